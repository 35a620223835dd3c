"""The material axis: the angle of repose φ of heaps of the production grains, and the map φ = f(μ_s, μ_r).

The article (Marchelli et al. 2020, "Heap-formation tests", Table 2, Fig. 8c, Eq. 4-6) runs the heap test of
its validation section with the 100 mm grains of its slit-dam runs over a grid of (μ_s, μ_r) and fits
φ = sqrt(μ_s a(μ_r)), a = 23000 μ_r for μ_r ≤ 0.12 and 2800 above (Eq. 4-5), simplified to φ = 150 sqrt(μ_s μ_r)
(Eq. 6), which gives its slit-dam material (μ_s, μ_r) = (0.58, 0.068) for φ = 30°. This study measures the same
map with this engine, so that a φ asked of the toolkit becomes the (μ_s, μ_r) that this engine's grains need.

Heaps (``dem.scenes.heap.production_heap_parameters``): the heap test of SPEC §2a scaled with D, made of the
slit-dam scene's grains: D = 0.1 m, radii ±5 %, ρ = 2500 kg/m³, k_n = 1e6 N/m, k_t = 2/7 k_n, c = 0.8, α_t = 0,
7,640 grains (Table 2), walls μ_s,w = 1.5 μ_s and μ_r,w = 2 μ_r; plate 20 D, reservoir 40 D, container 12 D
thick, gates 5 D, collector 20 D below; dt = t_c/50 or t_c/12 (:data:`GRID_STEP`, below); the scene's stop
rule (rest: kinetic energy on the plate below 1e-5 m g D per grain for 5 τ, τ = sqrt(D/g) = 0.101 s) and time
limit (400 τ after the gates open).

The grid (:data:`GRID`, fixed before any run; 17 pairs × seeds 1 and 2 = 34 heaps):

* the article's ratio line μ_r = k μ_s, k = 0.068/0.58 (:data:`RATIO`), through its pair (0.58, 0.068):
  μ_s = 0.2, 0.4, 0.58, 0.8, 1.0;
* Table 1's (μ_s, μ_r) = (0.4; 0.02, 0.04, 0.05) (the validation's values, here with 100 mm grains);
* no rolling resistance, μ_r = 0 at μ_s = 0.58 and 1.0 (the article: no heap stands);
* the saturation of a(μ_r) above μ_r = 0.12: (0.2, 0.2), (0.58, 0.15), (0.58, 0.2), (1.0, 0.2);
* fill: (0.2, 0.1), (1.0, 0.04), (0.8, 0.15).

φ of a heap: the ridge fit of ``dem.measurements.ridge_repose_angles`` (the highest grain of each of 20
segments across the plate, one continuous two-flank line fitted with its crest; on synthetic packed ridges of
known slope no bias beyond 0.2° and 0.4-1° of scatter per flank, ``tests/dem/test_measurements_flank.py``),
recomputed here from each run's ``heap_final.csv``; the article's ten segments per half-plate
(``phi_ten_segment_deg``, :func:`dem.scenes.heap.heap_repose_angle`) are reported beside it. A heap enters the
fit if its run ended at rest and it passes the test of what is a heap (below); one that drained (no grain left
on the plate) enters with φ = 0; one stopped by the time limit or failed is listed and left out.

The fit (:func:`fit_map`, form fixed before any run): Eq. 4-5 made continuous,

    φ = sqrt(A μ_s min(μ_r, μ_r*))  [deg],    parameters A [deg²] and μ_r* [-]

(the article: A = 23000, μ_r* = 0.12, A μ_r* = 2760 ≈ its 2800), fitted to every heap (each seed a point)
by least squares on φ in degrees (``scipy.optimize.least_squares``, started from the best μ_r* of a profile
scan, A solved in closed form at each); residuals are reported per heap, with their rms and maximum, next to
those of the article's Eq. 4-5 and Eq. 6 against the same heaps. When the best μ_r* is at or above the largest
μ_r fitted, the data show no saturation and μ_r* is reported as unresolved.

A second form (stated after 14 grid heaps had come in, before any of the other 20: the first form misses
them by 5.9° rms, largest 9.0°, because φ on the ratio line grows less than linearly with μ_s while φ still
rises with μ_r at μ_s = 0.2 and 0.58). The heaps seen when it was written are the ratio line's ten, (0.2, 0.2)
and (0.58, 0.15), seeds 1 and 2 (results of 57242f8). A saturating product, zero without rolling resistance
or friction like Eq. 4-5 and bounded like the article's a(μ_r):

    φ = φ_∞ x / (1 + x),   x = C μ_s^a μ_r^b   [deg],    parameters φ_∞ [deg], C, a, b [-]

(:func:`saturating_model`, least squares on φ in degrees like the first). Which form is the map (rule fixed with
the form): each form's leave-one-pair-out error (both seeds of a pair left out, the pair predicted by the fit to
the rest; rms over all heaps of the fit) is computed on the finished grid; the map is the form with the smaller
one. Reported beside it, as a test of the second form on heaps it was not shaped on: both forms fitted to the
14 heaps above predict the heaps finished after them (rms and largest error). Whichever form is chosen, the
book states its leave-one-pair-out error as the map's uncertainty in φ.

Inverse (:func:`material_for_phi`): along the ratio line μ_r = k μ_s (default; unique, φ grows with μ_s) or
at fixed μ_s, inside the span of the grid on that path (μ_s 0.2-1.0 on the ratio line: ValueError outside,
stating the φ range). The ratio line ends at φ ≈ 36° (μ_s = 1.0); the path that reaches the grid's largest φ,
stated with the second form, is "ratio_then_mu_r": the ratio line up to μ_s = 1.0, then μ_r from 0.117 up
to 0.2 at μ_s = 1.0 (both forms grow with μ_s and μ_r, so φ grows along it and the answer is unique); the
grid's corner (1.0, 0.2) bounds what the map may answer. :func:`phi_of` and :func:`material_for_phi` live here
until the map is adopted; they move to the toolkit then.

Beyond the grid (:data:`EXTENSION`, stated with the second form, before any heap at μ_s = 1.0 above μ_r =
0.117 had finished): both forms fitted to the first 14 heaps put the grid's corner (1.0, 0.2) near 38°, short of
the 45° the map must reach. If the grid's largest φ (a pair's mean over its seeds) is below 45°, the heaps
(1.0, 0.3) and (1.0, 0.5), seeds 1 and 2 (``--pairs extension``), continue the path's last leg; they enter the
fits and the choice of form as grid heaps do, and the path's μ_r then runs up to the largest μ_r of the heaps
at μ_s = 1.0. If φ still stays below 45° there, the map says so and answers up to its largest φ.

What is a heap (:func:`heap_test`; rule stated after every grid heap and the heaps at (1.0, 0.3) were seen, before
either heap at (1.0, 0.5) had finished). A pile on the plate is measured as a heap only if both flanks fall
freely to the plate's edges: the ridge fit's two flank lines, extended from the crest to x = ±L_x/2, must meet
the edges below the gate's top z = L_g (5 D). Above L_g the reservoir's side walls stand at the edges
(μ_s,w = 1.5 μ_s, μ_r,w = 2 μ_r); a flank whose line meets an edge higher leans on the side wall, so its slope is
that of grains the walls kept, not of a free flank (at (1.0, 0.3) the piles stand 11-14 D high at the edges,
a block held between the walls with no flank at all). Heaps that came to rest and fail the test, and any whose
run folder lacks what the test reads, are listed with the tent's edge heights and left out of the fits, like
those stopped by the time limit; a drained run (no grain left) has no flank to lean and enters with φ = 0.

Checks at the article's pair, seed 1 (SPEC §2a; planned with the grid, run with ``--checks``):

* stiffness: k_n = 1e5 and 1e7 N/m against 1e6 (dt = t_c/50 of each). Zhou et al. (2001) found φ insensitive
  to it; the check passes if |Δφ| ≤ max(1°, the spread of the pair's two seeds);
* container thickness: T = 6 D and 24 D against 12 D, n_grains ∝ T (3,820 and 15,280) so that the settled
  column keeps its height. Zhou et al. (2001): φ falls as T grows; reported, not judged.

The time-step check (``--checks time_step``; rule fixed before its runs). The grid runs at t_c/50, the step the
heap scene takes for Zhou's strongly damped grains (c = 0.2); the production grains are those of the slit-dam
runs (c = 0.8), whose design preset steps at t_c/12, where a head-on impact returns c = 0.793 on average over
the contact's onsets within a step (``benchmarks/closed_form_cases.py``), against 0.7997 at t_c/50. A heap
at t_c/12 costs about a quarter as much. The check reruns the ten heaps of the ratio line (its five pairs, seeds
1 and 2, all at rest at t_c/50) at dt = t_c/12 (``dt12_`` runs) and takes Δφ = φ(t_c/12) − φ(t_c/50) heap by heap
(a different realization of the same heap, so Δφ scatters about as two seeds do). It passes if every one of the
twenty heaps came to rest and the 90 % Student interval of the mean Δφ lies inside ±1.5°
(:data:`TIME_STEP_MARGIN_DEG`). If it passes, the grid's remaining heaps and the other checks run at t_c/12 and
the map is fitted to the heaps of one time step only; if not, the grid stays at t_c/50. :data:`GRID_STEP` names
the grid's step (the prefix of its runs' keys); the heaps of the other step are the check's.

Resuming: each run has its folder ``--work/<key>``; a finished run (``result.json``) is read, not rerun (refused
if its settings differ from the script's: move the folder); an interrupted one (``checkpoint.npz``, written
every 5 minutes and on Ctrl-C) resumes from its checkpoint. ``benchmarks/results/material_map.json`` is
rewritten after every finished run: every run's row (φ both ways, ended_by, grains left, wall seconds, engine
and physics version, git commit and dirty flag, host), the fit and the checks. The results file is tracked, so
once rewritten it sets the dirty flag of the runs that end before it is committed; ``written_by.dirty_paths``
lists the modified tracked files at each writing, to tell that case from modified code.

Cost: the pilot (the article's pair, seed 1) came to rest at t = 20.4 s (t_open = 1.6 s; 432,000 steps of
dt = 4.7e-5 s, 1.6e9 particle-steps, 892 grains left) in 1,149 s on one core (``pilot_wall_seconds``); the plan
takes the mean wall time of the finished heaps and scales it by grains × sqrt(k_n) for the checks: about 11 h
for the 34 grid heaps and 2 h for the four checks on one core. Heaps that do not come to rest (μ_r = 0) run on
to the time limit, 42 s, with few grains left: perhaps 1.5 times the cost of one that rests.
``--plan`` prints the runs and their estimate.

    python benchmarks/material_map.py --plan [--checks stiffness,thickness]
    python benchmarks/material_map.py [--pairs 2,5 | all | extension | none] [--seeds 1,2] [--checks ...] [--only KEYS]
                                      [--workers 1] [--work benchmarks/results/material_map_runs]
    python benchmarks/material_map.py --fit-only      # refit from the finished runs, run nothing
"""
from __future__ import annotations

