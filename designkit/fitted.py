"""The fitted models of a surrogate as plain arrays, predicting with numpy and scipy alone.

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
numbers to the last bit (tests/designkit/test_fitted.py compares them with the installed scikit-learn). The
logistic classifier and the Bayesian polynomial regressor have their fitted form too
(:mod:`designkit.fitted_linear`), and so have the random forests (:mod:`designkit.fitted_forest`). A
:class:`designkit.surrogate.Surrogate` keeps
its fits in this form (:func:`fitted_form`), fitted at load or read back from the model cache
(:mod:`designkit.model_cache`); fitting needs scikit-learn, predicting does not.

:func:`fits_to_arrays` and :func:`fits_from_arrays` turn a surrogate's fits (:class:`SurrogateFits`) into named
arrays and back, checking every name, dtype, shape and value on the way back; the layout names each model's
family.
"""

from __future__ import annotations

import itertools
import warnings
from dataclasses import dataclass

import numpy as np
from scipy.linalg import solve, solve_triangular
from scipy.spatial.distance import cdist
from scipy.special import erf

from .common import FEATURES, LINKS, MECHANISMS, LatentPrediction, Standardisation, one_blas_thread
from .common import checked_inputs as _checked_inputs
from .fitted_forest import LEAF, RANDOM_FOREST, FittedForestClassifier, FittedForestRegressor, Trees
from .fitted_linear import (BAYESIAN_POLYNOMIAL, LOGISTIC, FittedLogistic, FittedPolynomialRegressor,
                            PolynomialFeatures)

__all__ = ["GPKernel", "Standardisation", "BinaryLaplaceGP", "FittedClassifier", "FittedRegressor",
           "FITTED_CLASSIFIER_FAMILIES", "FITTED_REGRESSOR_FAMILIES",
           "SurrogateFits", "fitted_form", "fits_to_arrays", "fits_from_arrays", "laplace_probability"]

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


def laplace_probability(latent_mean: np.ndarray, latent_var: np.ndarray, coefs: np.ndarray,
                        lambdas: np.ndarray) -> np.ndarray:
    """P(class) from the latent mean and variance (GPML Algorithm 3.2, line 7): the logistic integral as the sum
    of five error functions of coefficients ``coefs`` and scales ``lambdas`` (5, 1)."""
    alpha = 1 / (2 * latent_var)
    gamma = lambdas * latent_mean
    integrals = (np.sqrt(np.pi / alpha) * erf(gamma * np.sqrt(alpha / (alpha + lambdas ** 2)))
                 / (2 * np.sqrt(latent_var * 2 * np.pi)))
    return (coefs * integrals).sum(axis=0) + 0.5 * coefs.sum()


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
        return laplace_probability(latent_mean, latent_var, self.coefs, self.lambdas)

    def proba(self, Z: np.ndarray) -> np.ndarray:
        """P(class) at standardised inputs Z (m, d), as scikit-learn's predict_proba(Z)[:, 1]."""
        K_star = self.kernel(self.X_train, Z)
        latent_mean = K_star.T.dot(self.y_train - self.pi)
        v = solve(self.L, self.W_sr[:, np.newaxis] * K_star)
        latent_var = self.kernel.diag(Z) - np.einsum("ij,ij->j", v, v)
        return self._integral(latent_mean, latent_var)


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
        scaler = Standardisation.from_scaler(estimator.scaler_)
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


class FittedRegressor(LatentPrediction):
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
        return cls(estimator.link, Standardisation.from_scaler(estimator.scaler_),
                   gpr.X_train_, gpr.alpha_, gpr.L_, gpr._y_train_mean, gpr._y_train_std,
                   GPKernel.from_sklearn(gpr.kernel_))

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


# the fitted form of each family
_CLASSIFIER_FORMS = {GAUSSIAN_PROCESS: FittedClassifier, LOGISTIC: FittedLogistic,
                     RANDOM_FOREST: FittedForestClassifier}
