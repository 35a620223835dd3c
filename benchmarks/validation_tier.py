"""The validation tier: reduced-cost versions of the published checks, and a check of the shipped release.

Each check compares the current engine (or the shipped data) with a number from outside the code: the article's
Table 4, Eq. 3 and Fig. 15, or the README's own statement. ``tests/validation/`` asserts the same checks
(``python -m pytest -m validation -n 2 --dist loadgroup``, run by ``.ci/run``); this script runs them outside
pytest and commits their numbers to ``benchmarks/results/validation_tier.json``, which the book's verification
chapter prints. Both take every number they compare against from here, and this module from
``benchmarks/reference`` and the README.

Checks (name: what, expected value and its source, tolerance):

* ``release_verify``: ``python -m database verify`` on ``database/store`` and on
  ``benchmarks/results/fidelity_store``; 0 problems.
* ``readme_calibration``: the interval calibration factors the README states ("by 1.21 for E_m and 3.55 for
  E_K on v0", on the logit of each fraction) recomputed with ``designkit.surrogate.calibration_factor`` on the shipped release; within 0.01.
* ``flow_front_theta20``, ``flow_front_theta35``: v_f and h_f of the undisturbed run (``quick`` preset, the
  design database's, seed 1) against Table 4 at θ = 20° and 35° (θ/φ = 0.67 and 1.17); within
  :data:`TABLE4_TOLERANCE` relative. The θ = 20° run is cut at 3 s, once its front has passed the barrier plane:
  a run is deterministic up to its end, so the cut run's v_f is the full run's. The θ = 35° run is the full
  undisturbed run the Fig. 15 cases are measured against.
* ``heap_D10mm``: angle of repose of the D = 10 mm heap (Table 1: 10,640 grains, μ_s = 0.4, μ_r = 0.02) against
  Eq. 3 (19.3°, the Zhou et al. 2002 correlation; ``reference/heap_zhou2002.csv``); within
  :data:`HEAP_TOLERANCE_DEG`. Read from the committed record of ``python benchmarks/heap_validation.py --cases
  D10mm`` (``results/heap_validation.json``, about 15 minutes on one core), not run here: a cheaper heap does not
  stand in for it (the finding below).
* ``fig15_R``, ``fig15_I``: the clogging mechanism at θ/φ = 1.17 (θ = 35°, φ = 30°) for S/r = 4 (article: R)
  and S/r = 10 (article: I), ``quick`` preset, seed 1. The letter of one seed is a realization of a chaotic
  flow (R and P alternate between seeds at S/r = 4, B and I at S/r = 10: book, fidelity chapter), so the check is
  the article's description of each case as measured by the rule's own thresholds, :data:`FIG15_PROPERTIES`:
  R, "rapid" clogging of the outlet that keeps the material, is at least half the layers clogged within the rule's
  rapid time (135 scaled units) with E_m >= 0.5; I, "little material behind the wings", is E_m below the rule's
  low retention (0.2). The letter itself and whether it is the article's are recorded beside the verdict.

Finding (run here, not a pass/fail check): ``heap_reduced``, the same heap with 2,000 grains (seeds 1-3) and
5,000 grains (seed 1) at the same stiffness (:data:`HEAP_REDUCED`). The full reservoir's own realizations differ
(18.3° at an earlier engine commit, 16.6° at physics 3) by more than the reduced heaps' scatter between seeds, so
these runs cannot show that a smaller reservoir reads the same φ: the check stays the full heap.

The scene runs go to ``--work/<run>/`` (default ``runs/validation_tier``); a finished run found there with the
same settings is read, not run again, and a run cut short resumes from its checkpoint, so the script picks up
where it stopped (a new ``--work`` folder runs everything again). Cost: about 25 minutes on 2 cores shared with
other work
(``cost_seconds`` of each check and finding in the JSON: the stepping time of its scene runs).

    python benchmarks/validation_tier.py [--checks all] [--workers 2] [--work runs/validation_tier]
"""
from __future__ import annotations