import argparse
import concurrent.futures as cf
import csv
import dataclasses
import json
import math
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
if not __package__ and str(ROOT) not in sys.path[:1]:
    # run as python benchmarks/material_map.py: import this work tree's dem, not an installed one
    sys.path.insert(0, str(ROOT))

OUT = HERE / "results" / "material_map.json"
#: finished heaps are committed here (result.json and the two CSVs of each), so the study resumes on any clone;
#: checkpoints of a heap in progress are not (.gitignore)
DEFAULT_WORK = ROOT / "benchmarks" / "results" / "material_map_runs"

#: the article's slit-dam material and the ratio line through it
ARTICLE_PAIR = (0.58, 0.068)
RATIO = 0.068 / 0.58
#: the grid of (μ_s, μ_r), fixed before any run (see the module docstring)
GRID: tuple[tuple[float, float], ...] = (
    # the ratio line μ_r = RATIO μ_s (μ_r rounded to 4 decimals; the article's pair exact)
    (0.2, 0.0234), (0.4, 0.0469), (0.58, 0.068), (0.8, 0.0938), (1.0, 0.1172),
    # Table 1 at μ_s = 0.4
    (0.4, 0.02), (0.4, 0.04), (0.4, 0.05),
    # no rolling resistance
    (0.58, 0.0), (1.0, 0.0),
    # saturation of a(μ_r)
    (0.2, 0.2), (0.58, 0.15), (0.58, 0.2), (1.0, 0.2),
    # fill
    (0.2, 0.1), (1.0, 0.04), (0.8, 0.15),
)
#: beyond the grid, on the path's last leg at μ_s = 1.0 (module docstring); run only when asked for
EXTENSION: tuple[tuple[float, float], ...] = ((1.0, 0.3), (1.0, 0.5))
#: the extension runs when the grid's largest pair-mean φ is below this [deg] (:func:`extension_due`)
EXTENSION_BELOW_DEG = 45.0
#: every pair of the map: the grid's, then the extension's (``--pairs`` indexes into this)
MAP_PAIRS = (*GRID, *EXTENSION)
SEEDS = (1, 2)
#: the checks at the article's pair, seed 1: name -> HeapParameters overrides
CHECKS: dict[str, dict[str, dict]] = {
    "stiffness": {"kn1e5": {"k_n": 1.0e5}, "kn1e7": {"k_n": 1.0e7}},
    "thickness": {"T6": {"thickness_in_D": 6.0, "n_grains": 3820}, "T24": {"thickness_in_D": 24.0, "n_grains": 15280}},
}
CHECK_SEED = 1
STIFFNESS_TOLERANCE_DEG = 1.0
#: the time-step check (module docstring): the ratio line's pairs (indices into GRID) and seeds rerun at the
#: step "variant" (a key of STEP_FRACTIONS, t_c/12)
TIME_STEP_CHECK = {"variant": "dt12", "pairs": (0, 1, 2, 3, 4), "seeds": (1, 2)}
#: every check --checks knows: those at the article's pair, and the time-step check
CHECK_NAMES = (*CHECKS, "time_step")
TIME_STEP_MARGIN_DEG = 1.5  # equivalence margin of the mean Δφ [deg]
TIME_STEP_CONFIDENCE = 0.90  # two-sided Student interval of the mean Δφ
#: the time steps of the study's heaps, by the prefix of their keys: dt = fraction · t_c
STEP_FRACTIONS = {"": 1.0 / 50.0, "dt12": 1.0 / 12.0}
#: the time step (a key of STEP_FRACTIONS) of the grid and of the stiffness and thickness checks: the map is
#: fitted to the grid heaps of this step only
GRID_STEP = ""
#: Eq. 4-5 with the article's constants (continuous form) and Eq. 6
#: the grid heaps finished when the second form and the rule choosing between the forms were written (module
#: docstring): the ratio line's ten, (0.2, 0.2) and (0.58, 0.15), seeds 1 and 2
SEEN_BEFORE_SECOND_FORM = tuple(f"mu_s{m:g}_mu_r{r:g}_seed{seed}" for m, r in (*GRID[:5], GRID[10], GRID[11])
                                for seed in SEEDS)
