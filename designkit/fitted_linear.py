"""The fitted polynomial families of a surrogate as plain arrays, predicting with numpy and scipy alone.

Two families of :mod:`designkit.models` are linear in degree-2 polynomial features of the standardised inputs:
the ``"logistic"`` mechanism classifier (multinomial logistic regression) and the ``"bayesian_polynomial"``
efficiency regressor (Bayesian ridge). Each is a pipeline: the estimator's input standardisation z = (x − m)/s,
the polynomial features φ(z) (1, z_i, z_i z_j), their standardisation f = (φ − m_f)/s_f, then

- logistic: the scores f Wᵀ + b of each class, P = softmax(scores) for three classes or more, (1 − p, p) with
  p = expit(score) for two (:class:`FittedLogistic`);
- Bayesian ridge: the latent mean f w + b and σ² = (f − f_0) Σ (f − f_0)ᵀ + 1/α, with Σ the posterior covariance of
  the weights, f_0 the features' offset of the fit and α the noise precision (:class:`FittedPolynomialRegressor`).

They predict with the operations of scikit-learn's own predictions, on the same arrays and in the same order, so
the same numbers to the last bit (tests/designkit/test_fitted.py compares them with the installed scikit-learn).
With the Gaussian processes of :mod:`designkit.fitted` and the forests of :mod:`designkit.fitted_forest` they let
the model cache (:mod:`designkit.model_cache`) hold every family; fitting needs scikit-learn, predicting does not.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.special import expit

from .common import LatentPrediction, Standardisation, checked_inputs, one_blas_thread

__all__ = ["PolynomialFeatures", "FittedLogistic", "FittedPolynomialRegressor", "LOGISTIC", "BAYESIAN_POLYNOMIAL"]

LOGISTIC = "logistic"
BAYESIAN_POLYNOMIAL = "bayesian_polynomial"


@dataclass(frozen=True)
class PolynomialFeatures:
    """Polynomial features of standardised inputs, then standardised: f = (φ(z) − mean_) / scale_.

    powers (p, d) int: the power of each input in each feature (scikit-learn's ``powers_``; a row of zeros is the
    constant 1); mean_, scale_ (p,): the features' standardisation (a constant feature has scale 1).
    """

    powers: np.ndarray
    mean_: np.ndarray
    scale_: np.ndarray

    @classmethod
    def from_pipeline(cls, pipeline) -> "PolynomialFeatures":
        """From a fitted pipeline of PolynomialFeatures and StandardScaler (and an estimator) of designkit.models."""
        polynomial, scaler = pipeline[0], pipeline[1]
        return cls(np.asarray(polynomial.powers_, dtype=np.int64), np.asarray(scaler.mean_, dtype=float),
                   np.asarray(scaler.scale_, dtype=float))

    def transform(self, Z: np.ndarray) -> np.ndarray:
        """(m, p) standardised features of standardised inputs Z (m, d); each product taken factor by factor from
        1, as scikit-learn multiplies them (a product of two numbers is the same either way round)."""
        features = np.empty((Z.shape[0], self.powers.shape[0]))
        with np.errstate(over="ignore"):             # refused below
            for k, row in enumerate(self.powers):
                column = np.ones(Z.shape[0])
                for j, power in enumerate(row):
                    for _ in range(int(power)):
                        column = column * Z[:, j]
                features[:, k] = column
            features = (features - self.mean_) / self.scale_
        if not np.isfinite(features).all():   # as scikit-learn's scaler refuses features that overflow
            raise ValueError("the polynomial features of these inputs are not finite numbers")
        return features


class FittedLogistic:
    """The logistic mechanism classifier, fitted: probabilities of the mechanisms over (θ/φ, S/r, φ).

    classes_ (array of str): the mechanisms seen in the fit, sorted; scaler_
    (:class:`designkit.common.Standardisation`); features (:class:`PolynomialFeatures` | None); coef (c, p) and
    intercept (c,): the class scores' weights, one row for two classes; None for a single class (then predicted
    with probability one).
    """

    family = LOGISTIC

    def __init__(self, classes, scaler, features: PolynomialFeatures | None, coef, intercept):
        self.classes_ = np.asarray(classes)
        self.scaler_ = scaler
        self.features, self.coef, self.intercept = features, coef, intercept
        self.n_features_in_ = len(scaler.mean_)

    @classmethod
    def from_estimator(cls, estimator) -> "FittedLogistic":
        """From a fitted :class:`designkit.models.MechanismClassifier` of the logistic family."""
        scaler = Standardisation.from_scaler(estimator.scaler_)
        if estimator.model_ is None:
            return cls(estimator.classes_, scaler, None, None, None)
        logistic = estimator.model_[-1]
        return cls(estimator.classes_, scaler, PolynomialFeatures.from_pipeline(estimator.model_),
                   np.asarray(logistic.coef_, dtype=float), np.asarray(logistic.intercept_, dtype=float))

    def predict_proba(self, X) -> np.ndarray:
        """(n, n_classes) probabilities, columns in the order of ``classes_``."""
        X = checked_inputs(X, self.n_features_in_)
        if self.coef is None:
            return np.ones((X.shape[0], 1))
        with one_blas_thread():
            scores = self.features.transform(self.scaler_.transform(X)) @ self.coef.T + self.intercept
            if scores.shape[1] == 1:
                p = expit(scores.reshape(-1))
                return np.stack([1 - p, p], axis=1)
            scores -= np.max(scores, axis=1).reshape((-1, 1))
            np.exp(scores, out=scores)
            scores /= np.sum(scores, axis=1).reshape((-1, 1))
            return scores

    def predict(self, X) -> np.ndarray:
        """The most probable mechanism of each row."""
        return self.classes_[np.argmax(self.predict_proba(X), axis=1)]


class FittedPolynomialRegressor(LatentPrediction):
    """The Bayesian polynomial efficiency regressor, fitted (see :class:`designkit.models.EfficiencyRegressor`).

    link (str): "identity" or "logit"; scaler_ (:class:`designkit.common.Standardisation`); features
    (:class:`PolynomialFeatures`); coef (p,), intercept: the posterior mean of the weights; offset (p,): the
    features' mean removed in the fit (f_0); sigma (p, p): the weights' posterior covariance Σ; alpha: the
    noise precision α [1/latent²].
    """

    family = BAYESIAN_POLYNOMIAL

    def __init__(self, link: str, scaler, features: PolynomialFeatures, coef, intercept, offset, sigma, alpha):
        self.link, self.scaler_, self.features = link, scaler, features
        self.coef, self.intercept = coef, np.float64(intercept)
        self.offset, self.sigma, self.alpha = offset, sigma, np.float64(alpha)
        self.n_features_in_ = len(scaler.mean_)

    @classmethod
    def from_estimator(cls, estimator) -> "FittedPolynomialRegressor":
        """From a fitted :class:`designkit.models.EfficiencyRegressor` of the Bayesian polynomial family."""
        ridge = estimator.model_[-1]
        return cls(estimator.link, Standardisation.from_scaler(estimator.scaler_),
                   PolynomialFeatures.from_pipeline(estimator.model_), np.asarray(ridge.coef_, dtype=float),
                   ridge.intercept_, np.asarray(ridge.X_offset_, dtype=float), np.asarray(ridge.sigma_, dtype=float),
                   ridge.alpha_)

    def predict_latent(self, X, return_std: bool = True):
        """Latent (link-space) mean and standard deviation (std None unless ``return_std``)."""
        X = checked_inputs(X, self.n_features_in_)
        with one_blas_thread():
            features = self.features.transform(self.scaler_.transform(X))
            mean = features @ self.coef + self.intercept
            if not return_std:
                return mean, None
            centred = features - self.offset
            return mean, np.sqrt((np.dot(centred, self.sigma) * centred).sum(axis=1) + (1.0 / self.alpha))
