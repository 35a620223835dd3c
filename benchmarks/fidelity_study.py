"""Speed against accuracy: the slit-dam scene's fidelity presets and numerical choices against ``paper``.

Granular flow is chaotic, so a numerical choice only matters where it moves a result by more than the
scatter between replicate runs with different seeds. This study runs the same points with every variant and
compares each with the ``paper`` preset, next to the seed-to-seed scatter.

Points: θ/φ = 0.67 and 1.17 (θ = 20° and 35° at φ = 30°), S/r = 4, 6, 10, seeds 1, 2, 3 (18 barrier runs
and 6 undisturbed references per variant). Variants:

* the presets ``paper``, ``standard``, ``quick`` (``dem.scenes.presets``);
* ``standard`` with dt = t_c/10, t_c/20, t_c/50, t_c/100 (``dt_10`` … ``dt_100``; ``dt_50`` is ``paper``
  by its settings, so ``paper``'s runs are its runs, :func:`variants_of`);
* ``standard`` with k_n = 1e5 and 1e7 N/m at the matched step dt = t_c(k_n)/25 (``kn_1e5``, ``kn_1e7``;
  ``standard`` itself is k_n = 1e6);
* ``quick_60s``: ``quick`` as it was before this study's first results, stopped at 60 s of simulated time
  (the presets now all stop at 150 s). Not run by default: its runs are the study's record of what the
  shorter time limit costs. A run that ended by its stop rule before 60 s counts for ``quick`` and
  ``quick_60s`` alike (:func:`variants_of`);
* ``quick_dt8`` and ``quick_dt6``: ``quick`` with the coarser steps dt = t_c/8 and t_c/6 (not run by default).

**Coarser steps for the design preset.** What a database point costs is, at a given rate per particle-step, the
number of steps to its answer, and ``quick``'s t_c/12 is not the coarsest step the contact law survives (the damped
stability bound of the lightest pair is 1.30 ms, t_c/6 is 0.41 ms; a head-on impact at c = 0.8, 1 m/s, returns 0.782
on average over nine onsets of the contact within a step at t_c/6 (0.773-0.792), 0.787 at t_c/8 and 0.793 at t_c/12,
``benchmarks/closed_form_cases.py``). Rule, fixed before any of their runs: ``quick_dt6`` runs first, and
``quick_dt8`` only if ``quick_dt6`` does not stand in. The coarsest of the two whose ``stands_in`` is True
(:func:`verdicts`, unchanged, the rule ``quick`` passed) becomes the step of a new preset that is ``quick`` in every
other setting, and the design releases from v1 on use it; ``quick`` itself stays as it is, for v0 and its fresh
runs. If neither stands in, the design releases stay at ``quick``. Their runs are made as every run is now, with the
grains sorted into cell order every 1,000 steps (``dem.scenes.slit_dam.SORT_INTERVAL``; the other variants' stored
runs predate it, and ``benchmarks/sort_study.py`` found sorted and unsorted runs equivalent).

The study's stored runs read the flow as physics version 2 did (:data:`STUDY_PHYSICS_VERSION`); version 3
steps the same flow and reads it otherwise, so every run the study makes now takes version 2's readings, and
the analysis compares runs of that version only.

Runs go through the campaign runner into their own store (``--root``, default
``benchmarks/results/fidelity_store``, committed with the results), one sweep per variant, so that the study
resumes after any interruption and never mixes with the design database. Each run writes a checkpoint every
five minutes into ``--work-dir`` (default ``runs/fidelity_study``, not committed); a run stopped part-way
continues from it when the study is run again, so runs longer than a working day still finish. A run's id
includes the git commit: run the study from a clean work tree; the analysis takes, for each variant and
point, the newest successful run, whatever its commit (the study's commits were checked to give bitwise the
same runs where they ran the same settings; engine commits in general need not).

    python benchmarks/fidelity_study.py run [--variants quick,standard,...] [--seeds 1,2,3] [--points 35:4,20:4]
                                            [--workers 2] [--threads 1] [--work-dir runs/fidelity_study]
                                            [--e-k-only]
    python benchmarks/fidelity_study.py analyse   # -> benchmarks/results/fidelity_study{,_summary,_points}.csv
    python benchmarks/fidelity_study.py status    # stored and missing runs per variant, their rough cost

``run`` takes the presets first, then the other variants in order of increasing cost, unless ``--variants`` says
otherwise, and skips every run a stored run of an equivalent variant already covers (:func:`stored_coverage`); it
runs ``--workers`` one-worker campaigns at once, one per variant, θ and seed (the runs that share a reference). With
``--e-k-only`` it makes E_K-window runs instead (:data:`E_K_TIME_LIMIT`): each run and its reference stop at 6 s,
once E_K's window has closed, which gives the full run's v_f and E_K bit for bit on the same machine for a tenth to
a twentieth of the cost of a run that goes on for minutes, where neither the full run nor such a run is stored; the
analysis uses them for v_f and E_K where the full run is missing, and for nothing else. (On a CPU of another
instruction set a run is another realization: ``benchmarks/reference_pairing.py``.)

``analyse`` writes one row per variant, point and seed (E_m, E_K, mechanism, v_f, the t_stop profile against
``paper``'s, wall seconds; a run that stopped with an error is listed with ``ended_by = failed`` and its error, an
E_K-window run with ``ended_by = e_k_window``); one row per variant (its failed runs counted apart): mean |ΔE_m|,
|ΔE_K|, |Δv_f|/v_f and mechanism agreement against ``paper`` over the points where both exist (next to the agreement
two independent runs would reach by chance, :func:`chance_agreement`), the seed-to-seed standard deviation of E_m
and E_K, the median cost and the verdicts (:func:`verdicts`); and one row per variant and point
(:func:`point_table`): mean error against ``paper`` next to the scatter.
"""
from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
if not __package__ and str(HERE.parent) not in sys.path[:1]:
    # run as python benchmarks/fidelity_study.py: run this work tree's engine, not an installed one (a run
    # records the commit of the tree its engine comes from)
    sys.path.insert(0, str(HERE.parent))