#: the two forms of the map, by name: the first (Eq. 4-5 made continuous, fixed before any run) and the second
#: (saturating, stated after the heaps above)
FORMS = ("eq4_5", "saturating")
#: the paths through (μ_s, μ_r) along which a φ is turned into a pair (:func:`path_point`)
PATHS = ("ratio", "fixed_mu_s", "ratio_then_mu_r")
ARTICLE_FIT = {"A": 23000.0, "mu_r_star": 0.12}
EQ6_FIT = {"A": 150.0**2, "mu_r_star": math.inf}
#: wall seconds of one production heap (7,640 grains, k_n = 1e6) assumed by --plan until a run has finished
DEFAULT_WALL_SECONDS = 3600.0
FIT_ENDINGS = ("rest", "drained")


# ---------------------------------------------------------------------------------------------------------------
# runs
# ---------------------------------------------------------------------------------------------------------------

def run_key(mu_s: float, mu_r: float, seed: int, check: str | None = None, step: str = "") -> str:
    """Folder name of a run, e.g. ``mu_s0.58_mu_r0.068_seed1``, ``kn1e5_mu_s0.58_mu_r0.068_seed1``, or at the
    time step ``step`` (a key of :data:`STEP_FRACTIONS`) ``dt12_mu_s0.58_mu_r0.068_seed1``."""
    return "".join(f"{part}_" for part in (step, check) if part) + f"mu_s{mu_s:g}_mu_r{mu_r:g}_seed{seed}"


def step_overrides(step: str) -> dict:
    """HeapParameters overrides of the time step ``step`` (none for the scene's own t_c/50)."""
    fraction = STEP_FRACTIONS[step]
    return {} if fraction == STEP_FRACTIONS[""] else {"time_step_fraction": fraction}


def plan_runs(pairs=None, seeds=SEEDS, checks=()) -> list[dict]:
    """The runs asked for: map pairs (indices into MAP_PAIRS, default the grid's) × seeds at the grid's time step,
    then the named checks (the time-step check: the ratio line at the time step that is not the grid's)."""
    pairs = range(len(GRID)) if pairs is None else pairs
    runs = []
    for i in pairs:
        mu_s, mu_r = MAP_PAIRS[i]
        kind = "grid" if i < len(GRID) else "extension"
        for seed in seeds:
            runs.append({"key": run_key(mu_s, mu_r, seed, step=GRID_STEP), "kind": kind, "pair": i, "mu_s": mu_s,
                         "mu_r": mu_r, "seed": int(seed), "overrides": step_overrides(GRID_STEP)})
    for name in checks:
        if name == "time_step":
            c = TIME_STEP_CHECK
            other = "" if GRID_STEP == c["variant"] else c["variant"]
            for i in c["pairs"]:
                mu_s, mu_r = GRID[i]
                for seed in c["seeds"]:
                    runs.append({"key": run_key(mu_s, mu_r, seed, step=other), "kind": name,
                                 "variant": other or "tc50", "pair": i, "mu_s": mu_s, "mu_r": mu_r,
                                 "seed": int(seed), "overrides": step_overrides(other)})
            continue
        for variant, overrides in CHECKS[name].items():
            mu_s, mu_r = ARTICLE_PAIR
            runs.append({"key": run_key(mu_s, mu_r, CHECK_SEED, variant, step=GRID_STEP), "kind": name,
                         "variant": variant, "mu_s": mu_s, "mu_r": mu_r, "seed": CHECK_SEED,
                         "overrides": {**step_overrides(GRID_STEP), **overrides}})
    return runs


def params_for(run: dict):
    """HeapParameters of a planned run."""
    from dem.scenes.heap import production_heap_parameters
    return production_heap_parameters(run["mu_s"], run["mu_r"], seed=run["seed"], **run["overrides"])


def estimated_wall_seconds(run: dict, per_heap: float) -> float:
    """Wall seconds of a run from those of one production heap (at t_c/50): ∝ grains × sqrt(k_n) / (dt/t_c)
    (steps ∝ 1/dt)."""
    p = params_for(run)
    return per_heap * p.n_grains / 7640.0 * math.sqrt(p.k_n / 1.0e6) * (1.0 / 50.0) / p.time_step_fraction


def run_one(run: dict, work: str, threads: int = 1) -> dict:
    """Run (or read, or resume) one heap in ``work/<key>``; returns its result dict."""
    from dem.scenes.heap import run_heap
    from dem.scenes.parameters import jsonable_settings
    from dem.scenes.runner import CHECKPOINT, RESULT

    params = params_for(run)
    out = Path(work) / run["key"]
    done = out / RESULT
    if done.exists():
        result = json.loads(done.read_text())
        if result.get("settings") != jsonable_settings(params):
            raise RuntimeError(f"{done} was made with other settings than this script's run {run['key']}: "
                               "move the folder away to rerun it")
        return result
    out.mkdir(parents=True, exist_ok=True)
    return run_heap(params, out, threads=threads, progress=False, resume=(out / CHECKPOINT).exists())


def read_final(path: Path):
    """Positions (n, 3) [m] and radii (n,) [m] of ``heap_final.csv``."""
    import numpy as np
    with open(path) as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        return np.zeros((0, 3)), np.zeros(0)
    x = np.array([[float(r["x"]), float(r["y"]), float(r["z"])] for r in rows])
    return x, np.array([float(r["radius"]) for r in rows])


def row_of(run: dict, result: dict, work: str) -> dict:
    """The summary row of a finished run: its settings, φ both ways (recomputed from heap_final.csv), how it
    ended, its cost and provenance."""
    from dem.scenes.heap import heap_repose_angle

    nan = float("nan")
    angles = {"phi_deg": nan, "phi_left_deg": nan, "phi_right_deg": nan, "phi_ridge_deg": nan,
              "phi_ridge_left_deg": nan, "phi_ridge_right_deg": nan, "n_left": 0, "ridge": {}}
    final = Path(work) / run["key"] / "heap_final.csv"
    if result.get("status") == "ok" and final.exists():
        x, r = read_final(final)
        if len(r):
            angles.update(heap_repose_angle(x, r, half_width=result["geometry"]["half_width"]))
    s = result["settings"]
    row = {k: run[k] for k in ("key", "kind", "mu_s", "mu_r", "seed")}
    row.update({"pair": run.get("pair"), "variant": run.get("variant"), "mu_s_w": s["mu_s_w"],
                "mu_r_w": s["mu_r_w"], "k_n": s["k_n"], "thickness_in_D": s["thickness_in_D"],
                "n_grains": result.get("n_grains"), "n_left": angles["n_left"], "status": result.get("status"),
                "ended_by": result.get("ended_by"), "t_end": result.get("t_end"),
                "phi_ridge_deg": angles["phi_ridge_deg"], "phi_ridge_left_deg": angles["phi_ridge_left_deg"],
                "phi_ridge_right_deg": angles["phi_ridge_right_deg"],
                "crest_x": angles["ridge"].get("crest_x", nan) if isinstance(angles["ridge"], dict) else nan,
                "phi_ten_segment_deg": angles["phi_deg"], "phi_ten_segment_left_deg": angles["phi_left_deg"],
                "phi_ten_segment_right_deg": angles["phi_right_deg"], "warnings": result.get("warnings", []),
                "error": result.get("error"), "wall_seconds": result.get("wall_seconds"),
                "particle_steps": result.get("particle_steps"), "dt": result.get("dt")})
    for key in ("engine_version", "physics_version", "git_commit", "git_dirty", "host", "cpu", "start_utc",
                "end_utc"):
        if key in result:
            row[key] = result[key]
    if row["ended_by"] == "drained":
        row["phi_ridge_deg"] = 0.0  # no heap stands: φ = 0
    return row


# ---------------------------------------------------------------------------------------------------------------
# the map
# ---------------------------------------------------------------------------------------------------------------

def model(mu_s, mu_r, A: float, mu_r_star: float):
    """Eq. 4-5, continuous: φ = sqrt(A μ_s min(μ_r, μ_r*)) [deg]; arrays broadcast."""
    import numpy as np
    return np.sqrt(A * np.asarray(mu_s, dtype=float) * np.minimum(np.asarray(mu_r, dtype=float), mu_r_star))


