"""The energy-breaking study's readings and verdicts on hand-made kinetic-energy records
(benchmarks/energy_breaking_study.py)."""
import csv
import math

import numpy as np
import pytest

from benchmarks import energy_breaking_study as study

TAU = 0.5  # [s] a time scale sqrt(H/g) for the hand-made records: window 10 TAU = 5 s


def _record(K, K_all, t_end=12.0, dt=0.01):
    t = np.arange(0.0, t_end + dt / 2, dt)
    return {"t": t, "K": np.full(t.size, float(K)), "K_all": np.full(t.size, float(K_all))}


def test_readings_of_constant_records_by_hand():
    # upstream K: 2 J undisturbed, 1 J with the barrier -> E_K = (2 - 1) / 2 = 0.5 over any window;
    # channel: 4 J and 1 J -> 0.75; the undisturbed run keeps half its channel K upstream
    barrier = {**_record(1.0, 1.0), "t0": 1.0}
    undisturbed = {**_record(2.0, 4.0), "ended": False}
    out = study.readings(barrier, undisturbed, TAU)
    assert out["scene"] == pytest.approx(0.5, abs=1e-12)
    assert out["window_2x"] == pytest.approx(0.5, abs=1e-12)
    assert out["channel"] == pytest.approx(0.75, abs=1e-12)
    assert out["undisturbed_upstream_share"] == pytest.approx(0.5, abs=1e-12)


def test_an_undisturbed_run_that_ended_counts_zero_energy_after_its_end():
    # the undisturbed run drained at 6 s (K = 2 J until then); window 1 .. 6 s covered, 1 .. 11 s is not:
    # by the rule its K is 0 after 6 s, so the 2x window integrates 2 J over 5 s only (linear ramp over the last
    # gap to the appended zero at 11 s: 2 * 5 + 2 * 5 / 2 = 15 J s); barrier 1 J throughout: 10 J s
    barrier = {**_record(1.0, 1.0), "t0": 1.0}
    u = _record(2.0, 2.0, t_end=6.0)
    out = study.readings(barrier, {**u, "ended": True}, TAU)
    assert out["scene"] == pytest.approx(0.5, abs=1e-12)
    assert out["window_2x"] == pytest.approx(1.0 - 10.0 / 15.0, rel=1e-3)


def test_a_barrier_run_shorter_than_the_window_is_not_measured():
    barrier = {**_record(1.0, 1.0, t_end=4.0), "t0": 1.0}
    out = study.readings(barrier, {**_record(2.0, 2.0), "ended": False}, TAU)
    assert math.isnan(out["scene"]) and math.isnan(out["window_2x"])


def test_verdicts_read_the_article_statement_as_stated():
    rows = [{"theta": t, "s_over_r": s, "scene": 0.5 if t == 20.0 else 0.65, "window_2x": 0.85, "channel": 0.9}
            for t in study.SLOPES for s in study.OPENINGS]
    v = study.analyse(rows)
    assert v["complete"]
    assert not v["verdicts"]["scene"]["very_high"] and not v["verdicts"]["scene"]["weak_in_slope"]
    assert v["verdicts"]["scene"]["largest_slope_change"] == pytest.approx(0.15)
    assert v["verdicts"]["window_2x"]["very_high"] and v["verdicts"]["window_2x"]["weak_in_slope"]
    assert v["verdicts"]["channel"]["min"] == 0.9


def test_series_reads_the_scene_file(tmp_path):
    with open(tmp_path / "kinetic_energy.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["t", "K", "n_upstream", "m_upstream", "K_all"])
        w.writerows([[0.0, 1.5, 10, 5.0, 2.5], [0.02, 1.0, 9, 4.5, 3.0]])
    s = study.series(tmp_path)
    assert list(s["t"]) == [0.0, 0.02] and list(s["K"]) == [1.5, 1.0] and list(s["K_all"]) == [2.5, 3.0]


def test_the_plan_reaches_the_article_slit_width():
    widest = max(s["s_over_r"] for s in study.plan() if s["s_over_r"] is not None)
    assert widest * 0.05 / 1.9 >= 0.6  # S/W = 0.6, the article's widest statement
