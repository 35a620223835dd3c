"""Boxes against spheres: the slit-dam barrier as two analytic boxes or as an assembly of fixed spheres.

The article's barrier is "an assembly of compacted spheres" whose motion is prevented; ours is by default two
smooth boxes (``SlitDamParameters(barrier="boxes")``). A rough slit edge of spheres may hold arches that a
smooth edge lets go, so the clogging mechanism may depend on the choice. This study runs both barriers at the
same points and seeds and puts their outcomes side by side.

Points (φ = 30°): θ/φ = 1.17 (θ = 35°) at S/r = 4, 5, 6, 10, and θ/φ = 0.67 (θ = 20°) at S/r = 6, 10; seeds
1, 2, 3; barriers "boxes" and "spheres" (diameter 2 r, simple cubic packing; :mod:`dem.scenes.slit_dam`);
plus one undisturbed run per θ and seed, which both barriers' runs at that θ and seed share (the undisturbed
run has no barrier, so its settings do not depend on one). 36 barrier runs and 6 undisturbed runs at the
``--fidelity`` preset (default ``quick``).

Decision rule (written before any result of this study existed). The article's mechanisms are those of
Fig. 15, all at θ/φ = 1.17: R at S/r = 4, P at 5, B at 6, I at 10
(``benchmarks/reference/slit_dam_article_findings.csv``). At each of these four points a barrier's modal
mechanism is the letter most of its seeds give (finished runs only; a tie between letters gives no modal
letter, which agrees with nothing). The default barrier is the one whose modal letter agrees with the
article's at more of the four points; a tie goes to "boxes" (cheaper, and the status quo). The θ/φ = 0.67
points have no mechanism in the article's text (its Fig. 16 is lost) and are reported, not scored. The
decision is final only when every scored run has finished (``"complete": true`` in the summary); before that
the summary gives the counts so far. A run of part of the study (``--points``, ``--seeds`` or ``--barriers``
other than the defaults) gives no decision (``"full_study": false``).

Runs (``--work``, default ``runs/barrier_comparison``): one folder per run, ``theta35_sr4_seed1_spheres``,
``theta35_seed1_undisturbed``. A folder whose ``result.json`` holds the same settings and a finished run is
read, not rerun; one holding a checkpoint is resumed. ``--workers N`` runs N processes (the undisturbed runs
first, then the barrier runs). The summary (``--summary``, default ``<work>/summary.json``) is rewritten as
each run finishes: per run E_m, E_K, mechanism, t0, t_stop(z), wall seconds and how it ended; per point and
barrier the seeds' mechanisms, their modal letter, mean E_m and wall seconds; and the decision.

    python benchmarks/barrier_comparison.py [--work DIR] [--workers 2] [--fidelity quick] [--seeds 1,2,3]
                                            [--points 35:4,35:5,35:6,35:10,20:6,20:10] [--barriers boxes,spheres]
                                            [--summary FILE] [--threads 1] [--summary-only]
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from collections import Counter
from pathlib import Path

HERE = Path(__file__).resolve().parent
if str(HERE.parent) not in sys.path:
    sys.path.insert(0, str(HERE.parent))

from benchmarks.process_pool import run_tasks  # noqa: E402

PHI = 30.0  # [deg]
#: the physics version of the study's runs: its committed runs are of physics 3, whose friction for φ is Eq. 6's;
#: pinned (``dem.scenes.slit_dam.friction_of_physics``) so that they stay its runs under a later default map
STUDY_PHYSICS_VERSION = 3
POINTS = ((35.0, 4.0), (35.0, 5.0), (35.0, 6.0), (35.0, 10.0), (20.0, 6.0), (20.0, 10.0))  # (θ [deg], S/r)
SEEDS = (1, 2, 3)
BARRIERS = ("boxes", "spheres")
# the article's mechanisms (Fig. 15, θ/φ = 1.17), by (θ [deg], S/r): the points the decision scores
ARTICLE_MECHANISMS = {(35.0, 4.0): "R", (35.0, 5.0): "P", (35.0, 6.0): "B", (35.0, 10.0): "I"}
DEFAULT_BARRIER = "boxes"  # the tie's winner
FINISHED = ("rest", "drained", "settled", "max_time", "error")  # ended_by of a run that is done (error: failed)


def run_name(theta: float, s_over_r: float | None, seed: int, barrier: str | None) -> str:
    """Folder name of a run; ``s_over_r = None`` names the undisturbed run of (θ, seed)."""
    if s_over_r is None:
        return f"theta{theta:g}_seed{seed}_undisturbed"
    return f"theta{theta:g}_sr{s_over_r:g}_seed{seed}_{barrier}"


def parameters(theta, s_over_r, seed, barrier, fidelity):
    """The scene's settings of a run (undisturbed when ``s_over_r`` is None)."""
    from dem.scenes.slit_dam import SlitDamParameters, friction_of_physics
    friction = friction_of_physics(STUDY_PHYSICS_VERSION, PHI)
    if s_over_r is None:
        return SlitDamParameters(theta=theta, phi=PHI, seed=seed, fidelity=fidelity, no_barrier=True, **friction)
    return SlitDamParameters(theta=theta, phi=PHI, s_over_r=s_over_r, seed=seed, fidelity=fidelity, barrier=barrier,
                             **friction)