def _heaps(mu_s, mu_r, phi, *, least: int, fit: str):
    """The heaps (μ_s, μ_r, φ) as float arrays, checked: 1-D of one length, at least ``least``, φ finite."""
    import numpy as np
    mu_s, mu_r, phi = (np.asarray(v, dtype=float) for v in (mu_s, mu_r, phi))
    if not (mu_s.shape == mu_r.shape == phi.shape and mu_s.ndim == 1):
        raise ValueError("mu_s, mu_r and phi must be 1-D arrays of one length")
    if mu_s.size < least:
        raise ValueError(f"{fit} needs at least {least} heaps, got {mu_s.size}")
    if not np.all(np.isfinite(phi)):
        raise ValueError("phi must be finite")
    return mu_s, mu_r, phi


def fit_map(mu_s, mu_r, phi) -> dict:
    """Least-squares fit of :func:`model` to heaps (μ_s, μ_r, φ [deg]); returns the coefficients, the residuals
    φ − f per heap [deg], their rms and maximum, and whether μ_r* is resolved by the data."""
    import numpy as np
    from scipy.optimize import least_squares

    mu_s, mu_r, phi = _heaps(mu_s, mu_r, phi, least=3, fit="the fit")
    top = float(mu_r.max())
    if not top > 0.0:
        raise ValueError("the fit needs heaps with mu_r > 0")

    def sqrt_a_for(b):  # φ = sqrt(A) g: closed-form least squares in sqrt(A) at fixed μ_r* = b
        g = np.sqrt(mu_s * np.minimum(mu_r, b))
        gg = float(g @ g)
        return (float(g @ phi) / gg if gg > 0 else 0.0), g

    scan = np.linspace(top / 200.0, top, 400)
    sse = []
    for b in scan:
        s, g = sqrt_a_for(b)
        sse.append(float(np.sum((s * g - phi) ** 2)))
    b0 = float(scan[int(np.argmin(sse))])
    s0, _ = sqrt_a_for(b0)

    def residuals(p):
        return model(mu_s, mu_r, p[0] ** 2, p[1]) - phi

    sol = least_squares(residuals, x0=[max(s0, 1e-6), b0], bounds=([0.0, top / 1000.0], [np.inf, top]),
                        x_scale=[max(s0, 1.0), top])
    A, b = float(sol.x[0] ** 2), float(sol.x[1])
    res = phi - model(mu_s, mu_r, A, b)
    resolved = b < top * (1.0 - 1e-6) and bool(np.any(mu_r > b))
    return {"form": "phi = sqrt(A mu_s min(mu_r, mu_r_star)) [deg]", "A": A,
            "mu_r_star": b if resolved else math.inf, "mu_r_star_fitted": b, "mu_r_star_resolved": resolved,
            "n_heaps": int(phi.size), "residuals_deg": res.tolist(),
            "rms_residual_deg": float(np.sqrt(np.mean(res**2))),
            "max_abs_residual_deg": float(np.max(np.abs(res))), "mu_s_range": [float(mu_s.min()), float(mu_s.max())],
            "mu_r_range": [float(mu_r.min()), top]}


def saturating_model(mu_s, mu_r, phi_inf: float, C: float, a: float, b: float):
    """The second form: φ = φ_∞ x / (1 + x), x = C μ_s^a μ_r^b [deg]; zero where μ_s or μ_r is; arrays broadcast."""
    import numpy as np
    mu_s, mu_r = np.broadcast_arrays(np.asarray(mu_s, dtype=float), np.asarray(mu_r, dtype=float))
    x = np.zeros(mu_s.shape)
    pos = (mu_s > 0.0) & (mu_r > 0.0)
    x[pos] = C * mu_s[pos] ** a * mu_r[pos] ** b
    return phi_inf * x / (1.0 + x)


def fit_saturating(mu_s, mu_r, phi) -> dict:
    """Least-squares fit of :func:`saturating_model` to heaps (μ_s, μ_r, φ [deg]), in the parameters φ_∞, ln C,
    a and b (φ_∞ in (0, 90], a and b in (0, 5]), started from a fixed set of points and kept at the lowest sum
    of squares; returns the coefficients and the residuals φ − f per heap [deg] with their rms and maximum."""
    import numpy as np
    from scipy.optimize import least_squares

    mu_s, mu_r, phi = _heaps(mu_s, mu_r, phi, least=5, fit="the saturating fit")
    if not np.any((mu_s > 0.0) & (mu_r > 0.0) & (phi > 0.0)):
        raise ValueError("the saturating fit needs heaps with mu_s > 0, mu_r > 0 and phi > 0")

    def residuals(p):
        return saturating_model(mu_s, mu_r, p[0], math.exp(p[1]), p[2], p[3]) - phi

    best = None
    top = max(float(phi.max()), 1.0)
    for phi_inf in (1.2 * top, 2.0 * top):
        for a in (0.5, 1.0):
            for b in (0.5, 1.0):
                sol = least_squares(residuals, x0=[min(phi_inf, 90.0), 3.0, a, b],
                                    bounds=([1e-6, -30.0, 1e-3, 1e-3], [90.0, 30.0, 5.0, 5.0]))
                if best is None or sol.cost < best.cost:
                    best = sol
    phi_inf, log_c, a, b = (float(v) for v in best.x)
    res = -residuals(best.x)
    return {"form": "phi = phi_inf x / (1 + x), x = C mu_s^a mu_r^b [deg]", "phi_inf": phi_inf,
            "C": math.exp(log_c), "a": a, "b": b, "n_heaps": int(phi.size), "residuals_deg": res.tolist(),
            "rms_residual_deg": float(np.sqrt(np.mean(res**2))), "max_abs_residual_deg": float(np.max(np.abs(res))),
            "mu_s_range": [float(mu_s.min()), float(mu_s.max())],
            "mu_r_range": [float(mu_r.min()), float(mu_r.max())]}


def fit_form(form: str, mu_s, mu_r, phi) -> dict:
    """The fit of the named form (:data:`FORMS`) to heaps, with ``form_name`` set."""
    if form == "eq4_5":
        fit = fit_map(mu_s, mu_r, phi)
    elif form == "saturating":
        fit = fit_saturating(mu_s, mu_r, phi)
    else:
        raise ValueError(f"form must be one of {', '.join(FORMS)}, got {form!r}")
    return {**fit, "form_name": form}


def predict(fit: dict, mu_s, mu_r):
    """φ [deg] of a fit of either form at (μ_s, μ_r)."""
    if fit.get("form_name", "eq4_5") == "saturating":
        return saturating_model(mu_s, mu_r, fit["phi_inf"], fit["C"], fit["a"], fit["b"])
    return model(mu_s, mu_r, fit["A"], fit["mu_r_star"])


def leave_one_pair_out(form: str, mu_s, mu_r, phi) -> dict:
    """Each (μ_s, μ_r) pair's heaps predicted by the form fitted to the other pairs' heaps: the errors
    f − φ per heap [deg] (predicted minus measured, in the input order; the fits' residuals are the other way
    round, φ − f), their rms and maximum."""
    import numpy as np
    mu_s, mu_r, phi = (np.asarray(v, dtype=float) for v in (mu_s, mu_r, phi))
    err = np.full(phi.size, np.nan)
    for pair in sorted(set(zip(mu_s.tolist(), mu_r.tolist()))):
        out = (mu_s == pair[0]) & (mu_r == pair[1])
        fit = fit_form(form, mu_s[~out], mu_r[~out], phi[~out])
        err[out] = predict(fit, mu_s[out], mu_r[out]) - phi[out]
    return {"errors_deg": err.tolist(), "rms_deg": float(np.sqrt(np.mean(err**2))),
            "max_abs_deg": float(np.max(np.abs(err)))}


