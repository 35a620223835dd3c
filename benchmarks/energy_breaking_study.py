"""Energy-breaking study: why E_K sits near 0.5 here where the article finds it "always very high".

The article (Eq. 7-8, Fig. 10-11): K is Eq. 7 "measured only in the portion of the domain located upstream of the
barrier position, regardless of the presence of the barrier"; E_K = ∫(K_undisturbed − K_barrier) dt /
∫K_undisturbed dt from the first impact t0 over "the first 10 dimensionless time units"; E_K is "always very high
… a weak function of the channel inclination … even for relatively large slits (S/W = 0.6)". The scene reads
exactly that (``dem.scenes.slit_dam``: K upstream of the barrier face, window 10 sqrt(H/g) from t0), and the
stored runs give E_K = 0.38-0.57 at θ = 20-40° and 0.11-0.24 at 10°, with the widest sampled slit S/W = 0.32.

Runs (:func:`plan`, fixed before any run): θ = 20° and 35° (θ/φ = 0.67, 1.17), S/r = 6, 10, 14, 18, 23
(S/W = 0.16 to 0.61), seed 1, fidelity ``quick`` but keeping the whole channel (``keep_downstream=None``, so that
the grains that passed the slit count in the channel reading), each barrier run against the undisturbed run of
its slope and settings. Every run stops at 12 s of simulated time (``max_time``): the readings below use
nothing later than t0 + 20 sqrt(H/g) ≤ 1.3 + 7.4 s, and a run is the same run up to its end whatever its time
limit, so the limit changes no reading and spares minutes of drain per run. Readings of each pair
(:func:`readings`), all from the runs' ``kinetic_energy.csv``:

* ``scene``: the scene's E_K (K upstream, window 10 sqrt(H/g));
* ``window_2x``: K upstream, window 20 sqrt(H/g) (how much the window's end matters);
* ``channel``: K_all, Eq. 7 over every grain in the channel, window 10 sqrt(H/g): the undisturbed K no longer
  falls as its mass passes the barrier plane, and the barrier run counts the grains that passed the slit;
* ``undisturbed_upstream_share``: the share of the undisturbed run's channel K that is upstream, averaged over
  the window: how much of the undisturbed flow the upstream reading still sees.

Decision rule (written before the runs): the article's text fixes the reading (K upstream, from t0, 10 time
units), and the scene follows it, so no definition changes by this study unless a reading shows that ours
departs from the text (e.g. t0 or the window measured differently). The study reports each reading against the
article's statement: "very high" read as E_K ≥ 0.8 at every slit, "weak function of inclination" as a change of
at most 0.1 between θ = 20° and 35° at the same S/r.

Resuming: one folder per run under ``--work`` (default ``benchmarks/results/energy_breaking_runs``); a finished
run (``result.json`` with the same settings, ended) is read, not rerun; a run with a checkpoint resumes. The
summary (``benchmarks/results/energy_breaking_study.json``) is rewritten after every run.

    python -m benchmarks.energy_breaking_study [--workers 2] [--work DIR]
    python -m benchmarks.energy_breaking_study --analyse
"""
from __future__ import annotations

import argparse
import concurrent.futures as cf
import csv
import json
import math
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
if not __package__ and str(ROOT) not in sys.path[:1]:
    # run as python benchmarks/energy_breaking_study.py: import this work tree's dem, not an installed one
    sys.path.insert(0, str(ROOT))

DEFAULT_WORK = HERE / "results" / "energy_breaking_runs"
SUMMARY = HERE / "results" / "energy_breaking_study.json"
SLOPES = (20.0, 35.0)  # [deg]
OPENINGS = (6.0, 10.0, 14.0, 18.0, 23.0)  # S/r [-]
SEED = 1
FIDELITY = "quick"
OVERRIDES = {"keep_downstream": None, "max_time": 12.0}  # [m], [s]: whole channel; past every reading's window
#: the physics version of the study's runs: its committed runs are of physics 3, whose friction for φ is Eq. 6's;
#: pinned (``dem.scenes.slit_dam.friction_of_physics``) so that they stay its runs under a later default map
STUDY_PHYSICS_VERSION = 3
PHI = 30.0  # [deg]: the scene's default material
VERY_HIGH = 0.8  # [-] "always very high", as read here
WEAK_SLOPE = 0.1  # [-] "a weak function of the channel inclination", as read here
FINISHED = ("rest", "drained", "settled", "max_time")


