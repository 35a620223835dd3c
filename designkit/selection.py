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

``python -m designkit select [--release NAME]`` prints the table.
"""

from __future__ import annotations

import warnings

import numpy as np
import pandas as pd
from sklearn.exceptions import ConvergenceWarning
from sklearn.model_selection import LeaveOneGroupOut

from .data import design_matrix
from .models import (CLASSIFIER_FAMILIES, MECHANISMS, REGRESSOR_FAMILIES, Z90, EfficiencyRegressor,
                     MechanismClassifier, link_forward, link_inverse)

__all__ = ["out_of_fold_probabilities", "out_of_fold_regression", "calibration_table", "compare_families"]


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


def _classifier_scores(labels, proba: np.ndarray, bins: int) -> dict:
    onehot = np.array([[label == m for m in MECHANISMS] for label in labels], dtype=float)
    p_true = np.clip((proba * onehot).sum(axis=1), 1e-15, 1.0)
    cal = calibration_table(labels, proba, bins)
    filled = cal.dropna()
    ece = float((filled["count"] * (filled["confidence"] - filled["accuracy"]).abs()).sum() / cal["count"].sum())
    return {"log_loss": float(-np.log(p_true).mean()), "brier": float(((proba - onehot) ** 2).sum(axis=1).mean()),
            "accuracy": float(np.mean(np.array(MECHANISMS)[np.argmax(proba, axis=1)] == np.asarray(labels))),
            "ece": ece}


def compare_families(table: pd.DataFrame, *, bins: int = 5, link: str = "logit") -> pd.DataFrame:
    """Leave-one-θ/φ-out scores of every family: one row per (target, family); regressors in ``link``."""
    if len(np.unique(_groups(table))) < 2:
        raise ValueError("cross-validation by slope needs runs at two theta/phi values at least")
    rows = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        for family in CLASSIFIER_FAMILIES:
            proba = out_of_fold_probabilities(table, family)
            rows.append({"target": "mechanism", "family": family,
                         **_classifier_scores(table["mechanism"].to_numpy(), proba, bins)})
        for target in ("E_m", "E_K"):
            y = table[target].to_numpy(float)
            z = link_forward(y, link)
            for family in REGRESSOR_FAMILIES:
                mean, std = out_of_fold_regression(table, target, family, link)
                covered = np.abs(z - mean) <= Z90 * std
                centre = link_inverse(mean, link)
                rows.append({"target": target, "family": family,
                             "rmse": float(np.sqrt(np.mean((y - centre) ** 2))),
                             "coverage_90": float(covered.mean())})
    return pd.DataFrame(rows)