DEFAULT_ROOT = HERE / "results" / "fidelity_store"
RESULTS = HERE / "results"
DEFAULT_WORK_DIR = HERE.parent / "runs" / "fidelity_study"  # not committed: checkpoints of runs in flight

THETAS = (20.0, 35.0)
PHI = 30.0
S_OVER_R = (4.0, 6.0, 10.0)
SEEDS = (1, 2, 3)
REFERENCE_S_OVER_R = 4.0

# name -> (preset, overrides); "dt_fraction" is turned into dt = fraction * t_c of the point
VARIANTS = {
    "paper": ("paper", {}),
    "standard": ("standard", {}),
    "quick": ("quick", {}),
    "dt_10": ("standard", {"dt_fraction": 1 / 10}),
    "dt_20": ("standard", {"dt_fraction": 1 / 20}),
    "dt_50": ("standard", {"dt_fraction": 1 / 50}),
    "dt_100": ("standard", {"dt_fraction": 1 / 100}),
    "kn_1e5": ("standard", {"k_n": 1e5}),
    "kn_1e7": ("standard", {"k_n": 1e7}),
    # the quick preset before the study: stopped at 60 s, which cut off late clogging (not run by default)
    "quick_60s": ("quick", {"max_time": 60.0}),
    # quick with coarser time steps, candidates for the design preset (module docstring; not run by default)
    "quick_dt8": ("quick", {"dt_fraction": 1 / 8}),
    "quick_dt6": ("quick", {"dt_fraction": 1 / 6}),
}
#: the physics version whose readings every run of the study takes (dem.scenes.slit_dam.MEASUREMENTS_OF_PHYSICS):
#: the stored runs were made under version 2, and version 3 steps the same flow, reading it otherwise
STUDY_PHYSICS_VERSION = 2
# variants whose time limit is not the presets' (left out of the pooled seed scatter, point_table)
OTHER_TIME_LIMIT = tuple(name for name, (_, overrides) in VARIANTS.items() if "max_time" in overrides)
# Time limit [s] of an E_K-window run (``run --e-k-only``): E_K's window closes at t0 + 10 sqrt(H/g) = t0 + 3.71 s,
# and the study's runs reach the barrier at t0 = 0.94-1.25 s; v_f is measured before t0. Such a run is its
# variant's full run up to 6 s, so it gives that run's v_f and E_K (not its E_m, mechanism or t_stop) for a tenth
# to a twentieth of the cost of a run that goes on for minutes (the first seconds, all grains upstream, are the
# dearest): paper 340-490 s against 6,100 s at theta/phi 0.67, S/r 10.
E_K_TIME_LIMIT = 6.0
E_K_WINDOW = "e_k_window"  # ended_by of an E_K-window run in the analysis tables
# the presets first (the comparisons that fix the defaults: quick and standard against paper, with the seed
# scatter), then the numerical variants, cheapest first; dt_50 is paper's runs (variants_of)
RUN_ORDER = ("quick", "standard", "paper", "dt_10", "dt_20", "kn_1e5", "kn_1e7", "dt_100")


def variant_points(name: str, seeds=SEEDS, points_wanted=None, e_k_only=False) -> list[dict]:
    """Sweep points of a variant: the study's (θ, S/r, seed) with the variant's overrides.

    points_wanted: (θ, S/r) pairs to keep (default: all of THETAS × S_OVER_R); e_k_only: stop each run (and
    its reference) at E_K_TIME_LIMIT.
    """
    from dem.scenes.slit_dam import SlitDamParameters

    preset, overrides = VARIANTS[name]
    pairs = points_wanted or [(theta, s_over_r) for theta in THETAS for s_over_r in S_OVER_R]
    points = []
    for theta, s_over_r in pairs:
        for seed in seeds:
            point = {"theta": theta, "phi": PHI, "s_over_r": s_over_r, "seed": int(seed)}
            if "k_n" in overrides:
                point["k_n"] = overrides["k_n"]
            if "max_time" in overrides:
                point["max_time"] = overrides["max_time"]
            if e_k_only:
                point["max_time"] = E_K_TIME_LIMIT
            if "dt_fraction" in overrides:
                t_c = SlitDamParameters(theta=theta, phi=PHI, s_over_r=s_over_r, seed=int(seed),
                                        fidelity=preset).contact_duration
                point["dt"] = overrides["dt_fraction"] * t_c
            points.append(point)
    return points


def variant_sweep(name: str, seeds=SEEDS, points_wanted=None, e_k_only=False):
    from database.sweep import Sweep

    preset, _ = VARIANTS[name]
    return Sweep(name=f"fidelity-{name}" + ("-e_k" if e_k_only else ""), fidelity=preset,
                 points=tuple(variant_points(name, seeds, points_wanted, e_k_only)),
                 reference_s_over_r=REFERENCE_S_OVER_R, source=f"fidelity_study:{name}",
                 physics_version=STUDY_PHYSICS_VERSION)


def same_time_limit(row, max_time: float) -> bool:
    """Whether stored run ``row`` is what it would have been with the time limit ``max_time`` [s]: it had that
    limit, or its stop rule (or a numerical failure) ended it before both limits (a run is deterministic up to
    its end)."""
    if math.isclose(row["max_time"], max_time, rel_tol=1e-9):
        return True
    ended_early = row.get("ended_by") in ("rest", "drained", "error")
    t_end = row.get("t_end")
    return bool(ended_early and t_end is not None and t_end <= min(row["max_time"], max_time) + 1e-9)


