"""Grains sorted into cell order: what it buys over a whole slit-dam run, and whether it changes an answer.

A dense deposit is read from memory pair by pair; once the grains have flowed, neighbours in space lie far
apart in the arrays (mean |i − j| over the listed pairs about 500 at θ = 35°, S/r 4, t = 3.5 s, against 110
after a sort). ``dem.Simulation(sort_interval=N)`` sorts them into the neighbour search's cell order every N
steps (:meth:`dem.Simulation.sort_particles`); the scenes read :data:`dem.scenes.slit_dam.SORT_INTERVAL` and
:data:`dem.scenes.heap.SORT_INTERVAL`. A sort changes only the order of the sums, so a sorted run is another
sample of the same flow, not the same trajectory.

Speed (``--speed``): θ = 35°, S/r 4, seed 1, φ = 30°, the ``quick`` preset, one thread: the barrier run with
sorting off and with sorting every :data:`INTERVAL` steps, both at the same time (one per core of this 2-core
machine), ``--repeats`` times (default 3). Each run's rate is its particle-steps over its wall seconds (the runs
need not end at the same time, being different samples); the ratio on/off of the rates and of the wall
seconds, and their medians, are printed and stored.

Outcomes: θ = 35° at S/r 4 and 10, seeds 1, 2, 3, sorting on (with their undisturbed runs, sorting on), against
the barrier comparison's runs with boxes at the same points and seeds (``benchmarks/results/
barrier_comparison_runs``, made at 3bcf4f7, whose engine is bitwise this one's with sorting off).

Decision rule (written before any run of this study): sorting every :data:`INTERVAL` steps becomes the
default of the slit-dam and heap scenes if the median rate ratio on/off is at least 1.05 and, at both points,
the φ study's rule (:func:`benchmarks.phi_study.compare_point`: the 90 % Welch interval of the difference of
means inside ±0.10 for E_m and ±0.05 for E_K, the modal mechanisms equal) finds the outcomes agree. Otherwise
it stays off and the study says which part failed.

Runs (``--work``, default ``benchmarks/results/sort_study_runs``): a finished run is read, not rerun; the summary
(``<work>/summary.json``) is rewritten after each.

    python -m benchmarks.sort_study [--workers 2] [--speed] [--repeats 3] [--work DIR] [--summary-only]
"""
from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

DEFAULT_WORK = HERE / "results" / "sort_study_runs"
OFF_RUNS = HERE / "results" / "barrier_comparison_runs"
INTERVAL = 1000  # [steps]
PHI = 30.0  # [deg]
#: the physics version of the study's runs: its committed runs are of physics 3, whose friction for φ is Eq. 6's;
#: pinned (``dem.scenes.slit_dam.friction_of_physics``) so that they stay its runs under a later default map
STUDY_PHYSICS_VERSION = 3
THETA = 35.0  # [deg]
POINTS = (4.0, 10.0)  # S/r
SEEDS = (1, 2, 3)
SPEED_POINT = (35.0, 4.0, 1)  # θ [deg], S/r, seed
RATE_RATIO_NEEDED = 1.05
FIDELITY = "quick"

RUN = """
import json, sys
from pathlib import Path
import dem.scenes.slit_dam as sd
theta, s_over_r, seed, fidelity, interval, out, undisturbed = json.loads(sys.argv[1])
sd.SORT_INTERVAL = interval
params = sd.SlitDamParameters(theta=theta, phi=%(phi)r, s_over_r=s_over_r, seed=seed, fidelity=fidelity,
                              no_barrier=s_over_r is None, **sd.friction_of_physics(%(version)r, %(phi)r))
ref = None if undisturbed is None else json.loads(Path(undisturbed).read_text())
resume = (Path(out) / "checkpoint.npz").exists()
result = sd.run_slit_dam(params, Path(out), threads=1, undisturbed=ref, resume=resume)
print(json.dumps({k: result.get(k) for k in ("ended_by", "status", "wall_seconds", "particle_steps", "t_end",
                                             "E_m", "E_K", "mechanism", "sort_interval")}))
""" % {"phi": PHI, "version": STUDY_PHYSICS_VERSION}


