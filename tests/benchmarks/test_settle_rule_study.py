"""The settled stop rule's replay, on synthetic run folders whose upstream mass and clogging histories are known.

Expected values come from the histories written here: the rule (outflow below f · m_tot per second over the
last D seconds) holds first at the observation counted by hand below.
"""
import csv
import json
import math

import numpy as np
import pytest

from benchmarks import settle_rule_study as study

H = 1.35  # [m]
M_TOT = 1000.0  # [kg]
WINDOW = 10.0 * math.sqrt(H / study.G)  # [s], 3.71


def write_run(folder, t, m_upstream, clogged, *, t0=1.0, E_m=0.5, mechanism="B", t_end=None, no_barrier=False):
    folder.mkdir(parents=True)
    with open(folder / "kinetic_energy.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["t", "K", "n_upstream", "m_upstream"])
        w.writerows([[a, 1.0, 10, b] for a, b in zip(t, m_upstream)])
    with open(folder / "clogging.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["t", *[f"layer_{j}" for j in range(10)]])
        w.writerows([[a, *map(int, row)] for a, row in zip(t, clogged)])
    result = {"settings": {"H": H, "no_barrier": no_barrier}, "status": "ok", "E_m": E_m, "t0": t0,
              "m_tot": M_TOT, "m_base": 0.0, "t_end": t[-1] if t_end is None else t_end, "ended_by": "rest",
              "mechanism": mechanism, "mechanism_v2": mechanism}
    (folder / "result.json").write_text(json.dumps(result))


def draining_then_held(t):
    """Upstream mass [kg]: 900 kg falling by 10 kg/s until t = 20 s, then constant at 710 kg."""
    return np.where(t < 20.0, 900.0 - 10.0 * (t - 1.0), 710.0)


def test_stop_time_is_the_first_observation_where_the_outflow_stayed_below_the_rate():
    t = np.arange(0.0, 40.0 + 1e-9, 0.5)
    m = draining_then_held(t)
    # f = 1e-3 /s: the rate is 1 kg/s. Draining at 10 kg/s stops at t = 20 s; over D = 5 s the drop is below
    # 5 kg first when the window starts at 20 s, i.e. at t = 25 s (the drop from 19.5 s to 24.5 s is 5 kg, not
    # below 5 kg)
    got = study.stop_time(t, m, M_TOT, 1e-3, 5.0, window_end=1.0 + WINDOW, t_end=40.0)
    assert got == pytest.approx(25.0)
    # a run that ends at rest before the rule holds is not stopped by it
    assert study.stop_time(t, m, M_TOT, 1e-3, 5.0, window_end=1.0 + WINDOW, t_end=24.0) is None


def test_replay_gives_the_saved_time_the_upper_bound_of_E_m_and_the_cut_mechanism(tmp_path):
    t = np.arange(0.0, 60.0 + 1e-9, 0.5)
    m = draining_then_held(t)
    # the whole outlet clogs at t = 50 s, long after the outflow stopped; cut at 25 s the history has no clogged
    # layer, which rule v2 reads as I whatever the full run's letter (here a synthetic B)
    clogged = np.zeros((t.size, 10), dtype=bool)
    clogged[t >= 50.0, :] = True
    write_run(tmp_path / "run", t, m, clogged, E_m=0.70, mechanism="B")
    row = study.replay(tmp_path / "run", 1e-3, 5.0)
    assert row["t_settled"] == pytest.approx(25.0)
    assert row["saved_seconds"] == pytest.approx(35.0)
    assert row["E_m_settled"] == pytest.approx(710.0 / M_TOT)
    assert row["dE_m"] == pytest.approx(0.71 - 0.70)
    assert row["mechanism_settled"] == "I"  # nothing was clogged at 25 s


def test_study_admits_a_candidate_only_if_every_run_keeps_its_mechanism_and_E_m(tmp_path):
    t = np.arange(0.0, 60.0 + 1e-9, 0.5)
    m = draining_then_held(t)
    full = np.ones((t.size, 10), dtype=bool)
    full[t < 2.0, :] = False  # clogged over the whole height by t = 2 s, for good
    write_run(tmp_path / "a", t, m, full, E_m=0.71, mechanism="R")
    write_run(tmp_path / "undisturbed", t, m, full, no_barrier=True)  # not a barrier run: left out
    out = study.study(tmp_path)
    by_key = {(c["settle_fraction"], c["settle_duration"]): c for c in out["candidates"]}
    c = by_key[(1e-3, 5.0)]
    assert c["runs"] == 1 and c["stopped_early"] == 1 and c["admissible"]
    assert c["mechanism_changed"] == [] and c["replay_mismatches"] == []
    # the proposal saves the most time among the admissible ones
    admissible = [c for c in out["candidates"] if c["admissible"]]
    assert out["proposal"]["saved_seconds"] == max(c["saved_seconds"] for c in admissible)