def _matching_variants(row) -> list[tuple[str, float]]:
    """(variant, its time limit [s]) for every variant whose preset settings, k_n and dt / t_c run ``row``
    matches, whatever its time limit."""
    from dem.scenes.presets import SLIT_DAM_PRESETS, fidelity_settings

    def preset_settings(name):  # everything of a preset but its time step and time limit
        return {k: v for k, v in fidelity_settings(name).items() if k != "max_time"}

    run_settings = preset_settings(row["fidelity"])
    fraction = row["dt"] / row["contact_duration"] if row.get("contact_duration") else None
    found = []
    for name, (p, overrides) in VARIANTS.items():
        if preset_settings(p) != run_settings:
            continue
        k_n = overrides.get("k_n", 1e6)
        if not math.isclose(row["k_n"], k_n, rel_tol=1e-9):
            continue
        wanted = overrides.get("dt_fraction", SLIT_DAM_PRESETS[p]["time_step_fraction"])
        if fraction is None or not math.isclose(fraction, wanted, rel_tol=1e-6):
            continue
        found.append((name, overrides.get("max_time", SLIT_DAM_PRESETS[p]["max_time"])))
    return found


def is_e_k_run(row) -> bool:
    """Whether stored run ``row`` is an E_K-window run: stopped by a time limit of E_K_TIME_LIMIT."""
    return bool(row.get("ended_by") == "max_time" and math.isclose(row["max_time"], E_K_TIME_LIMIT, rel_tol=1e-9))


def e_k_variants_of(row) -> list[str]:
    """The variants of which stored run ``row`` is an E_K-window run (:data:`E_K_TIME_LIMIT`): up to its end it
    is the variant's full run (a run is deterministic up to its end), so its v_f and E_K are those of the full
    run, while its E_m, mechanism and t_stop mean nothing. Empty for a run that is not one."""
    if not is_e_k_run(row):
        return []
    return [name for name, limit in _matching_variants(row) if limit > E_K_TIME_LIMIT]


def variants_of(row) -> list[str]:
    """The study's variants a stored run belongs to, from its settings (empty: none of the study's).

    A run belongs to every variant whose preset settings, k_n, dt / t_c and time limit it matches; a run that
    ended by its stop rule before the time limit of several variants (``quick`` and ``quick_60s``) belongs to
    each. Presets are compared by their settings, not their names: ``paper`` is ``standard`` at dt = t_c/50,
    so a ``paper`` run is also the ``dt_50`` run of its point (and a ``standard`` run at t_c/50 the ``paper``
    one), as the study's two ``dt_50`` runs at S/r = 4 confirmed bitwise.
    """
    return [name for name, limit in _matching_variants(row) if same_time_limit(row, limit)]


def parse_points(text: str) -> list[tuple[float, float]]:
    """``"35:4,20:4"`` -> [(35.0, 4.0), (20.0, 4.0)]; each θ must be in THETAS and S/r in S_OVER_R."""
    pairs = []
    for item in text.split(","):
        try:
            theta, s_over_r = (float(v) for v in item.split(":"))
        except ValueError:
            raise SystemExit(f"--points: expected theta:s_over_r pairs such as 35:4, got {item!r}") from None
        if theta not in THETAS or s_over_r not in S_OVER_R:
            raise SystemExit(f"--points: {item!r} is not a study point; theta in {THETAS}, S/r in {S_OVER_R}")
        pairs.append((theta, s_over_r))
    return pairs


def run(args) -> int:
    from database.campaign import run_campaign

    names = args.variants.split(",") if args.variants else list(RUN_ORDER)
    seeds = tuple(int(s) for s in args.seeds.split(","))
    for name in names:
        if name not in VARIANTS:
            raise SystemExit(f"--variants: unknown variant {name!r}; allowed: {', '.join(VARIANTS)}")
    points_wanted = parse_points(args.points) if args.points else None
    e_k_only = bool(getattr(args, "e_k_only", False))
    if e_k_only and any("max_time" in VARIANTS[name][1] for name in names):
        raise SystemExit("--e-k-only: not for a variant with its own time limit "
                         f"({', '.join(n for n in names if 'max_time' in VARIANTS[n][1])})")
    # a full run covers a point for either kind of run; an E_K-window run only for another one
    done = stored_coverage(args.root, with_e_k_runs=e_k_only)
    groups = []  # one sweep per (variant, θ, seed): its barrier runs share one undisturbed reference
    for name in names:
        sweep = variant_sweep(name, seeds, points_wanted, e_k_only)
        todo = [p for p in sweep.points if (name, p["theta"], p["s_over_r"], p["seed"]) not in done]
        if len(todo) < len(sweep.points):
            what = "runs (full or E_K-window)" if e_k_only else "runs"
            print(f"{name}: {len(sweep.points) - len(todo)} of {len(sweep.points)} {what} already stored "
                  f"(this or an equivalent variant, any commit)", flush=True)
        keys = list(dict.fromkeys((p["theta"], p["seed"]) for p in todo))
        for theta, seed in keys:
            points = tuple(p for p in todo if (p["theta"], p["seed"]) == (theta, seed))
            groups.append((f"{name} θ={theta:g} seed {seed}", dataclasses.replace(sweep, points=points)))

    def one(group):
        label, sweep = group
        report = run_campaign(sweep, root=args.root, workers=1, threads=args.threads, work_dir=args.work_dir,
                              progress=not args.no_progress)
        print(f"{label}: {report}", flush=True)

    # each group is a one-worker campaign; `workers` of them run at once, in the order above, so no core idles
    # while another variant's last run finishes
    if args.workers <= 1:
        for group in groups:
            one(group)
    else:
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(max_workers=args.workers) as pool:
            for future in [pool.submit(one, group) for group in groups]:
                future.result()
    return 0


