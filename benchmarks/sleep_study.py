"""What sleeping grains buy and what they cost: whole slit-dam runs with and without sleep, side by side.

Sleep (``SlitDamParameters(sleep_speed=..., sleep_duration=...)``, the rule in ``dem.Simulation``) stops
integrating islands of grains that have stayed calm; any awake contact wakes them. It changes the run (a
sleeping grain is held exactly at rest where it would creep), so its cost is judged on the outcomes, and what
it buys is the share of grain-steps it removes (``awake_share`` of each result: awake free grain-steps over all
free grain-steps) and the wall time.

Points (φ = 30°): the fidelity study's six, θ = 20° and 35° at S/r = 4, 6, 10; seeds 1, 2, 3; variants
``none`` (the preset as it is) and one per threshold pair in ``THRESHOLDS`` (``--variants`` picks some), at the
``--fidelity`` preset (default ``quick``; a variant is screened only against ``none`` runs of the same work
folder). Each run's undisturbed reference is run without sleep and shared by
the variants of its (θ, seed), so E_m's m_base is the same for all of them.

Decision rule (written before any run of this study). Sleep can become ``quick``'s default only through the
fidelity study's rule against ``paper`` (``benchmarks/fidelity_study.py``) at all six points and three seeds;
this study is the screen before that campaign. A variant passes the screen when, over the runs that finished
with and without it: the mechanism letter is the same in at least as many runs as two seeds of ``none`` agree
with each other at the same points (the replicate agreement, computed from the ``none`` runs), its mean
|ΔE_m| and |ΔE_K| against ``none`` (same point and seed) are at most the seed-to-seed standard deviation of
``none`` at those points (or 0.02 when a single seed ran), and the awake share is below 0.9 (at least a tenth of
the integration removed). A partial study (``--points``/``--seeds`` other than the defaults) reports but does
not screen (``"full_study": false``).

Runs (``--work``, default ``runs/sleep_study``): one folder per run (``theta35_sr4_seed1_sleep1mm``,
``theta35_seed1_undisturbed``); a finished run with the same settings is read, not rerun; a checkpoint is
resumed. The summary (``--summary``, default ``<work>/summary.json``) is rewritten after each run.

    python -m benchmarks.sleep_study [--work DIR] [--workers 2] [--variants none,sleep1mm,sleep5mm]
                                     [--points 35:4,35:6] [--seeds 1] [--fidelity quick] [--threads 1]
                                     [--summary-only]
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
from benchmarks.barrier_comparison import finished_result, parse_points  # noqa: E402  (same run folders)

PHI = 30.0  # [deg]
#: the physics version of the study's runs: its committed runs are of physics 3, whose friction for φ is Eq. 6's;
#: pinned (``dem.scenes.slit_dam.friction_of_physics``) so that they stay its runs under a later default map
STUDY_PHYSICS_VERSION = 3
POINTS = ((20.0, 4.0), (20.0, 6.0), (20.0, 10.0), (35.0, 4.0), (35.0, 6.0), (35.0, 10.0))  # (θ [deg], S/r)
SEEDS = (1, 2, 3)
# variant -> (sleep_speed [m/s], sleep_duration [s]); "none" runs without sleep
THRESHOLDS = {"none": None, "sleep1mm": (1e-3, 0.5), "sleep5mm": (5e-3, 0.5)}
AWAKE_SHARE_LIMIT = 0.9  # the screen's least saving: a tenth of the grain-steps
SINGLE_SEED_E_MARGIN = 0.02  # |ΔE_m|, |ΔE_K| allowed when no seed scatter is available


def run_name(theta, s_over_r, seed, variant) -> str:
    if s_over_r is None:
        return f"theta{theta:g}_seed{seed}_undisturbed"
    return f"theta{theta:g}_sr{s_over_r:g}_seed{seed}_{variant}"


def parameters(theta, s_over_r, seed, variant, fidelity):
    """The scene's settings of a run (undisturbed, without sleep, when ``s_over_r`` is None)."""
    from dem.scenes.slit_dam import SlitDamParameters, friction_of_physics
    friction = friction_of_physics(STUDY_PHYSICS_VERSION, PHI)
    if s_over_r is None:
        return SlitDamParameters(theta=theta, phi=PHI, seed=seed, fidelity=fidelity, no_barrier=True, **friction)
    sleep = THRESHOLDS[variant]
    extra = {} if sleep is None else {"sleep_speed": sleep[0], "sleep_duration": sleep[1]}
    return SlitDamParameters(theta=theta, phi=PHI, s_over_r=s_over_r, seed=seed, fidelity=fidelity, **extra,
                             **friction)


