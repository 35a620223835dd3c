"""The fitted Gaussian processes of a surrogate as plain arrays, predicting with numpy and scipy alone.

The default families of :mod:`designkit.models` are Gaussian processes: the mechanism classifier is one binary
Laplace GP per mechanism (one-vs-rest; a single one for two mechanisms), each regressor a GP with white noise.
What a prediction needs from their fit is a few arrays and the kernel's hyper-parameters, all in the
standardised inputs (dimensionless):

- a binary Laplace GP classifier (:class:`BinaryLaplaceGP`): its training inputs, labels y (0 or 1), the
  posterior mode's π and √W and the Cholesky factor L of B = I + √W K √W (GPML Algorithm 3.1), and the kernel;
  P(class) is GPML Algorithm 3.2, the logistic integral approximated by five error functions (Williams & Barber
  1998), with the coefficients the fitting library used, recorded with the fit;
- a GP regressor (:class:`FittedRegressor`): its training inputs, the weights α = (K + σ_n² I)⁻¹ y, the Cholesky
  factor L of K + σ_n² I, the mean and standard deviation by which y was normalised, and the kernel.

The kernels are c · RBF(ℓ) (classifier) and c · RBF(ℓ) + σ_n² δ (regressor) (:class:`GPKernel`).
:class:`FittedClassifier` and :class:`FittedRegressor` hold these with the input standardisation and predict as
:class:`designkit.models.MechanismClassifier` and :class:`designkit.models.EfficiencyRegressor` of that family
do: the operations of scikit-learn's own predictions, on the same arrays and in the same order, so the same
numbers to the last bit (tests/designkit/test_fitted.py compares them with the installed scikit-learn). A
:class:`designkit.surrogate.Surrogate` keeps its Gaussian-process fits in this form and predicts from them;
fitting needs scikit-learn, predicting does not.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
from scipy.linalg import solve, solve_triangular
from scipy.spatial.distance import cdist
from scipy.special import erf

from .common import Z90, link_inverse, one_blas_thread

__all__ = ["GPKernel", "Standardisation", "BinaryLaplaceGP", "FittedClassifier", "FittedRegressor",
           "SurrogateFits", "fitted_form"]

GAUSSIAN_PROCESS = "gaussian_process"


class GPKernel:
    """c · RBF(ℓ), plus white noise σ_n² when ``noise_level`` is given, over standardised inputs.

    constant (float): c [-]; length_scale (array of one per input, or one): ℓ [-]; noise_level (float | None):
    σ_n² [-] (regressor), None for the classifier's kernel. k(x, x') = c exp(−|x/ℓ − x'/ℓ|² / 2), and
    + σ_n² where x and x' are the same training input (on the diagonal: :meth:`diag`).
    """

    def __init__(self, constant, length_scale, noise_level=None):
        self.constant = np.float64(constant)
        self.length_scale = np.squeeze(np.asarray(length_scale, dtype=float))
        self.noise_level = None if noise_level is None else np.float64(noise_level)

    def __call__(self, X: np.ndarray, Y: np.ndarray) -> np.ndarray:
        """(len(X), len(Y)) kernel between two sets of inputs (the white noise adds nothing between them)."""
        X = np.atleast_2d(X)
        rbf = np.exp(-0.5 * cdist(X / self.length_scale, Y / self.length_scale, metric="sqeuclidean"))
        return np.full((X.shape[0], Y.shape[0]), self.constant) * rbf

    def diag(self, X: np.ndarray) -> np.ndarray:
        """k(x, x) of each input: c, plus σ_n² with the white noise."""
        diagonal = np.full(X.shape[0], self.constant) * np.ones(X.shape[0])
        return diagonal if self.noise_level is None else diagonal + np.full(X.shape[0], self.noise_level)

    def to_sklearn(self):
        """The same kernel as the scikit-learn kernel of :mod:`designkit.models` it was fitted as (hyper-parameters
        and bounds), for the bootstrap refits that keep it."""
        from .models import classifier_kernel, regressor_kernel

        n = self.length_scale.size
        if self.noise_level is None:
            return classifier_kernel(n, self.constant, self.length_scale)
        return regressor_kernel(n, self.constant, self.length_scale, self.noise_level)

    @classmethod
    def from_sklearn(cls, kernel) -> "GPKernel":
        """The hyper-parameters of a fitted ConstantKernel * RBF, or (ConstantKernel * RBF) + WhiteKernel."""
        from sklearn.gaussian_process.kernels import RBF, ConstantKernel, Product, Sum, WhiteKernel

        noise = None
        if isinstance(kernel, Sum) and isinstance(kernel.k2, WhiteKernel):
            kernel, noise = kernel.k1, kernel.k2.noise_level
        if not (isinstance(kernel, Product) and isinstance(kernel.k1, ConstantKernel)
                and isinstance(kernel.k2, RBF)):
            raise TypeError(f"not a kernel of designkit's Gaussian processes: {kernel!r}")
        return cls(kernel.k1.constant_value, kernel.k2.length_scale, noise)


@dataclass(frozen=True)
class Standardisation:
    """The input standardisation of a fitted model: z = (x − mean_) / scale_, per input (θ/φ [-], S/r [-],
    φ [deg]); named as scikit-learn's StandardScaler names them."""

    mean_: np.ndarray
    scale_: np.ndarray

    def transform(self, X: np.ndarray) -> np.ndarray:
        return (X - self.mean_) / self.scale_


def _checked_inputs(X, n_features: int) -> np.ndarray:
    """X as a 2-d float array of n_features columns of finite numbers, or ValueError."""
    X = np.asarray(X, dtype=np.float64)
    if X.ndim != 2 or X.shape[1] != n_features:
        raise ValueError(f"X must be a 2-d array of {n_features} columns, got shape {X.shape}")
    if not np.isfinite(X).all():
        raise ValueError("X must hold finite numbers only (no NaN or infinity)")
    return X


class BinaryLaplaceGP:
    """A fitted binary Laplace Gaussian-process classifier (see the module docstring); inputs standardised.

    X_train (n, d), y_train (n,) of 0 and 1, pi (n,), W_sr (n,), L (n, n) lower triangular, kernel
    (:class:`GPKernel`), coefs and lambdas (5, 1): the error-function approximation of the logistic integral.
    """

    def __init__(self, X_train, y_train, pi, W_sr, L, kernel: GPKernel, coefs, lambdas):
        self.X_train, self.y_train, self.pi, self.W_sr, self.L = X_train, y_train, pi, W_sr, L
        self.kernel, self.coefs, self.lambdas = kernel, coefs, lambdas

    @classmethod
    def from_sklearn(cls, binary) -> "BinaryLaplaceGP":
        """From a fitted scikit-learn binary Laplace classifier (a GaussianProcessClassifier's base estimator of
        two classes, or one of its one-vs-rest estimators)."""
        from sklearn.gaussian_process._gpc import COEFS, LAMBDAS

        return cls(binary.X_train_, binary.y_train_, binary.pi_, binary.W_sr_, binary.L_,
                   GPKernel.from_sklearn(binary.kernel_), COEFS, LAMBDAS)

    def _integral(self, latent_mean: np.ndarray, latent_var: np.ndarray) -> np.ndarray:
        """P(class) from the latent mean and variance (GPML Algorithm 3.2, line 7)."""
        alpha = 1 / (2 * latent_var)
        gamma = self.lambdas * latent_mean
        integrals = (np.sqrt(np.pi / alpha) * erf(gamma * np.sqrt(alpha / (alpha + self.lambdas ** 2)))
                     / (2 * np.sqrt(latent_var * 2 * np.pi)))
        return (self.coefs * integrals).sum(axis=0) + 0.5 * self.coefs.sum()

    def proba(self, Z: np.ndarray) -> np.ndarray:
        """P(class) at standardised inputs Z (m, d), as scikit-learn's predict_proba(Z)[:, 1]."""
        K_star = self.kernel(self.X_train, Z)
        latent_mean = K_star.T.dot(self.y_train - self.pi)
        v = solve(self.L, self.W_sr[:, np.newaxis] * K_star)
        latent_var = self.kernel.diag(Z) - np.einsum("ij,ij->j", v, v)
        return self._integral(latent_mean, latent_var)

    def proba_from_kernel(self, K_star: np.ndarray, Z: np.ndarray) -> np.ndarray:
        """P(class) at Z (m, d) from the kernel between Z and the training inputs, ``K_star`` (m, n), given (the
        bootstrap refits, which share their query kernels): lines 4-7 of GPML Algorithm 3.2 with a triangular
        solve and the variance kept above 1e-12."""
        f_star = K_star @ (self.y_train - self.pi)
        v = solve_triangular(self.L, self.W_sr[:, None] * K_star.T, lower=True)
        var = np.maximum(self.kernel.diag(Z) - np.einsum("ij,ij->j", v, v), 1e-12)
        return self._integral(f_star, var)


class FittedClassifier:
    """The Gaussian-process mechanism classifier, fitted: probabilities of the mechanisms over (θ/φ, S/r, φ).

    classes_ (array of str): the mechanisms seen in the fit, sorted; scaler_ (:class:`Standardisation`);
    binaries (list of :class:`BinaryLaplaceGP` | None): one per class (one-vs-rest) for three classes or more, one
    for two, None for a single class (then predicted with probability one).
    """

    family = GAUSSIAN_PROCESS

    def __init__(self, classes, scaler: Standardisation, binaries):
        self.classes_ = np.asarray(classes)
        self.scaler_ = scaler
        self.binaries = binaries
        self.n_features_in_ = len(scaler.mean_)

    @classmethod
    def from_estimator(cls, estimator) -> "FittedClassifier":
        """From a fitted :class:`designkit.models.MechanismClassifier` of the Gaussian-process family."""
        scaler = Standardisation(estimator.scaler_.mean_, estimator.scaler_.scale_)
        if estimator.model_ is None:
            return cls(estimator.classes_, scaler, None)
        base = estimator.model_.base_estimator_
        binaries = base.estimators_ if len(estimator.classes_) > 2 else [base]
        return cls(estimator.classes_, scaler, [BinaryLaplaceGP.from_sklearn(b) for b in binaries])

    def predict_proba(self, X) -> np.ndarray:
        """(n, n_classes) probabilities, columns in the order of ``classes_`` (one-vs-rest probabilities
        normalised to sum to one)."""
        X = _checked_inputs(X, self.n_features_in_)
        if self.binaries is None:
            return np.ones((X.shape[0], 1))
        with one_blas_thread():
            Z = self.scaler_.transform(X)
            if len(self.binaries) == 1:
                p = self.binaries[0].proba(Z)
                return np.vstack((1 - p, p)).T
            Y = np.array([binary.proba(Z) for binary in self.binaries]).T
            row_sums = np.sum(Y, axis=1)[:, np.newaxis]
            np.divide(Y, row_sums, out=Y, where=row_sums != 0)
            return Y

    def predict(self, X) -> np.ndarray:
        """The most probable mechanism of each row."""
        return self.classes_[np.argmax(self.predict_proba(X), axis=1)]


class FittedRegressor:
    """A Gaussian-process efficiency regressor, fitted (see :class:`designkit.models.EfficiencyRegressor`).

    link (str): "identity" or "logit"; scaler_ (:class:`Standardisation`); X_train (n, d) standardised;
    alpha (n,); L (n, n) lower triangular; y_mean, y_std: the normalisation of the latent y; kernel
    (:class:`GPKernel`, with white noise).
    """

    family = GAUSSIAN_PROCESS

    def __init__(self, link: str, scaler: Standardisation, X_train, alpha, L, y_mean, y_std, kernel: GPKernel):
        self.link, self.scaler_ = link, scaler
        self.X_train, self.alpha, self.L = X_train, alpha, L
        self.y_mean, self.y_std = np.float64(y_mean), np.float64(y_std)
        self.kernel = kernel
        self.n_features_in_ = len(scaler.mean_)

    @classmethod
    def from_estimator(cls, estimator) -> "FittedRegressor":
        """From a fitted :class:`designkit.models.EfficiencyRegressor` of the Gaussian-process family."""
        gpr = estimator.model_
        if gpr.alpha_.ndim != 1:
            raise ValueError("a regressor of one target was expected")
        return cls(estimator.link, Standardisation(estimator.scaler_.mean_, estimator.scaler_.scale_),
                   gpr.X_train_, gpr.alpha_, gpr.L_, gpr._y_train_mean, gpr._y_train_std,
                   GPKernel.from_sklearn(gpr.kernel_))

    def predict(self, X, return_std: bool = False):
        """The central value (inverse link of the latent mean); with ``return_std``, ``(centre, std)``, std the
        latent σ."""
        mean, std = self.predict_latent(X, return_std=return_std)
        centre = link_inverse(mean, self.link)
        return (centre, std) if return_std else centre

    def predict_latent(self, X, return_std: bool = True):
        """Latent (link-space) mean and standard deviation (std None unless ``return_std``)."""
        X = _checked_inputs(X, self.n_features_in_)
        with one_blas_thread():
            Z = self.scaler_.transform(X)
            K_trans = self.kernel(Z, self.X_train)
            mean = self.y_std * (K_trans @ self.alpha) + self.y_mean
            if not return_std:
                return mean, None
            V = solve_triangular(self.L, K_trans.T, lower=True, check_finite=False)
            var = self.kernel.diag(Z).copy()
            var -= np.einsum("ij,ji->i", V.T, V)
            negative = var < 0
            if np.any(negative):
                warnings.warn("Predicted variances smaller than 0. Setting those variances to 0.")
                var[negative] = 0.0
            var = np.outer(var, self.y_std ** 2).reshape(*var.shape, -1)
            return mean, np.sqrt(np.squeeze(var, axis=1))

    def predict_interval(self, X, factor: float = 1.0, z: float = Z90):
        """(centre, low, high) on y's scale: the inverse link of μ and of μ ∓ z · factor · σ (90 % for the
        default z)."""
        mean, std = self.predict_latent(X)
        half = z * factor * std
        return (link_inverse(mean, self.link), link_inverse(mean - half, self.link),
                link_inverse(mean + half, self.link))


def fitted_form(estimator):
    """A fitted MechanismClassifier or EfficiencyRegressor of the Gaussian-process family as a
    :class:`FittedClassifier` or :class:`FittedRegressor`; an estimator of another family as it is."""
    if getattr(estimator, "family", None) != GAUSSIAN_PROCESS:
        return estimator
    from .models import EfficiencyRegressor, MechanismClassifier

    if isinstance(estimator, MechanismClassifier):
        return FittedClassifier.from_estimator(estimator)
    if isinstance(estimator, EfficiencyRegressor):
        return FittedRegressor.from_estimator(estimator)
    return estimator


@dataclass
class SurrogateFits:
    """What a surrogate fits to a release: the mechanism ``classifier``, the ``E_m`` and ``E_K`` regressors and
    the ``bootstrap`` refits (:meth:`designkit.surrogate.Surrogate.bootstrap`; None: not fitted yet)."""

    classifier: object
    E_m: object
    E_K: object
    bootstrap: list | None = None