import argparse
import concurrent.futures as cf
import csv
import json
import math
import re
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
OUT = HERE / "results" / "validation_tier.json"
REFERENCE = HERE / "reference"
README = ROOT / "README.md"
STORES = {"database/store": ROOT / "database" / "store",
          "benchmarks/results/fidelity_store": HERE / "results" / "fidelity_store"}

#: Relative tolerance of v_f and h_f against Table 4. The project stated none before; 20 % is the spread that
#: measuring the same front differently gives here (a barrier run's v_f moves by up to 18 % with the observation
#: at which the first contact is seen, book chapter "Speed versus accuracy"; seeds at one slope differ by up to
#: 10 %), and the article itself warns that "different methods for measuring v_f and h_f can give substantially
#: different results". A front outside it differs from the article's, not from its own measurement.
TABLE4_TOLERANCE = 0.20
#: Tolerance of the angle of repose against Eq. 3 [deg]: the 3° the project asks (book, validation chapter).
HEAP_TOLERANCE_DEG = 3.0
#: the committed record of the heap benchmark (benchmarks/heap_validation.py) and the case the tier checks
HEAP_RECORD = HERE / "results" / "heap_validation.json"
HEAP_CASE = "D10mm"
HEAP_D = 0.010
#: the reduced heaps of the finding: grains (Table 1: 10,640; the heap left on the 20 D plate holds about 520) and
#: their seeds
HEAP_REDUCED = {2000: (1, 2, 3), 5000: (1,)}
HEAP_STIFFNESS_NUMBER = 7.8e3
#: the Fig. 15 slope and the material of release v0
FIG15_THETA = 35.0
PHI = 30.0
FIG15_CASES = {"fig15_R": 4.0, "fig15_I": 10.0}
#: what each article letter is checked by (classify_mechanism's defaults: significant_fraction, rapid_time,
#: low_retention)
FIG15_PROPERTIES = {
    "R": {"min_clogged_fraction": 0.5, "max_tau_last": 135.0, "min_E_m": 0.5},
    "I": {"max_E_m": 0.2},
}
FLOW_FRONT_THETAS = {"flow_front_theta20": 20.0, "flow_front_theta35": 35.0}
#: the θ = 20° front passes the barrier plane after about 1.3 s; the run stops at this simulated time [s]
FLOW_FRONT_CUT = 3.0
FIDELITY = "quick"
SEED = 1
#: the README's calibration factors must hold to this (absolute)
README_FACTOR_TOLERANCE = 0.01

CHECKS = ("release_verify", "readme_calibration", *FLOW_FRONT_THETAS, "heap_D10mm", *FIG15_CASES)
#: measurements recorded beside the checks, without a verdict
FINDINGS = ("heap_reduced",)
#: checks that share the θ = 35° undisturbed run: run in one worker, after it
THETA35_CHAIN = ("flow_front_theta35", "fig15_R", "fig15_I")


# ---------------------------------------------------------------------------------------------------
# reference numbers
# ---------------------------------------------------------------------------------------------------

def reference_rows(name: str) -> list[dict]:
    """Rows of a table of benchmarks/reference (lines starting with '#' skipped)."""
    with open(REFERENCE / name, encoding="utf-8") as handle:
        return list(csv.DictReader(line for line in handle if not line.startswith("#")))


def table4(theta: float) -> dict:
    """The article's Table 4 row at slope θ [deg]: v_f [m/s], h_f [m], Fr [-]."""
    for row in reference_rows("flow_front_table4.csv"):
        if math.isclose(float(row["theta_deg"]), theta):
            return {"v_f": float(row["v_f_m_s"]), "h_f": float(row["h_f_m"]), "Fr": float(row["Fr"])}
    raise KeyError(f"Table 4 has no row at theta = {theta}")


def eq3_heap(D: float) -> dict:
    """The Eq. 3 row of reference/heap_zhou2002.csv at grain diameter D [m]."""
    for row in reference_rows("heap_zhou2002.csv"):
        if math.isclose(float(row["D_m"]), D):
            return {k: float(v) for k, v in row.items()}
    raise KeyError(f"heap_zhou2002.csv has no row at D = {D}")


