"""Choosing the model families: cross-validation that leaves out whole slopes, and calibration.

A surrogate is used to answer at slopes the database did not sample, so it is scored the same way: each
fold leaves out every run of one θ/φ value (``sklearn.model_selection.LeaveOneGroupOut`` with θ/φ as the
group), the model is fitted on the other slopes and scored on the left-out one. Replicate runs (several
seeds at one point) stay in the same fold as their slope.

Scores: classifiers — log loss, Brier score (multi-class, summed over classes) and accuracy of the
out-of-fold probabilities, and the expected calibration error (ECE) of the top-class probability over
``bins`` equal-width bins; regressors — RMSE of the central value, and the coverage of the nominal 90 % interval
(latent mean ± 1.645 σ, mapped back through the link), which a calibrated regressor keeps near 0.90. The
regressors are scored in the link the surrogates use (``link``, default "logit": :mod:`designkit.models`).

Calibrated out of fold. A surrogate's probabilities and intervals may be recalibrated from these same
out-of-fold predictions, so the scores say how each recalibration does on a slope it did not see: the
mechanism probabilities by a temperature (:func:`fit_temperature`, p_T ∝ p^(1/T), one number fitted by log
loss), the regressors' σ by the factor of :func:`designkit.surrogate.factor_holding_ninety_percent`; for each
left-out slope the temperature or the factor is fitted to the other slopes' out-of-fold predictions only
(:func:`out_of_fold_temperatures`, :func:`out_of_fold_interval_coverage`). This is not a nested
cross-validation: those predictions come from models that were trained on the left-out slope, so the slope
still enters its own scaling through them; fitting one number per fold keeps what that can flatter small.

Replicates: all runs of one design point have the same coordinates, hence identical out-of-fold probabilities,
so in the top-class reliability table (:func:`calibration_table`) a point's runs fall in one confidence bin,
and each bin compares its mean probability with the frequency of the predicted letter over the replicate runs
of its points.

The rule that picks the families from the table is :func:`choose_families`; :func:`families_of_choice` turns
its choice into the surrogate's arguments, which fit the chosen temperature to the whole release and apply it
to every probability they answer with (:class:`designkit.surrogate.Surrogate`).

``python -m designkit select [--release NAME]`` prints the table and the choice.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pandas as pd
from sklearn.exceptions import ConvergenceWarning
from sklearn.model_selection import LeaveOneGroupOut

from .common import _check_probabilities, apply_temperature
from .data import design_matrix
from .models import (CLASSIFIER_FAMILIES, MECHANISMS, REGRESSOR_FAMILIES, Z90, EfficiencyRegressor,
                     MechanismClassifier, link_forward, link_inverse)

__all__ = ["out_of_fold_probabilities", "out_of_fold_regression", "calibration_table", "compare_families",
           "fit_temperature", "apply_temperature", "out_of_fold_temperatures", "out_of_fold_interval_coverage",
           "choose_families", "choice_lines", "families_of_choice", "families_in_use", "reliability_of_choice",
           "ECE_MAX", "COVERAGE_BAND"]

ECE_MAX = 0.05  # largest leave-one-slope-out ECE of the mechanism probabilities that qualifies a classifier
COVERAGE_BAND = (0.85, 0.95)  # leave-one-slope-out coverage of the 90 % interval that qualifies a regressor
TEMPERATURE_RANGE = (0.05, 20.0)  # searched by fit_temperature
LOG_FLOOR = 1e-15  # the probability a log loss gives a letter predicted impossible


def _groups(table: pd.DataFrame) -> np.ndarray:
    return np.round(table["theta_over_phi"].to_numpy(float), 6)


def out_of_fold_probabilities(table: pd.DataFrame, family: str) -> np.ndarray:
    """(n, 4) probabilities of R, P, B, I for each run, from a model that never saw its slope."""
    X, y = design_matrix(table), table["mechanism"].to_numpy()
    proba = np.zeros((len(table), len(MECHANISMS)))
    for train, test in LeaveOneGroupOut().split(X, y, _groups(table)):
        model = MechanismClassifier(family).fit(X[train], y[train])
        p = model.predict_proba(X[test])
        for k, label in enumerate(model.classes_):
            proba[test, MECHANISMS.index(label)] = p[:, k]
    return proba


def out_of_fold_regression(table: pd.DataFrame, target: str, family: str,
                           link: str = "identity") -> tuple[np.ndarray, np.ndarray]:
    """Out-of-fold latent mean and standard deviation of ``target`` ("E_m" or "E_K") for each run: of the
    target itself for the identity link, of ``link_forward(target, link)`` otherwise (the regressor is fitted
    to the transformed target, as an :class:`EfficiencyRegressor` of that link is)."""
    X, y = design_matrix(table), link_forward(table[target].to_numpy(float), link)
    mean, std = np.zeros(len(y)), np.zeros(len(y))
    for train, test in LeaveOneGroupOut().split(X, y, _groups(table)):
        model = EfficiencyRegressor(family).fit(X[train], y[train])
        mean[test], std[test] = model.predict(X[test], return_std=True)
    return mean, std


def calibration_table(labels, proba: np.ndarray, bins: int = 5) -> pd.DataFrame:
    """Reliability of the top-class probability: per bin, mean confidence, observed accuracy and count."""
    labels = np.asarray(labels)
    top = np.argmax(proba, axis=1)
    confidence = proba[np.arange(len(top)), top]
    correct = np.array([MECHANISMS[k] == label for k, label in zip(top, labels)], dtype=float)
    edges = np.linspace(0.0, 1.0, bins + 1)
    which = np.clip(np.digitize(confidence, edges[1:-1]), 0, bins - 1)
    rows = []
    for b in range(bins):
        mask = which == b
        rows.append({"bin_low": edges[b], "bin_high": edges[b + 1], "count": int(mask.sum()),
                     "confidence": float(confidence[mask].mean()) if mask.any() else np.nan,
                     "accuracy": float(correct[mask].mean()) if mask.any() else np.nan})
    return pd.DataFrame(rows)


def _groups_at_least_two(groups) -> np.ndarray:
    unique = np.unique(groups)
    if len(unique) < 2:
        raise ValueError(f"recalibration out of fold needs runs at two theta/phi values at least, got {len(unique)}")
    return unique


def fit_temperature(labels, proba: np.ndarray) -> float:
    """The temperature T (in :data:`TEMPERATURE_RANGE`) whose probabilities p_T (:func:`apply_temperature`)
    have the least mean log loss on ``labels`` (letters of :data:`MECHANISMS`; ``proba`` (n, 4) in that order;
    a true letter of probability 0 counts as :data:`LOG_FLOOR`, as in the scores). T > 1 softens probabilities
    that are too sure of themselves, T < 1 sharpens timid ones; T = 1 leaves them as they are. A T at an end
    of the range means the best lies beyond it."""
    from scipy.optimize import minimize_scalar

    proba = _check_probabilities(proba)
    true = np.array([MECHANISMS.index(label) for label in labels])
    if len(true) != len(proba) or len(true) == 0:
        raise ValueError(f"labels and proba must hold the same runs, at least one: {len(true)} and {len(proba)}")
    rows = np.arange(len(true))

    def loss(log_t: float) -> float:
        p_true = apply_temperature(proba, math.exp(log_t))[rows, true]
        return float(-np.log(np.maximum(p_true, LOG_FLOOR)).mean())

    low, high = (math.log(v) for v in TEMPERATURE_RANGE)
    found = minimize_scalar(loss, bounds=(low, high), method="bounded", options={"xatol": 1e-6})
    return float(math.exp(found.x))


def out_of_fold_temperatures(table: pd.DataFrame, proba: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Temperature-scaled out-of-fold probabilities: the runs of each slope (θ/φ) scaled by the temperature
    fitted to the other slopes' runs and probabilities (the fit itself never reads the left-out slope's letters;
    the slope enters only through the models that predicted the other slopes, which were trained on it); and
    each run's temperature. ``proba``: :func:`out_of_fold_probabilities` of ``table``."""
    groups, labels = _groups(table), table["mechanism"].to_numpy()
    proba = _check_probabilities(proba)
    scaled, temperatures = np.empty_like(proba), np.empty(len(labels))
    for group in _groups_at_least_two(groups):
        held = groups == group
        temperature = fit_temperature(labels[~held], proba[~held])
        scaled[held] = apply_temperature(proba[held], temperature)
        temperatures[held] = temperature
    return scaled, temperatures