def run_name(s_over_r, seed: int) -> str:
    if s_over_r is None:
        return f"theta{THETA:g}_seed{seed}_undisturbed"
    return f"theta{THETA:g}_sr{s_over_r:g}_seed{seed}_sorted"


def start(theta, s_over_r, seed, interval, out: Path, undisturbed: Path | None) -> subprocess.Popen:
    """The run in a fresh process (the scene's SORT_INTERVAL set there), from the tree of this script."""
    args = json.dumps([theta, s_over_r, seed, FIDELITY, interval, str(out), None if undisturbed is None else
                       str(undisturbed)])
    return subprocess.Popen([sys.executable, "-c", RUN, args], stdout=subprocess.PIPE, text=True, cwd=ROOT)


def finish(proc: subprocess.Popen) -> dict:
    out, _ = proc.communicate()
    if proc.returncode != 0:
        raise RuntimeError(f"a run failed (exit {proc.returncode})")
    return json.loads(out.strip().splitlines()[-1])


def finished(folder: Path, interval) -> dict | None:
    """The result in ``folder`` if it is a finished run with this sort interval."""
    from benchmarks.barrier_comparison import FINISHED
    path = folder / "result.json"
    if not path.exists():
        return None
    result = json.loads(path.read_text())
    if result.get("ended_by") not in FINISHED or result.get("sort_interval") != interval:
        return None
    return result


def run_outcome(task: tuple) -> dict:
    s_over_r, seed, work = task
    folder = Path(work) / run_name(s_over_r, seed)
    done = finished(folder, INTERVAL)
    if done is not None:
        return done
    ref = None if s_over_r is None else Path(work) / run_name(None, seed) / "result.json"
    finish(start(THETA, s_over_r, seed, INTERVAL, folder, ref))
    return json.loads((folder / "result.json").read_text())


def row(result: dict, s_over_r, seed: int, sorted_: bool) -> dict:
    return {"material": "sorted" if sorted_ else "off", "theta_over_phi": THETA / PHI, "s_over_r": s_over_r,
            "seed": seed, "status": result.get("status"), "ended_by": result.get("ended_by"),
            "E_m": result.get("E_m"), "E_K": result.get("E_K"), "mechanism": result.get("mechanism"),
            "wall_seconds": result.get("wall_seconds"), "particle_steps": result.get("particle_steps"),
            "t_end": result.get("t_end")}


def off_rows() -> list[dict]:
    """The barrier comparison's boxes runs at the study's points (sorting off)."""
    rows = []
    for s in POINTS:
        for seed in SEEDS:
            path = OFF_RUNS / f"theta{THETA:g}_sr{s:g}_seed{seed}_boxes" / "result.json"
            if path.exists():
                rows.append(row(json.loads(path.read_text()), s, seed, False))
    return rows


def decide(on: list[dict], off: list[dict], speed: dict | None) -> dict:
    """The module's rule over the outcome rows and the speed measurement."""
    from benchmarks.phi_study import compare_point
    points = {}
    for s in POINTS:
        a = [r for r in off if r["s_over_r"] == s]
        b = [r for r in on if r["s_over_r"] == s]
        points[f"{s:g}"] = {"complete": len(a) == len(SEEDS) and len(b) == len(SEEDS), **compare_point(a, b)}
    ratio = (speed or {}).get("rate_ratio_median")
    complete = all(p["complete"] for p in points.values()) and ratio is not None
    outcomes_agree = all(p["verdict"] == "agrees" for p in points.values())
    fast_enough = ratio is not None and ratio >= RATE_RATIO_NEEDED
    return {"points": points, "outcomes_agree": outcomes_agree, "rate_ratio_median": ratio,
            "fast_enough": fast_enough, "complete": complete,
            "adopt": (outcomes_agree and fast_enough) if complete else None,
            "rule": f"adopt sorting every {INTERVAL} steps if the median rate ratio on/off >= {RATE_RATIO_NEEDED} "
                    "and the outcomes agree at both points by benchmarks.phi_study.compare_point"}


