"""Gaussian-process predictions along a query line, summed over the distinct design points of the runs.

A surrogate answers along S/r at one slope and material: θ/φ and φ fixed, S/r scanned (:meth:`Surrogate.predict`,
:meth:`Surrogate.bootstrap_predict`). Two facts make those predictions cheap without changing what is computed:

- Replicate runs share their inputs. Every sum over a Gaussian process's training runs, the latent mean
  μ(z) = Σ_j k(z, x_j) β_j and the quadratic form q(z) = Σ_jl k(z, x_j) A_jl k(z, x_l) of its variance, adds up
  by design point: with Q the (runs × points) incidence matrix, β_u = Qᵀ β and A_u = Qᵀ A Q, over the p distinct
  points instead of the n runs (a release of three seeds per point has p ≈ n / 3; a bootstrap resample repeats
  runs, and its p is at most the table's).
- The kernel c · exp(−½ Σ_d ((z_d − x_d) / ℓ_d)²) is a product over the inputs, so along a line
  k(z_j, u_i) = c · a_i · g(s_j, s_i), with a_i from θ/φ and φ alone and g from S/r alone, and S/r takes few
  distinct values among the points (the sampled openings). With P the (points × openings) incidence matrix and
  G_jk = g(s_j, σ_k) over the u openings σ: μ = c · G Pᵀ (a ∘ β_u) and q_j = c² · G_j M G_jᵀ with
  M = Pᵀ (a aᵀ ∘ A_u) P, a u × u matrix.

For a binary Laplace classifier (GPML Algorithms 3.1 and 3.2) β = y − π and A = √W B⁻¹ √W = (L⁻¹ √W)ᵀ (L⁻¹ √W);
for a regressor β = α and A = (K + σ_n² I)⁻¹ = (L⁻¹)ᵀ L⁻¹. The latent variance is k(z, z) − q(z). A query of m
openings then costs O(p² + m u²) per process instead of O(n² m), and a bootstrap refit is kept as β_u and A_u
(p² numbers) instead of its training inputs and its n × n Cholesky factor. The sums are the same as the direct
ones but for the order of the additions, so the results agree to rounding (tests/designkit/test_points.py), not
to the last bit as :mod:`designkit.fitted`'s forms agree with scikit-learn's.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from scipy.linalg import solve_triangular

from .fitted import (GAUSSIAN_PROCESS, BinaryLaplaceGP, FittedRegressor, GPKernel, Standardisation,
                     _checked_inputs, laplace_probability)

__all__ = ["DesignPoints", "PointForm", "QueryLine", "binary_point_form", "regressor_point_form", "VARIANCE_FLOOR"]

VARIANCE_FLOOR = 1e-12  # smallest latent variance of a classifier's probability (a rounding guard) [-]


class DesignPoints:
    """The distinct rows of a design matrix X (runs × (θ/φ, S/r, φ)), ordered by S/r, then θ/φ, then φ, so
    that the points of one opening are contiguous.

    values (p, 3): the points; of_run (n,): each run's point; starts: the index of the first point of each
    opening (for ``np.add.reduceat``)."""

    def __init__(self, X: np.ndarray):
        unique, inverse = np.unique(np.asarray(X, dtype=float), axis=0, return_inverse=True)
        order = np.lexsort((unique[:, 2], unique[:, 0], unique[:, 1]))
        rank = np.empty_like(order)
        rank[order] = np.arange(len(order))
        self.values = unique[order]
        self.of_run = rank[np.ravel(inverse)]
        s = self.values[:, 1]
        self.starts = np.flatnonzero(np.r_[True, s[1:] != s[:-1]])

    def __len__(self) -> int:
        return len(self.values)


@dataclass
class PointForm:
    """One Gaussian process written over :class:`DesignPoints` (module docstring).

    kernel: its :class:`GPKernel`; weights (p,): β_u of the latent mean; quadratic (p, p) | None: A_u of the
    latent variance (None: the process gives its mean only, as a bootstrap refit of a regressor). A classifier's
    binary process carries ``coefs`` and ``lambdas`` (5, 1) of its logistic integral; a regressor's its input
    ``scaler`` (:class:`Standardisation`), the normalisation ``y_mean``, ``y_std`` of its latent y and its
    ``link``."""

    family: ClassVar[str] = GAUSSIAN_PROCESS
    kernel: GPKernel
    weights: np.ndarray
    quadratic: np.ndarray | None = None
    coefs: np.ndarray | None = None
    lambdas: np.ndarray | None = None
    scaler: Standardisation | None = None
    y_mean: float | None = None
    y_std: float | None = None
    link: str | None = None


def _quadratic(L: np.ndarray, diagonal: np.ndarray, of_run: np.ndarray, n_points: int) -> np.ndarray:
    """A_u = Qᵀ D L⁻ᵀ L⁻¹ D Q for the lower Cholesky factor L (n, n), D = diag(``diagonal``), Q the incidence of
    ``of_run``."""
    scattered = np.zeros((len(of_run), n_points))
    scattered[np.arange(len(of_run)), of_run] = diagonal
    R = solve_triangular(L, scattered, lower=True, check_finite=False)
    return R.T @ R


def binary_point_form(binary: BinaryLaplaceGP, of_run: np.ndarray, n_points: int) -> PointForm:
    """The :class:`PointForm` of a fitted binary Laplace classifier whose training run j is at point
    ``of_run[j]`` of ``n_points``."""
    weights = np.bincount(of_run, weights=binary.y_train - binary.pi, minlength=n_points)
    return PointForm(binary.kernel, weights, _quadratic(binary.L, binary.W_sr, of_run, n_points),
                     coefs=binary.coefs, lambdas=binary.lambdas)


def regressor_point_form(regressor: FittedRegressor, of_run: np.ndarray, n_points: int,
                         variance: bool = True) -> PointForm:
    """The :class:`PointForm` of a fitted regressor whose training run j is at point ``of_run[j]`` of
    ``n_points``; without its variance unless ``variance``."""
    weights = np.bincount(of_run, weights=regressor.alpha, minlength=n_points)
    quadratic = _quadratic(regressor.L, np.ones(len(of_run)), of_run, n_points) if variance else None
    return PointForm(regressor.kernel, weights, quadratic, scaler=regressor.scaler_, y_mean=float(regressor.y_mean),
                     y_std=float(regressor.y_std), link=regressor.link)


class QueryLine:
    """A query along S/r at one θ/φ and φ, against the points of a release: X (m, 3) raw inputs of finite
    numbers whose θ/φ and φ columns are constant (ValueError otherwise; m = 0 gives empty answers), ``points``
    the release's :class:`DesignPoints`."""

    def __init__(self, X: np.ndarray, points: DesignPoints):
        X = _checked_inputs(X, 3)  # (m, 3) of finite numbers, or ValueError saying which
        if len(X) and (np.any(X[:, 0] != X[0, 0]) or np.any(X[:, 2] != X[0, 2])):
            raise ValueError("a query line has one theta/phi and one phi")
        self.X, self.points = X, points
        self._factors: dict = {}

    def _standardised(self, scaler: Standardisation):
        return (self.X - scaler.mean_) / scaler.scale_, (self.points.values - scaler.mean_) / scaler.scale_

    def factors(self, kernel: GPKernel, scaler: Standardisation) -> tuple[np.ndarray, np.ndarray]:
        """(a (p,), G (m, u)) of ``kernel`` over the inputs standardised by ``scaler`` (module docstring);
        computed once per kernel and scaler. A line of no opening (m = 0) has a = 0 and an empty G."""
        if len(self.X) == 0:
            return np.zeros(len(self.points)), np.zeros((0, len(self.points.starts)))
        key = (float(kernel.constant), tuple(np.atleast_1d(kernel.length_scale)), tuple(scaler.mean_),
               tuple(scaler.scale_))
        if key not in self._factors:
            Z, U = self._standardised(scaler)
            ell = np.broadcast_to(kernel.length_scale, (3,))
            a = np.exp(-0.5 * (((Z[0, 0] - U[:, 0]) / ell[0]) ** 2 + ((Z[0, 2] - U[:, 2]) / ell[2]) ** 2))
            openings = U[self.points.starts, 1]
            G = np.exp(-0.5 * ((Z[:, 1, None] - openings[None, :]) / ell[1]) ** 2)
            self._factors[key] = (a, G)
        return self._factors[key]

    def mean(self, form: PointForm, scaler: Standardisation) -> np.ndarray:
        """(m,) latent mean of ``form`` (its own scale: a regressor's before its normalisation)."""
        a, G = self.factors(form.kernel, scaler)
        return form.kernel.constant * (G @ np.add.reduceat(a * form.weights, self.points.starts))

    def variance(self, form: PointForm, scaler: Standardisation) -> np.ndarray:
        """(m,) latent variance k(z, z) − q(z) of ``form``, before any floor."""
        a, G = self.factors(form.kernel, scaler)
        weighted = form.quadratic * a[:, None] * a[None, :]
        starts = self.points.starts
        M = np.add.reduceat(np.add.reduceat(weighted, starts, axis=0), starts, axis=1)
        q = form.kernel.constant ** 2 * np.einsum("jk,kl,jl->j", G, M, G)
        return form.kernel.diag(self.X) - q

    def probability(self, form: PointForm, scaler: Standardisation) -> np.ndarray:
        """(m,) P(class) of a binary classifier's ``form``: GPML Algorithm 3.2 with the latent variance kept
        above :data:`VARIANCE_FLOOR`."""
        variance = np.maximum(self.variance(form, scaler), VARIANCE_FLOOR)
        return laplace_probability(self.mean(form, scaler), variance, form.coefs, form.lambdas)

    def regression(self, form: PointForm, with_std: bool = True):
        """(mean, std) of a regressor's ``form`` in its link space (std None unless ``with_std``; a negative
        variance from rounding is taken as 0, as scikit-learn takes it)."""
        mean = form.y_std * self.mean(form, form.scaler) + form.y_mean
        if not with_std:
            return mean, None
        variance = np.maximum(self.variance(form, form.scaler), 0.0)
        return mean, np.sqrt(variance) * form.y_std