_REGRESSOR_FORMS = {GAUSSIAN_PROCESS: FittedRegressor, BAYESIAN_POLYNOMIAL: FittedPolynomialRegressor,
                    RANDOM_FOREST: FittedForestRegressor}
FITTED_CLASSIFIER_FAMILIES = tuple(_CLASSIFIER_FORMS)
FITTED_REGRESSOR_FAMILIES = tuple(_REGRESSOR_FORMS)


def fitted_form(estimator):
    """A fitted MechanismClassifier or EfficiencyRegressor in its fitted form: of the Gaussian-process family a
    :class:`FittedClassifier` or :class:`FittedRegressor`, of the logistic or Bayesian polynomial family a
    :class:`designkit.fitted_linear.FittedLogistic` or :class:`designkit.fitted_linear.FittedPolynomialRegressor`,
    of the random-forest family a :class:`designkit.fitted_forest.FittedForestClassifier` or
    :class:`designkit.fitted_forest.FittedForestRegressor`; anything else as it is."""
    family = getattr(estimator, "family", None)
    if family not in _CLASSIFIER_FORMS and family not in _REGRESSOR_FORMS:
        return estimator
    from .models import EfficiencyRegressor, MechanismClassifier

    if isinstance(estimator, MechanismClassifier) and family in _CLASSIFIER_FORMS:
        return _CLASSIFIER_FORMS[family].from_estimator(estimator)
    if isinstance(estimator, EfficiencyRegressor) and family in _REGRESSOR_FORMS:
        return _REGRESSOR_FORMS[family].from_estimator(estimator)
    return estimator


@dataclass
class SurrogateFits:
    """What a surrogate fits to a release: the mechanism ``classifier``, the ``E_m`` and ``E_K`` regressors and
    the ``bootstrap`` refits (:meth:`designkit.surrogate.Surrogate.bootstrap`; None: not fitted yet)."""

    classifier: object
    E_m: object
    E_K: object
    bootstrap: list | None = None


# -- to arrays and back --------------------------------------------------------------------------------------------


def _put_kernel(out: dict, name: str, kernel: GPKernel) -> None:
    out[f"{name}.constant"] = np.asarray(kernel.constant, dtype=float)
    out[f"{name}.length_scale"] = np.asarray(kernel.length_scale, dtype=float)
    if kernel.noise_level is not None:
        out[f"{name}.noise_level"] = np.asarray(kernel.noise_level, dtype=float)


def _put_scaler(out: dict, name: str, scaler: Standardisation) -> None:
    out[f"{name}.mean"] = np.asarray(scaler.mean_, dtype=float)
    out[f"{name}.scale"] = np.asarray(scaler.scale_, dtype=float)


def _put_binary(out: dict, name: str, b: BinaryLaplaceGP) -> None:
    for field in ("X_train", "y_train", "pi", "W_sr", "L", "coefs", "lambdas"):
        out[f"{name}.{field}"] = np.asarray(getattr(b, field))
    _put_kernel(out, f"{name}.kernel", b.kernel)


def _put_features(out: dict, name: str, features: PolynomialFeatures) -> None:
    out[f"{name}.powers"] = np.asarray(features.powers, dtype=np.int64)
    out[f"{name}.mean"] = np.asarray(features.mean_, dtype=float)
    out[f"{name}.scale"] = np.asarray(features.scale_, dtype=float)


def _put_trees(out: dict, name: str, trees: Trees) -> None:
    for field in ("left", "right", "feature", "roots"):
        out[f"{name}.{field}"] = np.asarray(getattr(trees, field), dtype=np.int64)
    out[f"{name}.threshold"] = np.asarray(trees.threshold, dtype=float)
    out[f"{name}.value"] = np.asarray(trees.value, dtype=float)