def run_one(task: dict) -> dict:
    from dem.scenes.slit_dam import run_slit_dam
    folder = Path(task["folder"])
    params = parameters(task["theta"], task["s_over_r"], task["seed"], task["variant"], task["fidelity"])
    done = finished_result(folder, params)
    if done is not None:
        return done
    undisturbed = None
    if task["s_over_r"] is not None:
        reference = parameters(task["theta"], None, task["seed"], None, task["fidelity"])
        undisturbed = finished_result(Path(task["undisturbed_folder"]), reference)
        if undisturbed is None:
            raise RuntimeError(f"{folder.name}: its undisturbed run has not finished")
    resume = (folder / "checkpoint.npz").exists()
    return run_slit_dam(params, folder, threads=task["threads"], undisturbed=undisturbed, resume=resume)


def row_of(task, result) -> dict:
    return {"name": Path(task["folder"]).name, "theta": task["theta"], "s_over_r": task["s_over_r"],
            "seed": task["seed"], "variant": task["variant"], "status": result.get("status"),
            "ended_by": result.get("ended_by"), "E_m": result.get("E_m"), "E_K": result.get("E_K"),
            "mechanism": result.get("mechanism"), "t_end": result.get("t_end"),
            "wall_seconds": result.get("wall_seconds"), "awake_share": result.get("awake_share"),
            "particle_steps": result.get("particle_steps")}


def _finite(x) -> bool:
    return x is not None and isinstance(x, (int, float)) and math.isfinite(x)


def screen(rows: list[dict], variants, full_study: bool) -> dict:
    """Per variant: runs compared with ``none``, mechanism agreement, mean |ΔE_m| and |ΔE_K|, the awake share
    and wall time, and whether it passes the screen (module docstring); None when not a full study."""
    barrier = [r for r in rows if r["variant"] is not None and r["status"] == "ok"]
    none = {(r["theta"], r["s_over_r"], r["seed"]): r for r in barrier if r["variant"] == "none"}
    # the replicate agreement and scatter of "none": pairs of seeds at the same point
    pairs, same, sd_m, sd_k = 0, 0, [], []
    for point in {(t, s) for t, s, _ in none}:
        runs = [r for (t, s, _), r in none.items() if (t, s) == point]
        for a in range(len(runs)):
            for b in range(a + 1, len(runs)):
                pairs += 1
                same += runs[a]["mechanism"] == runs[b]["mechanism"]
        for key, out in (("E_m", sd_m), ("E_K", sd_k)):
            values = [r[key] for r in runs if _finite(r[key])]
            if len(values) > 1:
                out.append(statistics.stdev(values))
    agreement_replicates = same / pairs if pairs else None
    margin_m = statistics.mean(sd_m) if sd_m else SINGLE_SEED_E_MARGIN
    margin_k = statistics.mean(sd_k) if sd_k else SINGLE_SEED_E_MARGIN
    out = {"replicate_mechanism_agreement": agreement_replicates, "E_m_margin": margin_m, "E_K_margin": margin_k,
           "variants": {}}
    for variant in variants:
        if variant == "none":
            continue
        matched = [(r, none[(r["theta"], r["s_over_r"], r["seed"])]) for r in barrier
                   if r["variant"] == variant and (r["theta"], r["s_over_r"], r["seed"]) in none]
        if not matched:
            out["variants"][variant] = {"runs": 0}
            continue
        d_m = [abs(a["E_m"] - b["E_m"]) for a, b in matched if _finite(a["E_m"]) and _finite(b["E_m"])]
        d_k = [abs(a["E_K"] - b["E_K"]) for a, b in matched if _finite(a["E_K"]) and _finite(b["E_K"])]
        agree = sum(a["mechanism"] == b["mechanism"] for a, b in matched) / len(matched)
        shares = [a["awake_share"] for a, _ in matched if _finite(a.get("awake_share"))]
        walls = [(a["wall_seconds"], b["wall_seconds"]) for a, b in matched
                 if _finite(a["wall_seconds"]) and _finite(b["wall_seconds"])]
        entry = {"runs": len(matched), "mechanism_agreement": agree,
                 "mean_abs_dE_m": statistics.mean(d_m) if d_m else None,
                 "mean_abs_dE_K": statistics.mean(d_k) if d_k else None,
                 "awake_share_median": statistics.median(shares) if shares else None,
                 "wall_ratio_median": statistics.median(b / a for a, b in walls if a > 0) if walls else None}
        if full_study and agreement_replicates is not None and entry["mean_abs_dE_m"] is not None:
            entry["passes_screen"] = bool(agree >= agreement_replicates and entry["mean_abs_dE_m"] <= margin_m
                                          and (entry["mean_abs_dE_K"] or 0.0) <= margin_k
                                          and entry["awake_share_median"] is not None
                                          and entry["awake_share_median"] < AWAKE_SHARE_LIMIT)
        else:
            entry["passes_screen"] = None
        out["variants"][variant] = entry
    return out


