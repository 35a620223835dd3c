"""Heap formation (SPEC §2a): angle of repose for the article's Table 1 sizes against Eq. 3, and the
μ_s = 0 and μ_r = 0 cases.

Each case runs the Zhou reservoir (``dem.scenes.heap``, Table 1 values, 10,640 grains unless
``--n-grains``) into ``--work/<case>/`` and is skipped when its ``result.json`` exists, so the script resumes
after an interruption; the summary goes to ``benchmarks/results/heap_validation.json`` (and the final grain
positions of each heap to ``benchmarks/results/heap_<case>.csv`` for the book's picture).

Stiffness: at k_n = 1e6 N/m a 2 mm grain needs dt ≈ 1.4e-7 s, hours per heap. The article (after Zhou et al.
2001) finds φ insensitive to stiffness, so each size is run at the same dimensionless stiffness
k_n D / (m g) = ``--stiffness-number`` (default 7.8e3, i.e. k_n = 1e4 N/m at D = 10 mm, 2.5e3 at 5 mm, 400 at
2 mm); the overlap under the weight of the 40-D column then stays below 1 % of D. The value is recorded.

    python benchmarks/heap_validation.py [--cases all] [--workers 2]
"""
from __future__ import annotations

import argparse
import concurrent.futures as cf
import csv
import json
import math
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
OUT = HERE / "results" / "heap_validation.json"
G = 9.81
RHO = 2500.0

# case name -> (D [m], overrides)
CASES = {
    "D2mm": (0.002, {}),
    "D5mm": (0.005, {}),
    "D10mm": (0.010, {}),
    "D5mm_mu_s0": (0.005, {"mu_s": 0.0}),
    "D5mm_mu_r0": (0.005, {"mu_r": 0.0, "mu_r_w": 0.0}),
}


def eq3(D: float, mu_s: float, mu_s_w: float, mu_r: float, mu_r_w: float) -> float:
    """Article Eq. 3 (Zhou et al. 2002): φ = 47 μ_s^0.27 μ_s,w^0.22 μ_r^0.06 μ_r,w^0.12 D^-0.02 [deg], D in m."""
    if min(mu_s, mu_s_w, mu_r, mu_r_w) <= 0.0:
        return 0.0
    return 47.0 * mu_s**0.27 * mu_s_w**0.22 * mu_r**0.06 * mu_r_w**0.12 * D**-0.02


def stiffness_for(D: float, number: float) -> float:
    m = RHO * math.pi / 6.0 * D**3
    return number * m * G / D


def run_case(name: str, work: str, stiffness_number: float, n_grains: int | None) -> dict:
    from dem.scenes.heap import HeapParameters, run_heap
    from dem.scenes.runner import CHECKPOINT

    D, overrides = CASES[name]
    kwargs = {"D": D, "k_n": stiffness_for(D, stiffness_number), **overrides}
    if n_grains is not None:
        kwargs["n_grains"] = n_grains
    params = HeapParameters(**kwargs)
    out = Path(work) / name
    done = out / "result.json"
    if done.exists():
        return json.loads(done.read_text())
    out.mkdir(parents=True, exist_ok=True)
    resume = (out / CHECKPOINT).exists()
    return run_heap(params, out, threads=1, progress=False, resume=resume)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--cases", default="all", help=f"comma-separated, from {', '.join(CASES)}")
    parser.add_argument("--work", default=str(HERE.parent / "runs" / "heap_validation"))
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--stiffness-number", type=float, default=7.8e3)
    parser.add_argument("--n-grains", type=int, default=None)
    args = parser.parse_args(argv)
    names = list(CASES) if args.cases == "all" else args.cases.split(",")
    for name in names:
        if name not in CASES:
            parser.error(f"--cases: unknown case {name!r}; allowed: {', '.join(CASES)}")
    summary = json.loads(OUT.read_text()) if OUT.exists() else {"cases": {}}
    tic = time.perf_counter()
    with cf.ProcessPoolExecutor(max_workers=args.workers) as pool:
        futures = {pool.submit(run_case, n, args.work, args.stiffness_number, args.n_grains): n for n in names}
        for future in cf.as_completed(futures):
            name = futures[future]
            result = future.result()
            s = result["settings"]
            row = {"D": s["D"], "mu_s": s["mu_s"], "mu_s_w": s["mu_s_w"], "mu_r": s["mu_r"], "mu_r_w": s["mu_r_w"],
                   "k_n": s["k_n"], "n_grains": s["n_grains"], "status": result["status"],
                   "ended_by": result.get("ended_by"), "phi_deg": result.get("phi_deg"),
                   "phi_left_deg": result.get("phi_left_deg"), "phi_right_deg": result.get("phi_right_deg"),
                   "phi_eq3_deg": eq3(s["D"], s["mu_s"], s["mu_s_w"], s["mu_r"], s["mu_r_w"]),
                   "wall_seconds": result.get("wall_seconds"), "warnings": result.get("warnings", []),
                   "git_commit": result.get("git_commit"), "physics_version": result.get("physics_version")}
            summary["cases"][name] = row
            summary["stiffness_number"] = args.stiffness_number
            OUT.write_text(json.dumps(summary, indent=1) + "\n")
            final = Path(args.work) / name / "heap_final.csv"
            if final.exists():
                with open(final) as src, open(HERE / "results" / f"heap_{name}.csv", "w", newline="") as dst:
                    rows = csv.reader(src)
                    writer = csv.writer(dst)
                    for r in rows:
                        writer.writerow(r[1:])  # x, y, z, radius, on_plate
            print(f"{name}: phi = {row['phi_deg']} deg (Eq. 3: {row['phi_eq3_deg']:.1f}), {row['ended_by']}, "
                  f"{row['wall_seconds']:.0f} s", flush=True)
    print(f"done in {time.perf_counter() - tic:.0f} s; summary in {OUT}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