def _put_classifier(out: dict, name: str, c) -> dict:
    out[f"{name}.classes"] = np.asarray(c.classes_, dtype=str)
    _put_scaler(out, f"{name}.scaler", c.scaler_)
    if isinstance(c, FittedForestClassifier):
        if c.trees is not None:
            _put_trees(out, f"{name}.trees", c.trees)
        return {"family": RANDOM_FOREST, "single": c.trees is None}
    if isinstance(c, FittedLogistic):
        if c.coef is not None:
            _put_features(out, f"{name}.features", c.features)
            out[f"{name}.coef"] = np.asarray(c.coef, dtype=float)
            out[f"{name}.intercept"] = np.asarray(c.intercept, dtype=float)
        return {"family": LOGISTIC, "single": c.coef is None}
    for k, b in enumerate(c.binaries or []):
        _put_binary(out, f"{name}.binary{k}", b)
    return {"family": GAUSSIAN_PROCESS, "binaries": None if c.binaries is None else len(c.binaries)}


def _put_regressor(out: dict, name: str, r) -> dict:
    _put_scaler(out, f"{name}.scaler", r.scaler_)
    if isinstance(r, FittedForestRegressor):
        _put_trees(out, f"{name}.trees", r.trees)
        return {"family": RANDOM_FOREST, "link": r.link}
    if isinstance(r, FittedPolynomialRegressor):
        _put_features(out, f"{name}.features", r.features)
        for field in ("coef", "offset", "sigma"):
            out[f"{name}.{field}"] = np.asarray(getattr(r, field), dtype=float)
        out[f"{name}.intercept"] = np.asarray(r.intercept, dtype=float)
        out[f"{name}.alpha"] = np.asarray(r.alpha, dtype=float)
        return {"family": BAYESIAN_POLYNOMIAL, "link": r.link}
    for field in ("X_train", "alpha", "L"):
        out[f"{name}.{field}"] = np.asarray(getattr(r, field))
    out[f"{name}.y_mean"] = np.asarray(r.y_mean, dtype=float)
    out[f"{name}.y_std"] = np.asarray(r.y_std, dtype=float)
    _put_kernel(out, f"{name}.kernel", r.kernel)
    return {"family": GAUSSIAN_PROCESS, "link": r.link}


def fits_to_arrays(fits: SurrogateFits) -> tuple[dict, dict]:
    """(layout, arrays): a JSON-able description of ``fits`` and its named arrays. Only fits in their fitted form
    (:func:`fitted_form`) with their bootstrap refits can be written (ValueError otherwise)."""
    from .points import PointForm

    if fits.bootstrap is None:
        raise ValueError("the bootstrap refits must be fitted before the fits are written")
    models = (fits.classifier, fits.E_m, fits.E_K)
    classifiers, regressors = tuple(_CLASSIFIER_FORMS.values()), tuple(_REGRESSOR_FORMS.values())
    if not (isinstance(fits.classifier, classifiers) and isinstance(fits.E_m, regressors)
            and isinstance(fits.E_K, regressors)):
        raise ValueError(f"only fits in their fitted form (designkit.fitted.fitted_form) can be written, got "
                         f"{[type(m).__name__ for m in models]}")
    arrays: dict = {}
    layout = {"classifier": _put_classifier(arrays, "classifier", fits.classifier),
              "E_m": _put_regressor(arrays, "E_m", fits.E_m), "E_K": _put_regressor(arrays, "E_K", fits.E_K),
              "bootstrap": []}
    for i, refit in enumerate(fits.bootstrap):
        name = f"bootstrap{i}"
        arrays[f"{name}.rows"] = np.asarray(refit["rows"], dtype=np.int64)
        entry = {"classes": [str(c) for c in refit["classes"]]}
        models = refit["classifiers"]
        if isinstance(models, FittedClassifier):                     # a release of a single mechanism
            entry["classifiers"] = {"single": _put_classifier(arrays, f"{name}.classifier", models)}
        elif isinstance(models, (FittedLogistic, FittedForestClassifier)):
            entry["classifiers"] = {models.family: _put_classifier(arrays, f"{name}.classifier", models)}
        elif isinstance(models, list) and all(isinstance(m, (float, PointForm)) for m in models):
            kinds = []
            for k, m in enumerate(models):
                if isinstance(m, float):                             # the class always or never, in this resample
                    arrays[f"{name}.classifier{k}.constant"] = np.asarray(m, dtype=float)
                    kinds.append("constant")
                else:
                    _put_point_form(arrays, f"{name}.classifier{k}", m)
                    kinds.append("points")
            entry["classifiers"] = {"binaries": kinds}
        else:
            raise ValueError(f"only refits in their fitted form can be written, got {type(models).__name__}")
        for target in ("E_m", "E_K"):
            model = refit[target]
            if isinstance(model, PointForm):
                entry[target] = _put_point_form(arrays, f"{name}.{target}", model)
            elif isinstance(model, (FittedPolynomialRegressor, FittedForestRegressor)):
                entry[target] = _put_regressor(arrays, f"{name}.{target}", model)
            else:
                raise ValueError(f"only refits in their fitted form can be written, got {type(model).__name__}")
        layout["bootstrap"].append(entry)
    return layout, arrays


