"""Is φ enough? Two materials of one angle of repose, and the article's θ/φ scaling across φ = 25°, 30°, 35°.

The design card describes the debris by its angle of repose φ alone, and the article plots its results against
θ/φ. Both are claims about this engine that the material map (``benchmarks/material_map.py``) makes testable:
many pairs (μ_s, μ_r) give one φ, and the same θ/φ can be reached at different φ.

Materials (``MATERIALS``), their (μ_s, μ_r) from the engine's map of heaps (``benchmarks/material_map.py``'s fit
of the form its rule chooses, once its grid is complete) and frozen in ``<work>/plan.json`` at the first run, so
that a later refit of the map cannot change a study under way:

* ``phi30``: φ = 30° on the toolkit's path (``dem.constitutive``, the map's inverse since physics 4): the
  article's ratio line μ_r = (0.068/0.58) μ_s up to μ_s = 1.0, then μ_r up at μ_s = 1.0 (path
  "ratio_then_mu_r" of ``benchmarks/material_map.py``, its last leg up to the map's ``mu_r_top``);
* ``phi30_alt``: φ = 30° at μ_s = 1.0 (the grid's largest), μ_r from the map: much more sliding friction and
  much less rolling resistance than ``phi30``;
* ``phi25`` and ``phi35``: φ = 25° and 35° on the same path. 25° and 30° lie on the ratio line; 35° lies just
  past its end (the complete map puts the line's end, μ_s = 1.0, at 34.9°), at μ_s = 1.0 with a little more μ_r.
  (Stated before any run of the study: when it was written the materials were "on the ratio line", which the
  complete map does not reach at 35°; the toolkit's own path is the material a practitioner's φ becomes.)

Points: θ/φ = 2/3 and 7/6 (θ = 20° and 35° at φ = 30°, the article's 0.67 and 1.17), S/r = 4 and 6; seeds 1, 2,
3; the ``--fidelity`` preset (default ``quick``) with the default barrier; one undisturbed run per material, θ and
seed, shared by that material's barrier runs at that θ and seed (E_K needs it). 48 barrier runs and 24
undisturbed runs.

Decision rule (written before any run of this study). At each point a comparison sets a material B against a
material A (``COMPARISONS``): ``phi30_alt`` against ``phi30`` (is φ enough?), ``phi25`` and
``phi35`` against ``phi30`` (θ/φ scaling). For E_m and for E_K, Δ = mean(B) − mean(A) over the seeds,
with the two-sided 90 % Welch interval of the difference of means (two one-sided tests at 5 %):

* *equivalent* when the interval lies inside (−m, m), margins m = 0.10 for E_m (a tenth of the released mass) and
  0.05 for E_K (a tenth of its typical value, 0.5);
* *different* when the interval excludes 0 and |Δ| > m;
* *inconclusive* otherwise (or with fewer than two values on a side).

The mechanism *agrees* when both materials' modal letters (the letter most seeds give; a tie gives none) exist and
are equal, *differs* when both exist and differ, and is inconclusive otherwise. A point *agrees* when E_m and
E_K are equivalent and the mechanism agrees; it *differs* when any of the three is different; else it is
inconclusive. A claim *holds* when every point of its comparisons agrees, is *refuted* when any point differs,
and is *not shown* otherwise; it is *pending* until every run of its comparisons has finished. E_m and the
mechanism are read from runs whose ending is final (``dem.scenes.slit_dam.FINAL_ENDINGS``) only; E_K, read in
a window that closes seconds after the first impact, from every run that finished without error.

What the answers decide (stated with the rule): if φ is enough, release v1 samples the material along the ratio
line only and a recommendation for φ holds for any debris of that φ; if it is refuted, v1 still samples the
ratio line, and every answer states that it is for that line's materials (the book shows by how much the other
material differs). If the θ/φ scaling holds, v1 samples few φ values and reads its results in θ/φ; if it is
refuted, φ is sampled as its own axis at three values or more. A claim *not shown* (added while the study ran,
before either claim had left *pending*): it is read as the issue reads it, "where the study does not show that
θ/φ collapses the outcomes, sample φ as densely as θ/φ", so v1 samples the other φ on the full grid, as if
refuted; and a recommendation states that φ alone was not shown to be enough, as if that claim were refuted.

Runs (``--work``, default ``benchmarks/results/phi_study_runs``): one folder per run
(``phi30_theta20_sr4_seed1``, ``phi30_theta20_seed1_undisturbed``); a finished run with the same
settings is read, not rerun; a checkpoint is resumed. The summary (``<work>/summary.json``) is rewritten after
every run.

    python -m benchmarks.phi_study --plan                     # the materials from the map, the runs, nothing run
    python -m benchmarks.phi_study [--workers 2] [--materials phi30,phi30_alt] [--seeds 1,2,3]
                                   [--fidelity quick] [--threads 1] [--work DIR] [--summary-only]
"""
from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
if str(HERE.parent) not in sys.path:
    sys.path.insert(0, str(HERE.parent))

