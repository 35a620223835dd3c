"""E_m and E_K are fractions: the regressors of a surrogate fit the logit of the value, so that central values
and 90 % intervals stay inside [0, 1], and the interval calibration is made in that space.

Known answers: a synthetic store whose true E_m runs from 0.999 (narrow slits) to 0.002 (wide ones) and whose
true E_K sits near 0 and 1 at the two ends; a regressor whose latent predictions are the truth with a claimed σ.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

import designkit.selection as selection_module
from designkit.data import training_table
from designkit.models import FRACTION_CLIP, EfficiencyRegressor, link_forward, link_inverse
from designkit.surrogate import Surrogate, calibration_factor
from tests.designkit.conftest import S_OVER_R, make_store


def true_E_m(theta, s):
    return 0.002 + 0.997 / (1.0 + np.exp(2.0 * (s - 7.0)))       # 0.999 at S/r = 2, 0.002 at S/r = 12


def true_E_K(theta, s):
    return 0.98 - 0.97 * (s - 2.0) / 10.0                        # 0.98 at S/r = 2, 0.01 at S/r = 12


@pytest.fixture(scope="module")
def extreme_store(tmp_path_factory):
    return make_store(tmp_path_factory.mktemp("extreme"), E_m_of=true_E_m, E_K_of=true_E_K)


def test_link_round_trip_and_clip():
    y = np.array([0.0, 1e-4, 0.2, 0.5, 0.97, 1.0])
    z = link_forward(y, "logit")
    assert np.all(np.isfinite(z))
    np.testing.assert_allclose(link_inverse(z, "logit"), np.clip(y, FRACTION_CLIP, 1 - FRACTION_CLIP))
    np.testing.assert_array_equal(link_forward(y, "identity"), y)
    assert np.all((link_inverse(np.array([-1e6, 1e6]), "logit") >= 0) & (link_inverse(np.array([-1e6, 1e6]),
                                                                                       "logit") <= 1))
    with pytest.raises(ValueError, match="link"):
        link_forward(y, "probit")


def test_predictions_and_intervals_stay_fractions_where_the_truth_is_near_0_and_1(extreme_store):
    surrogate = Surrogate(training_table(root=extreme_store), "v0")
    s = np.linspace(2.0, 12.0, 101)
    for theta_over_phi in np.linspace(10 / 30, 40 / 30, 13):
        pred = surrogate.predict(theta_over_phi, 30.0, s)
        for target in ("E_m", "E_K"):
            low, centre, high = pred[f"{target}_low"], pred[target], pred[f"{target}_high"]
            assert np.all((low >= 0.0) & (high <= 1.0)), target
            assert np.all((low <= centre) & (centre <= high)), target
    # the central values recover the truth at the sampled openings (it lies within the clip's reach)
    pred = surrogate.predict(20 / 30, 30.0, list(S_OVER_R))
    truth = np.clip(true_E_m(20.0, np.array(S_OVER_R)), FRACTION_CLIP, 1 - FRACTION_CLIP)
    np.testing.assert_allclose(pred["E_m"], truth, atol=0.05)
    np.testing.assert_allclose(pred["E_K"], true_E_K(20.0, np.array(S_OVER_R)), atol=0.05)


def test_a_logit_regressor_answers_fractions_on_any_input():
    rng = np.random.default_rng(0)
    X = rng.uniform(size=(30, 3))
    y = np.where(X[:, 1] < 0.5, 1.0, 0.0)                         # a step from 1 to 0
    model = EfficiencyRegressor(link="logit", n_restarts=0).fit(X, y)
    far = rng.uniform(-5.0, 5.0, size=(200, 3))                  # well beyond the data
    centre, low, high = model.predict_interval(far, factor=3.0)
    assert np.all((0.0 <= low) & (low <= centre) & (centre <= high) & (high <= 1.0))


class LatentTruthRegressor:
    """Predicts the latent truth 2 − 0.4 S/r (whatever it was fitted on) with a claimed σ of 0.05."""

    def __init__(self, family="latent_truth", random_state=0):
        self.family = family

    def fit(self, X, y):
        return self

    def predict(self, X, return_std=False):
        mean = 2.0 - 0.4 * np.asarray(X, dtype=float)[:, 1]
        return (mean, np.full(len(mean), 0.05)) if return_std else mean


def test_the_calibration_factor_is_measured_on_the_logit(monkeypatch):
    # runs E = expit(2 − 0.4 S/r + N(0, 0.1²)): on the logit the residuals are the noise, so the factor on the
    # claimed σ of 0.05 is 0.1 / 0.05 = 2
    monkeypatch.setattr(selection_module, "EfficiencyRegressor", LatentTruthRegressor)
    rng = np.random.default_rng(1)
    n = 4000
    s = rng.uniform(2.0, 12.0, n)
    latent = 2.0 - 0.4 * s + 0.1 * rng.standard_normal(n)
    table = pd.DataFrame({"theta_over_phi": np.repeat(np.linspace(0.4, 1.3, 5), n // 5), "s_over_r": s,
                          "phi": 30.0, "E_m": link_inverse(latent, "logit"), "E_K": 0.5})
    assert calibration_factor(table, "E_m", "latent_truth", "logit") == pytest.approx(2.0, rel=0.05)
