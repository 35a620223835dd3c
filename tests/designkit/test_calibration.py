"""The interval calibration and its cache.

Expected factors come from hand arithmetic or from the normal distribution, never from the code under test:
``factor_holding_ninety_percent`` on residuals laid out by hand, and ``calibration_factor`` end to end with a
stand-in regressor that knows the synthetic truth, on targets drawn around it with a known spread, so that
the 90 % factor is the ratio of the true spread to the claimed one (the 90 % quantile of |N(0, s²)| is
1.645 s). The stand-in recalls its training targets exactly, so a calibration that scored the runs a fold was
fitted on (rather than the left-out slope) would find no error at all and a factor of 1.
"""

from __future__ import annotations

import json
import warnings

import numpy as np
import pandas as pd
import pytest

import designkit.selection as selection_module
import designkit.surrogate as surrogate_module
from designkit.data import training_table
from designkit.models import Z90
from designkit.surrogate import (CalibrationCacheWarning, Surrogate, calibration_cache_dir, calibration_factor,
                                 factor_holding_ninety_percent)
from tests.designkit.conftest import make_store

# -- the 90 % factor by hand ----------------------------------------------------------------------------------


def test_factor_of_ten_residuals_is_the_ninth_smallest_over_1645():
    # |z| = 0.2, 0.4, ..., 2.0 times 1.645: nine of the ten (90 %) hold within 1.645 c σ from c = 9 × 0.2 = 1.8
    y = np.arange(1, 11) * 0.2 * Z90
    assert factor_holding_ninety_percent(y, np.zeros(10), np.ones(10)) == pytest.approx(1.8, rel=1e-8)
    # the order and the sign of the residuals do not matter, nor the scale shared by residual and σ
    assert factor_holding_ninety_percent(-y[::-1] * 3.0, np.zeros(10), np.full(10, 3.0)) == pytest.approx(1.8)
    # nine values within 1.645 σ at z <= 1, one at z = 3: the ninth smallest decides, 0.9 × 1.2 = 1.08
    z = np.array([0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9 * Z90 * 1.2, 3.0 * Z90])
    assert factor_holding_ninety_percent(z, np.zeros(10), np.ones(10)) == pytest.approx(1.08, rel=1e-6)


def test_factor_divides_each_residual_by_its_own_sigma():
    # the residuals of the first test, each with its own σ = 1, 2, ..., 10 and scaled by it: |z| is unchanged
    sigma = np.arange(1.0, 11.0)
    y = np.arange(1, 11) * 0.2 * Z90 * sigma
    assert factor_holding_ninety_percent(y, np.zeros(10), sigma) == pytest.approx(1.8, rel=1e-8)


def test_factor_of_seven_residuals_needs_all_seven():
    # ceil(0.9 × 7) = 7: 90 % of seven runs is all of them, so the largest |z| = 3.5 × 1.645 decides
    y = np.array([1, 2, 3, 4, 5, 6, 7]) * 0.5 * Z90
    assert factor_holding_ninety_percent(y, np.zeros(7), np.ones(7)) == pytest.approx(3.5, rel=1e-8)


def test_factor_is_never_below_one():
    # 18 of 20 residuals within half the nominal interval, 2 far out: 90 % already hold at c = 0.5 -> 1
    y = np.r_[np.full(18, 0.5 * Z90), np.full(2, 10.0)]
    assert factor_holding_ninety_percent(y, np.zeros(20), np.ones(20)) == 1.0


def test_factor_measures_residuals_from_the_mean():
    mean = np.linspace(-1.0, 1.0, 10)
    y = mean + np.arange(1, 11) * 0.2 * Z90
    assert factor_holding_ninety_percent(y, mean, np.ones(10)) == pytest.approx(1.8, rel=1e-8)


# -- calibration_factor end to end, with a regressor whose predictions are known ---------------------------------

SIGMA_CLAIMED = 0.01


def truth(X):
    """The synthetic truth of the table below: 1 - 0.08 S/r (E_m), whatever the slope."""
    return 1.0 - 0.08 * X[:, 1]


class KnownTruthRegressor:
    """At a point it was fitted on: that point's target (it memorises); elsewhere: the truth, with the claimed σ."""

    def __init__(self, family="known_truth", random_state=0):
        self.family = family

    def fit(self, X, y):
        self.memory_ = {tuple(row): float(v) for row, v in zip(np.asarray(X), np.asarray(y))}
        return self

    def predict(self, X, return_std=False):
        X = np.asarray(X, dtype=float)
        known = truth(X)
        mean = np.array([self.memory_.get(tuple(row), t) for row, t in zip(X, known)])
        return (mean, np.full(len(X), SIGMA_CLAIMED)) if return_std else mean