from benchmarks.process_pool import run_tasks  # noqa: E402
from benchmarks.barrier_comparison import FINISHED, finished_result  # noqa: E402  (the same run folders)

DEFAULT_WORK = HERE / "results" / "phi_study_runs"
#: the materials, by name: φ [deg] and the path through (μ_s, μ_r) on which the map is inverted
MATERIALS = {
    "phi30": {"phi": 30.0, "path": "ratio_then_mu_r"},
    "phi30_alt": {"phi": 30.0, "path": "fixed_mu_s", "mu_s": 1.0},
    "phi25": {"phi": 25.0, "path": "ratio_then_mu_r"},
    "phi35": {"phi": 35.0, "path": "ratio_then_mu_r"},
}
THETA_OVER_PHI = (2.0 / 3.0, 7.0 / 6.0)
S_OVER_R = (4.0, 6.0)
SEEDS = (1, 2, 3)
#: (claim, material B, material A)
COMPARISONS = (("phi_enough", "phi30_alt", "phi30"),
               ("theta_over_phi_scaling", "phi25", "phi30"),
               ("theta_over_phi_scaling", "phi35", "phi30"))
MARGINS = {"E_m": 0.10, "E_K": 0.05}
CONFIDENCE = 0.90


# ---------------------------------------------------------------------------------------------------------------
# the materials and the runs
# ---------------------------------------------------------------------------------------------------------------

def materials_from_map(fit: dict, names=tuple(MATERIALS), mu_r_top: float = 0.2) -> dict:
    """(μ_s, μ_r) of each named material on the map ``fit`` (either form of ``benchmarks/material_map.py``), the
    path "ratio_then_mu_r" ending at ``mu_r_top`` [-] (the map's, at μ_s = 1.0)."""
    from benchmarks.material_map import material_for_phi
    out = {}
    for name in names:
        spec = MATERIALS[name]
        mu_s, mu_r = material_for_phi(spec["phi"], fit, path=spec["path"], mu_s=spec.get("mu_s"),
                                      mu_r_range=(0.0, mu_r_top))
        out[name] = {**spec, "mu_s": float(mu_s), "mu_r": float(mu_r)}
    return out


def map_is_complete(results: dict) -> tuple[bool, str]:
    """Whether the material map's results hold a fit of the whole grid (every grid heap finished)."""
    from benchmarks.material_map import GRID, SEEDS as MAP_SEEDS
    fit = results.get("fit") or {}
    expected = len(GRID) * len(MAP_SEEDS)
    grid = [r for r in (results.get("runs") or {}).values() if r.get("kind") == "grid"]
    done = [r for r in grid if r.get("ended_by") is not None]
    if not fit or len(done) < expected:
        return False, f"{len(done)} of the map's {expected} grid heaps have finished"
    return True, f"fit of {fit.get('n_heaps')} heaps"


def load_plan(work: Path, map_path: Path | None = None) -> dict:
    """The study's frozen materials (``<work>/plan.json``), made from the complete map at the first call."""
    from benchmarks.material_map import OUT as MAP_OUT
    path = work / "plan.json"
    if path.exists():
        return json.loads(path.read_text())
    map_path = Path(map_path or MAP_OUT)
    results = json.loads(map_path.read_text()) if map_path.exists() else {}
    complete, why = map_is_complete(results)
    if not complete:
        raise RuntimeError(f"the material map is not complete ({why}): finish benchmarks/material_map.py first; "
                           "the study's materials come from the whole grid's fit")
    from benchmarks.material_map import chosen_fit
    fit = chosen_fit(results)
    coefficients = ("phi_inf", "C", "a", "b") if fit["form_name"] == "saturating" else ("A", "mu_r_star")
    mu_r_top = float((results.get("inverse_of_chosen_form") or {}).get("mu_r_top", 0.2))
    plan = {"materials": materials_from_map(fit, mu_r_top=mu_r_top),
            "map": {"form": fit["form_name"], **{k: fit[k] for k in coefficients}, "n_heaps": fit.get("n_heaps"),
                    "rms_residual_deg": fit.get("rms_residual_deg"), "mu_r_top": mu_r_top, "source": str(map_path.name),
                    "written_by": results.get("written_by")}}
    from dem.scenes.runner import write_json_atomic
    work.mkdir(parents=True, exist_ok=True)
    write_json_atomic(path, plan)
    return plan