def plan() -> list[dict]:
    """Every run: the undisturbed run of each slope first, then the barrier runs."""
    runs = [{"key": f"theta{t:g}_undisturbed", "theta": t, "s_over_r": None} for t in SLOPES]
    runs += [{"key": f"theta{t:g}_sr{s:g}", "theta": t, "s_over_r": s} for t in SLOPES for s in OPENINGS]
    return runs


def parameters(theta: float, s_over_r: float | None):
    from dem.scenes.slit_dam import SlitDamParameters, friction_of_physics
    return SlitDamParameters(theta=theta, phi=PHI, s_over_r=s_over_r, no_barrier=s_over_r is None, seed=SEED,
                             fidelity=FIDELITY, **OVERRIDES, **friction_of_physics(STUDY_PHYSICS_VERSION, PHI))


def finished(folder: Path, params) -> dict | None:
    """The run's result if ``folder`` holds a finished run of these settings, else None."""
    from dem.scenes.parameters import jsonable_settings
    path = folder / "result.json"
    if not path.exists():
        return None
    result = json.loads(path.read_text())
    if result.get("settings") != jsonable_settings(params) or result.get("ended_by") not in FINISHED:
        return None
    return result


def run_one(spec: dict, work: Path) -> dict:
    from dem.scenes.slit_dam import run_slit_dam
    params = parameters(spec["theta"], spec["s_over_r"])
    folder = work / spec["key"]
    done = finished(folder, params)
    if done is not None:
        return done
    undisturbed = None
    if spec["s_over_r"] is not None:
        undisturbed = finished(work / f"theta{spec['theta']:g}_undisturbed", parameters(spec["theta"], None))
        if undisturbed is None:
            raise RuntimeError(f"{spec['key']}: its undisturbed run has not finished")
    resume = (folder / "checkpoint.npz").exists()
    return run_slit_dam(params, folder, threads=1, undisturbed=undisturbed, resume=resume)


def series(folder: Path) -> dict[str, np.ndarray]:
    """t [s], K [J] (upstream) and K_all [J] (channel) of a run folder's kinetic_energy.csv."""
    with open(folder / "kinetic_energy.csv") as fh:
        rows = list(csv.DictReader(fh))
    return {k: np.array([float(r[k]) for r in rows]) for k in ("t", "K", "K_all")}


def energy_breaking(t_b, K_b, t_u, K_u, t0: float, window: float, undisturbed_ended: bool) -> float:
    """Eq. 8 over [t0, t0 + window] (``dem.measurements.energy_breaking_efficiency``); an undisturbed run that
    ended (at rest or drained) before the window's end is extended by zero kinetic energy, as the scene does."""
    from dem import measurements
    if undisturbed_ended and t_u[-1] < t0 + window:
        t_u, K_u = np.append(t_u, t0 + window), np.append(K_u, 0.0)
    if t_b[-1] < t0 + window:
        return math.nan  # the barrier run stopped before the window's end: not measured
    return measurements.energy_breaking_efficiency(t_b, K_b, t_u, K_u, t0, window)


def readings(barrier: dict, undisturbed: dict, time_scale: float) -> dict:
    """Every reading of one pair, from the series dicts of :func:`series` plus ``t0`` and ``ended`` of each."""
    window = 10.0 * time_scale
    t0 = barrier["t0"]
    out = {}
    for name, key, w in (("scene", "K", window), ("window_2x", "K", 2 * window), ("channel", "K_all", window)):
        out[name] = energy_breaking(barrier["t"], barrier[key], undisturbed["t"], undisturbed[key], t0, w,
                                    undisturbed["ended"])
    inside = (undisturbed["t"] >= t0) & (undisturbed["t"] <= t0 + window) & (undisturbed["K_all"] > 0)
    share = undisturbed["K"][inside] / undisturbed["K_all"][inside]
    out["undisturbed_upstream_share"] = float(share.mean()) if share.size else math.nan
    return out