def stored_study_runs(root):
    """Every barrier run in the study's store at the study's points, successful or failed (a refused setting
    is that variant's outcome at the point), from any commit, of the study's physics version: one row per
    variant the run belongs to (:func:`variants_of`, and :func:`e_k_variants_of` with ``e_k_only`` True), with
    columns variant, theta, s_over_r, seed, status, wall_seconds, e_k_only.
    """
    import pandas as pd

    import database

    columns = ["variant", "theta", "s_over_r", "seed", "status", "wall_seconds", "e_k_only"]
    try:
        runs = database.load("working", root=root, physics_version=STUDY_PHYSICS_VERSION, include_failed=True)
    except database.ReleaseError:
        return pd.DataFrame(columns=columns)
    rows = []
    for r in study_barrier_runs(runs).to_dict("records"):
        r["contact_duration"] = stored_contact_duration(r)
        for names, e_k_only in ((variants_of(r), False), (e_k_variants_of(r), True)):
            for name in names:
                rows.append({"variant": name, "theta": r["theta"], "s_over_r": r["s_over_r"],
                             "seed": int(r["seed"]), "status": r["status"], "wall_seconds": r["wall_seconds"],
                             "e_k_only": e_k_only})
    return pd.DataFrame(rows, columns=columns)


def stored_coverage(root, with_e_k_runs=False) -> set[tuple[str, float, float, int]]:
    """(variant, θ, S/r, seed) of every full barrier run in the study's store (:func:`stored_study_runs`), and
    of every E_K-window run too with ``with_e_k_runs``.

    A run's id includes its commit, so the campaign runner alone would run a point again from a newer commit;
    the analysis takes the newest run of each, and the study's commits give bitwise the same runs.
    """
    return _coverage(stored_study_runs(root), with_e_k_runs)


def _coverage(runs, with_e_k_runs=False) -> set[tuple[str, float, float, int]]:
    """(variant, θ, S/r, seed) of each row of :func:`stored_study_runs`' frame (its full runs only, unless
    ``with_e_k_runs``)."""
    if not with_e_k_runs and "e_k_only" in runs:
        runs = runs[~runs["e_k_only"].astype(bool)]
    return set(zip(runs["variant"], runs["theta"], runs["s_over_r"], runs["seed"].astype(int)))


def steps_per_quick_step(name: str) -> float:
    """Time steps a run of variant ``name`` takes per step of ``quick`` over the same simulated time [-]
    (dt = fraction × t_c, t_c ∝ k_n^-1/2)."""
    from dem.scenes.presets import SLIT_DAM_PRESETS

    preset, overrides = VARIANTS[name]
    fraction = overrides.get("dt_fraction", SLIT_DAM_PRESETS[preset]["time_step_fraction"])
    return SLIT_DAM_PRESETS["quick"]["time_step_fraction"] / fraction * math.sqrt(overrides.get("k_n", 1e6) / 1e6)


def estimated_wall_seconds(costs, name: str, theta: float, s_over_r: float) -> float:
    """Rough wall-clock cost [s] of one run of variant ``name`` at (θ, S/r), from the stored successful runs
    ``costs`` (:func:`stored_study_runs`): the median cost of ``quick`` there times the variant's cost ratio to
    ``quick``, the median over the points where both ran (where it has not run yet, its steps per ``quick``
    step, :func:`steps_per_quick_step`). NaN without a ``quick`` run at the point.

    The ratio hides that a run's length depends on its outcome (a slit that never clogs steps the full time
    limit, and ``quick`` removes passed grains): it is a planning figure, not a measurement.
    """
    import numpy as np

    ok = costs[(costs["status"] == "ok") & (costs["wall_seconds"] > 0)]
    if "e_k_only" in ok:
        ok = ok[~ok["e_k_only"].astype(bool)]  # an E_K-window run costs a fraction of the run it stands for
    medians = ok.groupby(["variant", "theta", "s_over_r"])["wall_seconds"].median()
    if ("quick", theta, s_over_r) not in medians:
        return float("nan")
    base = medians[("quick", theta, s_over_r)]
    if name == "quick":
        return float(base)
    ratios = [medians[(name, t, s)] / medians[("quick", t, s)]
              for (v, t, s) in medians.index if v == name and ("quick", t, s) in medians]
    ratio = float(np.median(ratios)) if ratios else steps_per_quick_step(name)
    return float(base * ratio)


def status(args) -> int:
    """Print, per variant, how many of the study's barrier runs are stored, which are missing and roughly
    what the missing ones cost (:func:`estimated_wall_seconds`); a missing run marked "(E_K)" has its E_K-window
    run stored."""
    runs = stored_study_runs(args.root)
    done = _coverage(runs)
    e_k_done = (_coverage(runs[runs["e_k_only"].astype(bool)], with_e_k_runs=True) if "e_k_only" in runs
                else set())
    import numpy as np

    total_missing, total_hours, total_unpriced = 0, 0.0, 0
    for name in [*RUN_ORDER, *(v for v in VARIANTS if v not in RUN_ORDER)]:
        planned = [(p["theta"], p["s_over_r"], p["seed"]) for p in variant_points(name)]
        missing = [p for p in planned if (name, *p) not in done]
        costs = [estimated_wall_seconds(runs, name, t, s) for t, s, _ in missing]
        hours = float(np.nansum(costs)) / 3600.0
        unpriced = int(np.isnan(costs).sum()) if costs else 0
        if name in RUN_ORDER:
            total_missing += len(missing)
            total_hours += hours
            total_unpriced += unpriced
        listed = ", ".join(f"{t:g}:{s:g}/{seed}" + (" (E_K)" if (name, t, s, seed) in e_k_done else "")
                           for t, s, seed in missing) or "-"
        note = "" if name in RUN_ORDER else " (not run by default)"
        unpriced_note = f" (+{unpriced} unpriced: no quick run at their point)" if unpriced else ""
        e_k_known = sum((name, *p) in done or (name, *p) in e_k_done for p in planned)
        e_k_note = f", E_K at {e_k_known} (with E_K-window runs)" if e_k_known > len(planned) - len(missing) else ""
        print(f"{name:>10}: {len(planned) - len(missing):2d} of {len(planned)} stored{e_k_note}{note}; missing, "
              f"≈ {hours:.1f} core-hours{unpriced_note} (θ:S/r/seed): {listed}")
    unpriced_note = f", {total_unpriced} of them unpriced" if total_unpriced else ""
    print(f"{total_missing} runs of the default variants missing{unpriced_note}, ≈ {total_hours:.0f} core-hours at "
          f"the stored runs' pace (each point's quick cost times the variant's median cost ratio to quick)")
    return 0