def known_spread_table(spread_E_m: float, spread_E_K: float, n_per_slope: int = 800, slopes=5, seed=0):
    """Runs at ``slopes`` slopes, S/r uniform in [2, 12], targets = truth + N(0, spread²)."""
    rng = np.random.default_rng(seed)
    n = n_per_slope * slopes
    theta_over_phi = np.repeat(np.linspace(0.4, 1.3, slopes), n_per_slope)
    s = rng.uniform(2.0, 12.0, n)
    X = np.column_stack([theta_over_phi, s, np.full(n, 30.0)])
    return pd.DataFrame({"theta_over_phi": theta_over_phi, "s_over_r": s, "phi": 30.0,
                         "E_m": truth(X) + spread_E_m * rng.standard_normal(n),
                         "E_K": truth(X) + spread_E_K * rng.standard_normal(n)})


@pytest.fixture
def known_truth_regressor(monkeypatch):
    monkeypatch.setattr(selection_module, "EfficiencyRegressor", KnownTruthRegressor)


def test_calibration_factor_is_the_ratio_of_the_true_spread_to_the_claimed_one(known_truth_regressor):
    # residuals of the left-out slopes are the noise, N(0, s²); their 90 % quantile is 1.645 s, so the factor
    # on a claimed σ is s / σ: 2 and 3 here. 4000 runs: the sampling error of the quantile is about 1.4 %
    table = known_spread_table(2.0 * SIGMA_CLAIMED, 3.0 * SIGMA_CLAIMED)
    assert calibration_factor(table, "E_m", "known_truth") == pytest.approx(2.0, rel=0.05)
    assert calibration_factor(table, "E_K", "known_truth") == pytest.approx(3.0, rel=0.05)


def test_calibration_factor_of_an_interval_wider_than_needed_is_one(known_truth_regressor):
    table = known_spread_table(0.5 * SIGMA_CLAIMED, 0.5 * SIGMA_CLAIMED)
    assert calibration_factor(table, "E_m", "known_truth") == 1.0


def test_calibration_needs_three_slopes(known_truth_regressor):
    table = known_spread_table(2.0 * SIGMA_CLAIMED, 2.0 * SIGMA_CLAIMED, n_per_slope=50, slopes=2)
    assert calibration_factor(table, "E_m", "known_truth") == 1.0      # too few folds to say
    three = known_spread_table(2.0 * SIGMA_CLAIMED, 2.0 * SIGMA_CLAIMED, n_per_slope=1000, slopes=3)
    assert calibration_factor(three, "E_m", "known_truth") == pytest.approx(2.0, rel=0.05)


def test_surrogate_widens_the_regressors_sigma_by_its_factors(synthetic_store):
    table = training_table(root=synthetic_store)
    surrogate = Surrogate(table, "v0", interval_scale={"E_m": 2.5, "E_K": 4.0})
    X = np.array([[35.0 / 30.0, 5.0, 30.0]])
    pred = surrogate.predict(35.0 / 30.0, 30.0, [5.0])
    for target, factor, model in (("E_m", 2.5, surrogate.E_m_model), ("E_K", 4.0, surrogate.E_K_model)):
        mean, std = model.predict_latent(X)
        assert pred[f"{target}_std"] == pytest.approx(factor * std)          # the σ of the logit
        assert pred[target] == pytest.approx(model.predict(X))               # the centre is not moved
        # the interval is the logistic function of the widened latent interval
        expit = lambda z: 1.0 / (1.0 + np.exp(-z))                          # noqa: E731
        assert pred[f"{target}_low"] == pytest.approx(expit(mean - 1.645 * factor * std), rel=1e-3)
        assert pred[f"{target}_high"] == pytest.approx(expit(mean + 1.645 * factor * std), rel=1e-3)


def test_surrogate_takes_its_factors_from_calibration_factor(synthetic_store, monkeypatch):
    factors = {"E_m": 1.25, "E_K": 4.5}
    monkeypatch.setattr(surrogate_module, "calibration_factor", lambda table, target, family, link: factors[target])
    assert Surrogate(training_table(root=synthetic_store), "v0").interval_scale == factors


# -- the cache -------------------------------------------------------------------------------------------------


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    return calibration_cache_dir()