def fig15_mechanism(s_over_r: float) -> str:
    """The article's mechanism at θ/φ = 1.17 and this S/r (reference/slit_dam_article_findings.csv)."""
    for row in reference_rows("slit_dam_article_findings.csv"):
        if math.isclose(float(row["theta_over_phi"]), 1.17) and math.isclose(float(row["s_over_r"]), s_over_r):
            return row["mechanism"]
    raise KeyError(f"Fig. 15 has no case at S/r = {s_over_r}")


def readme_factors(text: str | None = None) -> dict:
    """The calibration factors and release the README states: ``{"E_m": 1.21, "E_K": 3.55, "release": "v0"}``."""
    text = README.read_text(encoding="utf-8") if text is None else text
    flat = " ".join(text.split())
    found = re.search(r"by ([0-9.]+) for E_m and ([0-9.]+) for E_K on ([\w.-]+)\)", flat)
    if found is None:
        raise ValueError("README.md no longer states the calibration factors as 'by X for E_m and Y for E_K on R)'")
    return {"E_m": float(found.group(1)), "E_K": float(found.group(2)), "release": found.group(3)}


# ---------------------------------------------------------------------------------------------------
# the checks
# ---------------------------------------------------------------------------------------------------

def verify_store(root: Path) -> dict:
    """``python -m database verify --root root``: its exit status, summary line and problem count."""
    proc = subprocess.run([sys.executable, "-m", "database", "verify", "--root", str(root)], cwd=ROOT,
                          capture_output=True, text=True, timeout=600)
    head = proc.stdout.strip().splitlines()[0] if proc.stdout.strip() else proc.stderr.strip()
    found = re.search(r"(\d+) problems", head)
    return {"returncode": proc.returncode, "summary": head, "problems": int(found.group(1)) if found else None,
            "output": proc.stdout + proc.stderr}


def check_release_verify() -> dict:
    stores = {name: verify_store(root) for name, root in STORES.items()}
    passed = all(s["returncode"] == 0 and s["problems"] == 0 for s in stores.values())
    return {"expected": "0 problems in each store", "source": "the store's own integrity rule",
            "measured": {name: s["summary"] for name, s in stores.items()}, "passed": passed}


def recompute_calibration(release: str) -> dict:
    """The interval calibration factors of E_m and E_K on ``release`` of the shipped store, computed afresh by
    designkit's public functions (no cache)."""
    import database
    from designkit.data import training_table
    from designkit.surrogate import EFFICIENCY_LINK, calibration_factor

    table = training_table(release, root=database.DEFAULT_ROOT)
    # in the space the answers' intervals are built in (the logit of the fraction)
    return {target: calibration_factor(table, target, link=EFFICIENCY_LINK) for target in ("E_m", "E_K")}


def check_readme_calibration() -> dict:
    stated = readme_factors()
    measured = recompute_calibration(stated["release"])
    passed = all(abs(measured[t] - stated[t]) <= README_FACTOR_TOLERANCE for t in ("E_m", "E_K"))
    return {"expected": stated, "source": "README.md, first section", "measured": measured,
            "tolerance": README_FACTOR_TOLERANCE, "passed": passed}


def _reuse(out: Path, settings: dict) -> dict | None:
    """A finished scene result in ``out`` made with these settings, or None."""
    from dem.scenes.runner import RESULT

    path = out / RESULT
    if not path.exists():
        return None
    previous = json.loads(path.read_text())
    if previous.get("settings") != settings or previous.get("status") != "ok" or previous.get("ended_by") not in (
            "rest", "drained", "settled", "max_time"):
        return None
    return previous


def _reuse_or_run(run, params, work: Path, **kwargs) -> dict:
    """The finished result in ``work`` made with ``params`` (:func:`_reuse`), else ``run(params, work, ...)``
    on one thread, resuming from a checkpoint found there; ``kwargs`` go to ``run``."""
    from dem.scenes.parameters import jsonable_settings
    from dem.scenes.runner import CHECKPOINT

    out = Path(work)
    found = _reuse(out, jsonable_settings(params))
    if found is not None:
        return found
    out.mkdir(parents=True, exist_ok=True)
    return run(params, out, threads=1, resume=(out / CHECKPOINT).exists(), **kwargs)


