"""The fitted models as arrays (designkit.fitted: the Gaussian processes; designkit.fitted_linear: the logistic and
Bayesian polynomial families; designkit.fitted_forest: the random forests) predict as the scikit-learn estimators
they are taken from, to the last bit: equalities here are exact (``np.testing.assert_array_equal``), never
approximate.
"""

from __future__ import annotations

import numpy as np
import pytest

from designkit.data import design_matrix, training_table
from designkit.fitted import BinaryLaplaceGP, FittedClassifier, FittedRegressor, GPKernel, fitted_form
from designkit.fitted_forest import (FittedForestClassifier, FittedForestRegressor, forest_leaves,
                                     forest_leaves_along, line_axis)
from designkit.fitted_linear import FittedLogistic, FittedPolynomialRegressor
from designkit.models import EfficiencyRegressor, MechanismClassifier, regressor_kernel

# the estimators fitted here reach the bounds of their hyper-parameters on the small synthetic grid, as expected
pytestmark = pytest.mark.filterwarnings("ignore::sklearn.exceptions.ConvergenceWarning")


def queries(n: int = 200) -> np.ndarray:
    """Design points inside and around the synthetic grid (θ/φ 0.33-1.33, S/r 2-12, φ 30 deg) and beyond it."""
    rng = np.random.default_rng(7)
    return np.column_stack([rng.uniform(0.1, 1.8, n), rng.uniform(0.5, 16.0, n), rng.uniform(25.0, 35.0, n)])


def assert_regressor_predicts_as(fitted, estimator):
    """The fitted regressor's latent mean and σ, its prediction and its interval equal the estimator's, bit for
    bit, at the queries."""
    X = queries()
    for got, want in zip(fitted.predict_latent(X), estimator.predict_latent(X)):
        np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(fitted.predict_latent(X, return_std=False)[0],
                                  estimator.predict_latent(X, return_std=False)[0])
    np.testing.assert_array_equal(fitted.predict(X), estimator.predict(X))
    for got, want in zip(fitted.predict_interval(X, factor=1.7), estimator.predict_interval(X, factor=1.7)):
        np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("mechanisms", [("R", "P"), ("R", "P", "B", "I")])
def test_fitted_classifier_predicts_as_the_estimator_to_the_last_bit(synthetic_store, mechanisms):
    table = training_table(root=synthetic_store)
    table = table[table["mechanism"].isin(mechanisms)]
    estimator = MechanismClassifier().fit(design_matrix(table), table["mechanism"].to_numpy())
    fitted = FittedClassifier.from_estimator(estimator)
    assert len(fitted.binaries) == (1 if len(mechanisms) == 2 else len(mechanisms))
    X = queries()
    np.testing.assert_array_equal(fitted.predict_proba(X), estimator.predict_proba(X))
    np.testing.assert_array_equal(fitted.predict(X), estimator.predict(X))
    np.testing.assert_array_equal(fitted.classes_, estimator.classes_)


def test_fitted_classifier_of_one_mechanism_is_certain():
    X = np.random.default_rng(0).uniform(size=(6, 3))
    fitted = FittedClassifier.from_estimator(MechanismClassifier().fit(X, ["B"] * 6))
    assert fitted.binaries is None and fitted.predict(X[:2]).tolist() == ["B", "B"]
    np.testing.assert_array_equal(fitted.predict_proba(X[:2]), [[1.0], [1.0]])


@pytest.mark.parametrize("target, link", [("E_m", "logit"), ("E_K", "logit"), ("E_m", "identity")])
def test_fitted_regressor_predicts_as_the_estimator_to_the_last_bit(synthetic_store, target, link):
    table = training_table(root=synthetic_store)
    estimator = EfficiencyRegressor(link=link).fit(design_matrix(table), table[target].to_numpy())
    fitted = FittedRegressor.from_estimator(estimator)
    assert_regressor_predicts_as(fitted, estimator)


def test_fitted_models_refuse_inputs_that_are_not_design_points(synthetic_store):
    table = training_table(root=synthetic_store)
    X = design_matrix(table)
    fitted = FittedRegressor.from_estimator(EfficiencyRegressor(n_restarts=0).fit(X, table["E_m"].to_numpy()))
    with pytest.raises(ValueError, match="3 columns"):
        fitted.predict(X[:, :2])
    with pytest.raises(ValueError, match="finite"):
        fitted.predict(np.array([[0.5, np.nan, 30.0]]))