class _Reader:
    """Takes arrays out of a dict by name, each checked for its dtype kind, shape and finite values; raises
    ValueError naming the array. ``unused()``: the names never taken."""

    def __init__(self, arrays: dict):
        self.arrays, self.taken = arrays, set()

    def get(self, name: str, shape: tuple, kind: str = "f") -> np.ndarray:
        if name not in self.arrays:
            raise ValueError(f"array {name!r} is missing")
        a = self.arrays[name]
        self.taken.add(name)
        if a.dtype.kind != kind or (kind in "fi" and a.dtype.itemsize != 8) or not a.dtype.isnative:
            raise ValueError(f"array {name!r} is of dtype {a.dtype.str}, not the expected one (native byte order)")
        if a.ndim != len(shape) or any(want is not None and got != want for got, want in zip(a.shape, shape)):
            raise ValueError(f"array {name!r} has shape {a.shape}, not {shape}")
        if kind == "f" and not np.isfinite(a).all():
            raise ValueError(f"array {name!r} holds values that are not finite")
        return a

    def unused(self) -> list[str]:
        return sorted(set(self.arrays) - self.taken)


def _get_kernel(r: _Reader, name: str, d: int, noise: bool) -> GPKernel:
    # one length scale per input (the kernels of designkit.models are anisotropic), or a single one
    stored = r.arrays.get(f"{name}.length_scale")
    length_scale = r.get(f"{name}.length_scale", () if stored is not None and stored.ndim == 0 else (d,))
    kernel = GPKernel(r.get(f"{name}.constant", ()), length_scale, r.get(f"{name}.noise_level", ()) if noise else None)
    if kernel.constant <= 0 or np.any(kernel.length_scale <= 0) or (noise and kernel.noise_level < 0):
        raise ValueError(f"kernel {name!r} has a hyper-parameter out of its range")
    return kernel


def _get_scaler(r: _Reader, name: str, d: int) -> Standardisation:
    scale = r.get(f"{name}.scale", (d,))
    if np.any(scale <= 0):
        raise ValueError(f"array {name + '.scale'!r} holds a scale that is not positive")
    return Standardisation(r.get(f"{name}.mean", (d,)), scale)


def _get_binary(r: _Reader, name: str, d: int) -> BinaryLaplaceGP:
    X_train = r.get(f"{name}.X_train", (None, d))
    n = X_train.shape[0]
    y_train = r.get(f"{name}.y_train", (n,), kind="i")
    if not np.isin(y_train, (0, 1)).all():
        raise ValueError(f"array {name + '.y_train'!r} holds labels other than 0 and 1")
    return BinaryLaplaceGP(X_train, y_train, r.get(f"{name}.pi", (n,)), r.get(f"{name}.W_sr", (n,)),
                           r.get(f"{name}.L", (n, n)), _get_kernel(r, f"{name}.kernel", d, noise=False),
                           r.get(f"{name}.coefs", (5, 1)), r.get(f"{name}.lambdas", (5, 1)))