def undisturbed_run(theta: float, work: Path, max_time: float | None = None) -> dict:
    """The undisturbed slit-dam run at slope θ [deg] (``quick``, seed 1), cut at ``max_time`` [s] if given."""
    from dem.scenes.slit_dam import SlitDamParameters, run_slit_dam

    params = SlitDamParameters(theta=theta, phi=PHI, seed=SEED, fidelity=FIDELITY, no_barrier=True,
                               max_time=max_time)
    return _reuse_or_run(run_slit_dam, params, work)


def flow_front_numbers(result: dict, theta: float) -> dict:
    """The measured front of an undisturbed result against Table 4's row at θ."""
    ref = table4(theta)
    measured = {k: result[k] for k in ("v_f", "h_f", "Fr")}
    rel = {k: (measured[k] - ref[k]) / ref[k] for k in ("v_f", "h_f")}
    return {"expected": ref, "source": "Marchelli et al. 2020, Table 4", "measured": measured,
            "relative_error": rel, "tolerance": TABLE4_TOLERANCE, "t_front": result["t0"],
            "ended_by": result["ended_by"],
            "passed": all(abs(rel[k]) <= TABLE4_TOLERANCE for k in rel)}


def check_flow_front(name: str, work: Path, undisturbed: dict | None = None) -> dict:
    theta = FLOW_FRONT_THETAS[name]
    if undisturbed is None:
        cut = None if theta == FIG15_THETA else FLOW_FRONT_CUT
        undisturbed = undisturbed_run(theta, Path(work) / f"undisturbed_theta{theta:g}", max_time=cut)
    out = flow_front_numbers(undisturbed, theta)
    out["wall_seconds_run"] = undisturbed.get("wall_seconds")
    return out


def fig15_run(s_over_r: float, work: Path, undisturbed: dict) -> dict:
    """The barrier run at θ = 35°, S/r (``quick``, seed 1) against its undisturbed result."""
    from dem.scenes.slit_dam import SlitDamParameters, run_slit_dam

    params = SlitDamParameters(theta=FIG15_THETA, phi=PHI, s_over_r=s_over_r, seed=SEED, fidelity=FIDELITY)
    return _reuse_or_run(run_slit_dam, params, work, undisturbed=undisturbed)


def fig15_numbers(result: dict, s_over_r: float) -> dict:
    expected = fig15_mechanism(s_over_r)
    features = result.get("mechanism_features") or {}
    return {"expected": expected, "source": "Marchelli et al. 2020, Fig. 15 (theta/phi = 1.17)",
            "measured": {"mechanism": result.get("mechanism"), "E_m": result.get("E_m"), "E_K": result.get("E_K"),
                         "clogged_fraction": features.get("clogged_fraction"),
                         "tau_last": features.get("tau_last"), "ended_by": result.get("ended_by"),
                         "t_end": result.get("t_end")},
            "wall_seconds_run": result.get("wall_seconds"), "criteria": FIG15_PROPERTIES[expected],
            "letter_agrees": result.get("mechanism") == expected,
            "passed": fig15_properties_hold(expected, result.get("E_m"), features.get("clogged_fraction"),
                                            features.get("tau_last"))}


def fig15_properties_hold(letter: str, E_m, clogged_fraction, tau_last) -> bool:
    """Whether a run shows the article's description of mechanism ``letter`` (:data:`FIG15_PROPERTIES`).

    NaN or missing measurements fail every bound they enter.
    """
    crit = FIG15_PROPERTIES[letter]

    def finite(x):
        return x is not None and math.isfinite(x)

    if letter == "R":
        return (finite(clogged_fraction) and clogged_fraction >= crit["min_clogged_fraction"]
                and finite(tau_last) and tau_last <= crit["max_tau_last"] and finite(E_m) and E_m >= crit["min_E_m"])
    return finite(E_m) and E_m < crit["max_E_m"]


def heap_record(case: str = HEAP_CASE) -> dict:
    """One case of the committed heap benchmark record (``results/heap_validation.json``)."""
    return json.loads(HEAP_RECORD.read_text())["cases"][case]