def test_a_kernel_rebuilt_from_its_hyper_parameters_refits_as_the_original(synthetic_store):
    # the bootstrap refits keep the full fit's kernel: rebuilt from the arrays (to_sklearn), it must give the same
    # kernel values and the same refits as the fitted scikit-learn kernel itself
    from sklearn.gaussian_process import GaussianProcessClassifier

    table = training_table(root=synthetic_store)
    X, rows = design_matrix(table), np.random.default_rng(3).integers(0, len(table), len(table))
    regressor = EfficiencyRegressor(link="logit").fit(X, table["E_K"].to_numpy())
    kernel = FittedRegressor.from_estimator(regressor).kernel
    Z = regressor.scaler_.transform(X)
    np.testing.assert_array_equal(kernel.to_sklearn()(Z[:7], Z), regressor.model_.kernel_(Z[:7], Z))
    np.testing.assert_array_equal(kernel(Z[:7], Z), regressor.model_.kernel_(Z[:7], Z))
    np.testing.assert_array_equal(kernel.diag(Z), regressor.model_.kernel_.diag(Z))
    refits = [EfficiencyRegressor(link="logit", kernel=k).fit(X[rows], table["E_K"].to_numpy()[rows])
              for k in (regressor.model_.kernel_, kernel.to_sklearn())]
    for got, want in zip(refits[1].predict_latent(queries()), refits[0].predict_latent(queries())):
        np.testing.assert_array_equal(got, want)
    # a refit without optimiser sets the kernel's hyper-parameters to exp(log(value)), which is not always the
    # value: at hyper-parameters where it is not, the rebuilt kernel must still refit as the original
    rng = np.random.default_rng(11)
    values = [v for v in rng.uniform(0.5, 5.0, 200) if np.exp(np.log(v)) != v]
    original = regressor_kernel(3, values[0], np.array(values[1:4]), values[4] * 1e-3)
    rebuilt = GPKernel.from_sklearn(original).to_sklearn()
    refits = [EfficiencyRegressor(link="logit", kernel=k).fit(X[rows], table["E_K"].to_numpy()[rows])
              for k in (original, rebuilt)]
    for got, want in zip(refits[1].predict_latent(queries()), refits[0].predict_latent(queries())):
        np.testing.assert_array_equal(got, want)

    classifier = MechanismClassifier().fit(X, table["mechanism"].to_numpy())
    original = classifier.model_.base_estimator_.estimators_[0].kernel_
    rebuilt = FittedClassifier.from_estimator(classifier).binaries[0].kernel.to_sklearn()
    target = (table["mechanism"].to_numpy()[rows] == classifier.classes_[0]).astype(int)
    Zb = classifier.scaler_.transform(X[rows])
    binaries = [BinaryLaplaceGP.from_sklearn(GaussianProcessClassifier(kernel=k, optimizer=None).fit(Zb, target)
                                             .base_estimator_) for k in (original, rebuilt)]
    Zq = classifier.scaler_.transform(queries())
    np.testing.assert_array_equal(binaries[1].proba(Zq), binaries[0].proba(Zq))


def test_kernel_of_another_form_is_refused():
    from sklearn.gaussian_process.kernels import RBF

    with pytest.raises(TypeError, match="not a kernel"):
        GPKernel.from_sklearn(RBF(1.0))


# -- the logistic and Bayesian polynomial families ---------------------------------------------------------------


@pytest.mark.parametrize("mechanisms", [("R", "P"), ("R", "P", "B"), ("R", "P", "B", "I")])
def test_fitted_logistic_predicts_as_the_estimator_to_the_last_bit(synthetic_store, mechanisms):
    table = training_table(root=synthetic_store)
    table = table[table["mechanism"].isin(mechanisms)]
    estimator = MechanismClassifier("logistic").fit(design_matrix(table), table["mechanism"].to_numpy())
    fitted = fitted_form(estimator)
    assert isinstance(fitted, FittedLogistic) and fitted.coef.shape[0] == (1 if len(mechanisms) == 2 else
                                                                           len(mechanisms))
    X = queries()
    want = estimator.predict_proba(X)
    assert want.min() < 0.2 and want.max() > 0.8                     # probabilities far from even
    np.testing.assert_array_equal(fitted.predict_proba(X), want)
    np.testing.assert_array_equal(fitted.predict(X), estimator.predict(X))
    np.testing.assert_array_equal(fitted.classes_, estimator.classes_)


def test_fitted_logistic_of_one_mechanism_is_certain():
    X = np.random.default_rng(0).uniform(size=(6, 3))
    fitted = fitted_form(MechanismClassifier("logistic").fit(X, ["P"] * 6))
    assert isinstance(fitted, FittedLogistic) and fitted.predict(X[:2]).tolist() == ["P", "P"]
    np.testing.assert_array_equal(fitted.predict_proba(X[:2]), [[1.0], [1.0]])