def analyse(rows: list[dict]) -> dict:
    """Readings against the article's statement (module docstring)."""
    verdict = {}
    for name in ("scene", "window_2x", "channel"):
        values = [r[name] for r in rows if math.isfinite(r.get(name, math.nan))]
        by = {(r["theta"], r["s_over_r"]): r[name] for r in rows}
        slope_changes = [abs(by[(SLOPES[0], s)] - by[(SLOPES[1], s)]) for s in OPENINGS
                         if (SLOPES[0], s) in by and (SLOPES[1], s) in by
                         and math.isfinite(by[(SLOPES[0], s)]) and math.isfinite(by[(SLOPES[1], s)])]
        verdict[name] = {"min": min(values) if values else math.nan, "max": max(values) if values else math.nan,
                         "very_high": bool(values) and min(values) >= VERY_HIGH,
                         "largest_slope_change": max(slope_changes) if slope_changes else math.nan,
                         "weak_in_slope": bool(slope_changes) and max(slope_changes) <= WEAK_SLOPE}
    complete = len(rows) == len(SLOPES) * len(OPENINGS)
    return {"complete": complete, "very_high_at_least": VERY_HIGH, "weak_slope_at_most": WEAK_SLOPE,
            "verdicts": verdict, "rows": sorted(rows, key=lambda r: (r["theta"], r["s_over_r"]))}


def pair_rows(work: Path, results: dict[str, dict]) -> list[dict]:
    """One row of readings per finished barrier run whose undisturbed run has finished."""
    from dem.scenes.slit_dam import G
    rows = []
    for spec in plan():
        if spec["s_over_r"] is None or spec["key"] not in results:
            continue
        ref_key = f"theta{spec['theta']:g}_undisturbed"
        if ref_key not in results:
            continue
        b, u = results[spec["key"]], results[ref_key]
        if not math.isfinite(b.get("t0", math.nan)):
            continue
        sb, su = series(work / spec["key"]), series(work / ref_key)
        sb.update(t0=b["t0"])
        su.update(ended=u["ended_by"] in ("rest", "drained"))
        time_scale = math.sqrt(b["settings"]["H"] / G)
        rows.append({"theta": spec["theta"], "s_over_r": spec["s_over_r"],
                     "S_over_W": spec["s_over_r"] * b["settings"]["r"] / b["settings"]["W"],
                     "E_K_stored": b.get("E_K"), "E_m": b.get("E_m"), "mechanism": b.get("mechanism"),
                     "ended_by": b.get("ended_by"), "wall_seconds": b.get("wall_seconds"),
                     "git_commit": b.get("git_commit"), "physics_version": b.get("physics_version"),
                     **readings(sb, su, time_scale)})
    return rows


def write_summary(work: Path, results: dict[str, dict]) -> dict:
    summary = analyse(pair_rows(work, results))
    SUMMARY.parent.mkdir(parents=True, exist_ok=True)
    tmp = SUMMARY.with_suffix(".tmp")
    tmp.write_text(json.dumps(summary, indent=1, default=float, allow_nan=True))
    tmp.replace(SUMMARY)
    return summary


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=1, help="runs at once, one thread each (default 1)")
    ap.add_argument("--work", type=Path, default=DEFAULT_WORK, help=f"run folders (default {DEFAULT_WORK})")
    ap.add_argument("--analyse", action="store_true", help="rewrite the summary from the finished runs only")
    args = ap.parse_args(argv)
    if args.workers < 1:
        ap.error(f"--workers must be at least 1, got {args.workers}")
    args.work.mkdir(parents=True, exist_ok=True)
    results = {}
    for spec in plan():
        done = finished(args.work / spec["key"], parameters(spec["theta"], spec["s_over_r"]))
        if done is not None:
            results[spec["key"]] = done
    if not args.analyse:
        todo = [s for s in plan() if s["key"] not in results]
        print(f"{len(results)} of {len(plan())} runs finished; running {len(todo)}", flush=True)
        with cf.ProcessPoolExecutor(max_workers=args.workers) as pool:
            for wave in ([s for s in todo if s["s_over_r"] is None], [s for s in todo if s["s_over_r"] is not None]):
                futures = {pool.submit(run_one, spec, args.work): spec for spec in wave}
                for fut in cf.as_completed(futures):
                    spec = futures[fut]
                    results[spec["key"]] = fut.result()
                    print(f"  {spec['key']}: {results[spec['key']].get('ended_by')}, E_K "
                          f"{results[spec['key']].get('E_K')}", flush=True)
                    write_summary(args.work, results)
    summary = write_summary(args.work, results)
    for name, v in summary["verdicts"].items():
        print(f"{name}: E_K {v['min']:.2f}-{v['max']:.2f}; very high (>= {VERY_HIGH}): {v['very_high']}; largest "
              f"change with slope {v['largest_slope_change']:.2f} (weak if <= {WEAK_SLOPE}): {v['weak_in_slope']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