def check_heap_record(case: str = HEAP_CASE) -> dict:
    """The committed full-size heap against Eq. 3."""
    rec = heap_record(case)
    expected = eq3_heap(rec["D"])["phi_eq3_deg"]
    phi = rec["phi_deg"]
    return {"expected": {"phi_deg": expected}, "source": "Marchelli et al. 2020, Eq. 3 (Zhou et al. 2002)",
            "measured": {"phi_deg": phi, "phi_left_deg": rec["phi_left_deg"], "phi_right_deg": rec["phi_right_deg"],
                         "ended_by": rec["ended_by"], "n_grains": rec["n_grains"], "k_n": rec["k_n"],
                         "physics_version": rec["physics_version"], "git_commit": rec["git_commit"]},
            "record": f"benchmarks/results/heap_validation.json, case {case} "
                      f"(python benchmarks/heap_validation.py --cases {case})",
            "tolerance": HEAP_TOLERANCE_DEG, "wall_seconds_run": rec["wall_seconds"],
            "passed": rec["ended_by"] == "rest" and abs(phi - expected) <= HEAP_TOLERANCE_DEG}


def reduced_heap_run(n_grains: int, seed: int, work: Path) -> dict:
    """The D = 10 mm heap with ``n_grains`` grains (Table 1 friction, the benchmark's stiffness)."""
    try:
        from benchmarks.heap_validation import stiffness_for
    except ModuleNotFoundError:  # run as a script: benchmarks/ itself is on the path, not the repository
        from heap_validation import stiffness_for
    from dem.scenes.heap import HeapParameters, run_heap

    params = HeapParameters(D=HEAP_D, k_n=stiffness_for(HEAP_D, HEAP_STIFFNESS_NUMBER), n_grains=n_grains, seed=seed)
    return _reuse_or_run(run_heap, params, work)


def heap_reduced_finding(work: Path) -> dict:
    """φ of the reduced heaps of :data:`HEAP_REDUCED`, beside the full heap's and Eq. 3's."""
    import numpy as np

    sizes, cost = {}, 0.0
    for n_grains, seeds in HEAP_REDUCED.items():
        runs = [reduced_heap_run(n_grains, seed, Path(work) / f"heap_reduced_{n_grains}_s{seed}") for seed in seeds]
        phi = [r["phi_deg"] for r in runs]
        sizes[str(n_grains)] = {"seeds": list(seeds), "phi_deg": phi, "phi_mean_deg": float(np.mean(phi)),
                                "phi_sd_deg": float(np.std(phi, ddof=1)) if len(phi) > 1 else None,
                                "ended_by": [r["ended_by"] for r in runs], "n_on_plate": [r["n_left"] for r in runs]}
        cost += sum(r["wall_seconds"] for r in runs)
    return {"expected": {"phi_deg": eq3_heap(HEAP_D)["phi_eq3_deg"], "full_heap_phi_deg": heap_record()["phi_deg"]},
            "source": "a finding: reduced heaps against the full one (heap_validation.json) and Eq. 3",
            "measured": sizes, "wall_seconds_run": cost, "passed": None}


def run_check(name: str, work: Path) -> dict:
    """Run one check, or for ``theta35`` the undisturbed run and the three checks on it; returns the rows by
    check name, each with ``wall_seconds``, the wall time of its own part (the undisturbed run is the θ = 35°
    front's)."""
    work = Path(work)
    rows = {}

    def timed(check, function, *args):
        tic = time.perf_counter()
        rows[check] = function(*args)
        rows[check]["wall_seconds"] = time.perf_counter() - tic
        # what the check costs: its scene run's stepping time (kept when the run is reused), else this call's
        rows[check]["cost_seconds"] = rows[check].get("wall_seconds_run") or rows[check]["wall_seconds"]
        return rows[check]

    if name == "release_verify":
        timed(name, check_release_verify)
    elif name == "readme_calibration":
        timed(name, check_readme_calibration)
    elif name == "flow_front_theta20":
        timed(name, check_flow_front, name, work)
    elif name == "heap_D10mm":
        timed(name, check_heap_record)
    elif name == "heap_reduced":
        timed(name, heap_reduced_finding, work)
    elif name == "theta35":
        tic = time.perf_counter()
        undisturbed = undisturbed_run(FIG15_THETA, work / "undisturbed_theta35")
        timed("flow_front_theta35", check_flow_front, "flow_front_theta35", work, undisturbed)
        rows["flow_front_theta35"]["wall_seconds"] = time.perf_counter() - tic
        for case, s_over_r in FIG15_CASES.items():
            timed(case, lambda s=s_over_r, c=case: fig15_numbers(fig15_run(s, work / c, undisturbed), s))
    else:
        raise ValueError(f"unknown check {name!r}")
    return rows