def measure_speed(repeats: int) -> dict:
    """Off and on side by side, ``repeats`` times: wall seconds, rates and their ratios."""
    theta, s, seed = SPEED_POINT
    ref = OFF_RUNS / f"theta{theta:g}_seed{seed}_undisturbed" / "result.json"
    pairs = []
    for _ in range(repeats):
        with tempfile.TemporaryDirectory() as tmp:
            procs = {label: start(theta, s, seed, interval, Path(tmp) / label, ref)
                     for label, interval in (("off", None), ("on", INTERVAL))}
            out = {label: finish(p) for label, p in procs.items()}
        rates = {k: v["particle_steps"] / v["wall_seconds"] for k, v in out.items()}
        pairs.append({"off": out["off"], "on": out["on"], "rate_ratio": rates["on"] / rates["off"],
                      "wall_ratio": out["off"]["wall_seconds"] / out["on"]["wall_seconds"]})
        print(f"off {out['off']['wall_seconds']:.1f} s ({rates['off'] / 1e6:.2f} M/s), on "
              f"{out['on']['wall_seconds']:.1f} s ({rates['on'] / 1e6:.2f} M/s): rate ratio "
              f"{pairs[-1]['rate_ratio']:.3f}", flush=True)
    return {"point": list(SPEED_POINT), "pairs": pairs,
            "rate_ratio_median": statistics.median(p["rate_ratio"] for p in pairs),
            "wall_ratio_median": statistics.median(p["wall_ratio"] for p in pairs)}


def write_summary(path: Path, on: list[dict], speed: dict | None) -> dict:
    from dem.provenance import provenance
    from dem.scenes.runner import write_json_atomic
    off = off_rows()
    summary = {"interval": INTERVAL, "fidelity": FIDELITY, "theta": THETA, "phi": PHI, "speed": speed,
               "runs_on": sorted(on, key=lambda r: (r["s_over_r"], r["seed"])), "runs_off": off,
               "decision": decide(on, off, speed), "written_by": provenance()}
    write_json_atomic(path, summary)
    return summary


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", default=str(DEFAULT_WORK), help="run folders and summary (default: %(default)s)")
    ap.add_argument("--workers", type=int, default=2, help="processes for the outcome runs (default: %(default)s)")
    ap.add_argument("--speed", action="store_true", help="measure the speed too (two processes at once)")
    ap.add_argument("--repeats", type=int, default=3, help="speed pairs (default: %(default)s)")
    ap.add_argument("--summary-only", action="store_true", help="summarize what has finished, run nothing")
    args = ap.parse_args(argv)
    if args.workers < 1 or args.repeats < 1:
        ap.error("--workers and --repeats must be >= 1")
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    path = work / "summary.json"
    previous = json.loads(path.read_text()) if path.exists() else {}
    speed = previous.get("speed")
    on = []
    for s in POINTS:
        for seed in SEEDS:
            done = finished(work / run_name(s, seed), INTERVAL)
            if done is not None:
                on.append(row(done, s, seed, True))
    if not args.summary_only:
        tasks = [(None, seed, str(work)) for seed in SEEDS]
        tasks += [(s, seed, str(work)) for s in POINTS for seed in SEEDS]
        refs, barrier = tasks[:len(SEEDS)], tasks[len(SEEDS):]
        with ProcessPoolExecutor(max_workers=args.workers) as pool:
            list(pool.map(run_outcome, refs))
            futures = {pool.submit(run_outcome, t): t for t in barrier
                       if finished(work / run_name(t[0], t[1]), INTERVAL) is None}
            for future in as_completed(futures):
                s, seed, _ = futures[future]
                result = future.result()
                on = [r for r in on if (r["s_over_r"], r["seed"]) != (s, seed)] + [row(result, s, seed, True)]
                write_summary(path, on, speed)
                print(f"S/r {s:g} seed {seed}: {result.get('ended_by')}, E_m = {result.get('E_m')}, "
                      f"E_K = {result.get('E_K')}, {result.get('mechanism')}, {result.get('wall_seconds'):.0f} s",
                      flush=True)
        if args.speed:
            speed = measure_speed(args.repeats)
    summary = write_summary(path, on, speed)
    d = summary["decision"]
    print(f"outcomes agree: {d['outcomes_agree']}, rate ratio median: {d['rate_ratio_median']}, adopt: {d['adopt']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