def theta_of(material: dict, theta_over_phi: float) -> float:
    """Slope θ [deg] of a point θ/φ for a material of angle of repose φ, rounded to 1e-6 deg."""
    return round(theta_over_phi * material["phi"], 6)


def run_name(material: str, theta: float, s_over_r: float | None, seed: int) -> str:
    """Folder name of a run; ``s_over_r = None`` names the undisturbed run."""
    if s_over_r is None:
        return f"{material}_theta{theta:.4g}_seed{seed}_undisturbed"
    return f"{material}_theta{theta:.4g}_sr{s_over_r:g}_seed{seed}"


def parameters(material: dict, theta: float, s_over_r, seed: int, fidelity: str):
    """The scene's settings of a run (undisturbed when ``s_over_r`` is None); φ labels the run, the friction is
    the material's."""
    from dem.scenes.slit_dam import SlitDamParameters
    common = dict(theta=theta, phi=material["phi"], mu_s=material["mu_s"], mu_r=material["mu_r"], seed=seed,
                  fidelity=fidelity)
    if s_over_r is None:
        return SlitDamParameters(no_barrier=True, **common)
    return SlitDamParameters(s_over_r=s_over_r, **common)


def tasks(plan: dict, materials, seeds, fidelity: str, work: Path, threads: int) -> tuple[list, list]:
    """The undisturbed runs and the barrier runs, as :func:`run_one`'s tasks."""
    refs, runs = [], []
    for name in materials:
        material = plan["materials"][name]
        for t_over_phi in THETA_OVER_PHI:
            theta = theta_of(material, t_over_phi)
            for seed in seeds:
                ref = work / run_name(name, theta, None, seed)
                common = {"material": name, "spec": material, "theta": theta, "theta_over_phi": t_over_phi,
                          "seed": seed, "fidelity": fidelity, "threads": threads}
                refs.append({**common, "s_over_r": None, "folder": str(ref)})
                for s in S_OVER_R:
                    runs.append({**common, "s_over_r": s, "folder": str(work / run_name(name, theta, s, seed)),
                                 "undisturbed_folder": str(ref)})
    return refs, runs


def run_one(task: dict) -> dict:
    """Run (or read, or resume) one run of the study; returns its result."""
    from dem.scenes.slit_dam import run_slit_dam
    folder = Path(task["folder"])
    params = parameters(task["spec"], task["theta"], task["s_over_r"], task["seed"], task["fidelity"])
    done = finished_result(folder, params)
    if done is not None:
        return done
    undisturbed = None
    if task["s_over_r"] is not None:
        reference = parameters(task["spec"], task["theta"], None, task["seed"], task["fidelity"])
        undisturbed = finished_result(Path(task["undisturbed_folder"]), reference)
        if undisturbed is None:
            raise RuntimeError(f"{folder.name}: its undisturbed run in {task['undisturbed_folder']} has not finished")
    folder.mkdir(parents=True, exist_ok=True)
    resume = (folder / "checkpoint.npz").exists()
    return run_slit_dam(params, folder, threads=task["threads"], undisturbed=undisturbed, resume=resume)


def run_row(task: dict, result: dict) -> dict:
    """The summary's row of one run."""
    return {"name": Path(task["folder"]).name, "material": task["material"], "phi": task["spec"]["phi"],
            "mu_s": task["spec"]["mu_s"], "mu_r": task["spec"]["mu_r"], "theta": task["theta"],
            "theta_over_phi": task["theta_over_phi"], "s_over_r": task["s_over_r"], "seed": task["seed"],
            "status": result.get("status"), "ended_by": result.get("ended_by"), "E_m": result.get("E_m"),
            "E_K": result.get("E_K"), "mechanism": result.get("mechanism"), "t_end": result.get("t_end"),
            "wall_seconds": result.get("wall_seconds"), "error": result.get("error")}


# ---------------------------------------------------------------------------------------------------------------
# the rule
# ---------------------------------------------------------------------------------------------------------------

