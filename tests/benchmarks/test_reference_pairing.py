"""benchmarks/reference_pairing.py on synthetic runs: realizations are told apart by K(t), E_K is recomputed."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from benchmarks import reference_pairing as pairing

H = 0.1  # m: E_K's window is 10 sqrt(H/g) = 1.01 s
T0 = 1.0  # s


def _row(pairing, run_id, *, no_barrier, seed=1, start="2026-01-01T00:00", ended_by="drained", t0=T0):
    row = {column: 0.0 for column in pairing.SAME_RUN}
    row.update(theta=20.0, phi=30.0, seed=seed, dt=1e-4, k_n=1e6, fidelity="quick", n_grains=100, H=H,
               run_id=run_id, no_barrier=no_barrier, start_utc=start, ended_by=ended_by, t0=t0, m_base=0.0,
               s_over_r=4.0, E_K=float("nan"))
    return row


def test_references_that_part_are_two_realizations_and_e_k_is_recomputed():
    t = np.linspace(0.0, 10.0, 1001)
    t_short = t[t <= 6.0 + 1e-12]
    series = {
        "ref_a": (t, np.full_like(t, 100.0)),
        # the same run as ref_a, stopped at 6 s: one realization with it, not a second
        "ref_a_6s": (t_short, np.full_like(t_short, 100.0)),
        # another realization: parts from ref_a at 0.5 s
        "ref_b": (t, np.where(t < 0.5, 100.0, 120.0)),
        "bar": (t, np.full_like(t, 50.0)),
        "bar_other_seed": (t, np.full_like(t, 10.0)),
    }
    runs = pd.DataFrame([
        _row(pairing, "ref_a", no_barrier=True, start="2026-01-01T00:00"),
        _row(pairing, "ref_a_6s", no_barrier=True, start="2026-01-02T00:00", ended_by="max_time"),
        _row(pairing, "ref_b", no_barrier=True, start="2026-01-03T00:00"),
        _row(pairing, "bar", no_barrier=False),
        _row(pairing, "bar_other_seed", no_barrier=False, seed=2),
    ])
    table = pairing.pairing_table(runs, series)
    assert list(table["barrier_run"]) == ["bar"]  # one pair of realizations, one matching barrier run
    row = table.iloc[0]
    assert (row["reference_a"], row["reference_b"]) == ("ref_a", "ref_b")
    assert row["E_K_a"] == pytest.approx(1.0 - 50.0 / 100.0, rel=1e-12)
    assert row["E_K_b"] == pytest.approx(1.0 - 50.0 / 120.0, rel=1e-12)
    assert row["shift"] == pytest.approx(50.0 / 100.0 - 50.0 / 120.0, rel=1e-12)


def test_identical_references_give_no_rows():
    t = np.linspace(0.0, 10.0, 1001)
    series = {"ref_a": (t, np.full_like(t, 100.0)), "ref_c": (t, np.full_like(t, 100.0)),
              "bar": (t, np.full_like(t, 50.0))}
    runs = pd.DataFrame([_row(pairing, "ref_a", no_barrier=True), _row(pairing, "ref_c", no_barrier=True),
                         _row(pairing, "bar", no_barrier=False)])
    assert pairing.pairing_table(runs, series).empty


def test_same_realization_leaves_out_the_shorter_runs_last_observation():
    t = np.array([0.0, 1.0, 2.0, 3.0])
    a = (t, np.array([1.0, 2.0, 3.0, 4.0]))
    cut = (np.array([0.0, 1.0, 1.5]), np.array([1.0, 2.0, 2.5]))  # last chunk cut short at its limit
    apart = (t, np.array([1.0, 2.0 + 1e-15, 3.0, 4.0]))
    assert pairing.same_realization(a, cut)
    assert not pairing.same_realization(a, apart)