def finished_result(folder: Path, params) -> dict | None:
    """The run's result if ``folder`` holds a finished run of these settings, else None. A setting the stored run
    does not have matches when it is None here: a setting added to the scene after the run, off (sleep)."""
    from dem.scenes.parameters import jsonable_settings
    path = folder / "result.json"
    if not path.exists():
        return None
    with open(path) as fh:
        result = json.load(fh)
    stored = result.get("settings") or {}
    settings = {k: v for k, v in jsonable_settings(params).items() if k in stored or v is not None}
    if stored != settings or result.get("ended_by") not in FINISHED:
        return None
    return result


def run_one(task: dict) -> dict:
    """Run (or read) one run; ``task``: theta, s_over_r (None: undisturbed), seed, barrier, fidelity, folder,
    threads and, for a barrier run, the undisturbed run's folder. Returns its result."""
    from dem.scenes.slit_dam import run_slit_dam
    folder = Path(task["folder"])
    params = parameters(task["theta"], task["s_over_r"], task["seed"], task["barrier"], task["fidelity"])
    done = finished_result(folder, params)
    if done is not None:
        return done
    undisturbed = None
    if task["s_over_r"] is not None:
        reference = parameters(task["theta"], None, task["seed"], None, task["fidelity"])
        undisturbed = finished_result(Path(task["undisturbed_folder"]), reference)
        if undisturbed is None:
            raise RuntimeError(f"{folder.name}: its undisturbed run in {task['undisturbed_folder']} has not finished")
    resume = (folder / "checkpoint.npz").exists()
    return run_slit_dam(params, folder, threads=task["threads"], undisturbed=undisturbed, resume=resume)


def run_row(task: dict, result: dict) -> dict:
    """The summary's row of one run."""
    t_stop = result.get("t_stop")
    return {"name": Path(task["folder"]).name, "theta": task["theta"], "theta_over_phi": round(task["theta"] / PHI, 2),
            "s_over_r": task["s_over_r"], "seed": task["seed"], "barrier": task["barrier"] or "none",
            "status": result.get("status"), "ended_by": result.get("ended_by"), "E_m": result.get("E_m"),
            "E_K": result.get("E_K"), "mechanism": result.get("mechanism"), "t0": result.get("t0"),
            "t_stop": t_stop, "t_stop_z": result.get("t_stop_z"), "wall_seconds": result.get("wall_seconds"),
            "t_end": result.get("t_end"), "m_stop": result.get("m_stop"), "m_base": result.get("m_base"),
            "barrier_sphere_count": (result.get("geometry") or {}).get("barrier_sphere_count"),
            "error": result.get("error")}


def modal_letter(letters) -> str | None:
    """The letter most of ``letters`` give (None entries skipped); None for none or a tie between letters."""
    counts = Counter(x for x in letters if x is not None)
    if not counts:
        return None
    ranked = counts.most_common()
    if len(ranked) > 1 and ranked[0][1] == ranked[1][1]:
        return None
    return ranked[0][0]


def _mean(values):
    finite = [float(v) for v in values if v is not None and math.isfinite(float(v))]
    return sum(finite) / len(finite) if finite else None


def summarize(rows: list[dict], points=POINTS, seeds=SEEDS, barriers=BARRIERS) -> dict:
    """Per point and barrier: the seeds' mechanisms, the modal letter, mean E_m, E_K and wall seconds; and the
    decision of the module's rule over the points of :data:`ARTICLE_MECHANISMS` among ``points``."""
    table = []
    for theta, s in points:
        for barrier in barriers:
            runs = [r for r in rows if r["theta"] == theta and r["s_over_r"] == s and r["barrier"] == barrier]
            done = [r for r in runs if r.get("ended_by") in FINISHED]
            letters = [r.get("mechanism") for r in sorted(done, key=lambda r: r["seed"])]
            article = ARTICLE_MECHANISMS.get((theta, s))
            mode = modal_letter(letters)
            table.append({"theta": theta, "theta_over_phi": round(theta / PHI, 2), "s_over_r": s, "barrier": barrier,
                          "seeds_done": sorted(r["seed"] for r in done), "mechanisms": letters, "modal": mode,
                          "article": article, "agrees": None if article is None else mode == article,
                          "E_m_mean": _mean(r.get("E_m") for r in done),
                          "E_K_mean": _mean(r.get("E_K") for r in done),
                          "wall_seconds_mean": _mean(r.get("wall_seconds") for r in done)})
    scored = [(t, s) for t, s in points if (t, s) in ARTICLE_MECHANISMS]
    agreement = {b: sum(1 for p in table if p["barrier"] == b and p["agrees"]) for b in barriers}
    complete = all(len([p for p in table if (p["theta"], p["s_over_r"]) == point and p["barrier"] == b][0]
                       ["seeds_done"]) == len(seeds) for point in scored for b in barriers)
    best = max(agreement.values()) if agreement else 0
    leaders = [b for b in barriers if agreement[b] == best]
    default = leaders[0] if len(leaders) == 1 else DEFAULT_BARRIER
    return {"points": table, "scored_points": [list(p) for p in scored], "agreement": agreement,
            "complete": complete, "default_barrier": default if complete else None,
            "leading_so_far": default,
            "rule": "the barrier whose modal mechanism agrees with the article's Fig. 15 at more of the scored "
                    "points (ties: boxes); final when complete"}