def out_of_fold_interval_coverage(y, mean, std, groups) -> float:
    """Share of the values ``y`` inside mean ± 1.645 c σ where, for each group's values, c is the factor that the
    other groups' values would have given (:func:`designkit.surrogate.factor_holding_ninety_percent`): the
    coverage of the widened 90 % interval on a slope whose runs did not enter its factor (they enter, as
    above, only through the models that predicted the other slopes)."""
    from .surrogate import factor_holding_ninety_percent

    y, mean, std, groups = (np.asarray(a, float) for a in (y, mean, std, groups))
    if not (len(y) == len(mean) == len(std) == len(groups)) or not np.all(np.isfinite(np.r_[y, mean, std])):
        raise ValueError("y, mean and std must be finite and of one length with groups")
    covered = np.zeros(len(y), dtype=bool)
    for group in _groups_at_least_two(groups):
        held = groups == group
        factor = factor_holding_ninety_percent(y[~held], mean[~held], std[~held])
        covered[held] = np.abs(y[held] - mean[held]) <= Z90 * factor * np.maximum(std[held], 1e-12)
    return float(covered.mean())


def _classifier_scores(labels, proba: np.ndarray, bins: int) -> dict:
    onehot = np.array([[label == m for m in MECHANISMS] for label in labels], dtype=float)
    p_true = np.clip((proba * onehot).sum(axis=1), LOG_FLOOR, 1.0)
    cal = calibration_table(labels, proba, bins)
    filled = cal.dropna()
    ece = float((filled["count"] * (filled["confidence"] - filled["accuracy"]).abs()).sum() / cal["count"].sum())
    return {"log_loss": float(-np.log(p_true).mean()), "brier": float(((proba - onehot) ** 2).sum(axis=1).mean()),
            "accuracy": float(np.mean(np.array(MECHANISMS)[np.argmax(proba, axis=1)] == np.asarray(labels))),
            "ece": ece}