def _degree_two_powers(d: int) -> np.ndarray:
    """(p, d) powers of the features of a full polynomial of degree 2 in d inputs, in scikit-learn's order: the
    constant, each input, then each product x_i x_j with i <= j."""
    rows = [np.zeros(d, dtype=np.int64)]
    for degree in (1, 2):
        for combination in itertools.combinations_with_replacement(range(d), degree):
            rows.append(np.bincount(np.asarray(combination, dtype=np.int64), minlength=d))
    return np.array(rows, dtype=np.int64)


def _get_features(r: _Reader, name: str, d: int) -> PolynomialFeatures:
    expected = _degree_two_powers(d)
    powers = r.get(f"{name}.powers", expected.shape, kind="i")
    if not np.array_equal(powers, expected):
        raise ValueError(f"array {name + '.powers'!r} is not the powers of a polynomial of degree 2")
    p = powers.shape[0]
    scale = r.get(f"{name}.scale", (p,))
    if np.any(scale <= 0):
        raise ValueError(f"array {name + '.scale'!r} holds a scale that is not positive")
    return PolynomialFeatures(powers, r.get(f"{name}.mean", (p,)), scale)


def _get_trees(r: _Reader, name: str, d: int, classes: int | None = None) -> Trees:
    """A forest's :class:`designkit.fitted_forest.Trees`, checked so that every descent ends at a leaf of its own
    tree: each tree's nodes consecutive from its root, an internal node's children after it in its tree, its split
    on one of the ``d`` inputs; a classifier's values fractions of its ``classes`` classes."""
    left = r.get(f"{name}.left", (None,), kind="i")
    n = left.shape[0]
    right, feature = r.get(f"{name}.right", (n,), kind="i"), r.get(f"{name}.feature", (n,), kind="i")
    threshold = r.get(f"{name}.threshold", (n,))
    value = r.get(f"{name}.value", (n,) if classes is None else (n, classes))
    roots = r.get(f"{name}.roots", (None,), kind="i")
    if len(roots) == 0 or roots[0] != 0 or np.any(np.diff(roots) <= 0) or roots[-1] >= n:
        raise ValueError(f"array {name + '.roots'!r} does not start consecutive trees of its {n} nodes")
    end = np.repeat(np.append(roots[1:], n), np.diff(np.append(roots, n)))  # one past the last node of its tree
    leaf = left == LEAF
    inner, node = ~leaf, np.arange(n)
    if np.any(leaf != (right == LEAF)):
        raise ValueError(f"trees {name!r} have a node with a single child")
    for child in (left, right):
        if np.any(child[inner] <= node[inner]) or np.any(child[inner] >= end[inner]):
            raise ValueError(f"trees {name!r} have a child outside its tree or not after its parent")
    if np.any(feature[inner] < 0) or np.any(feature[inner] >= d):
        raise ValueError(f"trees {name!r} split on an input that is not one of the {d}")
    if classes is not None and (np.any(value < 0) or np.any(value > 1)):
        raise ValueError(f"array {name + '.value'!r} holds class fractions outside [0, 1]")
    return Trees(left, right, feature, threshold, value, roots)


def _family_of(layout: dict, name: str, families: tuple) -> str:
    family = layout.get("family")
    if family not in families:
        raise ValueError(f"model {name!r} is of the family {family!r}, not one of {families}")
    return family