def stored_contact_duration(row) -> float:
    """t_c [s] of a stored run, from its settings."""
    import json

    from dem.scenes.slit_dam import SlitDamParameters

    return SlitDamParameters(**json.loads(row["settings_json"])).contact_duration


def study_barrier_runs(frame):
    """The barrier runs of ``frame`` (stored runs) at the study's points."""
    keep = (~frame["no_barrier"] & frame["theta"].isin(THETAS) & frame["s_over_r"].isin(S_OVER_R)
            & (frame["phi"] == PHI))
    return frame[keep].copy()


def analyse(args) -> int:
    import numpy as np
    import pandas as pd

    import database

    runs = database.load("working", root=args.root, physics_version=args.physics_version)
    runs = study_barrier_runs(runs)
    if runs.empty:
        print("no barrier runs stored yet")
        return 0

    runs["contact_duration"] = runs.apply(stored_contact_duration, axis=1)
    records = runs.to_dict("records")
    full = runs.assign(variant=[variants_of(r) for r in records], e_k_only=False)
    window = runs.assign(variant=[e_k_variants_of(r) for r in records], e_k_only=True)
    # an E_K-window run is its variant's full run cut at 6 s: its v_f and E_K stand for the full run's where
    # that is not stored; its E_m, mechanism and t_stop mean nothing
    window.loc[:, ["E_m", "mechanism"]] = np.nan
    key4 = ["variant", "theta", "s_over_r", "seed"]
    full, window = (f.explode("variant").dropna(subset=["variant"]).sort_values("end_utc").groupby(key4).tail(1)
                    for f in (full, window))
    have_full = set(map(tuple, full[key4].to_numpy().tolist()))
    window = window[[tuple(k) not in have_full for k in window[key4].to_numpy().tolist()]]
    runs = pd.concat([full, window], ignore_index=True)
    t_stop = database.load_series("t_stop", "working", root=args.root, physics_version=args.physics_version)
    profiles = {rid: g.sort_values("layer")["t_stop"].to_numpy() for rid, g in t_stop.groupby("run_id")}
    key = ["theta", "s_over_r", "seed"]
    paper = runs[runs["variant"] == "paper"].set_index(key)
    rows = []
    for r in runs.to_dict("records"):
        k = tuple(r[c] for c in key)
        row = {"variant": r["variant"], "theta": r["theta"], "s_over_r": r["s_over_r"], "seed": r["seed"],
               "dt": r["dt"], "k_n": r["k_n"], "E_m": r["E_m"], "E_K": r["E_K"], "mechanism": r["mechanism"],
               "v_f": r["v_f"], "ended_by": E_K_WINDOW if r["e_k_only"] else r["ended_by"],
               "wall_seconds": r["wall_seconds"], "particle_steps": r["particle_steps"], "run_id": r["run_id"]}
        # the rigid-limit check (recorded by runs of engine commits since it was added; NaN before)
        row["overlap_mean_max"] = r.get("overlap_mean_max", float("nan"))
        row["overlap_max"] = r.get("overlap_max", float("nan"))
        # grains removed this far [m] past the barrier's back face (NaN: kept until the channel's end)
        row["keep_downstream"] = r.get("keep_downstream", float("nan"))
        # against paper's run of the same point and seed; not against itself (paper, and dt_50 whose runs are
        # paper's): that zero would be an identity, not a measurement
        if k in paper.index and paper.loc[k]["run_id"] != r["run_id"]:
            p = paper.loc[k]
            row.update({"dE_m": r["E_m"] - p["E_m"], "dE_K": r["E_K"] - p["E_K"],
                        "dv_f_rel": (r["v_f"] - p["v_f"]) / p["v_f"]})
            if not (r["e_k_only"] or p["e_k_only"]):
                row["same_mechanism"] = r["mechanism"] == p["mechanism"]
                a, b = profiles.get(r["run_id"]), profiles.get(p["run_id"])
                if a is not None and b is not None and len(a) == len(b):
                    row["t_stop_clogged_mismatch"], row["t_stop_mae"] = t_stop_profile_gap(a, b)
        rows.append(row)
    # runs that stopped with an error (a refused time step, an overlap beyond the limit): kept in the table,
    # with the error, where the variant has no successful run of that point
    failed = database.Store(args.root).effective_runs(statuses=("failed",))
    failed = study_barrier_runs(failed)
    failed = failed[failed["physics_version"].isin(set(runs["physics_version"]))]
    done = {(r["variant"], r["theta"], r["s_over_r"], r["seed"]) for r in rows}
    if not failed.empty:
        failed["contact_duration"] = failed.apply(stored_contact_duration, axis=1)
        for r in failed.to_dict("records"):
            for name in variants_of(r):
                if (name, r["theta"], r["s_over_r"], r["seed"]) in done:
                    continue
                done.add((name, r["theta"], r["s_over_r"], r["seed"]))
                rows.append({"variant": name, "theta": r["theta"], "s_over_r": r["s_over_r"], "seed": r["seed"],
                             "dt": r["dt"], "k_n": r["k_n"], "ended_by": "failed", "wall_seconds": r["wall_seconds"],
                             "run_id": r["run_id"], "error": r["error"]})
    table = pd.DataFrame(rows).sort_values(["variant", "theta", "s_over_r", "seed"])
    RESULTS.mkdir(exist_ok=True)
    table.to_csv(RESULTS / "fidelity_study.csv", index=False)
    chance = chance_agreement(table)
    summary = []
    for name, g in table.groupby("variant"):
        failed_runs = int((g["ended_by"] == "failed").sum())
        g = g[g["ended_by"] != "failed"]
        full_runs = g[g["ended_by"] != E_K_WINDOW]
        # the variant's own seed scatter, pooled over its points (Σ(n_i − 1) s_i² / Σ(n_i − 1)); its points
        # differ between variants, so compare it with point_table's scatter at a point, not across variants
        by_point = g.groupby(["theta", "s_over_r"])[["E_m", "E_K"]]
        dof_i, var_i = (by_point.count() - 1).clip(lower=0), by_point.var().fillna(0.0)
        pooled = {c: np.sqrt((dof_i[c] * var_i[c]).sum() / dof_i[c].sum()) if dof_i[c].sum() else np.nan
                  for c in ("E_m", "E_K")}
        entry = {"variant": name, "runs": len(full_runs), "e_k_window_runs": len(g) - len(full_runs),
                 "failed": failed_runs,
                 "median_wall_seconds": full_runs["wall_seconds"].median(),
                 "median_particle_steps": full_runs["particle_steps"].median(),
                 "seed_std_E_m": pooled["E_m"], "seed_std_E_K": pooled["E_K"]}
        if "dE_m" in g:
            compared = g.dropna(subset=["dE_m"])
            compared_k = g.dropna(subset=["dE_K"])  # E_K-window runs too
            entry.update({"compared_with_paper": len(compared), "mean_abs_dE_m": compared["dE_m"].abs().mean(),
                          "mean_abs_dE_K": compared_k["dE_K"].abs().mean(),
                          "mean_abs_dv_f_rel": compared_k["dv_f_rel"].abs().mean(),
                          "mechanism_agreement": compared["same_mechanism"].astype(float).mean(),
                          "mechanism_agreement_by_chance": float(np.mean([chance.get((t, s_r), np.nan) for t, s_r
                                                                          in zip(compared["theta"],
                                                                                 compared["s_over_r"])]))})
        summary.append(entry)
    summary = pd.DataFrame(summary)
    points = point_table(table)
    if not points.empty:
        points = points.merge(t_stop_baseline(table, profiles), on=["theta", "s_over_r"], how="left")
        if "t_stop_mae" in table:
            mae = table.groupby(["variant", "theta", "s_over_r"])["t_stop_mae"].mean().rename("t_stop_mae_mean")
            points = points.merge(mae.reset_index(), on=["variant", "theta", "s_over_r"], how="left")
    summary = summary.merge(verdicts(points), on="variant", how="left")
    summary.to_csv(RESULTS / "fidelity_study_summary.csv", index=False)
    print(summary.to_string(index=False))
    points.to_csv(RESULTS / "fidelity_study_points.csv", index=False)
    print()
    print(points.to_string(index=False))
    return 0