def compare_families(table: pd.DataFrame, *, bins: int = 5, link: str = "logit",
                     keep: dict | None = None) -> pd.DataFrame:
    """Leave-one-θ/φ-out scores of every family: one row per (target, family); regressors in ``link``.

    Classifiers: log loss, Brier score, accuracy and ECE of the out-of-fold probabilities as they are, and
    ``log_loss_temperature``, ``ece_temperature`` of the same probabilities temperature-scaled out of fold
    (:func:`out_of_fold_temperatures`), with ``temperature`` fitted to all runs. Regressors: RMSE, the coverage of
    the regressor's own 90 % interval (``coverage_90``), and of the interval widened by the factor fitted to the
    other slopes (``coverage_90_calibrated``, :func:`out_of_fold_interval_coverage`). ``keep`` (a dict), when
    given, receives each classifier family's out-of-fold probabilities as ``{family: (as they are,
    temperature-scaled out of fold)}``, for its reliability table (:func:`reliability_of_choice`)."""
    from .surrogate import factor_holding_ninety_percent

    groups = _groups(table)
    if len(np.unique(groups)) < 2:
        raise ValueError("cross-validation by slope needs runs at two theta/phi values at least")
    labels = table["mechanism"].to_numpy()
    rows = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        for family in CLASSIFIER_FAMILIES:
            proba = out_of_fold_probabilities(table, family)
            scaled, _ = out_of_fold_temperatures(table, proba)
            if keep is not None:
                keep[family] = (proba, scaled)
            tempered = _classifier_scores(labels, scaled, bins)
            rows.append({"target": "mechanism", "family": family, **_classifier_scores(labels, proba, bins),
                         "log_loss_temperature": tempered["log_loss"], "ece_temperature": tempered["ece"],
                         "temperature": fit_temperature(labels, proba)})
        for target in ("E_m", "E_K"):
            y = table[target].to_numpy(float)
            z = link_forward(y, link)
            for family in REGRESSOR_FAMILIES:
                mean, std = out_of_fold_regression(table, target, family, link)
                covered = np.abs(z - mean) <= Z90 * std
                centre = link_inverse(mean, link)
                rows.append({"target": target, "family": family,
                             "rmse": float(np.sqrt(np.mean((y - centre) ** 2))),
                             "coverage_90": float(covered.mean()),
                             "coverage_90_calibrated": out_of_fold_interval_coverage(z, mean, std, groups),
                             "factor": factor_holding_ninety_percent(z, mean, std)})
    return pd.DataFrame(rows)