@pytest.mark.parametrize("target, link", [("E_m", "logit"), ("E_K", "logit"), ("E_m", "identity")])
def test_fitted_polynomial_regressor_predicts_as_the_estimator_to_the_last_bit(synthetic_store, target, link):
    table = training_table(root=synthetic_store)
    estimator = EfficiencyRegressor("bayesian_polynomial", link=link).fit(design_matrix(table),
                                                                         table[target].to_numpy())
    fitted = fitted_form(estimator)
    assert isinstance(fitted, FittedPolynomialRegressor)
    assert_regressor_predicts_as(fitted, estimator)
    with pytest.raises(ValueError, match="finite"):
        fitted.predict(np.array([[0.5, np.inf, 30.0]]))
    with pytest.raises(ValueError, match="finite"):                     # its square overflows; scikit-learn refuses
        fitted.predict(np.array([[0.5, 1e160, 30.0]]))
    with pytest.raises(ValueError, match="infinity"), np.errstate(over="ignore"):
        estimator.predict(np.array([[0.5, 1e160, 30.0]]))


# -- the random forests ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("mechanisms", [("R", "P"), ("R", "P", "B", "I")])
def test_fitted_forest_classifier_predicts_as_the_estimator_to_the_last_bit(synthetic_store, mechanisms):
    table = training_table(root=synthetic_store)
    table = table[table["mechanism"].isin(mechanisms)]
    estimator = MechanismClassifier("random_forest", n_estimators=50).fit(design_matrix(table),
                                                                         table["mechanism"].to_numpy())
    fitted = fitted_form(estimator)
    assert isinstance(fitted, FittedForestClassifier) and fitted.trees.n_trees == 50
    X = queries()
    want = estimator.predict_proba(X)
    assert len(np.unique(want.round(6))) > 10                          # the trees disagree: sums of many fractions
    np.testing.assert_array_equal(fitted.predict_proba(X), want)
    np.testing.assert_array_equal(fitted.predict(X), estimator.predict(X))
    np.testing.assert_array_equal(fitted.classes_, estimator.classes_)


def test_fitted_forest_classifier_of_one_mechanism_is_certain():
    X = np.random.default_rng(0).uniform(size=(6, 3))
    fitted = fitted_form(MechanismClassifier("random_forest", n_estimators=5).fit(X, ["I"] * 6))
    assert isinstance(fitted, FittedForestClassifier) and fitted.trees is None
    assert fitted.predict(X[:2]).tolist() == ["I", "I"]
    np.testing.assert_array_equal(fitted.predict_proba(X[:2]), [[1.0], [1.0]])


@pytest.mark.parametrize("target, link", [("E_m", "logit"), ("E_K", "logit"), ("E_m", "identity")])
def test_fitted_forest_regressor_predicts_as_the_estimator_to_the_last_bit(synthetic_store, target, link):
    table = training_table(root=synthetic_store)
    estimator = EfficiencyRegressor("random_forest", n_estimators=50, link=link).fit(design_matrix(table),
                                                                                    table[target].to_numpy())
    fitted = fitted_form(estimator)
    assert isinstance(fitted, FittedForestRegressor) and fitted.trees.n_trees == 50
    assert_regressor_predicts_as(fitted, estimator)
    with pytest.raises(ValueError, match="finite"):
        fitted.predict(np.array([[0.5, np.nan, 30.0]]))


def test_points_at_the_splits_descend_as_in_the_estimator(synthetic_store):
    # inputs put at the thresholds, within the rounding of their way there and back: the trees compare an input in
    # single precision, so a descent that compared the input before its rounding to single precision parts from
    # scikit-learn's here (it does not at random points)
    table = training_table(root=synthetic_store)
    X = design_matrix(table)
    estimator = EfficiencyRegressor("random_forest", n_estimators=20).fit(X, table["E_K"].to_numpy())
    fitted = fitted_form(estimator)
    inner = fitted.trees.left >= 0
    feature, threshold = fitted.trees.feature[inner], fitted.trees.threshold[inner]
    scale, mean = estimator.scaler_.scale_, estimator.scaler_.mean_
    Z = np.tile(np.median(estimator.scaler_.transform(X), axis=0), (len(feature), 1))
    Z[np.arange(len(feature)), feature] = threshold
    on_split = Z * scale + mean
    for got, want in zip(fitted.predict_latent(on_split), estimator.predict_latent(on_split)):
        np.testing.assert_array_equal(got, want)