# Equivalence margins: an error against ``paper`` smaller than this is one a designer would not act on (five
# per cent of the released mass retained, or of the flow's kinetic energy broken). Set before the verdicts were
# computed and not to be tuned to them (most runs were known by then: a judgement, not a blind choice).
MARGIN_E_M = 0.05
MARGIN_E_K = 0.05
TARGETS = (("E_m", MARGIN_E_M), ("E_K", MARGIN_E_K))


def t_stop_profile_gap(a, b) -> tuple[float, float]:
    """Two runs' t_stop profiles (per layer, NaN where a layer never clogged): the share of layers that clogged
    in one run only, and the mean |difference| [s] over the layers that clogged in both (NaN if none)."""
    import numpy as np

    a, b = np.asarray(a, float), np.asarray(b, float)
    both = np.isfinite(a) & np.isfinite(b)
    mismatch = float(np.mean(np.isfinite(a) != np.isfinite(b)))
    return mismatch, (float(np.mean(np.abs(a[both] - b[both]))) if both.any() else float("nan"))


def t_stop_baseline(table, profiles):
    """Per (θ, S/r), the t_stop gap between two chaotic runs without a numerical difference: the mean of
    :func:`t_stop_profile_gap` over all pairs of distinct runs at the point (each run once, presets' time
    limit). A variant's ``t_stop_mae`` against ``paper`` is read against ``t_stop_mae_seeds``."""
    import itertools

    import numpy as np
    import pandas as pd

    ok = table[~table["ended_by"].isin(("failed", E_K_WINDOW)) & ~table["variant"].isin(OTHER_TIME_LIMIT)]
    ok = ok.drop_duplicates("run_id")
    rows = []
    for (theta, s_over_r), g in ok.groupby(["theta", "s_over_r"]):
        found = [profiles[r] for r in g["run_id"] if r in profiles]
        gaps = [t_stop_profile_gap(a, b) for a, b in itertools.combinations(found, 2) if len(a) == len(b)]
        rows.append({"theta": theta, "s_over_r": s_over_r,
                     "t_stop_mismatch_seeds": np.mean([m for m, _ in gaps]) if gaps else np.nan,
                     "t_stop_mae_seeds": np.nanmean([d for _, d in gaps]) if any(np.isfinite(d) for _, d in gaps)
                     else np.nan})
    return pd.DataFrame(rows, columns=["theta", "s_over_r", "t_stop_mismatch_seeds", "t_stop_mae_seeds"])


def chance_agreement(table) -> dict:
    """(θ, S/r) -> the probability that two independent runs there name the same mechanism, estimated from the
    point's n successful runs at the presets' time limit (each run once) as Σ_k n_k (n_k − 1) / (n (n − 1)),
    the share of agreeing pairs of distinct runs (Σ_k (n_k/n)² would count a run paired with itself).
    ``mechanism_agreement`` of a variant is read against its mean over the runs compared."""
    ok = table[(table["ended_by"] != "failed") & ~table["variant"].isin(OTHER_TIME_LIMIT)].dropna(subset=["mechanism"])
    ok = ok.drop_duplicates("run_id") if "run_id" in ok else ok
    chance = {}
    for point, g in ok.groupby(["theta", "s_over_r"]):
        counts, n = g["mechanism"].value_counts().to_numpy(), len(g)
        if n >= 2:
            chance[point] = float((counts * (counts - 1)).sum() / (n * (n - 1)))
    return chance