_NEEDED = {"mechanism": ("ece", "log_loss", "ece_temperature", "log_loss_temperature", "temperature"),
           "E_m": ("rmse", "coverage_90_calibrated"), "E_K": ("rmse", "coverage_90_calibrated")}


def _finite(*values) -> bool:
    return all(isinstance(v, (int, float, np.floating)) and math.isfinite(v) for v in values)


def choose_families(scores: pd.DataFrame, *, ece_max: float = ECE_MAX,
                    coverage_band: tuple[float, float] = COVERAGE_BAND) -> dict:
    """The model families by a rule on the scores of :func:`compare_families` (all leave-one-slope-out).

    Mechanism: each family's probabilities as they are and temperature-scaled are candidates; those whose ECE
    is at most ``ece_max`` qualify, and of them the one of least log loss is chosen. E_m and E_K, each apart:
    the families whose widened interval's coverage lies in ``coverage_band`` (ends included) qualify, and of
    them the one of least RMSE is chosen. When no candidate qualifies, the choice is made as if all did (the
    least log loss, a proper score of calibration and sharpness together; the least RMSE, since an interval can
    still be widened where a central value cannot be mended), and ``meets`` says so. A candidate whose scores
    are not finite numbers is never chosen; a target without rows in ``scores``, or without one finite
    candidate, is left out of the choice.

    Returns, per target, a dict with ``family``, ``meets`` and the scores that decided (for the mechanism also
    ``temperature``: None for the probabilities as they are, else the temperature fitted to all runs), and under
    ``rule`` the rule's parameters."""
    low, high = coverage_band
    if not (_finite(low, high) and 0.0 <= low <= 0.9 <= high <= 1.0):
        raise ValueError(f"coverage_band must hold 0.9 within [0, 1], got {coverage_band!r}")
    if isinstance(ece_max, bool) or not (_finite(ece_max) and 0.0 <= ece_max <= 1.0):
        raise ValueError(f"ece_max must be a number in [0, 1], got {ece_max!r}")
    if "target" not in scores or "family" not in scores:
        raise ValueError("scores must be a table of compare_families, with columns target and family")
    choice = {}
    for target, columns in _NEEDED.items():
        rows = scores[scores["target"] == target]
        missing = [c for c in columns if c not in rows]
        if len(rows) and missing:
            raise ValueError(f"scores of {target} lack the columns {', '.join(missing)} (a table of an older "
                             f"compare_families?)")
        if target == "mechanism":
            candidates = []
            for _, row in rows.iterrows():
                candidates.append({"family": row["family"], "temperature": None, "ece": row["ece"],
                                   "log_loss": row["log_loss"]})
                candidates.append({"family": row["family"], "temperature": float(row["temperature"]),
                                   "ece": row["ece_temperature"], "log_loss": row["log_loss_temperature"]})
            candidates = [c for c in candidates if _finite(c["ece"], c["log_loss"])
                          and (c["temperature"] is None or _finite(c["temperature"]))]
            qualified = [c for c in candidates if c["ece"] <= ece_max]
            key = "log_loss"
        else:
            candidates = [{"family": r["family"], "rmse": r["rmse"], "coverage": r["coverage_90_calibrated"]}
                          for _, r in rows.iterrows() if _finite(r["rmse"], r["coverage_90_calibrated"])]
            qualified = [c for c in candidates if low <= c["coverage"] <= high]
            key = "rmse"
        if candidates:
            best = min(qualified or candidates, key=lambda c: c[key])
            choice[target] = {**best, "meets": bool(qualified)}
    choice["rule"] = {"ece_max": ece_max, "coverage_band": (low, high)}
    return choice


