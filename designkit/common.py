"""What the estimators of :mod:`designkit.models` and their fitted forms (:mod:`designkit.fitted`,
:mod:`designkit.fitted_linear`) share, without scikit-learn: the design coordinates, the mechanism labels, the
names of the model families, the links of the efficiency regressors and the regressors' predictions read from
their link space (:class:`LatentPrediction`), the temperature scaling of mechanism probabilities, the
one-BLAS-thread context and the input standardisation of fitted models with the check of their inputs.

Kept apart from :mod:`designkit.models`, which imports scikit-learn (about 1.5 s of a cold start on two cores),
so that the modules that need only these names do not import it. :mod:`designkit.models` re-exports every name
here but the temperature scaling (:mod:`designkit.selection` exports it, with its fit); its module docstring
describes the links.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dem.measurements import MECHANISMS  # R, P, B, I (Fig. 15): the labels the engine gives the runs

__all__ = ["FEATURES", "MECHANISMS", "CLASSIFIER_FAMILIES", "REGRESSOR_FAMILIES", "Z90", "LINKS", "FRACTION_CLIP",
           "link_forward", "link_inverse", "apply_temperature", "check_temperature", "one_blas_thread",
           "Standardisation", "checked_inputs", "LatentPrediction"]

FEATURES = ("theta_over_phi", "s_over_r", "phi")
CLASSIFIER_FAMILIES = ("gaussian_process", "logistic", "random_forest")  # of designkit.models
REGRESSOR_FAMILIES = ("gaussian_process", "bayesian_polynomial", "random_forest")
Z90 = 1.6448536269514722  # a 90 % interval is mean ± Z90 σ (normal quantile 0.95)
LINKS = ("identity", "logit")
# a fraction is clipped to [ε, 1 − ε] before its logit: logit(0.98) = 3.9, so a run that kept everything does not
# pull the latent curve far out, and the noise of a value near 0 or 1 does not dominate the fit (on the synthetic
# linear truth of the tests ε = 0.005 doubled the leave-one-slope-out RMSE); predictions stay within (0, 1), and
# near [0.02, 0.98] at the data: a retention of 0.98 or more reads as 0.98
FRACTION_CLIP = 0.02


def link_forward(y, link: str) -> np.ndarray:
    """y in the space the regressor fits: y itself ("identity") or logit(clip(y, ε, 1 − ε)) ("logit")."""
    y = np.asarray(y, dtype=float)
    if link == "identity":
        return y
    if link == "logit":
        c = np.clip(y, FRACTION_CLIP, 1.0 - FRACTION_CLIP)
        return np.log(c) - np.log1p(-c)
    raise ValueError(f"link must be one of {LINKS}, got {link!r}")


def link_inverse(z, link: str) -> np.ndarray:
    """The inverse of :func:`link_forward` (the logistic function for "logit"), without the clipping."""
    z = np.asarray(z, dtype=float)
    if link == "identity":
        return z
    if link == "logit":
        return 0.5 * (1.0 + np.tanh(0.5 * z))  # expit, without overflow warnings
    raise ValueError(f"link must be one of {LINKS}, got {link!r}")


def _check_probabilities(proba) -> np.ndarray:
    proba = np.asarray(proba, float)
    if proba.ndim != 2 or proba.shape[1] != len(MECHANISMS) or not np.all(np.isfinite(proba)) or np.any(proba < 0):
        raise ValueError(f"proba must be an (n, {len(MECHANISMS)}) array of finite probabilities >= 0 "
                         f"(columns {', '.join(MECHANISMS)}), got shape {proba.shape}")
    return proba


def check_temperature(temperature) -> float:
    """``temperature`` when it is a finite number > 0, else ValueError naming it."""
    if isinstance(temperature, (bool, np.bool_)) or not (isinstance(temperature, (int, float, np.integer, np.floating))
                                                         and math.isfinite(temperature) and temperature > 0):
        raise ValueError(f"temperature must be a finite number > 0, got {temperature!r}")
    return temperature


def apply_temperature(proba: np.ndarray, temperature: float) -> np.ndarray:
    """Probabilities p_T ∝ p^(1/T) over the letters of non-zero probability, each row summing to 1: a letter of
    probability 0 (one its model never saw) stays at 0 at any temperature."""
    check_temperature(temperature)
    proba = _check_probabilities(proba)
    with np.errstate(divide="ignore"):
        z = np.log(proba) / float(temperature)  # -inf where p = 0
    top = z.max(axis=1, keepdims=True)
    z = np.exp(z - np.where(np.isfinite(top), top, 0.0))
    total = z.sum(axis=1, keepdims=True)
    return np.where(total > 0, z / np.where(total > 0, total, 1.0), 1.0 / len(MECHANISMS))


@dataclass(frozen=True)
class Standardisation:
    """The input standardisation of a fitted model: z = (x − mean_) / scale_, per input (θ/φ [-], S/r [-],
    φ [deg]); named as scikit-learn's StandardScaler names them."""

    mean_: np.ndarray
    scale_: np.ndarray

    @classmethod
    def from_scaler(cls, scaler) -> "Standardisation":
        """The standardisation of a fitted scikit-learn StandardScaler (its ``mean_`` and ``scale_``)."""
        return cls(np.asarray(scaler.mean_, dtype=float), np.asarray(scaler.scale_, dtype=float))

    def transform(self, X: np.ndarray) -> np.ndarray:
        return (X - self.mean_) / self.scale_


def checked_inputs(X, n_features: int) -> np.ndarray:
    """X as a 2-d float array of n_features columns of finite numbers, or ValueError."""
    X = np.asarray(X, dtype=np.float64)
    if X.ndim != 2 or X.shape[1] != n_features:
        raise ValueError(f"X must be a 2-d array of {n_features} columns, got shape {X.shape}")
    if not np.isfinite(X).all():
        raise ValueError("X must hold finite numbers only (no NaN or infinity)")
    return X


class LatentPrediction:
    """``predict`` and ``predict_interval`` of an efficiency regressor from its ``predict_latent(X, return_std)``
    (latent mean and σ in its link space) and its ``link``: shared by the estimators of :mod:`designkit.models` and
    their fitted forms."""

    def predict(self, X, return_std: bool = False):
        """The central value (inverse link of the latent mean); with ``return_std``, ``(centre, std)``, std the
        latent σ."""
        mean, std = self.predict_latent(X, return_std=return_std)
        centre = link_inverse(mean, self.link)
        return (centre, std) if return_std else centre

    def predict_interval(self, X, factor: float = 1.0, z: float = Z90):
        """(centre, low, high) on y's scale: the inverse link of μ and of μ ∓ z · factor · σ (90 % for the
        default z)."""
        mean, std = self.predict_latent(X)
        half = z * factor * std
        return (link_inverse(mean, self.link), link_inverse(mean - half, self.link),
                link_inverse(mean + half, self.link))


_CONTROLLER = None


def blas_controller():
    """The process's threadpoolctl controller of the BLAS thread pools (numpy's and scipy's OpenBLAS or MKL),
    found once per process (finding them costs milliseconds, more than a prediction)."""
    global _CONTROLLER
    if _CONTROLLER is None:
        from threadpoolctl import ThreadpoolController

        _CONTROLLER = ThreadpoolController()
    return _CONTROLLER


def one_blas_thread():
    """Context in which BLAS (numpy's and scipy's OpenBLAS or MKL) runs on one thread."""
    return blas_controller().limit(limits=1, user_api="blas")