def point_table(table):
    """One row per variant and (θ, S/r): means over seeds, the error against ``paper`` next to the scatter, and
    whether the error is resolved, excluded or neither.

    ``seeds`` and ``seeds_E_K`` count the variant's runs with E_m and with E_K (an E_K-window run, ``ended_by``
    "e_k_window", has E_K and v_f only; :data:`E_K_TIME_LIMIT`), ``paper_seeds`` and ``paper_seeds_E_K``
    ``paper``'s. ``scatter_E_m`` and ``scatter_E_K`` are the seed-to-seed standard deviation σ at the point, pooled
    over every variant with two or more values there (Σ(n_i − 1) s_i² / Σ(n_i − 1), ``scatter_dof`` and
    ``scatter_dof_E_K`` degrees of freedom): the variants differ only in numerics, and two or three seeds of one
    variant alone give a σ uncertain by a factor of two. Each run counts once, and only variants at the presets'
    time limit are pooled (``quick_60s`` is left out: E_m of a run means the retained share when the run ends, so
    runs under another limit measure another quantity; its runs that came to rest before 60 s count as the ``quick``
    runs they are). A run ended by the limit is a valid outcome under that limit (no arch within 150 s) and is
    pooled.

    For a variant other than ``paper`` (and not ``dt_50``, whose runs are ``paper``'s), with n_v seeds at the
    point and n_p of ``paper``: ``error_E_m`` is the difference of the two means over all their seeds (chaotic runs
    of one seed are not paired: the seed only jitters the start), its standard error se = σ √(1/n_v + 1/n_p),
    and for E_m and E_K alike:

    * ``band_E_m``: t(0.975, dof) · se. The error is *resolved* (``resolved_E_m``) when |error_E_m| exceeds it:
      the variant differs from ``paper`` beyond the noise of chaotic runs (two-sided, 5 %), however little.
    * ``bound_E_m``: |error_E_m| + t(0.95, dof) · se, the largest error the runs do not exclude (the upper end of
      the 90 % confidence interval of the error's size), and ``least_E_m``: |error_E_m| − t(0.95, dof) · se, the
      smallest they do not exclude.
    * ``verdict_E_m``: "equivalent" when the bound is below the margin ``MARGIN_E_M`` (the variant stands in
      for ``paper`` there: two one-sided tests, 5 %), "different" when even the smallest error not excluded
      exceeds the margin, else "undecided".
    * ``decidable_E_m``: whether three seeds of the variant and of ``paper`` could show equivalence at all at
      this scatter (t(0.95, dof) · σ √(2/3) below the margin); where they cannot, "not resolved" says nothing.

    ``verdict`` combines E_m and E_K ("different" if either is, "equivalent" if both are, else "undecided"; a
    point with E_K-window runs only is at best "undecided"). ``failed`` counts the variant's refused runs at the
    point (in no mean). NaN where σ is unknown (no replicate seeds) or ``paper`` has no run there.
    """
    import numpy as np
    import pandas as pd
    from scipy.stats import t as student_t

    rows = []
    for (theta, s_over_r), at_point in table.groupby(["theta", "s_over_r"]):
        ok = at_point[at_point["ended_by"] != "failed"]
        once = ok[~ok["variant"].isin(OTHER_TIME_LIMIT)]
        once = once.drop_duplicates("run_id") if "run_id" in once else once
        scatter, dof = {}, {}
        for c, _ in TARGETS:  # per quantity: an E_K-window run has E_K, not E_m
            groups = [g[c].dropna() for _, g in once.groupby("variant")]
            groups = [v for v in groups if len(v) >= 2]
            dof[c] = sum(len(v) - 1 for v in groups)
            scatter[c] = np.sqrt(sum((len(v) - 1) * v.var() for v in groups) / dof[c]) if dof[c] else np.nan
        paper = ok[ok["variant"] == "paper"]
        paper_ids = set(paper["run_id"]) if "run_id" in paper else set()
        for name, every in at_point.groupby("variant"):
            g = every[(every["ended_by"] != "failed")]
            row = {"variant": name, "theta": theta, "s_over_r": s_over_r, "seeds": int(g["E_m"].notna().sum()),
                   "seeds_E_K": int(g["E_K"].notna().sum()),
                   "failed": int((every["ended_by"] == "failed").sum()),
                   "E_m_mean": g["E_m"].mean(), "E_K_mean": g["E_K"].mean(),
                   "ended_by": ",".join(sorted(set(every["ended_by"]))),
                   "median_wall_seconds": g.loc[g["ended_by"] != E_K_WINDOW, "wall_seconds"].median(),
                   "scatter_E_m": scatter["E_m"], "scatter_E_K": scatter["E_K"], "scatter_dof": dof["E_m"],
                   "scatter_dof_E_K": dof["E_K"], "paper_seeds": int(paper["E_m"].notna().sum()),
                   "paper_seeds_E_K": int(paper["E_K"].notna().sum())}
            identical = "run_id" in g and bool(set(g["run_id"]) & paper_ids)  # paper itself, and dt_50
            if len(g) and len(paper) and not identical:
                for c, margin in TARGETS:  # from the point's scatter alone, whether or not the variant has c
                    if dof[c]:
                        row[f"decidable_{c}"] = bool(student_t.ppf(0.95, dof[c]) * scatter[c] * np.sqrt(2 / 3)
                                                     < margin)
                judged = {}  # quantity -> verdict, where measured and a σ is known
                for c, margin in TARGETS:
                    mine, theirs = g[c].dropna(), paper[c].dropna()
                    if c == "E_m":
                        row["compared_with_paper"] = len(mine)
                    if not (len(mine) and len(theirs)):
                        continue  # not measured (E_m of E_K-window runs)
                    d = mine.mean() - theirs.mean()
                    row[f"error_{c}"] = d
                    if not dof[c]:
                        continue
                    t95, t975 = student_t.ppf(0.95, dof[c]), student_t.ppf(0.975, dof[c])
                    se = scatter[c] * np.sqrt(1 / len(mine) + 1 / len(theirs))
                    band, bound, least = t975 * se, abs(d) + t95 * se, abs(d) - t95 * se
                    verdict = "equivalent" if bound < margin else "different" if least > margin else "undecided"
                    row.update({f"band_{c}": band, f"resolved_{c}": abs(d) > band, f"bound_{c}": bound,
                                f"least_{c}": least, f"verdict_{c}": verdict})
                    judged[c] = verdict
                if judged:  # equivalent only if every quantity is shown to be
                    v = list(judged.values())
                    row["verdict"] = ("different" if "different" in v else "equivalent"
                                      if len(v) == len(TARGETS) and all(x == "equivalent" for x in v) else "undecided")
            rows.append(row)
    if not rows:
        return pd.DataFrame()
    return pd.DataFrame(rows).sort_values(["variant", "theta", "s_over_r"])