def _get_logistic(r: _Reader, name: str, layout: dict, d: int, classes, scaler) -> FittedLogistic:
    if layout.get("single") is True:
        if len(classes) != 1:
            raise ValueError(f"classifier {name!r} has no weights but {len(classes)} classes")
        return FittedLogistic(classes, scaler, None, None, None)
    if layout.get("single") is not False or len(classes) < 2:
        raise ValueError(f"classifier {name!r} has weights for {len(classes)} classes")
    features = _get_features(r, f"{name}.features", d)
    rows = 1 if len(classes) == 2 else len(classes)
    return FittedLogistic(classes, scaler, features, r.get(f"{name}.coef", (rows, features.powers.shape[0])),
                          r.get(f"{name}.intercept", (rows,)))


def _get_classifier(r: _Reader, name: str, layout: dict, d: int):
    family = _family_of(layout, name, FITTED_CLASSIFIER_FAMILIES)
    classes = r.get(f"{name}.classes", (None,), kind="U")
    if not (set(classes) <= set(MECHANISMS) and list(classes) == sorted(set(classes))):
        raise ValueError(f"classifier {name!r} has the classes {list(classes)}, not distinct mechanisms in order")
    scaler = _get_scaler(r, f"{name}.scaler", d)
    if family == LOGISTIC:
        return _get_logistic(r, name, layout, d, classes, scaler)
    if family == RANDOM_FOREST:
        if layout.get("single") is not (len(classes) == 1):
            raise ValueError(f"classifier {name!r} has trees for {len(classes)} classes, or none for several")
        trees = None if len(classes) == 1 else _get_trees(r, f"{name}.trees", d, len(classes))
        return FittedForestClassifier(classes, scaler, trees)
    count = layout.get("binaries")
    if count is None:
        if len(classes) != 1:
            raise ValueError(f"classifier {name!r} has no binary classifiers but {len(classes)} classes")
        return FittedClassifier(classes, scaler, None)
    if len(classes) < 2 or count != (len(classes) if len(classes) > 2 else 1):
        raise ValueError(f"classifier {name!r} has {count} binary classifiers for {len(classes)} classes")
    return FittedClassifier(classes, scaler, [_get_binary(r, f"{name}.binary{k}", d) for k in range(count)])


def _put_point_form(out: dict, name: str, form) -> dict:
    """A bootstrap refit's :class:`designkit.points.PointForm`: a classifier's binary process (weights, quadratic
    form, the integral's coefficients) or a regressor's mean (input standardisation, weights, normalisation)."""
    _put_kernel(out, f"{name}.kernel", form.kernel)
    out[f"{name}.weights"] = np.asarray(form.weights, dtype=float)
    if form.quadratic is not None:
        out[f"{name}.quadratic"] = np.asarray(form.quadratic, dtype=float)
    if form.coefs is not None:
        out[f"{name}.coefs"], out[f"{name}.lambdas"] = np.asarray(form.coefs), np.asarray(form.lambdas)
    if form.scaler is not None:
        _put_scaler(out, f"{name}.scaler", form.scaler)
        out[f"{name}.y_mean"] = np.asarray(form.y_mean, dtype=float)
        out[f"{name}.y_std"] = np.asarray(form.y_std, dtype=float)
    return {"link": form.link}


def _get_point_form(r: _Reader, name: str, layout: dict, d: int, n_points: int, binary: bool):
    """The :class:`designkit.points.PointForm` :func:`_put_point_form` wrote: a binary classifier's with its
    quadratic form, or a regressor refit's mean alone."""
    from .points import PointForm

    weights = r.get(f"{name}.weights", (n_points,))
    if binary:
        return PointForm(_get_kernel(r, f"{name}.kernel", d, noise=False), weights,
                         r.get(f"{name}.quadratic", (n_points, n_points)), coefs=r.get(f"{name}.coefs", (5, 1)),
                         lambdas=r.get(f"{name}.lambdas", (5, 1)))
    if layout.get("link") not in LINKS:
        raise ValueError(f"regressor {name!r} has the link {layout.get('link')!r}, not one of {LINKS}")
    y_std = r.get(f"{name}.y_std", ())
    if y_std <= 0:
        raise ValueError(f"regressor {name!r} has a normalisation that is not positive")
    return PointForm(_get_kernel(r, f"{name}.kernel", d, noise=True), weights,
                     scaler=_get_scaler(r, f"{name}.scaler", d), y_mean=float(r.get(f"{name}.y_mean", ())),
                     y_std=float(y_std), link=layout["link"])


