"""How much E_K depends on which realization of the undisturbed run it is measured against.

E_K compares a barrier run's kinetic energy with that of its undisturbed reference of the same settings and
seed over t0 … t0 + 10√(H/g). On one machine the two are the same run until the flow meets the barrier. A run
is bitwise reproducible on one machine only: numba compiles the kernels for the host's CPU, and a run on a CPU
with another instruction set (fused multiply-add, vector width) rounds differently within the first steps;
the flow is chaotic, so the two runs part at the rounding level and by percents within half a second. A store
filled on several machines therefore holds, for some settings and seeds, references that are different
realizations, and a barrier run may be measured against a reference from another machine.

This script finds, in a store, every group of undisturbed runs with the same settings and seed whose K(t)
differ (distinct realizations; references that stop at another time limit but are the same run are one
realization), recomputes E_K of every stored barrier run of those settings and seed against each realization
(:func:`dem.scenes.slit_dam.energy_breaking_against`, the scene's own rule) and writes the shift

    shift = E_K(against realization b) − E_K(against realization a)

one row per barrier run and pair of realizations. E_m is not affected where the references' m_base (the mass
left at rest upstream of the barrier plane) is zero, as in every reference of the study's store.

    python benchmarks/reference_pairing.py [--root benchmarks/results/fidelity_store]
                                           [--out benchmarks/results/reference_pairing.csv]
"""
from __future__ import annotations

import argparse
import itertools
import math
from pathlib import Path

import numpy as np
import pandas as pd

import database
import dem
from dem.scenes.slit_dam import G, energy_breaking_against

ROOT = Path(__file__).resolve().parent
# settings that make two undisturbed runs the same run up to their time limit
SAME_RUN = ["theta", "phi", "seed", "dt", "k_n", "fidelity", "n_grains", "channel_length", "mu_s", "mu_r", "r",
            "W", "H"]


def load(root: Path) -> tuple[pd.DataFrame, dict[str, tuple[np.ndarray, np.ndarray]]]:
    """The store's successful runs at this physics version and their K(t) series (t [s], K [J]) by run id."""
    runs = database.load("working", root=root, physics_version=dem.PHYSICS_VERSION)
    k = database.load_series("kinetic_energy", "working", root=root, physics_version=dem.PHYSICS_VERSION)
    series = {run_id: (g["t"].to_numpy(), g["K"].to_numpy()) for run_id, g in k.groupby("run_id")}
    return runs, series


def same_realization(a: tuple[np.ndarray, np.ndarray], b: tuple[np.ndarray, np.ndarray]) -> bool:
    """True if two K(t) series agree bitwise over their common observations (the shorter run's last one left
    out: a run's last step chunk is cut short at its time limit)."""
    n = min(len(a[0]), len(b[0])) - 1
    return bool(np.array_equal(a[0][:n], b[0][:n]) and np.array_equal(a[1][:n], b[1][:n]))


def e_k_against(barrier: pd.Series, series, reference: pd.Series) -> float:
    """E_K of a stored barrier run measured against the given undisturbed run, by the scene's rule."""
    t_u, K_u = series[reference["run_id"]]
    t_b, K_b = series[barrier["run_id"]]
    undisturbed = {"kinetic_energy": {"t": t_u, "K": K_u}, "ended_by": reference["ended_by"]}
    return energy_breaking_against(t_b, K_b, undisturbed, barrier["t0"], 10.0 * math.sqrt(barrier["H"] / G))


def pairing_table(runs: pd.DataFrame, series) -> pd.DataFrame:
    """One row per barrier run and pair of distinct reference realizations of its settings and seed."""
    rows = []
    refs = runs[runs["no_barrier"]]
    barriers = runs[~runs["no_barrier"] & np.isfinite(runs["t0"].astype(float))]
    for key, group in refs.groupby(SAME_RUN, dropna=False):
        realizations: list[pd.Series] = []
        for _, ref in group.sort_values("start_utc").iterrows():
            if not any(same_realization(series[ref["run_id"]], series[r["run_id"]]) for r in realizations):
                realizations.append(ref)
        if len(realizations) < 2:
            continue
        match = np.ones(len(barriers), dtype=bool)
        for column, value in zip(SAME_RUN, key):
            col = barriers[column]
            match &= (col == value).to_numpy() | (col.isna().to_numpy() & pd.isna(value))
        for _, bar in barriers[match].iterrows():
            for a, b in itertools.combinations(realizations, 2):
                e_a, e_b = e_k_against(bar, series, a), e_k_against(bar, series, b)
                rows.append({"theta": key[0], "seed": key[2], "dt": key[3], "k_n": key[4],
                             "s_over_r": bar["s_over_r"], "barrier_run": bar["run_id"],
                             "reference_a": a["run_id"], "reference_b": b["run_id"],
                             "m_base_a": a["m_base"], "m_base_b": b["m_base"],
                             "stored_E_K": bar["E_K"], "E_K_a": e_a, "E_K_b": e_b, "shift": e_b - e_a})
    columns = ["theta", "seed", "dt", "k_n", "s_over_r", "barrier_run", "reference_a", "reference_b"]
    return pd.DataFrame(rows).sort_values(columns, ignore_index=True) if rows else pd.DataFrame(rows)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", type=Path, default=ROOT / "results" / "fidelity_store")
    parser.add_argument("--out", type=Path, default=ROOT / "results" / "reference_pairing.csv")
    args = parser.parse_args(argv)
    runs, series = load(args.root)
    table = pairing_table(runs, series)
    if table.empty:
        print("no settings with two distinct realizations of the undisturbed run")
        return
    table.to_csv(args.out, index=False)
    by = table.groupby("theta")["shift"]
    print(f"{len(table)} barrier runs measured against two realizations of their reference "
          f"({table[['theta', 'seed', 'dt', 'k_n']].drop_duplicates().shape[0]} settings and seeds)")
    print(pd.DataFrame({"n": by.size(), "rms shift": by.apply(lambda s: float(np.sqrt((s ** 2).mean()))),
                        "max |shift|": by.apply(lambda s: float(s.abs().max()))}).round(4).to_string())
    print(f"m_base differs between realizations in {(table['m_base_a'] != table['m_base_b']).sum()} rows")
    print(f"written {args.out}")


if __name__ == "__main__":
    main()