def verdicts(points):
    """Per variant, over the study's points, the decision rule of the book's fidelity chapter.

    points_judged: points with a verdict (a pooled σ and a ``paper`` run); points_different, points_equivalent
    and points_undecided: those points as "θ:S/r" joined by spaces (an undecided point is marked "*" where
    E_m cannot be decided with three seeds at its scatter, ``decidable_E_m``); points_failed: points where the
    variant had a refused run; "(E_K)" marks a point judged on E_K alone (E_K-window runs: they cannot show a
    difference in E_m, so such a point counts towards ``stands_in`` only where E_m is undecidable anyway).
    ``stands_in`` is True when the variant may stand in for ``paper``: no failed run and no error shown beyond the
    margin anywhere, E_K equivalent at all six points and E_m equivalent at every point where three seeds could
    decide it; False when a failure or an error beyond the margin rules it out; NaN while undecided.
    ``points_resolved``: the points where an error is resolved however small (E_m or E_K).
    """
    import numpy as np
    import pandas as pd

    columns = ["variant", "points_judged", "points_resolved", "points_different", "points_equivalent",
               "points_undecided",
               "points_failed", "stands_in"]
    if points.empty or "verdict" not in points:
        return pd.DataFrame(columns=columns)

    def names(frame):
        return " ".join(f"{t:g}:{s:g}" for t, s in zip(frame["theta"], frame["s_over_r"]))

    rows = []
    n_points = len(THETAS) * len(S_OVER_R)
    for name, g in points.groupby("variant"):
        judged = g.dropna(subset=["verdict"])
        different = judged[judged["verdict"] == "different"]
        equivalent = judged[judged["verdict"] == "equivalent"]
        undecided = judged[judged["verdict"] == "undecided"]
        failed = g[g["failed"] > 0]
        e_m_measured = (undecided["verdict_E_m"].notna() if "verdict_E_m" in undecided
                        else pd.Series(False, index=undecided.index))
        marks = [f"{t:g}:{s:g}{'' if bool(dec) else '*'}{'' if measured else '(E_K)'}" for t, s, dec, measured in
                 zip(undecided["theta"], undecided["s_over_r"], undecided["decidable_E_m"], e_m_measured)]
        if len(failed) or len(different):
            stands_in = False
        else:
            k_ok = (judged["verdict_E_K"] == "equivalent").sum() == n_points
            m_ok = all(v == "equivalent" or (pd.notna(dec) and not bool(dec))  # E_m undecidable at dec = False
                       for v, dec in zip(judged["verdict_E_m"], judged["decidable_E_m"]))
            stands_in = True if (k_ok and m_ok and len(judged) == n_points) else np.nan
        resolved = judged[judged["resolved_E_m"].fillna(False).astype(bool)
                          | judged["resolved_E_K"].fillna(False).astype(bool)]
        rows.append({"variant": name, "points_judged": len(judged), "points_resolved": names(resolved),
                     "points_different": names(different),
                     "points_equivalent": names(equivalent), "points_undecided": " ".join(marks),
                     "points_failed": names(failed), "stands_in": stands_in})
    return pd.DataFrame(rows, columns=columns)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="run the missing runs of the study")
    r.add_argument("--variants", default=None, help=f"comma-separated, from {', '.join(VARIANTS)}")
    r.add_argument("--seeds", default=",".join(map(str, SEEDS)))
    r.add_argument("--points", default=None,
                   help="only these (θ, S/r) points, as theta:s_over_r pairs, e.g. 35:4,20:4 (default: all)")
    r.add_argument("--workers", type=int, default=2)
    r.add_argument("--threads", type=int, default=1, help="engine threads per run")
    r.add_argument("--work-dir", default=str(DEFAULT_WORK_DIR),
                   help="runs' output folders; a run stopped part-way continues from its checkpoint there")
    r.add_argument("--no-progress", action="store_true")
    r.add_argument("--e-k-only", action="store_true",
                   help=f"stop each run at {E_K_TIME_LIMIT:g} s, once E_K's window has closed: the full run's v_f and "
                        "E_K for a fraction of its cost (not its E_m, mechanism or t_stop); for points whose "
                        "full run is neither stored nor an E_K-window run")
    a = sub.add_parser("analyse", help="tables of the stored runs against paper")
    a.add_argument("--physics-version", type=int, default=STUDY_PHYSICS_VERSION,
                   help="read the runs of this physics version (default: %(default)s, the study's)")
    st = sub.add_parser("status", help="which of the study's runs are stored and which are missing")
    for p in (r, a, st):
        p.add_argument("--root", default=str(DEFAULT_ROOT), help="the study's own store")
    args = parser.parse_args(argv)
    return {"run": run, "analyse": analyse, "status": status}[args.command](args)


if __name__ == "__main__":
    raise SystemExit(main())