def _get_polynomial_regressor(r: _Reader, name: str, layout: dict, d: int) -> FittedPolynomialRegressor:
    scaler = _get_scaler(r, f"{name}.scaler", d)
    features = _get_features(r, f"{name}.features", d)
    p = features.powers.shape[0]
    alpha = r.get(f"{name}.alpha", ())
    if alpha <= 0:
        raise ValueError(f"regressor {name!r} has a noise precision that is not positive")
    sigma = r.get(f"{name}.sigma", (p, p))
    # a Bayesian ridge's posterior covariance is symmetric (to rounding) and positive definite (its prior is)
    bound = 1e-9 * max(float(np.abs(sigma).max(initial=0.0)), np.finfo(float).tiny)
    if np.abs(sigma - sigma.T).max(initial=0.0) > bound or not np.linalg.eigvalsh(sigma).min(initial=1.0) > 0:
        raise ValueError(f"array {name + '.sigma'!r} is not a covariance (symmetric, positive definite)")
    return FittedPolynomialRegressor(layout["link"], scaler, features, r.get(f"{name}.coef", (p,)),
                                     r.get(f"{name}.intercept", ()), r.get(f"{name}.offset", (p,)), sigma, alpha)


def _get_regressor(r: _Reader, name: str, layout: dict, d: int):
    family = _family_of(layout, name, FITTED_REGRESSOR_FAMILIES)
    if layout.get("link") not in LINKS:
        raise ValueError(f"regressor {name!r} has the link {layout.get('link')!r}, not one of {LINKS}")
    if family == BAYESIAN_POLYNOMIAL:
        return _get_polynomial_regressor(r, name, layout, d)
    if family == RANDOM_FOREST:
        return FittedForestRegressor(layout["link"], _get_scaler(r, f"{name}.scaler", d),
                                     _get_trees(r, f"{name}.trees", d))
    X_train = r.get(f"{name}.X_train", (None, d))
    n = X_train.shape[0]
    y_std = r.get(f"{name}.y_std", ())
    if y_std <= 0:
        raise ValueError(f"regressor {name!r} has a normalisation that is not positive")
    return FittedRegressor(layout["link"], _get_scaler(r, f"{name}.scaler", d), X_train, r.get(f"{name}.alpha", (n,)),
                           r.get(f"{name}.L", (n, n)), r.get(f"{name}.y_mean", ()), y_std,
                           _get_kernel(r, f"{name}.kernel", d, noise=True))


def _check_refit(name: str, refit: dict, classifier, regressors: dict) -> None:
    """ValueError unless a bootstrap refit read back is of its full fit's families, links and classes, as
    :meth:`designkit.surrogate.Surrogate.bootstrap` makes them (a refit's classes are the full fit's; a refit
    classifier fitted whole may have seen fewer of them)."""
    from .points import PointForm

    classes = list(classifier.classes_)
    if refit["classes"] != classes:
        raise ValueError(f"refit {name!r} has the classes {refit['classes']}, not the full fit's {classes}")
    models = refit["classifiers"]
    if isinstance(models, list):            # a Gaussian process's binaries: the full fit has them too
        ok = (isinstance(classifier, FittedClassifier) and classifier.binaries is not None
              and len(models) == (len(classes) if len(classes) > 2 else 1))
    else:                       # fitted whole: logistic, a forest, or a Gaussian process of a single mechanism
        ok = (type(models) is type(classifier) and set(models.classes_) <= set(classes)
              and not (isinstance(classifier, FittedClassifier) and classifier.binaries is not None))
    if not ok:
        raise ValueError(f"refit {name!r} has a classifier of another family or classes than the full fit's")
    for target, full in regressors.items():
        model = refit[target]
        form = PointForm if isinstance(full, FittedRegressor) else type(full)
        if not isinstance(model, form) or model.link != full.link:
            raise ValueError(f"refit {name!r} has an {target} regressor of another family or link than the full fit's")