def welch_interval(a, b, confidence: float = CONFIDENCE):
    """Δ = mean(b) − mean(a) and its two-sided Welch interval at ``confidence``; None with < 2 values a side."""
    from scipy.stats import t as student_t
    a, b = [float(x) for x in a], [float(x) for x in b]
    if len(a) < 2 or len(b) < 2:
        return None
    d = statistics.fmean(b) - statistics.fmean(a)
    va, vb = statistics.variance(a) / len(a), statistics.variance(b) / len(b)
    se = math.sqrt(va + vb)
    if se == 0.0:
        return d, d, d
    df = (va + vb) ** 2 / (va**2 / (len(a) - 1) + vb**2 / (len(b) - 1))
    half = float(student_t.ppf(0.5 + confidence / 2.0, df)) * se
    return d, d - half, d + half


def verdict(interval, margin: float) -> str:
    """'equivalent', 'different' or 'inconclusive' for an interval (Δ, low, high) and a margin (module rule)."""
    if interval is None:
        return "inconclusive"
    d, lo, hi = interval
    if -margin < lo and hi < margin:
        return "equivalent"
    if (lo > 0.0 or hi < 0.0) and abs(d) > margin:
        return "different"
    return "inconclusive"


def modal_letter(letters) -> str | None:
    from benchmarks.barrier_comparison import modal_letter as modal
    return modal(letters)


def _finite(v) -> bool:
    return v is not None and math.isfinite(float(v))


def compare_point(rows_a: list[dict], rows_b: list[dict]) -> dict:
    """The rule at one point: E_m, E_K and mechanism of material B against material A."""
    from dem.scenes.slit_dam import FINAL_ENDINGS

    def values(rows, key):
        final = key != "E_K"
        return [r[key] for r in sorted(rows, key=lambda r: r["seed"])
                if r.get("status") == "ok" and _finite(r.get(key)) and (not final or r["ended_by"] in FINAL_ENDINGS)]

    out = {}
    for key in ("E_m", "E_K"):
        a, b = values(rows_a, key), values(rows_b, key)
        interval = welch_interval(a, b)
        out[key] = {"A": a, "B": b, "delta": None if interval is None else interval[0],
                    "interval": None if interval is None else [interval[1], interval[2]],
                    "margin": MARGINS[key], "verdict": verdict(interval, MARGINS[key])}
    letters_a = [r["mechanism"] for r in sorted(rows_a, key=lambda r: r["seed"])
                 if r.get("status") == "ok" and r["ended_by"] in FINAL_ENDINGS]
    letters_b = [r["mechanism"] for r in sorted(rows_b, key=lambda r: r["seed"])
                 if r.get("status") == "ok" and r["ended_by"] in FINAL_ENDINGS]
    ma, mb = modal_letter(letters_a), modal_letter(letters_b)
    mech = "inconclusive" if ma is None or mb is None else ("agrees" if ma == mb else "differs")
    out["mechanism"] = {"A": letters_a, "B": letters_b, "modal_A": ma, "modal_B": mb, "verdict": mech}
    verdicts = (out["E_m"]["verdict"], out["E_K"]["verdict"], mech)
    if verdicts == ("equivalent", "equivalent", "agrees"):
        out["verdict"] = "agrees"
    elif "different" in verdicts or "differs" in verdicts:
        out["verdict"] = "differs"
    else:
        out["verdict"] = "inconclusive"
    return out


def summarize(rows: list[dict], seeds=SEEDS) -> dict:
    """Every comparison at every point, and the verdict of each claim (module rule)."""
    by = {}
    for r in rows:
        if r["s_over_r"] is not None:
            by.setdefault((r["material"], round(r["theta_over_phi"], 6), r["s_over_r"]), []).append(r)
    comparisons, claims = [], {}
    for claim, b, a in COMPARISONS:
        for t_over_phi in THETA_OVER_PHI:
            for s in S_OVER_R:
                key_a, key_b = (a, round(t_over_phi, 6), s), (b, round(t_over_phi, 6), s)
                rows_a, rows_b = by.get(key_a, []), by.get(key_b, [])
                done = (len([r for r in rows_a if r["ended_by"] in FINISHED]) == len(seeds)
                        and len([r for r in rows_b if r["ended_by"] in FINISHED]) == len(seeds))
                entry = {"claim": claim, "A": a, "B": b, "theta_over_phi": t_over_phi, "s_over_r": s,
                         "complete": done, **compare_point(rows_a, rows_b)}
                comparisons.append(entry)
                claims.setdefault(claim, []).append(entry)
    verdicts = {}
    for claim, entries in claims.items():
        if not all(e["complete"] for e in entries):
            verdicts[claim] = "pending"
        elif all(e["verdict"] == "agrees" for e in entries):
            verdicts[claim] = "holds"
        elif any(e["verdict"] == "differs" for e in entries):
            verdicts[claim] = "refuted"
        else:
            verdicts[claim] = "not shown"
    return {"comparisons": comparisons, "claims": verdicts, "margins": MARGINS, "confidence": CONFIDENCE}