def choose_form(keys, mu_s, mu_r, phi, seen=SEEN_BEFORE_SECOND_FORM) -> dict:
    """The rule of the module docstring: both forms' leave-one-pair-out errors over the heaps given, the map's
    form (the smaller rms), and the prospective test (both forms fitted to the ``seen`` heaps predict the
    others; None while there are none)."""
    import numpy as np
    keys = list(keys)
    mu_s, mu_r, phi = (np.asarray(v, dtype=float) for v in (mu_s, mu_r, phi))
    scores = {}
    for form in FORMS:
        try:
            lopo = leave_one_pair_out(form, mu_s, mu_r, phi)
        except ValueError as exc:
            scores[form] = {"error": str(exc)}
            continue
        scores[form] = {"rms_deg": lopo["rms_deg"], "max_abs_deg": lopo["max_abs_deg"],
                        "errors_deg": dict(zip(keys, lopo["errors_deg"]))}
    # a form is chosen only when both were scored: one that cannot be fitted leaves the choice open
    chosen = (min(FORMS, key=lambda f: scores[f]["rms_deg"]) if all("rms_deg" in scores[f] for f in FORMS)
              else None)
    old = np.array([k in set(seen) for k in keys])
    prospective = None
    if old.any() and (~old).any():
        prospective = {"seen": [k for k, o in zip(keys, old) if o]}
        for form in FORMS:
            try:
                fit = fit_form(form, mu_s[old], mu_r[old], phi[old])
            except ValueError as exc:
                prospective[form] = {"error": str(exc)}
                continue
            err = predict(fit, mu_s[~old], mu_r[~old]) - phi[~old]
            prospective[form] = {"rms_deg": float(np.sqrt(np.mean(err**2))), "max_abs_deg": float(np.max(np.abs(err))),
                                 "errors_deg": dict(zip([k for k, o in zip(keys, old) if not o], err.tolist()))}
    return {"rule": "the form with the smaller leave-one-pair-out rms error", "leave_one_pair_out": scores,
            "chosen": chosen, "prospective": prospective, "error_sign": "predicted minus measured [deg]"}


def chosen_fit(results: dict) -> dict:
    """The fit of the form the rule chose, from a results file's content (``form_choice``; the first form when
    the results predate the choice), with ``form_name`` set; ValueError if there is none."""
    chosen = (results.get("form_choice") or {}).get("chosen") or "eq4_5"
    fit = results.get("fit_saturating") if chosen == "saturating" else results.get("fit")
    if not fit:
        raise ValueError(f"the material map's results hold no fit of its chosen form {chosen!r}")
    return {**fit, "form_name": chosen}


def load_fit(path: Path = OUT) -> dict:
    """The fit of the chosen form stored in the results file (:func:`chosen_fit`; ValueError if there is none)."""
    data = json.loads(Path(path).read_text()) if Path(path).exists() else {}
    try:
        return chosen_fit(data)
    except ValueError:
        raise ValueError(f"no fitted map in {path} yet: run benchmarks/material_map.py") from None


def phi_of(mu_s, mu_r, fit: dict | None = None):
    """φ [deg] of the map at (μ_s, μ_r); ``fit``: a fit of either form, default the stored fit of the chosen
    form."""
    fit = load_fit() if fit is None else fit
    return predict(fit, mu_s, mu_r)


def material_for_phi(phi: float, fit: dict | None = None, *, path: str = "ratio", k: float = RATIO,
                     mu_s: float | None = None, mu_s_range=(0.2, 1.0), mu_r_range=(0.0, 0.2)) -> tuple[float, float]:
    """(μ_s, μ_r) giving the angle of repose ``phi`` [deg] on the map, along a stated path.

    path "ratio": μ_r = k μ_s (default k = 0.068/0.58, the article's material), μ_s inside ``mu_s_range``
    (the grid's span on that line); φ grows with μ_s there, so the answer is unique. path "fixed_mu_s": μ_s
    as given, μ_r inside ``mu_r_range`` (for the first form, below the saturation μ_r*). path
    "ratio_then_mu_r": the ratio line, then μ_r up to the top of ``mu_r_range`` at the top of ``mu_s_range``
    (:func:`path_point`). The first form is inverted in closed form on the first two paths; the second form,
    and the third path, by bisection along the path. ValueError, with the reachable φ range, when ``phi``
    lies outside.
    """
    fit = load_fit() if fit is None else fit
    phi = float(phi)
    if not math.isfinite(phi) or phi < 0.0:
        raise ValueError(f"phi must be a finite angle >= 0 [deg], got {phi!r}")
    if fit.get("form_name") == "saturating" or path == "ratio_then_mu_r":
        if fit.get("form_name", "eq4_5") == "eq4_5" and path == "ratio_then_mu_r":
            # φ of the first form stops growing at μ_r*: the path's last leg ends there, so the answer is unique
            top = max(k * mu_s_range[1], min(mu_r_range[1], float(fit["mu_r_star"])))
            mu_r_range = (mu_r_range[0], top)
        return _invert_on_path(phi, fit, path=path, k=k, mu_s=mu_s, mu_s_range=mu_s_range, mu_r_range=mu_r_range)
    A, b = float(fit["A"]), float(fit["mu_r_star"])
    if path == "ratio":
        lo, hi = mu_s_range
        phi_lo, phi_hi = float(model(lo, k * lo, A, b)), float(model(hi, k * hi, A, b))
        if not phi_lo <= phi <= phi_hi:
            raise ValueError(f"phi = {phi:g} deg is outside the map's range on the ratio line mu_r = {k:.4g} mu_s "
                             f"with mu_s in [{lo:g}, {hi:g}]: [{phi_lo:.2f}, {phi_hi:.2f}] deg")
        m = phi / math.sqrt(A * k)           # below saturation: φ = μ_s sqrt(A k)
        if k * m > b:
            m = phi**2 / (A * b)             # saturated: φ = sqrt(A b μ_s)
        return m, k * m
    if path == "fixed_mu_s":
        if mu_s is None or not mu_s > 0.0:
            raise ValueError("path 'fixed_mu_s' needs mu_s > 0")
        top = min(mu_r_range[1], b)
        phi_lo, phi_hi = float(model(mu_s, mu_r_range[0], A, b)), float(model(mu_s, top, A, b))
        if not phi_lo <= phi <= phi_hi or (phi == phi_hi and top == b and mu_r_range[1] > b):
            raise ValueError(f"phi = {phi:g} deg is outside the map's range at mu_s = {mu_s:g} with mu_r in "
                             f"[{mu_r_range[0]:g}, {top:g}]: [{phi_lo:.2f}, {phi_hi:.2f}] deg")
        return float(mu_s), phi**2 / (A * mu_s)
    raise ValueError(f"path must be one of {', '.join(PATHS)}, got {path!r}")


def path_point(t: float, path: str, *, k: float = RATIO, mu_s: float | None = None, mu_s_range=(0.2, 1.0),
               mu_r_range=(0.0, 0.2)) -> tuple[float, float]:
    """(μ_s, μ_r) at the position t in [0, 1] along a path of :data:`PATHS`: "ratio", μ_s from the bottom to the
    top of ``mu_s_range`` with μ_r = k μ_s; "fixed_mu_s", μ_r over ``mu_r_range`` at the given μ_s;
    "ratio_then_mu_r", the ratio line over its first half (t ≤ 0.5) and then, at the top of ``mu_s_range``,
    μ_r from k μ_s up to the top of ``mu_r_range``."""
    lo, hi = mu_s_range
    if path == "ratio":
        m = lo + t * (hi - lo)
        return m, k * m
    if path == "fixed_mu_s":
        if mu_s is None or not mu_s > 0.0:
            raise ValueError("path 'fixed_mu_s' needs mu_s > 0")
        return float(mu_s), mu_r_range[0] + t * (mu_r_range[1] - mu_r_range[0])
    if path == "ratio_then_mu_r":
        if k * hi > mu_r_range[1]:
            raise ValueError(f"the ratio line leaves mu_r_range before mu_s = {hi:g}")
        if t <= 0.5:
            m = lo + 2.0 * t * (hi - lo)
            return m, k * m
        return hi, k * hi + (2.0 * t - 1.0) * (mu_r_range[1] - k * hi)
    raise ValueError(f"path must be one of {', '.join(PATHS)}, got {path!r}")