def fits_from_arrays(layout: dict, arrays: dict, n_runs: int, n_refits: int, *, n_points: int) -> SurrogateFits:
    """The :class:`SurrogateFits` that :func:`fits_to_arrays` gave ``layout`` and ``arrays`` for, for a training
    table of ``n_runs`` runs at ``n_points`` distinct design points and ``n_refits`` bootstrap refits. Raises
    ValueError saying what does not fit: a missing or extra array, a dtype or shape other than expected, a value
    that is not finite or out of its range, a layout that does not add up."""
    if not isinstance(layout, dict) or not isinstance(layout.get("bootstrap"), list):
        raise ValueError("the layout is not a description of fits")
    if len(layout["bootstrap"]) != n_refits:
        raise ValueError(f"it holds {len(layout['bootstrap'])} bootstrap refits, not {n_refits}")
    d = len(FEATURES)
    r = _Reader(arrays)
    try:
        classifier = _get_classifier(r, "classifier", layout["classifier"], d)
        E_m = _get_regressor(r, "E_m", layout["E_m"], d)
        E_K = _get_regressor(r, "E_K", layout["E_K"], d)
        refits = []
        for i, entry in enumerate(layout["bootstrap"]):
            name = f"bootstrap{i}"
            rows = r.get(f"{name}.rows", (n_runs,), kind="i")
            if rows.min(initial=0) < 0 or rows.max(initial=0) >= n_runs:
                raise ValueError(f"array {name + '.rows'!r} indexes runs outside the training table")
            refit = {"classes": [str(c) for c in entry["classes"]], "rows": rows}
            models = entry["classifiers"]
            whole = {"single": FittedClassifier, LOGISTIC: FittedLogistic, RANDOM_FOREST: FittedForestClassifier}
            if len(models) == 1 and next(iter(models)) in whole:
                kind = next(iter(models))
                refit["classifiers"] = _get_classifier(r, f"{name}.classifier", models[kind], d)
                if type(refit["classifiers"]) is not whole[kind]:
                    raise ValueError(f"refit {name!r} has a classifier of another family than its layout says")
            else:
                binaries = []
                for k, kind in enumerate(models["binaries"]):
                    if kind == "constant":
                        value = float(r.get(f"{name}.classifier{k}.constant", ()))
                        if value not in (0.0, 1.0):
                            raise ValueError(f"refit {name!r} has a constant probability {value!r}, not 0 or 1")
                        binaries.append(value)
                    elif kind == "points":
                        binaries.append(_get_point_form(r, f"{name}.classifier{k}", {}, d, n_points, binary=True))
                    else:
                        raise ValueError(f"refit {name!r} has a classifier of unknown kind {kind!r}")
                refit["classifiers"] = binaries
            for target in ("E_m", "E_K"):
                if entry[target].get("family") in (BAYESIAN_POLYNOMIAL, RANDOM_FOREST):
                    refit[target] = _get_regressor(r, f"{name}.{target}", entry[target], d)
                else:
                    refit[target] = _get_point_form(r, f"{name}.{target}", entry[target], d, n_points, binary=False)
            _check_refit(name, refit, classifier, {"E_m": E_m, "E_K": E_K})
            refits.append(refit)
    except (KeyError, TypeError, AttributeError) as exc:  # a layout of the wrong shape
        raise ValueError(f"the layout does not describe fits ({type(exc).__name__}: {exc})") from None
    if r.unused():
        raise ValueError(f"arrays {', '.join(r.unused()[:3])} belong to no fit")
    return SurrogateFits(classifier, E_m, E_K, refits)
