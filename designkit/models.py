"""Surrogate estimators over the design coordinates (θ/φ, S/r, φ), in scikit-learn's conventions.

:class:`MechanismClassifier` gives the probability of each clogging mechanism (R, P, B, I; article Fig. 15);
:class:`EfficiencyRegressor` gives the mean and standard deviation of an efficiency (E_m, Eq. 9, or E_K,
Eq. 8). Each wraps one of a few model families, named by ``family``; which family serves the design
guidance is decided by :mod:`designkit.selection` (cross-validation that leaves out whole θ/φ values).

The inputs are the columns of :data:`FEATURES`: θ/φ [-], S/r [-], φ [deg]. They are standardised inside
the estimators; a column with a single sampled value (φ in a release at one material) is left centred,
so it does not move a prediction.

The estimators fit and predict with one BLAS thread (:func:`one_blas_thread`): their matrices have a few hundred
rows at most, too few for threads to help, and on a loaded machine (more runnable threads than cores) the
threads' waiting for each other made a Gaussian-process fit several times slower.

Families
--------
classifier: ``"gaussian_process"`` (one-vs-rest Laplace GP, anisotropic RBF), ``"logistic"`` (multinomial
logistic regression on degree-2 polynomial features), ``"random_forest"``.
regressor: ``"gaussian_process"`` (anisotropic RBF + white noise, so replicate runs set the noise level),
``"bayesian_polynomial"`` (Bayesian ridge on degree-2 polynomial features), ``"random_forest"`` (spread of
the trees as the uncertainty).

Links
-----
E_m and E_K are fractions. An :class:`EfficiencyRegressor` with ``link="logit"`` fits the family to
z = logit(clip(y, ε, 1 − ε)), ε = :data:`FRACTION_CLIP`, and maps back with the logistic function: its
prediction (the back-transformed latent mean, i.e. the median of the predictive distribution) and every
interval ``expit(μ ± c σ)`` lie inside (0, 1) whatever the data or the slope. σ is then a standard deviation
of z, and an interval's coverage is that of the latent interval (the map is monotone), so a calibration
factor on σ keeps its meaning. ``link="identity"`` (the default of the class; the surrogates of a release use
"logit") fits y itself.

The coordinates, the links and :func:`one_blas_thread` are defined in :mod:`designkit.common`, which answers from
fitted models import without scikit-learn, and re-exported here; the fitted models of every family predict as
plain arrays (:mod:`designkit.fitted`, :mod:`designkit.fitted_linear`, :mod:`designkit.fitted_forest`).
"""

from __future__ import annotations

import numpy as np
from sklearn.base import BaseEstimator, ClassifierMixin, RegressorMixin
from sklearn.ensemble import RandomForestClassifier, RandomForestRegressor
from sklearn.gaussian_process import GaussianProcessClassifier, GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel
from sklearn.linear_model import BayesianRidge, LogisticRegression
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import PolynomialFeatures, StandardScaler
from sklearn.utils.multiclass import unique_labels
from sklearn.utils.validation import check_is_fitted, validate_data

from .common import (CLASSIFIER_FAMILIES, FEATURES, FRACTION_CLIP, LINKS, MECHANISMS,  # noqa: F401
                     REGRESSOR_FAMILIES, Z90, LatentPrediction, link_forward, link_inverse, one_blas_thread)

__all__ = ["FEATURES", "MECHANISMS", "Z90", "CLASSIFIER_FAMILIES", "REGRESSOR_FAMILIES", "LINKS", "FRACTION_CLIP",
           "MechanismClassifier", "EfficiencyRegressor", "one_blas_thread", "link_forward", "link_inverse",
           "classifier_kernel", "regressor_kernel"]


def _rbf(n_features: int, length_scale=None):
    # inputs are standardised; a length scale under 0.5 standard deviations would let the model fall back
    # to its prior between neighbouring sampled openings (S/r is sampled every ~0.3 standard deviations)
    return RBF(length_scale=np.ones(n_features) if length_scale is None else length_scale,
               length_scale_bounds=(0.5, 1e3))


def classifier_kernel(n_features: int, constant=1.0, length_scale=None):
    """The Gaussian-process classifier's kernel c · RBF(ℓ) over standardised inputs, within the bounds its fit
    searches; the hyper-parameters c [-] and ℓ [-] (one per input) default to where the fit starts."""
    return ConstantKernel(constant, (1e-2, 1e2)) * _rbf(n_features, length_scale)


def regressor_kernel(n_features: int, constant=0.1, length_scale=None, noise_level=1e-3):
    """The Gaussian-process regressor's kernel c · RBF(ℓ) + white noise σ_n² over standardised inputs, within the
    bounds its fit searches; the hyper-parameters default to where the fit starts."""
    return (ConstantKernel(constant, (1e-3, 1e1)) * _rbf(n_features, length_scale)
            + WhiteKernel(noise_level, (1e-6, 1e0)))


def _classifier_of(family: str, n_features: int, random_state, n_estimators: int = 200):
    if family == "gaussian_process":
        return GaussianProcessClassifier(kernel=classifier_kernel(n_features), random_state=random_state)
    if family == "logistic":
        return make_pipeline(PolynomialFeatures(2), StandardScaler(), LogisticRegression(C=1.0, max_iter=2000))
    if family == "random_forest":
        return RandomForestClassifier(n_estimators=n_estimators, min_samples_leaf=2, random_state=random_state)
    raise ValueError(f"family must be one of {CLASSIFIER_FAMILIES}, got {family!r}")


