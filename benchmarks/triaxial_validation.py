"""Triaxial test (SPEC §2b): ψ_peak and ψ_res for three (μ_s, μ_r) pairs, and the strain-rate check.

The article's Fig. 7 shows three tests at μ_r = 0.08 with μ_s varied; its Fig. 8 contours (ψ against μ_s and
μ_r) are lost from the text, which states only that ψ grows with μ_s and that μ_r has a limited influence.
The cases here are the same three kinds of test: μ_r = 0.08 with μ_s = 0.2, 0.5, 0.8 at the default inertial
number I = 5e-4, and the middle pair again at I = 1e-3 and 2.5e-4 (half and double the default strain rate)
to show that ψ no longer depends on the rate. ``mu_r0`` (μ_s = 0.5, μ_r = 0) is there to measure the
influence of rolling resistance and is run only when asked for.

Each case runs ``dem.scenes.triaxial`` (8,000 grains, the "paper" preset) into ``--work/<case>/`` and is
skipped when its ``result.json`` exists, so the script resumes after an interruption (a case cut off midway
starts again); the summary goes to ``benchmarks/results/triaxial_validation.json`` and each stress-strain
record to ``benchmarks/results/triaxial_<case>.csv`` for the book.

    python benchmarks/triaxial_validation.py [--cases default] [--workers 1]
"""
from __future__ import annotations

import argparse
import concurrent.futures as cf
import json
import shutil
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
OUT = HERE / "results" / "triaxial_validation.json"

# case name -> TriaxialParameters overrides
CASES = {
    "mu_s0.2": {"mu_s": 0.2, "mu_r": 0.08},
    "mu_s0.5": {"mu_s": 0.5, "mu_r": 0.08},
    "mu_s0.8": {"mu_s": 0.8, "mu_r": 0.08},
    "mu_s0.5_I1e-3": {"mu_s": 0.5, "mu_r": 0.08, "inertial_number": 1e-3},
    "mu_s0.5_I2.5e-4": {"mu_s": 0.5, "mu_r": 0.08, "inertial_number": 2.5e-4},
    "mu_r0": {"mu_s": 0.5, "mu_r": 0.0},
}
DEFAULT = ["mu_s0.2", "mu_s0.5", "mu_s0.8", "mu_s0.5_I1e-3", "mu_s0.5_I2.5e-4"]


def run_case(name: str, work: str) -> dict:
    from dem.scenes.triaxial import TriaxialParameters, run_triaxial

    out = Path(work) / name
    done = out / "result.json"
    if done.exists():
        return json.loads(done.read_text())
    return run_triaxial(TriaxialParameters(**CASES[name]), out, threads=1, progress=False)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--cases", default="default",
                        help=f"'default', 'all' or comma-separated names from {', '.join(CASES)}")
    parser.add_argument("--work", default=str(HERE.parent / "runs" / "triaxial_validation"))
    parser.add_argument("--workers", type=int, default=1)
    args = parser.parse_args(argv)
    names = {"default": DEFAULT, "all": list(CASES)}.get(args.cases) or args.cases.split(",")
    for name in names:
        if name not in CASES:
            parser.error(f"--cases: unknown case {name!r}; allowed: {', '.join(CASES)}")
    summary = json.loads(OUT.read_text()) if OUT.exists() else {"cases": {}}
    tic = time.perf_counter()
    with cf.ProcessPoolExecutor(max_workers=args.workers) as pool:
        futures = {pool.submit(run_case, n, args.work): n for n in names}
        for future in cf.as_completed(futures):
            name = futures[future]
            result = future.result()
            s = result["settings"]
            row = {"mu_s": s["mu_s"], "mu_r": s["mu_r"], "inertial_number": s["inertial_number"],
                   "inertial_number_measured": result.get("inertial_number_measured"),
                   "strain_rate": result.get("strain_rate"), "n_grains": result.get("n_grains"),
                   "status": result["status"], "ended_by": result.get("ended_by"),
                   "psi_peak_deg": result.get("psi_peak"), "psi_res_deg": result.get("psi_res"),
                   "eps_peak": result.get("eps_peak"), "p_mean": result.get("p_mean"),
                   "packing_fraction_isotropic": (result.get("isotropic") or {}).get("packing_fraction"),
                   "isotropic_ended_by": (result.get("isotropic") or {}).get("ended_by"),
                   "max_axial_strain_reached": result.get("max_axial_strain_reached"),
                   "wall_seconds": result.get("wall_seconds"), "warnings": result.get("warnings", []),
                   "error": result.get("error"), "git_commit": result.get("git_commit"),
                   "physics_version": result.get("physics_version")}
            summary["cases"][name] = row
            OUT.write_text(json.dumps(summary, indent=1) + "\n")
            record = Path(args.work) / name / "triaxial_stress_strain.csv"
            if record.exists():
                shutil.copyfile(record, HERE / "results" / f"triaxial_{name}.csv")
            print(f"{name}: psi_peak = {row['psi_peak_deg']} deg, psi_res = {row['psi_res_deg']} deg, "
                  f"I = {row['inertial_number_measured']}, {row['status']}, {row['wall_seconds']:.0f} s", flush=True)
    print(f"done in {time.perf_counter() - tic:.0f} s; summary in {OUT}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