def forests_of_three_inputs(n_estimators: int = 20):
    """A forest regressor (logit link) and classifier fitted to 300 points where all three inputs vary (θ/φ
    0.33-1.33, S/r 2-14, φ 20-35 deg in four values), with the design matrix."""
    rng = np.random.default_rng(3)
    X = np.column_stack([rng.uniform(0.33, 1.33, 300), rng.uniform(2.0, 14.0, 300),
                         rng.choice([20.0, 25.0, 30.0, 35.0], 300)])
    E = np.clip(1.0 / (1.0 + np.exp(X[:, 1] - 8.0 + 4.0 * X[:, 0] - X[:, 2] / 10.0)) + rng.normal(0, 0.05, 300),
                0.01, 0.99)
    mechanisms = np.where(E > 0.7, "R", np.where(E > 0.4, "P", np.where(X[:, 2] > 27.0, "B", "I")))
    regressor = EfficiencyRegressor("random_forest", n_estimators=n_estimators).fit(X, E)
    classifier = MechanismClassifier("random_forest", n_estimators=n_estimators).fit(X, mechanisms)
    return X, regressor, classifier


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_points_on_a_line_descend_as_in_the_estimator(axis):
    # a query's openings lie on a line (one θ/φ and φ, S/r rising): the descent by ranges of points must reach each
    # point's leaf, here on lines along each input through the trees' splits on it (each split's threshold, and the
    # single-precision numbers either side of it) and with repeated points, the other inputs at training points'
    X, regressor, classifier = forests_of_three_inputs()
    fitted = fitted_form(regressor)
    trees = fitted.trees
    inner = (trees.left >= 0) & (trees.feature == axis)
    at = trees.threshold[inner].astype(np.float32)
    along = np.concatenate([at, np.nextafter(at, np.float32(-np.inf)), np.nextafter(at, np.float32(np.inf)),
                            np.linspace(-3.0, 3.0, 101), at[:5]])
    scale, mean = regressor.scaler_.scale_, regressor.scaler_.mean_
    reached = np.zeros(len(trees.left), dtype=bool)
    for row in regressor.scaler_.transform(X[:12]):
        Z = np.tile(row, (len(along), 1))
        Z[:, axis] = np.sort(along)
        line = Z * scale + mean
        Z32 = np.ascontiguousarray(fitted.scaler_.transform(line), dtype=np.float32)
        assert line_axis(Z32) == axis
        np.testing.assert_array_equal(
            forest_leaves_along(trees.left, trees.right, trees.feature, trees.threshold, trees.roots, Z32, axis,
                                trees.most_nodes),
            forest_leaves(trees.left, trees.right, trees.feature, trees.threshold, trees.roots, Z32))
        for got, want in zip(fitted.predict_latent(line), regressor.predict_latent(line)):
            np.testing.assert_array_equal(got, want)
        np.testing.assert_array_equal(fitted_form(classifier).predict_proba(line), classifier.predict_proba(line))
        reached |= np.asarray(regressor.model_.decision_path(Z32)[0].sum(axis=0)).ravel() > 0
    assert reached[inner].mean() > 0.5                  # the lines pass through most of the splits on their input


def test_a_single_point_predicts_as_in_the_estimator():
    X, regressor, classifier = forests_of_three_inputs()
    for x in X[:20]:
        for got, want in zip(fitted_form(regressor).predict_latent(x[None, :]), regressor.predict_latent(x[None, :])):
            np.testing.assert_array_equal(got, want)
        np.testing.assert_array_equal(fitted_form(classifier).predict_proba(x[None, :]),
                                      classifier.predict_proba(x[None, :]))


def test_only_rows_on_a_rising_line_take_the_descent_by_ranges(monkeypatch):
    import designkit.fitted_forest as fitted_forest

    line = np.column_stack([np.full(5, 0.5), np.arange(5.0), np.full(5, 30.0)]).astype(np.float32)
    assert line_axis(line) == 1
    assert line_axis(np.repeat(line[:1], 3, axis=0)) == 0               # one point repeated: any axis is a line
    assert line_axis(line[::-1]) is None                                # falling
    bent = line.copy()
    bent[2, 0] = 0.6
    assert line_axis(bent) is None                                      # two inputs vary
    assert line_axis(line[:1]) == 0                                     # one point
    assert line_axis(line[:0]) is None

    X, regressor, _ = forests_of_three_inputs(5)
    fitted = fitted_form(regressor)
    openings = np.column_stack([np.full(50, 0.8), np.linspace(2.0, 14.0, 50), np.full(50, 25.0)])
    want_line, want_scattered = regressor.predict_latent(openings), regressor.predict_latent(X)

    def refuse(*args):
        raise AssertionError("this kernel must not be used here")

    monkeypatch.setattr(fitted_forest, "forest_leaves", refuse)          # a line takes the descent by ranges
    for got, want in zip(fitted.predict_latent(openings), want_line):
        np.testing.assert_array_equal(got, want)
    monkeypatch.undo()
    monkeypatch.setattr(fitted_forest, "forest_leaves_along", refuse)    # scattered points, one at a time
    for got, want in zip(fitted.predict_latent(X), want_scattered):
        np.testing.assert_array_equal(got, want)
    with pytest.raises(ValueError, match="single precision"):
        fitted.predict_latent(np.array([[0.5, 1e300, 30.0]]))