def reliability_of_choice(table: pd.DataFrame, choice: dict, kept: dict, bins: int = 5) -> pd.DataFrame:
    """The reliability table (:func:`calibration_table`) of the mechanism probabilities :func:`choose_families`
    chose, out of fold: the chosen family's, temperature-scaled out of fold when the choice scales them; from
    ``kept``, the probabilities :func:`compare_families` kept."""
    proba, scaled = kept[choice["mechanism"]["family"]]
    return calibration_table(table["mechanism"], proba if choice["mechanism"]["temperature"] is None else scaled, bins)


def choice_lines(choice: dict) -> list[str]:
    """The families :func:`choose_families` picked, a line per target, saying whether each meets its rule."""
    ece_max, (low, high) = choice["rule"]["ece_max"], choice["rule"]["coverage_band"]
    lines = []
    if "mechanism" in choice:
        mech = choice["mechanism"]
        scaled = ("as they are" if mech["temperature"] is None
                  else f"temperature-scaled (T = {mech['temperature']:.2f})")
        missed = ("" if mech["meets"]
                  else f" (no candidate reaches ECE <= {ece_max}: the least log loss of all is taken)")
        lines.append(f"chosen for the mechanism: {mech['family']}, probabilities {scaled}: ECE {mech['ece']:.4f}, "
                     f"log loss {mech['log_loss']:.3f}{missed}")
    for target in ("E_m", "E_K"):
        if target not in choice:
            continue
        c = choice[target]
        missed = "" if c["meets"] else f" (none in {low}-{high}: the least RMSE of all is taken)"
        lines.append(f"chosen for {target}: {c['family']}: RMSE {c['rmse']:.3f}, widened 90 % interval covers "
                     f"{c['coverage']:.2f} out of fold{missed}")
    return lines


def families_of_choice(choice: dict) -> dict:
    """The keyword arguments of :class:`designkit.surrogate.Surrogate` (and of ``from_release``,
    ``load_surrogate``) that answer with the families :func:`choose_families` picked: ``classifier_family``,
    ``temperature_scaled`` and ``regressor_family`` (one name when E_m and E_K share it, else one per target).
    The temperature itself is fitted again by the surrogate to its release (the same fit as the table's)."""
    missing = [target for target in ("mechanism", "E_m", "E_K") if target not in choice]
    if missing:
        raise ValueError(f"the choice has no family for {', '.join(missing)} (too few finite scores?)")
    regressors = {target: choice[target]["family"] for target in ("E_m", "E_K")}
    return {"classifier_family": choice["mechanism"]["family"],
            "temperature_scaled": choice["mechanism"]["temperature"] is not None,
            "regressor_family": regressors["E_m"] if regressors["E_m"] == regressors["E_K"] else regressors}


def families_in_use() -> str:
    """The line saying which families designkit answers with today (:mod:`designkit.surrogate`'s defaults)."""
    from .surrogate import DEFAULT_CLASSIFIER, DEFAULT_REGRESSOR, DEFAULT_TEMPERATURE_SCALED, regressor_families

    scaled = "temperature-scaled" if DEFAULT_TEMPERATURE_SCALED else "as they are"
    families = regressor_families(DEFAULT_REGRESSOR)
    regressors = (f"{families['E_m']} for E_m and E_K" if families["E_m"] == families["E_K"]
                  else f"{families['E_m']} for E_m, {families['E_K']} for E_K")
    return f"in use by designkit: {DEFAULT_CLASSIFIER} for the mechanism (probabilities {scaled}), {regressors} " \
           f"(designkit.surrogate)"
