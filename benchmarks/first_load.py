"""The first load of a release's surrogates, by phase, on a synthetic table of a sweep's size and shape.

A release's first load on a machine fits everything the caches later hold (:mod:`designkit.surrogate`): the
classifier and the two regressors, the two interval factors (a leave-one-slope-out fit per slope and target), the
temperature when the probabilities are scaled (a leave-one-slope-out fit of the classifier per slope), and the
bootstrap refits; then the size of its model cache entry and the time of an answer once loaded. Its cost grows with
the release's runs much faster than linearly (Gaussian processes), so it is measured before a release of a new size
ships, on a table of that size: one run per point of the sweep file, outcomes drawn from a stated synthetic truth
(the mechanism R, P, B, I by bands of S/r that move with θ/φ, with noise; E_m and E_K falling linearly with S/r,
with noise), so that the fits meet replicates that disagree as a campaign's do. The times are wall clock on one BLAS
thread, as designkit fits.

    python -m benchmarks.first_load [--sweep database/sweeps/v1.toml] [--classifier NAME] [--regressor NAME]

The families default to designkit's (:mod:`designkit.surrogate`); the temperature is timed whatever the default
says, as it is paid only when the probabilities are scaled.
"""

from __future__ import annotations

import argparse
import time
import warnings
from pathlib import Path

import numpy as np
import pandas as pd

REPOSITORY = Path(__file__).resolve().parent.parent
SWEEP = REPOSITORY / "database" / "sweeps" / "v1.toml"


def synthetic_table(points: list[dict], seed: int = 0) -> pd.DataFrame:
    """A training table (:func:`designkit.data.training_table`'s columns) with one run per sweep point."""
    rng = np.random.default_rng(seed)
    rows = []
    for p in points:
        s, top = float(p["s_over_r"]), float(p["theta"]) / float(p["phi"])
        z = 1.5 * (s - 6.0 - 3.0 * (top - 0.8)) + rng.normal(0.0, 1.0)
        rows.append({"theta_over_phi": top, "s_over_r": s, "phi": float(p["phi"]),
                     "mechanism": "R" if z < -3 else "P" if z < -1 else "B" if z < 2 else "I",
                     "E_m": float(np.clip(1.0 - 0.05 * s + rng.normal(0.0, 0.05), 0.0, 1.0)),
                     "E_K": float(np.clip(0.5 - 0.02 * s + rng.normal(0.0, 0.05), 0.0, 1.0)),
                     "theta": float(p["theta"]), "seed": int(p["seed"]), "fidelity": "quick",
                     "run_id": f"synthetic-{len(rows)}", "final": True})
    table = pd.DataFrame(rows)
    return table.sort_values(["theta_over_phi", "s_over_r", "phi", "seed"]).reset_index(drop=True)


def main(argv=None) -> int:
    from sklearn.exceptions import ConvergenceWarning

    import designkit.surrogate as surrogate
    from database.sweep import load_sweep
    from designkit.data import design_matrix
    from designkit.fitted import SurrogateFits, fits_to_arrays
    from designkit.recommend import band_edge_intervals, objective_parameters, scan_grid

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sweep", type=Path, default=SWEEP,
                        help=f"sweep file (default {SWEEP.relative_to(REPOSITORY)})")
    parser.add_argument("--classifier", default=None,
                        help=f"classifier family (default designkit's, {surrogate.DEFAULT_CLASSIFIER})")
    parser.add_argument("--regressor", default=None,
                        help=f"regressor family for E_m and E_K (default designkit's, {surrogate.DEFAULT_REGRESSOR})")
    args = parser.parse_args(argv)
    points = list(load_sweep(args.sweep).points)
    table = synthetic_table(points)
    classifier, families, _ = surrogate.resolve_families(args.classifier, args.regressor)
    print(f"{len(table)} runs at {table['theta_over_phi'].round(6).nunique()} slopes "
          f"({table['phi'].nunique()} phi) from {args.sweep}")
    warnings.simplefilter("ignore", ConvergenceWarning)
    tic = time.perf_counter()
    fits = surrogate._fit(design_matrix(table), table, classifier, families)
    print(f"  fits of the classifier and the regressors: {time.perf_counter() - tic:.1f} s", flush=True)
    tic = time.perf_counter()
    factors = {t: surrogate.calibration_factor(table, t, families[t], surrogate.EFFICIENCY_LINK) for t in families}
    print(f"  interval factors {factors}: {time.perf_counter() - tic:.1f} s", flush=True)
    tic = time.perf_counter()
    temperature = surrogate.classifier_temperature(table, classifier)
    print(f"  temperature {temperature:.3f} (scaled probabilities only): {time.perf_counter() - tic:.1f} s", flush=True)
    built = surrogate.Surrogate(table, "synthetic", fits=fits, interval_scale=factors, classifier_family=classifier,
                                regressor_family=families, temperature_scaled=False)
    tic = time.perf_counter()
    built.bootstrap()
    print(f"  {surrogate.N_BOOTSTRAP} bootstrap refits: {time.perf_counter() - tic:.1f} s", flush=True)
    _, arrays = fits_to_arrays(SurrogateFits(built.classifier, built.E_m_model, built.E_K_model, built.bootstrap()))
    print(f"  model cache entry: {sum(a.nbytes for a in arrays.values()) / 1e6:.1f} MB of arrays")
    # then every answer: the predictions along the scanned openings and the band's edges over the refits, at
    # three sampled slopes of the middle material, each the median of five
    lines = table[["theta_over_phi", "phi"]].drop_duplicates()
    phi = float(np.sort(lines["phi"].unique())[len(lines["phi"].unique()) // 2])
    slopes = np.sort(lines.loc[lines["phi"] == phi, "theta_over_phi"].unique())
    for top in slopes[[len(slopes) // 4, len(slopes) // 2, (3 * len(slopes)) // 4]]:
        times = []
        for _ in range(5):
            tic = time.perf_counter()
            built.predict(top, phi, scan_grid(built, top, phi))
            band_edge_intervals(built, top, phi, "progressive", objective_parameters("progressive"))
            times.append(time.perf_counter() - tic)
        print(f"  an answer at theta/phi {top:.3g}, phi {phi:g}: {1e3 * float(np.median(times)):.0f} ms "
              f"(predictions and the band's edges over the refits, median of 5)", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