def _regressor_of(family: str, n_features: int, random_state, n_estimators: int = 200, n_restarts: int = 2):
    if family == "gaussian_process":
        return GaussianProcessRegressor(kernel=regressor_kernel(n_features), normalize_y=True,
                                        n_restarts_optimizer=n_restarts, random_state=random_state)
    if family == "bayesian_polynomial":
        return make_pipeline(PolynomialFeatures(2), StandardScaler(), BayesianRidge())
    if family == "random_forest":
        return RandomForestRegressor(n_estimators=n_estimators, min_samples_leaf=2, random_state=random_state)
    raise ValueError(f"family must be one of {REGRESSOR_FAMILIES}, got {family!r}")


class MechanismClassifier(ClassifierMixin, BaseEstimator):
    """Probabilities of the clogging mechanisms over the design coordinates.

    family (str): one of :data:`CLASSIFIER_FAMILIES`.
    random_state (int | None): seed of the family's randomness (forest bootstraps, GP optimiser restarts).
    n_estimators (int): trees of the ``random_forest`` family (unused by the others).

    Learned: ``classes_`` (labels seen in fit, sorted), ``scaler_`` (the input standardisation),
    ``model_`` (the fitted family; None when fit saw a single class, which is then predicted with
    probability one), ``n_features_in_``.
    """

    def __init__(self, family: str = "gaussian_process", random_state: int | None = 0, n_estimators: int = 200):
        self.family = family
        self.random_state = random_state
        self.n_estimators = n_estimators

    def fit(self, X, y):
        X, y = validate_data(self, X, y, dtype=np.float64)
        self.classes_ = unique_labels(y)
        self.scaler_ = StandardScaler().fit(X)
        Z = self.scaler_.transform(X)
        if len(self.classes_) == 1:
            _classifier_of(self.family, X.shape[1], self.random_state, self.n_estimators)  # reject an unknown family
            self.model_ = None
        else:
            with one_blas_thread():
                self.model_ = _classifier_of(self.family, X.shape[1], self.random_state, self.n_estimators).fit(Z, y)
        return self

    def predict_proba(self, X) -> np.ndarray:
        """(n, n_classes) probabilities, columns in the order of ``classes_``."""
        check_is_fitted(self)
        X = validate_data(self, X, dtype=np.float64, reset=False)
        if self.model_ is None:
            return np.ones((X.shape[0], 1))
        with one_blas_thread():
            return self.model_.predict_proba(self.scaler_.transform(X))

    def predict(self, X) -> np.ndarray:
        """The most probable mechanism of each row."""
        check_is_fitted(self)
        return self.classes_[np.argmax(self.predict_proba(X), axis=1)]

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.classifier_tags.poor_score = True
        return tags


class EfficiencyRegressor(LatentPrediction, RegressorMixin, BaseEstimator):
    """Central value and uncertainty of an efficiency (E_m or E_K) over the design coordinates.

    family (str): one of :data:`REGRESSOR_FAMILIES`.
    random_state (int | None): seed of the family's randomness.
    n_estimators (int): trees of the ``random_forest`` family; n_restarts (int): restarts of the optimiser of
        the ``gaussian_process`` family's kernel hyper-parameters, from random starts (each unused by the others).
    link (str): "identity" or "logit" (module docstring, Links): the space the family is fitted in.
    kernel (sklearn kernel | None): ``gaussian_process`` only: a fitted kernel to use as is (no optimiser), as
        the bootstrap refits of :mod:`designkit.surrogate` do; None fits the hyper-parameters.

    Learned: ``scaler_``, ``model_``, ``n_features_in_``. ``predict(X)`` is the central value (the inverse link
    of the latent mean); ``predict(X, return_std=True)`` returns ``(centre, std)`` with std the predictive
    standard deviation of the latent value (observation noise included; the unit of y for the identity link);
    :meth:`predict_latent` gives the latent mean and σ, :meth:`predict_interval` an interval on y's scale.
    """

    def __init__(self, family: str = "gaussian_process", random_state: int | None = 0, n_estimators: int = 200,
                 n_restarts: int = 2, link: str = "identity", kernel=None):
        self.family = family
        self.random_state = random_state
        self.n_estimators = n_estimators
        self.n_restarts = n_restarts
        self.link = link
        self.kernel = kernel

    def fit(self, X, y):
        X, y = validate_data(self, X, y, dtype=np.float64, y_numeric=True)
        z = link_forward(y, self.link)
        self.scaler_ = StandardScaler().fit(X)
        with one_blas_thread():
            model = _regressor_of(self.family, X.shape[1], self.random_state, self.n_estimators, self.n_restarts)
            if self.kernel is not None and self.family == "gaussian_process":
                model.set_params(kernel=self.kernel, optimizer=None, n_restarts_optimizer=0)
            self.model_ = model.fit(self.scaler_.transform(X), z)
        return self

    def predict_latent(self, X, return_std: bool = True):
        """Latent (link-space) mean and standard deviation (std None unless ``return_std``)."""
        check_is_fitted(self)
        X = validate_data(self, X, dtype=np.float64, reset=False)
        with one_blas_thread():
            if return_std:
                return self._predict(self.scaler_.transform(X), True)
            return self._predict(self.scaler_.transform(X), False), None

    def _predict(self, Z, return_std: bool):
        if not return_std:
            return self.model_.predict(Z)
        if self.family == "random_forest":
            trees = np.stack([tree.predict(Z) for tree in self.model_.estimators_])
            return trees.mean(axis=0), trees.std(axis=0)
        if self.family == "gaussian_process":
            return self.model_.predict(Z, return_std=True)
        # Bayesian ridge sits at the end of its pipeline
        features = self.model_[:-1].transform(Z)
        return self.model_[-1].predict(features, return_std=True)

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.regressor_tags.poor_score = True
        return tags