def _jobs(names) -> list[str]:
    """The units of work: the θ = 35° chain is one (its checks share the undisturbed run)."""
    jobs = [n for n in names if n not in THETA35_CHAIN]
    if any(n in THETA35_CHAIN for n in names):
        jobs.insert(0, "theta35")
    return jobs


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--checks", default="all", help=f"comma-separated, from {', '.join(CHECKS + FINDINGS)}")
    parser.add_argument("--work", default=str(ROOT / "runs" / "validation_tier"),
                        help="folder of the scene runs, reused when there (a new folder runs them all again)")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args(argv)
    names = list(CHECKS + FINDINGS) if args.checks == "all" else args.checks.split(",")
    for name in names:
        if name not in CHECKS + FINDINGS:
            parser.error(f"--checks: unknown check {name!r}; allowed: {', '.join(CHECKS + FINDINGS)}")
    from dem import PHYSICS_VERSION, __version__
    from dem.provenance import git_state, host_name, utc_now

    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    summary = json.loads(OUT.read_text()) if OUT.exists() else {}
    summary.setdefault("checks", {})
    summary.setdefault("findings", {})
    commit, dirty = git_state(ROOT)

    def store(rows):
        for name, row in rows.items():
            row.update(physics_version=PHYSICS_VERSION, engine_version=__version__, git_commit=commit,
                       git_dirty=dirty, host=host_name(), end_utc=utc_now())
            summary["findings" if name in FINDINGS else "checks"][name] = row
        # in the order of CHECKS and FINDINGS, whatever order the runs finished in
        for key, order in (("checks", CHECKS), ("findings", FINDINGS)):
            summary[key] = {k: summary[key][k] for k in order if k in summary[key]}
        summary.update(physics_version=PHYSICS_VERSION, updated_utc=utc_now(),
                       tolerances={"table4_relative": TABLE4_TOLERANCE, "heap_deg": HEAP_TOLERANCE_DEG,
                                   "readme_factor": README_FACTOR_TOLERANCE},
                       settings={"fidelity": FIDELITY, "seed": SEED, "phi": PHI, "heap_case": HEAP_CASE,
                                 "heap_reduced": {str(n): list(seeds) for n, seeds in HEAP_REDUCED.items()},
                                 "heap_stiffness_number": HEAP_STIFFNESS_NUMBER, "flow_front_cut_s": FLOW_FRONT_CUT})
        OUT.write_text(json.dumps(summary, indent=1, allow_nan=True) + "\n")

    tic = time.perf_counter()
    failed = []
    with cf.ProcessPoolExecutor(max_workers=max(1, args.workers)) as pool:
        futures = {pool.submit(run_check, job, work): job for job in _jobs(names)}
        for future in cf.as_completed(futures):
            job = futures[future]
            try:
                rows = future.result()
            except Exception as exc:  # one broken check must not lose the others' results
                failed.append(job)
                print(f"{job}: error {exc!r}", flush=True)
                continue
            store(rows)
            for name, row in rows.items():
                verdict = "recorded" if row["passed"] is None else ("pass" if row["passed"] else "FAIL")
                print(f"{name}: {verdict}; expected {row['expected']}, measured {row['measured']} "
                      f"({row['cost_seconds']:.0f} s)", flush=True)
    print(f"done in {time.perf_counter() - tic:.0f} s; summary in {OUT}"
          + (f"; not run: {', '.join(failed)}" if failed else ""))
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