def _invert_on_path(phi: float, fit: dict, **path_args) -> tuple[float, float]:
    """(μ_s, μ_r) on the path where the map's φ equals ``phi``, by bisection (φ grows along every path for maps
    that grow with μ_s and μ_r, as both forms do); ValueError with the path's φ range outside it."""
    from scipy.optimize import brentq

    def phi_at(t):
        return float(predict(fit, *path_point(t, **path_args)))

    lo, hi = phi_at(0.0), phi_at(1.0)
    if not lo <= phi <= hi:
        raise ValueError(f"phi = {phi:g} deg is outside the map's range on the path {path_args['path']!r}: "
                         f"[{lo:.2f}, {hi:.2f}] deg")
    if phi == lo:
        return path_point(0.0, **path_args)
    t = brentq(lambda t: phi_at(t) - phi, 0.0, 1.0, xtol=1e-14, rtol=1e-14)
    return path_point(t, **path_args)


def heap_test(rows: dict, work) -> dict:
    """The test of what is a heap (module docstring), by key for every row that came to rest: the heights [m]
    at which the ridge fit's left and right flank lines meet the plate's edges, the gate's top L_g [m], and
    ``passes`` (both below L_g); ``passes`` False with a ``reason`` when the run folder lacks the final heap
    or the geometry, or the ridge could not be fitted. Reported beside it, not used by it: the highest grain top
    [m] within 1 D of each edge and whether both lie below L_g (``grain_tops_below_gate``), a stricter reading
    whose effect on the map :func:`analyse` states."""
    import numpy as np
    from dem.scenes.heap import heap_repose_angle, on_plate

    out = {}
    for key, row in rows.items():
        if row.get("status") != "ok" or row.get("ended_by") != "rest":
            continue
        final, result = Path(work) / key / "heap_final.csv", Path(work) / key / "result.json"
        geometry = json.loads(result.read_text()).get("geometry", {}) if result.exists() else {}
        if not final.exists() or "gate_height" not in geometry or "half_width" not in geometry:
            out[key] = {"passes": False, "reason": "the run folder lacks heap_final.csv or the gate's geometry"}
            continue
        x, r = read_final(final)
        half_w, plate_top = geometry["half_width"], geometry.get("plate_top", 0.0)
        ridge = heap_repose_angle(x, r, half_width=half_w, plate_top=plate_top)["ridge"]
        if "error" in ridge or not ridge:
            out[key] = {"passes": False, "reason": f"no ridge could be fitted: {ridge.get('error')}"}
            continue
        c, h = ridge["crest_x"], ridge["crest_height"]
        left, right = h - ridge["slope_left"] * (c + half_w), h - ridge["slope_right"] * (half_w - c)
        gate = geometry["gate_height"]
        # reported beside the test, not part of it: the highest grain top within 1 D of each edge
        plate = on_plate(x, r, half_w, plate_top)
        xs, tops, D = x[plate, 0], x[plate, 2] - plate_top + r[plate], 2.0 * float(np.mean(r))
        top_left = float(tops[xs <= -half_w + D].max(initial=0.0))
        top_right = float(tops[xs >= half_w - D].max(initial=0.0))
        out[key] = {"edge_left_m": float(left), "edge_right_m": float(right), "gate_height_m": float(gate),
                    "passes": bool(left < gate and right < gate), "edge_top_left_m": top_left,
                    "edge_top_right_m": top_right, "grain_tops_below_gate": bool(max(top_left, top_right) < gate)}
        if not out[key]["passes"]:
            out[key]["reason"] = (f"a flank meets the plate's edge above the gate's top ({left:.2f} m left, "
                                  f"{right:.2f} m right, gate {gate:.2f} m): it leans on the side wall")
    return out


def path_top(mu_s, mu_r) -> float:
    """The μ_r [-] at which the path's last leg ends: the largest μ_r of a fitted heap at μ_s = 1.0, never below
    the ratio line's end (RATIO)."""
    at_one = mu_r[mu_s == 1.0]
    return max(RATIO, float(at_one.max())) if at_one.size else RATIO


def stricter_reading(form: str, keys, mu_s, mu_r, phi, heaps: dict) -> dict:
    """What the stricter reading of the heap test (a grain's top, not the flank line, against the gate's top;
    reported, not the rule) would change: the heaps it would leave out, the chosen form refitted without them,
    and φ [deg] at the end of the path (μ_s = 1.0, the largest μ_r of a heap kept there)."""
    import numpy as np
    out_keys = [k for k in keys if heaps.get(k, {}).get("grain_tops_below_gate") is False]
    keep = np.array([k not in out_keys for k in keys])
    entry = {"would_leave_out": out_keys, "form": form}
    try:
        fit = fit_form(form, mu_s[keep], mu_r[keep], phi[keep])
    except ValueError as exc:
        return {**entry, "error": str(exc)}
    top = path_top(mu_s[keep], mu_r[keep])
    return {**entry, "n_heaps": int(keep.sum()), "rms_residual_deg": fit["rms_residual_deg"], "mu_r_top": top,
            "phi_at_ratio_line_end_deg": float(predict(fit, 1.0, RATIO)),
            "phi_at_path_end_deg": float(predict(fit, 1.0, top))}


