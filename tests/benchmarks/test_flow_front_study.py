"""The flow-front study's arithmetic and decision rule on hand-made runs (benchmarks/flow_front_study.py)."""
import math

import numpy as np
import pytest

from benchmarks import flow_front_study as study

TABLE4 = study.table4()


def test_table4_is_the_article_table():
    assert TABLE4[35.0] == {"v_f": 7.83, "h_f": 0.36}
    assert sorted(TABLE4) == list(study.SLOPES)


def test_propagation_speed_is_the_slope_of_the_last_window():
    t = np.arange(0.0, 1.0, 0.02)
    # 2 m/s until 0.7 s, then 5 m/s: the last 0.2 s see only the 5 m/s part
    x = np.where(t < 0.7, 2.0 * t, 1.4 + 5.0 * (t - 0.7))
    assert study.propagation_speed(t, x) == pytest.approx(5.0, rel=1e-9)
    assert math.isnan(study.propagation_speed(t[:2], x[:2]))


def test_solid_fraction_depth_by_hand():
    # two grains of radius 0.05 m in the slab at 9 m (front at 10 m), one outside: volume 2 * 4/3 pi 0.05^3
    # = 1.0472e-3 m^3 over 0.2 m x 1.9 m at 0.6: 4.593e-3 m
    x = np.array([9.0, 9.05, 9.5])
    r = np.full(3, 0.05)
    depth = study.solid_fraction_depth(np.zeros(3), r, x, 10.0, 1.9)
    assert depth == pytest.approx(2 * 4 / 3 * math.pi * 0.05**3 / (0.2 * 1.9 * 0.6), rel=1e-12)


def _row(variant, theta, seed, v_factor, h_factor, fidelity=study.FIDELITY):
    """A run whose every reading is Table 4 times a factor (v_mean 0.6 of it, the others v_factor)."""
    ref = TABLE4[theta]
    row = {"key": f"{variant}_{theta}_{seed}_{fidelity}", "variant": variant, "theta": theta, "seed": seed,
           "fidelity": fidelity, "reached_barrier": True, "wall_seconds": 10.0}
    for name in study.V_READINGS:
        row[f"v_{name}"] = ref["v_f"] * (0.6 if name == "mean" else v_factor)
    for name in study.H_READINGS:
        row[f"h_{name}"] = ref["h_f"] * (1.5 if name == "q95" else h_factor)
    return row


def _rows(factors):
    """Rows of every planned quick run; ``factors[(variant, seed)] = (v_factor, h_factor)``."""
    rows = {}
    for spec in study.plan():
        if spec["fidelity"] != study.FIDELITY:
            continue
        vf, hf = factors.get((spec["variant"], spec["seed"]), (0.7, 1.4))
        rows[spec["key"]] = _row(spec["variant"], spec["theta"], spec["seed"], vf, hf)
    return rows


def test_score_is_the_worst_slope_of_the_worse_tolerance():
    errs = {10.0: (-0.30, 0.10), 20.0: (0.05, 0.50)}  # 0.30/0.15 = 2.0 and 0.50/0.25 = 2.0
    assert study.score(errs) == pytest.approx(2.0)
    assert study.score({10.0: (0.15, -0.25)}) == pytest.approx(1.0)
    assert math.isnan(study.score({10.0: (math.nan, 0.0)}))


def test_a_variant_that_beats_the_default_by_more_than_its_seed_spread_is_chosen():
    # default seeds: v 0.90, 0.88, 0.92 of Table 4, h 1.0: scores |e_v|/0.15 = 0.67, 0.80, 0.53 (spread 0.27,
    # mean 0.90 -> 0.67); s1.05_j0.0 at 0.98: score 0.13 — better by 0.53 > 0.27: chosen
    factors = {(study.DEFAULT_VARIANT, 1): (0.90, 1.0), (study.DEFAULT_VARIANT, 2): (0.88, 1.0),
               (study.DEFAULT_VARIANT, 3): (0.92, 1.0), ("s1.05_j0.0", 1): (0.98, 1.0)}
    d = study.analyse(_rows(factors))["decision"]
    assert d["complete"] and d["v_reading"] != "mean" and d["h_reading"] != "q95"
    assert d["best_variant"] == "s1.05_j0.0" and d["variant"] == "s1.05_j0.0"
    assert d["seed_resolution"] == pytest.approx(0.04 / 0.15, rel=1e-9)
    assert d["score"] == pytest.approx(0.02 / 0.15, rel=1e-9) and d["meets_target"]


def test_a_variant_within_the_seed_spread_does_not_replace_the_default():
    # the same default; s1.05_j0.0 at 0.91: score 0.60 against the default's 0.67 — within the spread 0.27
    factors = {(study.DEFAULT_VARIANT, 1): (0.90, 1.0), (study.DEFAULT_VARIANT, 2): (0.88, 1.0),
               (study.DEFAULT_VARIANT, 3): (0.92, 1.0), ("s1.05_j0.0", 1): (0.91, 1.0)}
    d = study.analyse(_rows(factors))["decision"]
    assert d["best_variant"] == "s1.05_j0.0" and d["variant"] == study.DEFAULT_VARIANT
    assert d["score"] == pytest.approx(0.10 / 0.15 * 1.0, rel=1e-9)  # the default's mean 0.90


def test_nothing_within_the_target_is_reported_as_closest_not_met():
    d = study.analyse(_rows({}))["decision"]  # everything 30 % slow and 40 % high
    assert d["variant"] == study.DEFAULT_VARIANT
    assert d["score"] == pytest.approx(2.0, rel=1e-9) and not d["meets_target"]


def test_a_missing_slope_leaves_the_study_incomplete():
    rows = _rows({})
    rows.pop(next(k for k, r in rows.items() if r["variant"] == "s1.05_j0.5"))
    assert not study.analyse(rows)["decision"]["complete"]


def test_finished_runs_with_other_settings_are_refused(tmp_path):
    import json
    spec = study.plan()[0]
    (tmp_path / f"{spec['key']}.json").write_text(json.dumps({**spec, "seed": 9}))
    with pytest.raises(SystemExit, match="seed"):
        study.load_finished(tmp_path, study.plan())