def write_summary(path: Path, plan: dict, rows: list[dict], args) -> dict:
    from dem.scenes.runner import write_json_atomic
    full = tuple(args.materials) == tuple(MATERIALS) and tuple(args.seeds) == SEEDS
    summary = {"fidelity": args.fidelity, "plan": plan, "seeds": list(args.seeds), "full_study": full,
               "runs": sorted(rows, key=lambda r: r["name"]), **summarize(rows, args.seeds)}
    if not full:
        summary["claims"] = {claim: None for claim in summary["claims"]}
    write_json_atomic(path, summary)
    return summary


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", default=str(DEFAULT_WORK), help="run folders and summary (default: %(default)s)")
    ap.add_argument("--map", default=None, help="the material map's results file (default: "
                                                "benchmarks/results/material_map.json)")
    ap.add_argument("--workers", type=int, default=1, help="processes (default: %(default)s)")
    ap.add_argument("--threads", type=int, default=1, help="numba threads per run (default: %(default)s)")
    ap.add_argument("--fidelity", default="quick", help="scene preset (default: %(default)s)")
    ap.add_argument("--materials", type=lambda s: tuple(s.split(",")), default=tuple(MATERIALS),
                    help=f"comma-separated, from {', '.join(MATERIALS)} (default: all)")
    ap.add_argument("--seeds", type=lambda s: tuple(int(x) for x in s.split(",")), default=SEEDS,
                    help="comma-separated seeds (default: 1,2,3)")
    ap.add_argument("--plan", action="store_true", help="print the materials and the runs, run nothing")
    ap.add_argument("--summary-only", action="store_true", help="summarize the finished runs, run nothing")
    args = ap.parse_args(argv)
    if args.workers < 1:
        ap.error("--workers must be >= 1")
    unknown = sorted(set(args.materials) - set(MATERIALS))
    if unknown:
        ap.error(f"--materials: unknown {unknown}; allowed: {', '.join(MATERIALS)}")
    work = Path(args.work)
    try:
        plan = load_plan(work, args.map)
    except RuntimeError as exc:
        print(exc, file=sys.stderr)
        return 2
    refs, runs = tasks(plan, args.materials, args.seeds, args.fidelity, work, args.threads)
    rows = []
    for task in refs + runs:
        params = parameters(task["spec"], task["theta"], task["s_over_r"], task["seed"], task["fidelity"])
        result = finished_result(Path(task["folder"]), params)
        if result is not None:
            rows.append(run_row(task, result))
    done = {r["name"] for r in rows}
    if args.plan:
        for name in args.materials:
            m = plan["materials"][name]
            print(f"{name}: phi = {m['phi']:g} deg, mu_s = {m['mu_s']:.4f}, mu_r = {m['mu_r']:.4f}")
        todo = [t for t in refs + runs if Path(t["folder"]).name not in done]
        print(f"{len(refs) + len(runs)} runs, {len(todo)} to run")
        return 0
    summary_path = work / "summary.json"
    write_summary(summary_path, plan, rows, args)
    if args.summary_only:
        return 0

    def on_done(task, result):
        name = Path(task["folder"]).name
        rows[:] = [r for r in rows if r["name"] != name] + [run_row(task, result)]
        summary = write_summary(summary_path, plan, rows, args)
        print(f"{name}: {result.get('ended_by')}, E_m = {result.get('E_m')}, E_K = {result.get('E_K')}, "
              f"mechanism = {result.get('mechanism')}, {result.get('wall_seconds', 0.0):.0f} s; "
              f"claims {summary['claims']}", flush=True)

    run_tasks(run_one, [t for t in refs if Path(t["folder"]).name not in done], args.workers, on_done)
    run_tasks(run_one, [t for t in runs if Path(t["folder"]).name not in done], args.workers, on_done)
    summary = write_summary(summary_path, plan, rows, args)
    print(f"claims: {summary['claims']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