def analyse(rows: dict, heaps: dict | None = None) -> dict:
    """The fit of the grid heaps that came to rest (or drained), the article's forms against them, and the
    checks, from the rows by key. ``heaps``: the :func:`heap_test` by key; a heap at rest enters the fits only
    if it passes (None: the test is not applied, for studies of the fits alone)."""
    import numpy as np

    def fails_heap_test(r):
        return heaps is not None and r["ended_by"] == "rest" and not heaps.get(r["key"], {}).get("passes", False)

    def why_left_out(r):
        if r["status"] != "ok" or r["ended_by"] not in FIT_ENDINGS:
            return f"{r['status']}, ended by {r['ended_by']}"
        if fails_heap_test(r):
            return "not a heap: " + heaps.get(r["key"], {}).get("reason", "not tested")
        return "phi could not be measured (NaN)"

    grid = [rows[key] for key in (run_key(mu_s, mu_r, seed, step=GRID_STEP) for mu_s, mu_r in MAP_PAIRS
                                  for seed in SEEDS) if key in rows]
    used = [r for r in grid if r["status"] == "ok" and r["ended_by"] in FIT_ENDINGS
            and math.isfinite(r["phi_ridge_deg"]) and not fails_heap_test(r)]
    left_out = {r["key"]: why_left_out(r) for r in grid if r not in used}
    out = {"fit": None, "left_out": left_out, "article_forms": {}, "checks": {}, "inverse": {}}
    if used:
        ms, mr, ph = (np.array([r[k] for r in used]) for k in ("mu_s", "mu_r", "phi_ridge_deg"))
        for name, coef in (("eq4_5", ARTICLE_FIT), ("eq6", EQ6_FIT)):
            res = ph - model(ms, mr, coef["A"], coef["mu_r_star"])
            out["article_forms"][name] = {**{k: (v if math.isfinite(v) else None) for k, v in coef.items()},
                                          "rms_residual_deg": float(np.sqrt(np.mean(res**2))),
                                          "residuals_deg": dict(zip([r["key"] for r in used], res.tolist()))}
        keys = [r["key"] for r in used]
        out["form_choice"] = choose_form(keys, ms, mr, ph)
        fits = {}  # each form fitted once to every heap: stored, inverted, and the chosen one's inverse
        for form, stored in (("eq4_5", "fit"), ("saturating", "fit_saturating")):
            try:
                fit = fit_form(form, ms, mr, ph)
            except ValueError as exc:
                out[f"{stored}_error"] = str(exc)
                continue
            fit["residuals_deg"] = dict(zip(keys, fit["residuals_deg"]))
            fits[form] = fit
            out[stored] = {k: v for k, v in fit.items() if k != "form_name"} if form == "eq4_5" else fit
        name = out["form_choice"]["chosen"]
        if name is not None and name in fits:
            top = path_top(ms, mr)
            out["inverse_of_chosen_form"] = {"form": name, "path": "ratio_then_mu_r", "mu_r_top": top}
            for target in (20.0, 30.0, 45.0):
                try:
                    m_s, m_r = material_for_phi(target, fits[name], path="ratio_then_mu_r", mu_r_range=(0.0, top))
                    out["inverse_of_chosen_form"][f"{target:g}"] = {"mu_s": m_s, "mu_r": m_r}
                except ValueError as exc:
                    out["inverse_of_chosen_form"][f"{target:g}"] = {"error": str(exc)}
            out["inverse_of_chosen_form"]["phi_at_path_end_deg"] = float(predict(fits[name], 1.0, top))
            if heaps is not None:
                out["stricter_heap_reading"] = stricter_reading(name, keys, ms, mr, ph, heaps)
        if "eq4_5" in fits:
            for target in (20.0, 30.0, 45.0):
                try:
                    m_s, m_r = material_for_phi(target, out["fit"])
                    out["inverse"][f"{target:g}"] = {"mu_s": m_s, "mu_r": m_r, "path": f"mu_r = {RATIO:.5f} mu_s"}
                except ValueError as exc:
                    out["inverse"][f"{target:g}"] = {"error": str(exc)}
    base = [r for r in grid if (r["mu_s"], r["mu_r"]) == ARTICLE_PAIR and r["ended_by"] == "rest"]
    base_phi = {r["seed"]: r["phi_ridge_deg"] for r in base}
    spread = max(base_phi.values()) - min(base_phi.values()) if len(base_phi) > 1 else None
    for name, variants in CHECKS.items():
        check = {"reference": base_phi.get(CHECK_SEED), "seed_spread_deg": spread, "variants": {}}
        for variant in variants:
            r = rows.get(run_key(*ARTICLE_PAIR, CHECK_SEED, variant, step=GRID_STEP))
            if r is None:
                continue
            entry = {"phi_ridge_deg": r["phi_ridge_deg"], "ended_by": r["ended_by"]}
            if check["reference"] is not None and math.isfinite(r["phi_ridge_deg"]):
                entry["delta_deg"] = r["phi_ridge_deg"] - check["reference"]
                if name == "stiffness":
                    tol = max(STIFFNESS_TOLERANCE_DEG, spread or 0.0)
                    entry["tolerance_deg"], entry["passes"] = tol, abs(entry["delta_deg"]) <= tol
            check["variants"][variant] = entry
        out["checks"][name] = check
    out["checks"]["time_step"] = time_step_check(rows)
    out["extension_due"] = extension_due(rows)
    return out


def extension_due(rows: dict) -> dict:
    """The rule for the heaps beyond the grid (module docstring): the grid's largest pair-mean φ [deg] over its
    finished heaps, and ``due`` — True when every grid heap has finished and that largest φ is below 45°, False
    when it is not below, None while the grid is running."""
    import numpy as np
    keys = {pair: [run_key(*pair, seed, step=GRID_STEP) for seed in SEEDS] for pair in GRID}
    means = {}
    for pair, ks in keys.items():
        phis = [rows[k]["phi_ridge_deg"] for k in ks if k in rows and rows[k]["status"] == "ok"
                and rows[k]["ended_by"] in FIT_ENDINGS and math.isfinite(rows[k]["phi_ridge_deg"])]
        if phis:
            means[pair] = float(np.mean(phis))
    complete = all(k in rows and rows[k].get("ended_by") is not None for ks in keys.values() for k in ks)
    top = max(means, key=means.get) if means else None
    largest = means[top] if top else None
    due = None if not complete else bool(largest is not None and largest < EXTENSION_BELOW_DEG)
    return {"largest_pair_mean_deg": largest, "at": list(top) if top else None, "threshold_deg": EXTENSION_BELOW_DEG,
            "grid_complete": complete, "due": due}


def time_step_check(rows: dict) -> dict:
    """The time-step check (module docstring) from the rows by key: Δφ per heap of the ratio line, the mean
    and its Student interval, and ``passes`` (None until every one of the heaps has finished)."""
    import numpy as np
    from scipy.stats import t as student_t

    c = TIME_STEP_CHECK
    pairs = {}
    for i in c["pairs"]:
        mu_s, mu_r = GRID[i]
        for seed in c["seeds"]:
            base = rows.get(run_key(mu_s, mu_r, seed))
            coarse = rows.get(run_key(mu_s, mu_r, seed, step=c["variant"]))
            entry = {"phi_ridge_deg": base["phi_ridge_deg"] if base else None,
                     "phi_ridge_coarse_deg": coarse["phi_ridge_deg"] if coarse else None,
                     "ended_by": base["ended_by"] if base else None,
                     "ended_by_coarse": coarse["ended_by"] if coarse else None}
            if base and coarse:
                entry["delta_deg"] = coarse["phi_ridge_deg"] - base["phi_ridge_deg"]
            pairs[run_key(mu_s, mu_r, seed)] = entry
    out = {"variant": c["variant"], "time_step_fraction": STEP_FRACTIONS[c["variant"]],
           "margin_deg": TIME_STEP_MARGIN_DEG, "confidence": TIME_STEP_CONFIDENCE, "heaps": pairs,
           "mean_delta_deg": None, "interval_deg": None, "passes": None}
    complete = all(e["ended_by"] is not None and e["ended_by_coarse"] is not None for e in pairs.values())
    if not complete:
        return out
    if not all(e["ended_by"] == "rest" and e["ended_by_coarse"] == "rest" for e in pairs.values()):
        out["passes"] = False
        return out
    d = np.array([e["delta_deg"] for e in pairs.values()], dtype=float)
    half = float(student_t.ppf(0.5 + TIME_STEP_CONFIDENCE / 2, d.size - 1) * d.std(ddof=1) / math.sqrt(d.size))
    mean = float(d.mean())
    out.update(mean_delta_deg=mean, interval_deg=[mean - half, mean + half],
               passes=bool(-TIME_STEP_MARGIN_DEG <= mean - half and mean + half <= TIME_STEP_MARGIN_DEG))
    return out


# ---------------------------------------------------------------------------------------------------------------
# the study
# ---------------------------------------------------------------------------------------------------------------