def tasks(args):
    work = Path(args.work)
    refs, runs = [], []
    for theta in sorted({t for t, _ in args.points}, reverse=True):
        for seed in args.seeds:
            ref = work / run_name(theta, None, seed, None)
            refs.append({"theta": theta, "s_over_r": None, "seed": seed, "variant": None, "fidelity": args.fidelity,
                         "folder": str(ref), "threads": args.threads})
            for t, s in args.points:
                if t != theta:
                    continue
                for variant in args.variants:
                    runs.append({"theta": theta, "s_over_r": s, "seed": seed, "variant": variant,
                                 "fidelity": args.fidelity, "folder": str(work / run_name(theta, s, seed, variant)),
                                 "threads": args.threads, "undisturbed_folder": str(ref)})
    return refs, runs


def write_summary(path: Path, rows, args) -> dict:
    full = tuple(args.points) == POINTS and tuple(args.seeds) == SEEDS
    summary = {"fidelity": args.fidelity, "phi": PHI, "thresholds": {k: v for k, v in THRESHOLDS.items()},
               "full_study": full, "screen": screen(rows, args.variants, full),
               "runs": sorted(rows, key=lambda r: r["name"])}
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(summary, indent=1, allow_nan=True) + "\n")
    tmp.replace(path)
    return summary


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", default="runs/sleep_study", help="run folders (default runs/sleep_study)")
    ap.add_argument("--summary", default=None, help="summary JSON (default <work>/summary.json)")
    ap.add_argument("--workers", type=int, default=1, help="processes at once (default 1)")
    ap.add_argument("--threads", type=int, default=1, help="numba threads per run (default 1)")
    ap.add_argument("--fidelity", default="quick", help="slit-dam preset (default quick)")
    ap.add_argument("--variants", type=lambda s: tuple(s.split(",")), default=tuple(THRESHOLDS),
                    help=f"comma-separated, from {', '.join(THRESHOLDS)} (default all)")
    ap.add_argument("--seeds", type=lambda s: tuple(int(x) for x in s.split(",")), default=SEEDS,
                    help="comma-separated seeds (default 1,2,3)")
    ap.add_argument("--points", type=parse_points, default=POINTS, help="theta:S/r pairs (default the six)")
    ap.add_argument("--summary-only", action="store_true", help="summarize the finished runs, run nothing")
    args = ap.parse_args(argv)
    unknown = set(args.variants) - set(THRESHOLDS)
    if unknown:
        ap.error(f"--variants: unknown {sorted(unknown)}; allowed: {', '.join(THRESHOLDS)}")
    if args.workers < 1:
        ap.error("--workers must be >= 1")
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    summary_path = Path(args.summary) if args.summary else work / "summary.json"
    refs, runs = tasks(args)
    rows = []
    for task in refs + runs:
        params = parameters(task["theta"], task["s_over_r"], task["seed"], task["variant"], task["fidelity"])
        result = finished_result(Path(task["folder"]), params)
        if result is not None:
            rows.append(row_of(task, result))
    write_summary(summary_path, rows, args)
    if args.summary_only:
        return 0
    done = {r["name"] for r in rows}

    def on_done(task, result):
        name = Path(task["folder"]).name
        rows[:] = [r for r in rows if r["name"] != name] + [row_of(task, result)]
        write_summary(summary_path, rows, args)
        print(f"{name}: {result.get('ended_by')}, E_m = {result.get('E_m')}, mechanism = {result.get('mechanism')}, "
              f"awake share {result.get('awake_share')}, {result.get('wall_seconds', 0.0):.0f} s", flush=True)

    run_tasks(run_one, [t for t in refs if Path(t["folder"]).name not in done], args.workers, on_done)
    run_tasks(run_one, [t for t in runs if Path(t["folder"]).name not in done], args.workers, on_done)
    summary = write_summary(summary_path, rows, args)
    print(json.dumps(summary["screen"], indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