def write_summary(path: Path, rows: list[dict], args) -> dict:
    from dem.scenes.runner import write_json_atomic
    summary = {"fidelity": args.fidelity, "phi": PHI, "seeds": list(args.seeds), "barriers": list(args.barriers),
               "runs": sorted(rows, key=lambda r: r["name"]),
               **summarize(rows, args.points, args.seeds, args.barriers)}
    # a subset of the study (fewer points, seeds or barriers) shows the runs, not the study's decision
    summary["full_study"] = (tuple(args.points) == POINTS and tuple(args.seeds) == SEEDS
                             and tuple(args.barriers) == BARRIERS)
    if not summary["full_study"]:
        summary["default_barrier"] = None
    write_json_atomic(path, summary)
    return summary


def tasks(args) -> tuple[list[dict], list[dict]]:
    """The undisturbed runs and the barrier runs, as :func:`run_one`'s tasks."""
    work = Path(args.work)
    refs, runs = [], []
    for theta in sorted({t for t, _ in args.points}, reverse=True):
        for seed in args.seeds:
            ref = work / run_name(theta, None, seed, None)
            refs.append({"theta": theta, "s_over_r": None, "seed": seed, "barrier": None, "fidelity": args.fidelity,
                         "folder": str(ref), "threads": args.threads})
            for t, s in args.points:
                if t != theta:
                    continue
                for barrier in args.barriers:
                    runs.append({"theta": theta, "s_over_r": s, "seed": seed, "barrier": barrier,
                                 "fidelity": args.fidelity, "folder": str(work / run_name(theta, s, seed, barrier)),
                                 "threads": args.threads, "undisturbed_folder": str(ref)})
    return refs, runs


def parse_points(text: str) -> tuple:
    out = []
    for item in text.split(","):
        theta, s = item.split(":")
        out.append((float(theta), float(s)))
    return tuple(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", default="runs/barrier_comparison")
    ap.add_argument("--summary", default=None, help="summary JSON (default <work>/summary.json)")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--fidelity", default="quick")
    ap.add_argument("--seeds", type=lambda s: tuple(int(x) for x in s.split(",")), default=SEEDS)
    ap.add_argument("--points", type=parse_points, default=POINTS)
    ap.add_argument("--barriers", type=lambda s: tuple(s.split(",")), default=BARRIERS)
    ap.add_argument("--summary-only", action="store_true", help="summarize the finished runs, run nothing")
    args = ap.parse_args(argv)
    if args.workers < 1:
        ap.error("--workers must be >= 1")
    unknown = set(args.barriers) - set(BARRIERS)
    if unknown:
        ap.error(f"--barriers: unknown {sorted(unknown)}; allowed: {', '.join(BARRIERS)}")
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    summary_path = Path(args.summary) if args.summary else work / "summary.json"
    refs, runs = tasks(args)
    rows = []
    for task in refs + runs:  # what has finished already
        params = parameters(task["theta"], task["s_over_r"], task["seed"], task["barrier"], task["fidelity"])
        result = finished_result(Path(task["folder"]), params)
        if result is not None:
            rows.append(run_row(task, result))
    write_summary(summary_path, rows, args)
    if args.summary_only:
        return 0
    done = {r["name"] for r in rows}

    def on_done(task, result):
        name = Path(task["folder"]).name
        rows[:] = [r for r in rows if r["name"] != name] + [run_row(task, result)]
        summary = write_summary(summary_path, rows, args)
        print(f"{name}: {result.get('ended_by')}, E_m = {result.get('E_m')}, mechanism = {result.get('mechanism')}, "
              f"{result.get('wall_seconds', 0.0):.0f} s; agreement so far {summary['agreement']}", flush=True)

    run_tasks(run_one, [t for t in refs if Path(t["folder"]).name not in done], args.workers, on_done)
    run_tasks(run_one, [t for t in runs if Path(t["folder"]).name not in done], args.workers, on_done)
    summary = write_summary(summary_path, rows, args)
    print(f"default barrier: {summary['default_barrier']} (complete: {summary['complete']}, agreement "
          f"{summary['agreement']})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