def interior_ridge_angles(rows: dict, work) -> dict:
    """A diagnostic, reported beside the fit and not used by it: by heap key, φ [deg] of the ridge fit over the
    grains that touch neither the front nor the back wall of the container (|y| + r below half its thickness),
    and how many of the grains on the plate touch one: whether the walls (μ_s,w = 1.5 μ_s, μ_r,w = 2 μ_r), which
    can hold grains above the flank, move the measured φ."""
    import numpy as np
    from dem.scenes.heap import heap_repose_angle, on_plate

    out = {}
    for key, row in rows.items():
        final = Path(work) / key / "heap_final.csv"
        result = Path(work) / key / "result.json"
        if row.get("status") != "ok" or row.get("ended_by") != "rest" or not (final.exists() and result.exists()):
            continue
        geometry = json.loads(result.read_text()).get("geometry", {})
        if "half_thickness" not in geometry:
            continue
        x, r = read_final(final)
        half_t, half_w = geometry["half_thickness"], geometry["half_width"]
        touching = np.abs(x[:, 1]) + r >= half_t * (1.0 - 1e-6) - 0.01 * r
        plate = on_plate(x, r, half_w, geometry.get("plate_top", 0.0))
        angles = heap_repose_angle(x[~touching], r[~touching], half_width=half_w)
        out[key] = {"phi_ridge_interior_deg": float(angles["phi_ridge_deg"]),
                    "n_on_plate_touching_walls": int((touching & plate).sum()), "n_on_plate": int(plate.sum())}
    return out


def write_results(rows: dict, path: Path, work=DEFAULT_WORK) -> dict:
    """Rewrite the results file from the rows (plan, rows, fit, checks, provenance of the writing; the
    diagnostic :func:`interior_ridge_angles` from the run folders under ``work``)."""
    from dem.provenance import provenance
    from dem.scenes.runner import write_json_atomic

    import subprocess

    pilot = rows.get(run_key(*ARTICLE_PAIR, 1))
    try:  # which tracked files were modified: a run's git_dirty may come from this results file alone
        status = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=ROOT,
                                capture_output=True, text=True, timeout=30).stdout
        dirty_paths = [line[3:] for line in status.splitlines() if line.strip()]
    except (OSError, subprocess.SubprocessError):
        dirty_paths = None
    tests = heap_test(rows, work)
    data = {"study": "material_map", "grid": [list(p) for p in GRID], "extension": [list(p) for p in EXTENSION],
            "seeds": list(SEEDS), "ratio": RATIO,
            "grid_step": GRID_STEP, "grid_time_step_fraction": STEP_FRACTIONS[GRID_STEP],
            "fit_form": "phi = sqrt(A mu_s min(mu_r, mu_r_star)) [deg] (Eq. 4-5 made continuous)",
            "phi_measure": "dem.measurements.ridge_repose_angles on heap_final.csv (20 segments across the plate)",
            "pilot_wall_seconds": pilot["wall_seconds"] if pilot else None,
            "written_by": {**provenance(), "dirty_paths": dirty_paths}, "runs": dict(sorted(rows.items())),
            "heap_test": tests, **analyse(rows, tests), "interior_ridge": interior_ridge_angles(rows, work)}
    write_json_atomic(path, data)
    return data


def per_heap_seconds(rows: dict) -> tuple[float, str]:
    """Wall seconds of one production heap (7,640 grains, k_n = 1e6) at t_c/50: the mean of the finished grid
    runs (a run at another step counted at its cost times its steps per t_c/50 step), or the default guess."""
    done = [r["wall_seconds"] * STEP_FRACTIONS[GRID_STEP] / STEP_FRACTIONS[""] for r in rows.values()
            if r["key"] == run_key(r["mu_s"], r["mu_r"], r["seed"], step=GRID_STEP) and r.get("wall_seconds")
            and r.get("n_grains") == 7640 and r.get("k_n") == 1e6]
    if done:
        return sum(done) / len(done), f"the mean of {len(done)} finished heap(s)"
    return DEFAULT_WALL_SECONDS, "a guess (no heap finished yet)"


def load_rows(path: Path) -> dict:
    return json.loads(Path(path).read_text()).get("runs", {}) if Path(path).exists() else {}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--pairs", default="all",
                        help=f"comma-separated indices into the map's pairs (grid 0-{len(GRID) - 1}, extension "
                             f"{len(GRID)}-{len(MAP_PAIRS) - 1}), 'all' (the grid), 'extension' or 'none'")
    parser.add_argument("--seeds", default=",".join(map(str, SEEDS)))
    parser.add_argument("--checks", default="", help=f"comma-separated, from {', '.join(CHECK_NAMES)}")
    parser.add_argument("--only", default="", help="comma-separated run keys: of the runs selected, only these, "
                                                   "in this order")
    parser.add_argument("--work", default=str(DEFAULT_WORK))
    parser.add_argument("--out", default=str(OUT))
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--threads", type=int, default=1, help="numba threads per run")
    parser.add_argument("--plan", action="store_true", help="print the runs and their estimated cost, run nothing")
    parser.add_argument("--fit-only", action="store_true", help="refit from the stored rows, run nothing")
    args = parser.parse_args(argv)
    try:
        named = {"all": list(range(len(GRID))), "none": [], "extension": list(range(len(GRID), len(MAP_PAIRS)))}
        pairs = named[args.pairs] if args.pairs in named else [int(p) for p in args.pairs.split(",")]
        seeds = [int(s) for s in args.seeds.split(",")]
    except ValueError:
        parser.error("--pairs and --seeds take comma-separated integers")
    if any(not 0 <= p < len(MAP_PAIRS) for p in pairs):
        parser.error(f"--pairs: indices run from 0 to {len(MAP_PAIRS) - 1}")
    checks = [c for c in args.checks.split(",") if c]
    for c in checks:
        if c not in CHECK_NAMES:
            parser.error(f"--checks: unknown check {c!r}; allowed: {', '.join(CHECK_NAMES)}")
    if args.workers < 1:
        parser.error("--workers must be >= 1")
    out = Path(args.out)
    rows = load_rows(out)
    runs = plan_runs(pairs, seeds, checks)
    if args.only:
        known = {run["key"]: run for run in runs}
        missing = [k for k in args.only.split(",") if k not in known]
        if missing:
            parser.error(f"--only: not among the selected runs: {', '.join(missing)}")
        runs = [known[k] for k in args.only.split(",")]
    if args.fit_only:
        write_results(rows, out, args.work)
        print(f"refitted {len(rows)} stored run(s) into {out}")
        return 0
    if args.plan:
        per_heap, source = per_heap_seconds(rows)
        total = 0.0
        print(f"{'run':44s} {'grains':>7s} {'k_n':>8s} {'T/D':>5s} {'est. s':>8s}  state")
        for run in runs:
            p = params_for(run)
            folder = Path(args.work) / run["key"]
            state = ("finished" if (folder / "result.json").exists() else
                     "interrupted" if (folder / "checkpoint.npz").exists() else "to run")
            cost = 0.0 if state == "finished" else estimated_wall_seconds(run, per_heap)
            total += cost
            print(f"{run['key']:44s} {p.n_grains:7d} {p.k_n:8.0e} {p.thickness_in_D:5g} {cost:8.0f}  {state}")
        print(f"{len(runs)} run(s); to run: about {total / 3600:.1f} core-hours ({total / 3600 / args.workers:.1f} h "
              f"on {args.workers} worker(s)), one heap taken as {per_heap:.0f} s ({source})")
        return 0
    tic = time.perf_counter()
    by_key = {run["key"]: run for run in runs}

    def finished(run, result):
        rows[run["key"]] = row_of(run, result, args.work)
        write_results(rows, out, args.work)
        r = rows[run["key"]]
        print(f"{run['key']}: phi = {r['phi_ridge_deg']:.2f} deg (ten segments {r['phi_ten_segment_deg']:.2f}), "
              f"{r['ended_by']}, {r['n_left']} grains left, {r['wall_seconds']:.0f} s", flush=True)

    if args.workers == 1:
        for run in runs:
            finished(run, run_one(run, args.work, args.threads))
    else:
        with cf.ProcessPoolExecutor(max_workers=args.workers) as pool:
            futures = {pool.submit(run_one, run, args.work, args.threads): run["key"] for run in runs}
            for future in cf.as_completed(futures):
                finished(by_key[futures[future]], future.result())
    print(f"done in {time.perf_counter() - tic:.0f} s; results in {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