def test_calibration_is_computed_once_per_content(tmp_path, cache, monkeypatch):
    calls = []

    def counted(table, target, family="gaussian_process", link="identity"):
        calls.append((len(table), target, family))
        return {"E_m": 1.5, "E_K": 2.5}[target]

    monkeypatch.setattr(surrogate_module, "calibration_factor", counted)
    store = make_store(tmp_path / "a")
    first = Surrogate.from_release(root=store)
    files = list(cache.glob("*.json"))
    assert len(files) == 1 and json.loads(files[0].read_text())["interval_scale"] == first.interval_scale
    assert len(calls) == 2
    with warnings.catch_warnings():
        warnings.simplefilter("error", CalibrationCacheWarning)
        assert Surrogate.from_release(root=store).interval_scale == first.interval_scale
        # another store of the same runs: the same content, the same entry
        assert Surrogate.from_release(root=make_store(tmp_path / "twin")).interval_scale == first.interval_scale
    assert len(calls) == 2
    # another regressor family, or other runs, is another calibration
    Surrogate.from_release(root=store, regressor_family="bayesian_polynomial")
    assert calls[2:] == [(54, "E_m", "bayesian_polynomial"), (54, "E_K", "bayesian_polynomial")]
    Surrogate.from_release(root=make_store(tmp_path / "fewer", replicates=False))
    assert calls[4:] == [(45, "E_m", "gaussian_process"), (45, "E_K", "gaussian_process")]
    assert len(list(cache.glob("*.json"))) == 3


def _resealed(entry: dict) -> dict:
    """The entry with its checksum recomputed, as an editor who knew the format would leave it."""
    entry["sha256"] = surrogate_module._entry_checksum(entry["key"], entry["interval_scale"])
    return entry


DAMAGES = {
    "factor edited to almost nothing": lambda e: {**e, "interval_scale": {**e["interval_scale"], "E_m": 1e-9}},
    "factor edited, checksum resealed": lambda e: _resealed({**e, "interval_scale": {**e["interval_scale"],
                                                                                     "E_K": 0.5}}),
    "NaN factor, checksum resealed": lambda e: _resealed({**e, "interval_scale": {**e["interval_scale"],
                                                                                  "E_m": float("nan")}}),
    "a factor that is text, resealed": lambda e: _resealed({**e, "interval_scale": {**e["interval_scale"],
                                                                                    "E_m": "2"}}),
    "a target missing": lambda e: _resealed({**e, "interval_scale": {"E_m": e["interval_scale"]["E_m"]}}),
    "another key": lambda e: _resealed({**e, "key": "0" * 64}),
    "another format": lambda e: {**e, "format": 0},
    "checksum removed": lambda e: {k: v for k, v in e.items() if k != "sha256"},
    "not an object": lambda e: [1, 2],
    "truncated": "truncated",
    "not text": "not text",
    "empty": "empty",
}
KEY = "ab" * 32
FACTORS = {"E_m": 1.33, "E_K": 2.98}


def damage_entry(path, how):
    valid = path.read_bytes()
    edit = DAMAGES[how]
    if edit == "truncated":
        path.write_bytes(valid[: len(valid) // 2])
    elif edit == "not text":
        path.write_bytes(b"\xff\xfe\x00garbage")
    elif edit == "empty":
        path.write_bytes(b"")
    else:
        path.write_text(json.dumps(edit(json.loads(valid))))


def test_a_written_entry_reads_back(cache):
    surrogate_module.write_calibration(KEY, FACTORS)
    with warnings.catch_warnings():
        warnings.simplefilter("error", CalibrationCacheWarning)
        assert surrogate_module.read_calibration(KEY) == FACTORS
        assert surrogate_module.read_calibration("cd" * 32) is None          # no entry: no warning either


@pytest.mark.parametrize("how", DAMAGES)
def test_a_damaged_entry_is_refused_with_a_warning_naming_its_file(cache, how):
    surrogate_module.write_calibration(KEY, FACTORS)
    path = cache / f"{KEY}.json"
    damage_entry(path, how)
    with pytest.warns(CalibrationCacheWarning, match=f"calibration cache {path} failed its check"):
        assert surrogate_module.read_calibration(KEY) is None


def test_a_damaged_entry_is_recomputed_and_rewritten_on_load(tmp_path, cache, monkeypatch):
    root = make_store(tmp_path / "store", replicates=False)
    calls = []

    def counted(table, target, family="gaussian_process", link="identity"):
        calls.append(target)
        return {"E_m": 1.5, "E_K": 2.5}[target]

    monkeypatch.setattr(surrogate_module, "calibration_factor", counted)
    assert Surrogate.from_release(root=root).interval_scale == {"E_m": 1.5, "E_K": 2.5}
    (path,) = cache.glob("*.json")
    damage_entry(path, "factor edited to almost nothing")            # the edit: intervals shrink to nothing
    with pytest.warns(CalibrationCacheWarning, match=f"calibration cache {path}"):
        assert Surrogate.from_release(root=root).interval_scale == {"E_m": 1.5, "E_K": 2.5}
    assert calls == ["E_m", "E_K"] * 2                                # computed again, not trusted
    with warnings.catch_warnings():
        warnings.simplefilter("error", CalibrationCacheWarning)
        assert Surrogate.from_release(root=root).interval_scale == {"E_m": 1.5, "E_K": 2.5}
    assert calls == ["E_m", "E_K"] * 2                                # the rewritten entry passes its check
