"""Predictions over the design points along a query line (designkit.points) are the direct sums over the runs,
to rounding: the same Gaussian processes, their sums reordered by design point and factorised along the line.

Tolerances: probabilities and regressor means and standard deviations agree within 1e-9 (absolute; the
quantities are of order one and the reordered sums differ by a few ulps of the terms, which reach about 1e3 in the
latent means); each check is made on the synthetic release (one seed a point, two at θ = 35°, whose replicates
share their points) and on a bootstrap resample of it (runs repeated and missing), at sampled and unsampled slopes,
and on a table of two materials, shuffled, with three seeds a point.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from designkit.data import design_matrix, training_table
from designkit.fitted import BinaryLaplaceGP, FittedClassifier, FittedRegressor
from designkit.models import MECHANISMS, EfficiencyRegressor, MechanismClassifier
from designkit.points import DesignPoints, QueryLine, binary_point_form, regressor_point_form
from designkit.surrogate import Surrogate

pytestmark = pytest.mark.filterwarnings("ignore::sklearn.exceptions.ConvergenceWarning")

TOL = 1e-9
S = np.linspace(1.5, 13.0, 47)  # the openings of a query line, past the sampled ones at both ends [-]


def line(theta_over_phi: float, phi: float = 30.0) -> np.ndarray:
    return np.column_stack([np.full_like(S, theta_over_phi), S, np.full_like(S, phi)])


LINES = [line(t) for t in (0.5, 20.0 / 30.0, 0.8, 1.17)] + [line(0.9, 27.0)]


def two_materials():
    """Three seeds a point at φ = 25° and 30°, θ/φ 0.5, 0.8, 1.1, S/r 2-10, in shuffled order (the benchmark's
    synthetic truth: replicates disagree)."""
    from benchmarks.first_load import synthetic_table

    points = [{"theta": t * phi, "phi": phi, "s_over_r": s, "seed": k} for phi in (25.0, 30.0)
              for t in (0.5, 0.8, 1.1) for s in (2.0, 4.0, 6.0, 8.0, 10.0) for k in (1, 2, 3)]
    return synthetic_table(points).sample(frac=1.0, random_state=4).reset_index(drop=True)


@pytest.fixture(scope="module", params=["synthetic release", "two materials"])
def table(request, synthetic_store):
    return training_table(root=synthetic_store) if request.param == "synthetic release" else two_materials()


@pytest.fixture(scope="module")
def resample(table):
    return np.random.default_rng(5).integers(0, len(table), len(table))


def test_design_points_are_the_distinct_runs_grouped_by_opening(table):
    X = design_matrix(table)
    points = DesignPoints(X)
    assert len(points) == len(np.unique(X, axis=0)) < len(X)               # replicates share their point
    np.testing.assert_array_equal(points.values[points.of_run], X)         # every run is at its point
    s = points.values[:, 1]
    assert np.all(np.diff(s) >= 0)                                         # ordered by S/r ...
    np.testing.assert_array_equal(s[points.starts], np.unique(s))          # ... each opening starting once


@pytest.mark.parametrize("resampled", [False, True], ids=["full fit", "bootstrap resample"])
def test_a_classifier_over_the_points_gives_the_probabilities_of_its_runs(table, resample, resampled):
    from sklearn.gaussian_process import GaussianProcessClassifier

    X, labels = design_matrix(table), table["mechanism"].to_numpy()
    full = FittedClassifier.from_estimator(MechanismClassifier().fit(X, labels))
    rows = resample if resampled else np.arange(len(X))
    points = DesignPoints(X)
    for k, label in enumerate(full.classes_):
        binary = full.binaries[k]
        if resampled:  # a refit to the resample with the full fit's kernel, as Surrogate.bootstrap makes them
            target = (labels[rows] == label).astype(int)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                fitted = GaussianProcessClassifier(kernel=binary.kernel.to_sklearn(), optimizer=None).fit(
                    full.scaler_.transform(X[rows]), target)
            binary = BinaryLaplaceGP.from_sklearn(fitted.base_estimator_)
        form = binary_point_form(binary, points.of_run[rows], len(points))
        for Xq in LINES:
            direct = binary.proba(full.scaler_.transform(Xq))
            np.testing.assert_allclose(QueryLine(Xq, points).probability(form, full.scaler_), direct, rtol=0,
                                       atol=TOL)


@pytest.mark.parametrize("resampled", [False, True], ids=["full fit", "bootstrap resample"])
def test_a_regressor_over_the_points_gives_the_mean_and_sigma_of_its_runs(table, resample, resampled):
    X = design_matrix(table)
    rows = resample if resampled else np.arange(len(X))
    points = DesignPoints(X)
    for target in ("E_m", "E_K"):
        regressor = FittedRegressor.from_estimator(
            EfficiencyRegressor(link="logit", n_restarts=0).fit(X[rows], table[target].to_numpy(float)[rows]))
        form = regressor_point_form(regressor, points.of_run[rows], len(points))
        mean_only = regressor_point_form(regressor, points.of_run[rows], len(points), variance=False)
        for Xq in LINES:
            want_mean, want_std = regressor.predict_latent(Xq)
            mean, std = QueryLine(Xq, points).regression(form)
            np.testing.assert_allclose(mean, want_mean, rtol=0, atol=TOL)
            np.testing.assert_allclose(std, want_std, rtol=0, atol=TOL)
            alone, none = QueryLine(Xq, points).regression(mean_only, with_std=False)
            np.testing.assert_array_equal(alone, mean)
            assert none is None


def test_the_surrogate_answers_as_its_fitted_forms_answer(table):
    surrogate = Surrogate(table, "v0", interval_scale={"E_m": 1.5, "E_K": 2.0})
    for Xq in LINES:
        pred = surrogate.predict(Xq[0, 0], Xq[0, 2], Xq[:, 1])
        raw = surrogate.classifier.predict_proba(Xq)
        for k, label in enumerate(surrogate.classifier.classes_):
            np.testing.assert_allclose(pred["proba"][:, MECHANISMS.index(label)], raw[:, k], rtol=0, atol=TOL)
        for target, model in (("E_m", surrogate.E_m_model), ("E_K", surrogate.E_K_model)):
            centre, low, high = model.predict_interval(Xq, factor=surrogate.interval_scale[target])
            for got, want in ((pred[target], centre), (pred[f"{target}_low"], low), (pred[f"{target}_high"], high)):
                np.testing.assert_allclose(got, want, rtol=0, atol=TOL)


def test_a_query_line_holds_one_slope_and_one_material(table):
    points = DesignPoints(design_matrix(table))
    bent = line(0.8)
    bent[3, 0] = 0.9
    with pytest.raises(ValueError, match="one theta/phi and one phi"):
        QueryLine(bent, points)
    with pytest.raises(ValueError, match="3 columns"):
        QueryLine(np.zeros((4, 2)), points)
    for bad in (np.nan, np.inf):
        with pytest.raises(ValueError, match="finite"):
            QueryLine(np.r_[line(0.8)[:3], [[0.8, bad, 30.0]]], points)


def test_a_query_of_no_opening_or_of_a_bad_one_is_answered_as_before(table):
    surrogate = Surrogate(table, "v0", interval_scale={"E_m": 1.0, "E_K": 1.0})
    empty = surrogate.predict(0.8, 30.0, [])
    assert empty["proba"].shape == (0, len(MECHANISMS)) and empty["E_m"].shape == (0,)
    assert all(len(refit["E_m"]) == 0 for refit in surrogate.bootstrap_predict(0.8, 30.0, []))
    with pytest.raises(ValueError, match="finite"):
        surrogate.predict(0.8, 30.0, [4.0, np.nan])
    with pytest.raises(ValueError, match="finite"):
        surrogate.predict(np.nan, 30.0, [4.0])
