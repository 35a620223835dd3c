"""The fitted surrogates of one database release, and the sampled region they may answer in.

Models are fitted from the release's runs when a :class:`Surrogate` is built (seconds for a few hundred runs,
with scikit-learn); the fits are kept as plain arrays (:mod:`designkit.fitted`), and :meth:`Surrogate.from_release`
keeps them in the model cache (:mod:`designkit.model_cache`), from which later loads take them without fitting or
importing scikit-learn;
nothing is read back from a pickle. :func:`load_surrogate` keeps one surrogate per (store, release, manifest
content, families) in memory.

The interval calibration (:func:`calibration_factor`, some seconds of cross-validation fits) is cached on disk
in :func:`calibration_cache_dir` (``~/.cache/slitdam/designkit``), one JSON file per :func:`calibration_key`, the
sha256 of what the factors are computed from (the training table's content, the regressor families, the library
versions and designkit's code); so is the temperature of temperature-scaled mechanism probabilities
(:func:`classifier_temperature`, as long again), in ``temperature-<key>.json`` (:func:`temperature_key`). Each
file holds its key and a checksum of its content; an entry that cannot be read or parsed, or fails the check
(another key, a checksum that does not match, a factor that is not a finite number >= 1, a temperature that is
not a finite number > 0), is recomputed and rewritten with a :class:`CalibrationCacheWarning`, never used.

Which families and whether the probabilities are temperature-scaled: :data:`DEFAULT_CLASSIFIER`,
:data:`DEFAULT_REGRESSOR` (one name, or one per target) and :data:`DEFAULT_TEMPERATURE_SCALED`; chosen on release v0
by its family table (the comment at them), to be set on release v1 from the rule of
:func:`designkit.selection.choose_families` (:func:`designkit.selection.families_of_choice`);
:func:`designkit.selection.families_in_use` says them.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import os
import time
import uuid
import warnings
from pathlib import Path

import numpy as np
import pandas as pd

from .common import (CLASSIFIER_FAMILIES, FEATURES, MECHANISMS, REGRESSOR_FAMILIES, Z90, apply_temperature,
                     check_temperature, link_forward, link_inverse, one_blas_thread)
from .data import design_matrix, training_table
from .fitted import BinaryLaplaceGP, FittedClassifier, FittedRegressor, SurrogateFits, fitted_form
from .points import DesignPoints, PointForm, QueryLine, binary_point_form, regressor_point_form
from .region import SampledRegion

__all__ = ["Surrogate", "load_surrogate", "calibration_factor", "factor_holding_ninety_percent", "calibration_key",
           "read_calibration", "write_calibration", "calibration_cache_dir", "CalibrationCacheWarning",
           "regressor_families", "classifier_temperature", "temperature_key", "read_temperature", "write_temperature",
           "DEFAULT_CLASSIFIER", "DEFAULT_REGRESSOR", "DEFAULT_TEMPERATURE_SCALED"]

# chosen by leave-one-theta/phi-out cross-validation on release v0 (designkit.selection, book chapter
# "Design: choosing the slit"): the classifier's log loss ties with the logistic one's (1.064 against
# 1.062) at a lower calibration error (ECE 0.07 against 0.10; logistic has the lower Brier score, 0.55
# against 0.58), the regressor has the lowest RMSE for E_m and E_K; rerun `python -m designkit select`
# when a release changes
DEFAULT_CLASSIFIER = "gaussian_process"
DEFAULT_REGRESSOR = "gaussian_process"
# whether the mechanism probabilities are temperature-scaled (designkit.selection.choose_families may choose it);
# DEFAULT_REGRESSOR may be one name or {"E_m": name, "E_K": name}; the model cache (the cold start without
# scikit-learn) holds surrogates of every family
DEFAULT_TEMPERATURE_SCALED = False
# E_m and E_K are fractions: their regressors are fitted to the logit of the (clipped) value, so predictions and
# intervals stay inside (0, 1) (designkit.models, Links)
EFFICIENCY_LINK = "logit"

_CACHE: dict[tuple, "Surrogate"] = {}
_LOG = logging.getLogger("designkit")  # says when a load fits instead of reading the caches (the CLI shows it)
N_BOOTSTRAP = 20  # refits behind the band's edge intervals
BOOTSTRAP_SEED = 0  # seed of their resampling
N_BOOTSTRAP_MIN_RUNS = 10  # fewer runs than this: no refits (a resample would hold too few distinct runs)


class Surrogate:
    """Mechanism classifier and E_m, E_K regressors fitted to one release.

    table (pandas.DataFrame): the training table (:func:`designkit.data.training_table`).
    release (str): the release's name; note (str): its manifest note; root: the store it came from; origin
        (str | None): "shipped" (the repository's store) or "user" (another store), None when not read from a
        store.
    classifier_family (str): the classifier's family; regressor_family (str | Mapping): the family of both
        regressors, or ``{"E_m": family, "E_K": family}`` (:func:`regressor_families`); families of
        :mod:`designkit.models`. None (for these and ``temperature_scaled``): the module's defaults
        (:data:`DEFAULT_CLASSIFIER`, :data:`DEFAULT_REGRESSOR`, :data:`DEFAULT_TEMPERATURE_SCALED`).
    temperature_scaled (bool): whether the mechanism probabilities are temperature-scaled, p_T ∝ p^(1/T)
        (:func:`designkit.selection.apply_temperature`), by the temperature T fitted by log loss to the classifier's
        leave-one-slope-out probabilities of the release's runs (:func:`classifier_temperature`); ``temperature``
        may give T (:meth:`from_release` reads it from its cache). :meth:`predict` and :meth:`bootstrap_predict`
        return the scaled probabilities, ``temperature`` holds T (None when not scaled).

    The regressors are fitted in the logit of the fraction (:data:`EFFICIENCY_LINK`), and their latent σ is
    calibrated: ``interval_scale[target]`` is the factor (never below 1) by which σ must grow for the latent
    mean ± 1.645 σ to hold 90 % of the release's (transformed) runs when each slope is left out of the fit in
    turn (:func:`calibration_factor`); the link being monotone, the back-transformed interval holds the same
    runs. :meth:`predict` returns the calibrated σ and interval. Leaving a slope out is the
    situation of a query between sampled slopes, and at the gentlest and steepest slopes a harder one, so the
    factor errs on the wide side. A release of fewer than three slopes keeps the factor at 1. ``interval_scale``
    may be given (:meth:`from_release` reads it from its cache, module docstring).

    ``classifier``, ``E_m_model``, ``E_K_model``: the fitted models in their fitted form
    (:func:`designkit.fitted.fitted_form`: :class:`designkit.fitted.FittedClassifier` and
    :class:`designkit.fitted.FittedRegressor` for Gaussian processes, the forms of :mod:`designkit.fitted_linear`
    for the logistic and Bayesian polynomial families, those of :mod:`designkit.fitted_forest` for the random
    forests, each predicting as the scikit-learn estimator it was taken from). ``fits``
    (:class:`designkit.fitted.SurrogateFits` | None) may give them, with or without the bootstrap refits, instead
    of fitting them (:meth:`from_release` reads them from the model cache); they must be of the named families.
    """

    def __init__(self, table: pd.DataFrame, release: str, *, note: str = "", root=None,
                 classifier_family: str | None = None, regressor_family=None, temperature_scaled: bool | None = None,
                 temperature: float | None = None, interval_scale: dict | None = None, origin: str | None = None,
                 fits: SurrogateFits | None = None):
        if len(table) < 3:
            raise ValueError(f"release {release!r} holds {len(table)} usable barrier runs; the surrogates need "
                             f"at least 3")
        classifier_family, families, temperature_scaled = resolve_families(classifier_family, regressor_family,
                                                                           temperature_scaled)
        if temperature is not None:
            if not temperature_scaled:
                raise ValueError("a temperature is given but temperature_scaled is False")
            check_temperature(temperature)
        self.table = table
        self.release = release
        self.note = note
        self.root = root
        self.origin = origin
        X = design_matrix(table)
        if fits is not None and (fits.classifier.family, fits.E_m.family, fits.E_K.family) != (
                classifier_family, families["E_m"], families["E_K"]):
            raise ValueError(f"the fits given are of the families {fits.classifier.family!r}, {fits.E_m.family!r}, "
                             f"{fits.E_K.family!r}, not {classifier_family!r}, {families['E_m']!r}, "
                             f"{families['E_K']!r}")
        if fits is None or interval_scale is None or (temperature_scaled and temperature is None):
            from sklearn.exceptions import ConvergenceWarning

            with warnings.catch_warnings():
                # GP hyper-parameters at a bound (phi constant in a one-material release) are expected
                warnings.simplefilter("ignore", ConvergenceWarning)
                if fits is None:
                    fits = _fit(X, table, classifier_family, families)
                if interval_scale is None:
                    interval_scale = {target: calibration_factor(table, target, families[target], EFFICIENCY_LINK)
                                      for target in ("E_m", "E_K")}
                if temperature_scaled and temperature is None:
                    temperature = classifier_temperature(table, classifier_family)
        self.classifier_family, self.regressor_families = classifier_family, families
        self.temperature = None if temperature is None else float(temperature)
        self.classifier, self.E_m_model, self.E_K_model = fits.classifier, fits.E_m, fits.E_K
        self.interval_scale = {target: float(interval_scale[target]) for target in ("E_m", "E_K")}
        pairs = table[["theta_over_phi", "phi"]].to_numpy(float)
        by_point: dict = {}
        for (top, phi), s in zip(np.round(pairs, 9), table["s_over_r"].to_numpy(float)):
            by_point.setdefault((top, phi), set()).add(float(s))
        self.region = SampledRegion(pairs, {k: sorted(v) for k, v in by_point.items()})
        self._bootstrap: dict = {} if fits.bootstrap is None else {(N_BOOTSTRAP, BOOTSTRAP_SEED): fits.bootstrap}
        self._design = X
        self._points = DesignPoints(X)
        self._forms: dict | None = None

    @classmethod
    def from_release(cls, release: str | None = None, *, root=None, **families) -> "Surrogate":
        """Fit to ``release`` of the store at ``root`` (default: the shipped store; :func:`designkit.stores.locate`
        says which release None means and where an explicit release is looked for).

        The interval calibration is read from its cache (:func:`read_calibration`) when an entry for this
        training table, regressor families and code passes its check, else computed and written there; so is the
        temperature of temperature-scaled probabilities (:func:`read_temperature`). The fits of every family,
        the bootstrap refits included, are read likewise from the model cache
        (:func:`designkit.model_cache.read_fits`), else fitted and written there. ``families``: the keyword
        arguments ``classifier_family``, ``regressor_family`` and ``temperature_scaled`` of the class. What a load fits instead of reading it from a cache, and how long
        it took, is said on the logger ``designkit`` at level INFO (the command line shows it on stderr).
        """
        from .model_cache import model_cache_key, read_fits, write_fits
        from .stores import locate

        located = locate(release, root)
        manifest = located.manifest
        table = training_table(manifest["name"], root=located.root)
        classifier, regressor, scaled = resolve_families(**families)
        key = calibration_key(table, regressor)
        scale = read_calibration(key)
        regressor_key = _canonical(regressor)
        temperature = None
        if scaled:
            t_key = temperature_key(table, classifier)
            temperature = read_temperature(t_key)
        fits_key = model_cache_key(table, classifier, regressor_key, link=EFFICIENCY_LINK, n_bootstrap=N_BOOTSTRAP,
                                   bootstrap_seed=BOOTSTRAP_SEED)
        n_refits = N_BOOTSTRAP if len(table) >= N_BOOTSTRAP_MIN_RUNS else 0  # as _fit_bootstrap makes them
        fits = read_fits(fits_key, len(table), n_refits, n_points=len(DesignPoints(design_matrix(table))))
        work = [] if fits is not None else ["the models and their bootstrap refits"]
        work += ["the interval calibration (leave-one-slope-out)"] if scale is None else []
        work += ["the temperature of the probabilities (leave-one-slope-out)"] if scaled and temperature is None else []
        if work:
            _LOG.info(f"fitting {', '.join(work)} to release {manifest['name']} ({len(table)} runs), once per machine "
                      "and release: later loads read them from the caches")
        started = time.perf_counter()
        surrogate = cls(table, manifest["name"], note=manifest.get("note", ""), root=located.root,
                        classifier_family=classifier, regressor_family=regressor, temperature_scaled=scaled,
                        interval_scale=scale, temperature=temperature, origin=located.origin, fits=fits)
        if scale is None:
            write_calibration(key, surrogate.interval_scale)
        if surrogate.temperature is not None and temperature is None:
            write_temperature(t_key, surrogate.temperature)
        if fits is None:
            write_fits(fits_key, SurrogateFits(surrogate.classifier, surrogate.E_m_model, surrogate.E_K_model,
                                               surrogate.bootstrap()))
        if work:
            _LOG.info(f"fitted in {time.perf_counter() - started:.1f} s")
        return surrogate

    def predict(self, theta_over_phi: float, phi: float, s_over_r) -> dict:
        """Predictions along S/r at one slope and material.

        Returns a dict of arrays over ``s_over_r``: ``proba`` (n, 4), columns in the order of
        :data:`designkit.models.MECHANISMS` (R, P, B, I; a class absent from the release has probability 0);
        ``E_m``, ``E_K`` [-] (central values, inside (0, 1)); ``E_m_low``, ``E_m_high``, ``E_K_low``,
        ``E_K_high`` [-] (calibrated 90 % intervals, inside (0, 1)); ``E_m_std``, ``E_K_std`` (calibrated σ of
        the logit, see the class docstring). ``proba`` is temperature-scaled when the surrogate is.
        """
        s = np.atleast_1d(np.asarray(s_over_r, dtype=float))
        X = np.column_stack([np.full_like(s, theta_over_phi), s, np.full_like(s, phi)])
        forms = self.line_forms()
        line = QueryLine(X, self._points) if forms else None
        with one_blas_thread():
            if "classifier" in forms:
                raw = _one_vs_rest(forms["classifier"], line, self.classifier.scaler_, len(s))
            else:
                raw = self.classifier.predict_proba(X)
        proba = np.zeros((len(s), len(MECHANISMS)))
        for k, label in enumerate(self.classifier.classes_):
            proba[:, MECHANISMS.index(label)] = raw[:, k]
        if self.temperature is not None:
            proba = apply_temperature(proba, self.temperature)
        out = {"s_over_r": s, "proba": proba}
        for target, model in (("E_m", self.E_m_model), ("E_K", self.E_K_model)):
            if target in forms:
                with one_blas_thread():
                    mean, std = line.regression(forms[target])
            else:
                mean, std = model.predict_latent(X)
            std = std * self.interval_scale[target]
            out[target] = link_inverse(mean, model.link)
            out[f"{target}_low"] = link_inverse(mean - Z90 * std, model.link)
            out[f"{target}_high"] = link_inverse(mean + Z90 * std, model.link)
            out[f"{target}_std"] = std
        return out


    def line_forms(self) -> dict:
        """The Gaussian-process fits written over the release's design points (:mod:`designkit.points`), by which
        :meth:`predict` answers along S/r: ``"classifier"`` (a form per binary process) when the classifier is a
        Gaussian process of two mechanisms or more, ``"E_m"``, ``"E_K"`` for Gaussian-process regressors; made at
        the first prediction and kept."""
        if self._forms is None:
            n, of_run = len(self._points), self._points.of_run
            forms: dict = {}
            with one_blas_thread():
                if isinstance(self.classifier, FittedClassifier) and self.classifier.binaries is not None:
                    forms["classifier"] = [binary_point_form(b, of_run, n) for b in self.classifier.binaries]
                for target, model in (("E_m", self.E_m_model), ("E_K", self.E_K_model)):
                    if isinstance(model, FittedRegressor):
                        forms[target] = regressor_point_form(model, of_run, n)
            self._forms = forms
        return self._forms

    @property
    def models(self) -> dict:
        """The families that answer: ``{"classifier", "temperature", "E_m", "E_K"}`` (temperature None when the
        probabilities are as the classifier gives them)."""
        return {"classifier": self.classifier_family, "temperature": self.temperature, **self.regressor_families}

    # -- bootstrap refits: the band's own uncertainty ----------------------------------------------------------

    def bootstrap(self, n: int = N_BOOTSTRAP, seed: int = BOOTSTRAP_SEED) -> list[dict]:
        """``n`` refits of the classifier and the two regressors, each to a resample (with replacement, by run) of
        the training table, fitted once per surrogate and kept. A Gaussian-process refit keeps the kernel
        hyper-parameters of the full fit (the classifier's one per mechanism, one-vs-rest as the full fit) and
        refits the rest (latent function, weights) to the resample, so a refit costs milliseconds; it is kept over
        the table's design points (:class:`designkit.points.PointForm`: a classifier's process with its variance,
        a regressor's mean alone, which is all the band's edges use); the other families are refitted whole, in
        their fitted form where they have one. The spread of the refits' answers is the models' uncertainty from
        the finite set of runs (the intervals of E_m and E_K already carry the run-to-run scatter). Empty below
        N_BOOTSTRAP_MIN_RUNS runs. Each refit: ``{"classes", "classifiers", "E_m", "E_K"}``."""
        key = (int(n), int(seed))
        if self._bootstrap.get(key) is None:
            self._bootstrap[key] = self._fit_bootstrap(int(n), int(seed))
        return self._bootstrap[key]

    def _fit_bootstrap(self, n: int, seed: int) -> list[dict]:
        if len(self.table) < N_BOOTSTRAP_MIN_RUNS:
            return []
        from sklearn.exceptions import ConvergenceWarning
        from sklearn.gaussian_process import GaussianProcessClassifier

        from .models import EfficiencyRegressor, MechanismClassifier

        X = design_matrix(self.table)
        labels = self.table["mechanism"].to_numpy()
        rng = np.random.default_rng(seed)
        classes = list(self.classifier.classes_)
        gp = isinstance(self.classifier, FittedClassifier) and self.classifier.binaries is not None
        if gp:
            kernels = [binary.kernel.to_sklearn() for binary in self.classifier.binaries]
        refits = []
        with warnings.catch_warnings(), one_blas_thread():
            warnings.simplefilter("ignore", ConvergenceWarning)
            for _ in range(n):
                rows = rng.integers(0, len(X), len(X))
                Xb, yb = X[rows], labels[rows]
                of_run = self._points.of_run[rows]
                refit = {"classes": classes, "rows": rows}
                if gp:
                    Zb = self.classifier.scaler_.transform(Xb)
                    binaries = []
                    for k, label in enumerate(classes if len(classes) > 2 else classes[1:]):
                        target = (yb == label).astype(int)
                        if target.min() == target.max():
                            binaries.append(float(target[0]))       # a constant: the class always or never
                        else:
                            fitted = GaussianProcessClassifier(kernel=kernels[k], optimizer=None).fit(Zb, target)
                            binaries.append(binary_point_form(BinaryLaplaceGP.from_sklearn(fitted.base_estimator_),
                                                              of_run, len(self._points)))
                    refit["classifiers"] = binaries
                else:
                    refit["classifiers"] = fitted_form(MechanismClassifier(self.classifier.family).fit(Xb, yb))
                for target, model in (("E_m", self.E_m_model), ("E_K", self.E_K_model)):
                    kernel = model.kernel.to_sklearn() if isinstance(model, FittedRegressor) else None
                    refitted = fitted_form(EfficiencyRegressor(model.family, link=model.link, kernel=kernel).fit(
                        Xb, self.table[target].to_numpy(float)[rows]))
                    if isinstance(refitted, FittedRegressor):  # its mean is all the band's edges need
                        refitted = regressor_point_form(refitted, of_run, len(self._points), variance=False)
                    refit[target] = refitted
                refits.append(refit)
        return refits

    def bootstrap_predict(self, theta_over_phi: float, phi: float, s_over_r, n: int = N_BOOTSTRAP) -> list[dict]:
        """For each refit of :meth:`bootstrap`: ``proba`` (m, 4) over MECHANISMS and the central ``E_m``,
        ``E_K`` along ``s_over_r`` at one slope and material; ``proba`` temperature-scaled as :meth:`predict`'s
        (by the full fit's temperature).

        Gaussian-process refits are kept and evaluated over the table's design points along the query line
        (:mod:`designkit.points`): a resample holds runs of the table, and the classifier's refits keep the full
        fit's kernels and input standardisation, so its kernel factors along the line are computed once for all of
        them (a regressor refit standardises its inputs anew, and has its own)."""
        s = np.atleast_1d(np.asarray(s_over_r, dtype=float))
        X = np.column_stack([np.full_like(s, theta_over_phi), s, np.full_like(s, phi)])
        refits = self.bootstrap(n)
        line = QueryLine(X, self._points)
        out = []
        with one_blas_thread():
            for refit in refits:
                proba = np.zeros((len(s), len(MECHANISMS)))
                classes = refit["classes"]
                models = refit["classifiers"]
                if isinstance(models, list):
                    raw = _one_vs_rest(models, line, self.classifier.scaler_, len(s))
                    for k, label in enumerate(classes):
                        proba[:, MECHANISMS.index(label)] = raw[:, k]
                else:
                    raw = models.predict_proba(X)
                    for k, label in enumerate(models.classes_):
                        proba[:, MECHANISMS.index(label)] = raw[:, k]
                if self.temperature is not None:
                    proba = apply_temperature(proba, self.temperature)
                pred = {"proba": proba}
                for target in ("E_m", "E_K"):
                    model = refit[target]
                    if isinstance(model, PointForm):
                        latent, _ = line.regression(model, with_std=False)
                        pred[target] = link_inverse(latent, model.link)
                    else:
                        pred[target] = model.predict(X)
                out.append(pred)
        return out


def _one_vs_rest(binaries: list, line: QueryLine, scaler, m: int) -> np.ndarray:
    """(m, classes) probabilities of a Gaussian-process classifier from its binary processes along ``line``
    (:class:`designkit.points.PointForm`, or a constant 0 or 1 for a class a resample always or never holds): one
    process of two classes gives (1 − p, p); several, one-vs-rest, are normalised to sum to one, as
    :meth:`designkit.fitted.FittedClassifier.predict_proba` normalises them (a row of zeros, which the logistic
    integral never gives, is spread evenly over the classes)."""
    cols = [np.full(m, b) if isinstance(b, float) else line.probability(b, scaler) for b in binaries]
    if len(cols) == 1:
        return np.column_stack([1.0 - cols[0], cols[0]])
    raw = np.column_stack(cols)
    total = raw.sum(axis=1, keepdims=True)
    return np.where(total > 0, raw / np.where(total > 0, total, 1.0), 1.0 / raw.shape[1])


def resolve_families(classifier_family: str | None = None, regressor_family=None,
                     temperature_scaled: bool | None = None) -> tuple[str, dict, bool]:
    """(classifier family, :func:`regressor_families`, temperature scaling), None taking the module's defaults
    as they are at the call; ValueError naming an argument that is not one of the allowed values."""
    classifier_family = DEFAULT_CLASSIFIER if classifier_family is None else classifier_family
    if classifier_family not in CLASSIFIER_FAMILIES:
        raise ValueError(f"classifier_family must be one of {CLASSIFIER_FAMILIES}, got {classifier_family!r}")
    families = regressor_families(DEFAULT_REGRESSOR if regressor_family is None else regressor_family)
    temperature_scaled = DEFAULT_TEMPERATURE_SCALED if temperature_scaled is None else temperature_scaled
    if not isinstance(temperature_scaled, bool):
        raise ValueError(f"temperature_scaled must be True or False, got {temperature_scaled!r}")
    return classifier_family, families, temperature_scaled


def regressor_families(regressor_family) -> dict:
    """``{"E_m": family, "E_K": family}`` from one family name for both regressors, or from a mapping with a
    family name for each of E_m and E_K (names of :data:`designkit.models.REGRESSOR_FAMILIES`)."""
    from collections.abc import Mapping

    if isinstance(regressor_family, str):
        families = {"E_m": regressor_family, "E_K": regressor_family}
    elif isinstance(regressor_family, Mapping) and set(regressor_family) == set(_TARGETS):
        families = {target: regressor_family[target] for target in _TARGETS}
    else:
        raise ValueError(f"regressor_family must be a family name or a mapping of E_m and E_K to family names, "
                         f"got {regressor_family!r}")
    for target, family in families.items():
        if family not in REGRESSOR_FAMILIES:
            raise ValueError(f"regressor_family of {target} must be one of {REGRESSOR_FAMILIES}, got {family!r}")
    return families


def _canonical(families: dict):
    """One family name when both regressors share it, else the mapping (how the caches' keys name them)."""
    return families["E_m"] if families["E_m"] == families["E_K"] else families


def _fit(X: np.ndarray, table: pd.DataFrame, classifier_family: str, families: dict) -> SurrogateFits:
    """The classifier and the two regressors (``families``: of :func:`regressor_families`) fitted to the design
    matrix ``X`` of ``table`` (scikit-learn), each in its fitted form (:func:`designkit.fitted.fitted_form`); no
    bootstrap refits yet."""
    from .models import EfficiencyRegressor, MechanismClassifier

    classifier = MechanismClassifier(classifier_family).fit(X, table["mechanism"].to_numpy())
    E_m = EfficiencyRegressor(families["E_m"], link=EFFICIENCY_LINK).fit(X, table["E_m"].to_numpy())
    E_K = EfficiencyRegressor(families["E_K"], link=EFFICIENCY_LINK).fit(X, table["E_K"].to_numpy())
    return SurrogateFits(fitted_form(classifier), fitted_form(E_m), fitted_form(E_K))


# -- the calibration cache ---------------------------------------------------------------------------------------

CALIBRATION_FORMAT = 2  # 2: factors on the σ of the logit (EFFICIENCY_LINK)
_TARGETS = ("E_m", "E_K")


class CalibrationCacheWarning(UserWarning):
    """A calibration cache entry failed its check and is recomputed."""


def calibration_cache_dir() -> Path:
    """Folder of the interval calibration cache, ``$XDG_CACHE_HOME/slitdam/designkit`` (``~/.cache`` without
    XDG_CACHE_HOME), read from the environment at each call."""
    cache = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(cache) / "slitdam" / "designkit"


def _digest_of(what: str, table: pd.DataFrame, columns: list, families: str) -> str:
    """sha256 (hex) of ``what`` (the kind of entry and its format), the ``columns`` of ``table``, ``families``,
    the library versions and designkit's model, table and calibration code."""
    from .model_cache import library_versions

    versions = library_versions()
    here = Path(__file__).resolve().parent
    digest = hashlib.sha256(f"{what}\n".encode())
    digest.update(table[columns].to_csv(index=False).encode())
    digest.update(f"{families} link {EFFICIENCY_LINK} sklearn {versions['sklearn']} numpy "
                  f"{versions['numpy']} scipy {versions['scipy']}".encode())
    for name in ("common.py", "data.py", "models.py", "selection.py", "surrogate.py"):
        digest.update((here / name).read_bytes())
    return digest.hexdigest()


def calibration_key(table: pd.DataFrame, regressor_family) -> str:
    """sha256 (hex) of everything the calibration factors are computed from: the training table's design
    coordinates, outcomes and slopes (its content, whichever release or store it came from), the regressor
    families (one name or a mapping, :func:`regressor_families`), the versions of scikit-learn, numpy and scipy
    (scikit-learn's from its installed metadata: the key is computed without importing it), and designkit's
    model, table and calibration code."""
    families = _canonical(regressor_families(regressor_family))
    if not isinstance(families, str):
        families = json.dumps(families, sort_keys=True)
    return _digest_of(f"designkit calibration {CALIBRATION_FORMAT}", table,
                      list(dict.fromkeys(list(FEATURES) + list(_TARGETS))), families)


def temperature_key(table: pd.DataFrame, classifier_family: str) -> str:
    """sha256 (hex) of everything :func:`classifier_temperature` is computed from: the training table's design
    coordinates and mechanisms, the classifier family, the library versions and designkit's code (as
    :func:`calibration_key`)."""
    return _digest_of(f"designkit temperature {CALIBRATION_FORMAT}", table, list(FEATURES) + ["mechanism"],
                      classifier_family)


def _entry_checksum(key: str, interval_scale: dict) -> str:
    body = json.dumps({"format": CALIBRATION_FORMAT, "key": key, "interval_scale": interval_scale}, sort_keys=True)
    return hashlib.sha256(body.encode()).hexdigest()


def _problem_of_header(entry, key: str) -> str | None:
    """Why a parsed cache entry is not one of this format written for ``key``, or None when it is."""
    if not isinstance(entry, dict):
        return "it is not a JSON object"
    if entry.get("format") != CALIBRATION_FORMAT:
        return f"its format is {entry.get('format')!r}, not {CALIBRATION_FORMAT}"
    if entry.get("key") != key:
        return "it was written for other inputs"
    return None


def _problem_of_entry(entry, key: str) -> str | None:
    """Why a parsed cache entry cannot be used for ``key``, or None when it can."""
    problem = _problem_of_header(entry, key)
    if problem is not None:
        return problem
    scale = entry.get("interval_scale")
    if not isinstance(scale, dict) or set(scale) != set(_TARGETS):
        return f"it does not hold one factor for each of {', '.join(_TARGETS)}"
    for target in _TARGETS:
        value = scale[target]
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 1.0:
            return f"its factor for {target} is {value!r}, not a finite number >= 1"
    if entry.get("sha256") != _entry_checksum(key, scale):
        return "its checksum does not match its content"
    return None


def _read_entry(path: Path, problem_of, what: str) -> dict | None:
    """The parsed cache entry at ``path`` when ``problem_of(entry)`` finds none, else None (with a
    :class:`CalibrationCacheWarning` naming the file, the problem and ``what`` is recomputed, unless there is no
    file)."""
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return None
    except OSError as exc:
        warnings.warn(f"calibration cache {path} cannot be read ({exc}); recomputing {what}",
                      CalibrationCacheWarning, stacklevel=4)
        return None
    try:
        entry = json.loads(data.decode("utf-8"))
    except ValueError as exc:  # not UTF-8, or not JSON
        problem = f"it is not valid JSON text ({exc})"
    else:
        problem = problem_of(entry)
    if problem is not None:
        warnings.warn(f"calibration cache {path} failed its check: {problem}; recomputing {what} and "
                      f"rewriting the file", CalibrationCacheWarning, stacklevel=4)
        return None
    return entry


def _write_entry(path: Path, entry: dict) -> None:
    """Write ``entry`` at ``path`` atomically; a folder that cannot be written is passed over (a cache only)."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        partial = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp")
        partial.write_text(json.dumps(entry, indent=1) + "\n", encoding="utf-8")
        os.replace(partial, path)
    except OSError:
        pass


def read_calibration(key: str) -> dict | None:
    """The cached factors for ``key``, or None when there is no entry or the entry fails its check (then
    with a :class:`CalibrationCacheWarning` naming the file; the caller recomputes and rewrites it)."""
    entry = _read_entry(calibration_cache_dir() / f"{key}.json", lambda e: _problem_of_entry(e, key),
                        "the calibration")
    return None if entry is None else {target: float(entry["interval_scale"][target]) for target in _TARGETS}


def write_calibration(key: str, interval_scale: dict) -> None:
    """Write the factors for ``key`` with their checksum, atomically. A cache only: a folder that cannot be
    written costs the next load the fits, nothing else."""
    scale = {target: float(interval_scale[target]) for target in _TARGETS}
    _write_entry(calibration_cache_dir() / f"{key}.json",
                 {"format": CALIBRATION_FORMAT, "key": key, "interval_scale": scale,
                  "sha256": _entry_checksum(key, scale)})


def _temperature_checksum(key: str, temperature: float) -> str:
    body = json.dumps({"format": CALIBRATION_FORMAT, "key": key, "temperature": temperature}, sort_keys=True)
    return hashlib.sha256(body.encode()).hexdigest()


def _problem_of_temperature_entry(entry, key: str) -> str | None:
    problem = _problem_of_header(entry, key)
    if problem is not None:
        return problem
    try:
        check_temperature(entry.get("temperature"))
    except ValueError as exc:
        return f"its {exc}"
    if entry.get("sha256") != _temperature_checksum(key, entry["temperature"]):
        return "its checksum does not match its content"
    return None


def read_temperature(key: str) -> float | None:
    """The cached temperature for ``key`` (:func:`temperature_key`), or None as :func:`read_calibration`."""
    entry = _read_entry(calibration_cache_dir() / f"temperature-{key}.json",
                        lambda e: _problem_of_temperature_entry(e, key), "the temperature")
    return None if entry is None else float(entry["temperature"])


def write_temperature(key: str, temperature: float) -> None:
    """Write the temperature for ``key`` with its checksum, atomically (a cache only, as
    :func:`write_calibration`)."""
    temperature = float(check_temperature(temperature))
    _write_entry(calibration_cache_dir() / f"temperature-{key}.json",
                 {"format": CALIBRATION_FORMAT, "key": key, "temperature": temperature,
                  "sha256": _temperature_checksum(key, temperature)})


def classifier_temperature(table: pd.DataFrame, family: str = DEFAULT_CLASSIFIER) -> float:
    """The temperature of :func:`designkit.selection.fit_temperature` fitted to the leave-one-slope-out
    probabilities of the ``family`` classifier on the runs of ``table`` (those that
    :func:`designkit.selection.compare_families` scores, the table's ``temperature``): one number for the whole
    release. 1 (the probabilities as they are) with a single slope, which leaves no slope out."""
    from sklearn.exceptions import ConvergenceWarning

    from .selection import _groups, fit_temperature, out_of_fold_probabilities

    if len(np.unique(_groups(table))) < 2:
        return 1.0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)  # as in the scores and the fits
        return fit_temperature(table["mechanism"].to_numpy(), out_of_fold_probabilities(table, family))


def calibration_factor(table: pd.DataFrame, target: str, family: str | None = None,
                       link: str = "identity") -> float:
    """Factor (>= 1) on the regressor's σ that makes mean ± 1.645 σ hold 90 % of the runs of ``table`` in
    leave-one-slope-out cross-validation, in the space of ``link`` (y there is ``link_forward(target, link)``,
    the mean and σ latent): the 90 % quantile of |y − mean| / σ over the out-of-fold
    predictions, over 1.645: the ⌈0.9 n⌉-th smallest |z| (nudged up by 1e-9 against rounding), the least factor
    that holds at least 90 % of the n runs. 1 with fewer than three slopes (too few folds to say)."""
    from .selection import _groups, out_of_fold_regression

    family = regressor_families(DEFAULT_REGRESSOR)[target] if family is None else family
    if len(np.unique(_groups(table))) < 3:
        return 1.0
    mean, std = out_of_fold_regression(table, target, family, link)
    return factor_holding_ninety_percent(link_forward(table[target].to_numpy(float), link), mean, std)


def factor_holding_ninety_percent(y, mean, std) -> float:
    """The least factor c >= 1 such that |y − mean| <= 1.645 c σ for at least 90 % of the values (see
    :func:`calibration_factor`)."""
    z = np.sort(np.abs(np.asarray(y, float) - mean) / np.maximum(std, 1e-12))
    needed = z[math.ceil(0.9 * len(z)) - 1] * (1.0 + 1e-9)
    return float(max(1.0, needed / Z90))


def load_surrogate(release: str | None = None, *, root=None, **families) -> Surrogate:
    """The surrogate of ``release`` (see :meth:`Surrogate.from_release`), fitted once per process and kept,
    keyed by the store, the release, the content of its manifest (which lists its runs and the sha256 of
    their files) and the families as resolved (:func:`resolve_families`: a default given by name is the default)."""
    from .stores import locate

    located = locate(release, root)
    manifest_digest = hashlib.sha256(json.dumps(located.manifest, sort_keys=True).encode()).hexdigest()
    classifier, regressor, scaled = resolve_families(**families)
    key = (str(located.root), located.release, manifest_digest, classifier, json.dumps(regressor, sort_keys=True),
           scaled)
    if key not in _CACHE:
        _CACHE[key] = Surrogate.from_release(located.release, root=located.root, classifier_family=classifier,
                                             regressor_family=regressor, temperature_scaled=scaled)
    return _CACHE[key]
