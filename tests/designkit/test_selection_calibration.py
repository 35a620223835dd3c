"""Recalibration out of fold and the rule that picks the model families.

Known answers, none taken from the code under test: a temperature is recovered from probabilities made too sure
(or too timid) by a known power of the true ones, on letters drawn from the true ones; the coverage of a widened
interval and the families' choice are worked out by hand on tables laid out for it.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from designkit.common import MECHANISMS, Z90
from designkit.selection import (apply_temperature, choice_lines, choose_families, fit_temperature,
                                 out_of_fold_interval_coverage, out_of_fold_temperatures)


def true_probabilities(n: int, rng) -> np.ndarray:
    """(n, 4) probabilities of R, P, B, I drawn around a different favourite letter for each run."""
    return rng.dirichlet(np.full(4, 0.8), size=n)


def letters_from(q: np.ndarray, rng) -> np.ndarray:
    cumulative = np.cumsum(q, axis=1)
    draws = rng.random(len(q))[:, None]
    return np.array(MECHANISMS)[np.minimum((draws > cumulative).sum(axis=1), 3)]


@pytest.mark.parametrize("power", [3.0, 0.5])
def test_fit_temperature_recovers_the_power_that_distorted_the_true_probabilities(power):
    # p ∝ q^power is q at temperature 1/power; scaling p by T gives q^(power/T): the truth is T = power. With
    # 6,000 letters drawn from q the fitted T lies within 10 % of it (the MLE's spread is a few per cent)
    rng = np.random.default_rng(7)
    q = true_probabilities(6000, rng)
    labels = letters_from(q, rng)
    distorted = apply_temperature(q, 1.0 / power)
    assert fit_temperature(labels, distorted) == pytest.approx(power, rel=0.10)
    # the true probabilities need no scaling
    assert fit_temperature(labels, q) == pytest.approx(1.0, rel=0.10)


def test_apply_temperature_keeps_rows_normalised_and_order_of_letters():
    proba = np.array([[0.7, 0.2, 0.1, 0.0], [0.25, 0.25, 0.25, 0.25]])
    for temperature in (0.5, 1.0, 4.0):
        scaled = apply_temperature(proba, temperature)
        np.testing.assert_allclose(scaled.sum(axis=1), 1.0)
        assert list(np.argsort(-scaled[0])) == [0, 1, 2, 3]
    np.testing.assert_allclose(apply_temperature(proba, 1.0)[0, :3], [0.7, 0.2, 0.1], atol=1e-11)
    # T = 2 takes square roots before normalising: 0.7, 0.2, 0.1 -> sqrt's over their sum
    root = np.sqrt([0.7, 0.2, 0.1])
    np.testing.assert_allclose(apply_temperature(proba, 2.0)[0, :3], root / root.sum(), rtol=1e-12)
    np.testing.assert_allclose(apply_temperature(proba, 3.0)[1], 0.25)
    # a letter of probability 0 (never seen by its model) stays at 0 at any temperature
    assert apply_temperature(proba, 20.0)[0, 3] == 0.0
    np.testing.assert_allclose(apply_temperature(np.array([[1.0, 0.0, 0.0, 0.0]]), 20.0), [[1.0, 0.0, 0.0, 0.0]])
    for bad in (0.0, -1.0, float("nan"), float("inf"), "2", True):
        with pytest.raises(ValueError, match="temperature must be a finite number > 0"):
            apply_temperature(proba, bad)
    with pytest.raises(ValueError, match="proba must be an"):
        fit_temperature(["R", "B"], np.array([[np.nan, 0.5, 0.5, 0.0], [0.25] * 4]))
    with pytest.raises(ValueError, match="labels and proba must hold the same runs"):
        fit_temperature(["R"], proba)


def test_recalibration_out_of_fold_needs_two_slopes():
    one_slope = pd.DataFrame({"theta_over_phi": [0.5, 0.5], "mechanism": ["R", "P"]})
    with pytest.raises(ValueError, match="two theta/phi values at least, got 1"):
        out_of_fold_temperatures(one_slope, np.full((2, 4), 0.25))
    with pytest.raises(ValueError, match="two theta/phi values at least, got 1"):
        out_of_fold_interval_coverage([0.1, 0.2], [0.0, 0.0], [1.0, 1.0], [0.5, 0.5])


def slopes_table(rng, n_per_slope=600, slopes=(0.33, 0.67, 1.0, 1.33)):
    """Runs on four slopes, letters drawn from known probabilities q; returns the table and q."""
    q = true_probabilities(n_per_slope * len(slopes), rng)
    table = pd.DataFrame({"theta_over_phi": np.repeat(slopes, n_per_slope), "mechanism": letters_from(q, rng)})
    return table, q


def test_the_out_of_fold_temperature_fit_never_reads_the_left_out_slopes_letters():
    rng = np.random.default_rng(3)
    table, q = slopes_table(rng)
    over_sure = apply_temperature(q, 1.0 / 3.0)
    scaled, temperatures = out_of_fold_temperatures(table, over_sure)
    # every fold finds the distortion (T = 3 within 10 %), and the scaled probabilities are near the truth
    assert np.all(np.abs(temperatures / 3.0 - 1.0) < 0.10)
    assert np.abs(scaled - q).mean() < 0.1 * np.abs(over_sure - q).mean() + 0.01
    # change every letter of the gentlest slope: its own scaled probabilities stay as they were, the others move
    changed = table.copy()
    first = changed["theta_over_phi"] == 0.33
    changed.loc[first, "mechanism"] = "I"
    scaled_changed, _ = out_of_fold_temperatures(changed, over_sure)
    np.testing.assert_array_equal(scaled_changed[first.to_numpy()], scaled[first.to_numpy()])
    assert not np.allclose(scaled_changed[~first.to_numpy()], scaled[~first.to_numpy()])


def test_widened_interval_coverage_out_of_fold_by_hand():
    # group A: |z| = 0.1, 0.2, ..., 1.0 (in units of 1.645 σ, σ = 1); group B: twice those
    z = np.arange(1, 11) * 0.1 * Z90
    y = np.r_[z, 2.0 * z]
    mean, std = np.zeros(20), np.ones(20)
    groups = np.r_[np.zeros(10), np.ones(10)]
    # A left out: B's factor is its ninth smallest |z| over 1.645 = 1.8; A's largest is 1.0: all ten covered.
    # B left out: A's factor would be 0.9, so 1 (never below); B's 0.2 ... 1.0 covered, 1.2 ... 2.0 not: 5 of 10
    assert out_of_fold_interval_coverage(y, mean, std, groups) == pytest.approx(15 / 20)


def scores_table(ece, ece_t, log_loss, log_loss_t, rmse, coverage):
    rows = [{"target": "mechanism", "family": f, "ece": e, "ece_temperature": et, "log_loss": ll,
             "log_loss_temperature": llt, "temperature": 2.0}
            for f, e, et, ll, llt in zip(("gaussian_process", "logistic", "random_forest"), ece, ece_t, log_loss,
                                         log_loss_t)]
    for target in ("E_m", "E_K"):
        rows += [{"target": target, "family": f, "rmse": r, "coverage_90_calibrated": c}
                 for f, r, c in zip(("gaussian_process", "bayesian_polynomial", "random_forest"), rmse, coverage)]
    return pd.DataFrame(rows)


def test_choose_families_takes_the_least_log_loss_among_the_calibrated():
    # qualified (ECE <= 0.05): GP scaled (log loss 0.90), logistic raw (0.95); random forest raw has the least
    # log loss (0.80) but ECE 0.12; the choice is GP, temperature-scaled
    scores = scores_table(ece=(0.09, 0.04, 0.12), ece_t=(0.03, 0.06, 0.07), log_loss=(1.0, 0.95, 0.80),
                          log_loss_t=(0.90, 0.93, 0.85), rmse=(0.10, 0.08, 0.05), coverage=(0.90, 0.87, 0.70))
    choice = choose_families(scores)
    assert choice["mechanism"] == {"family": "gaussian_process", "temperature": 2.0, "ece": 0.03,
                                   "log_loss": 0.90, "meets": True}
    # regressors: random forest has the least RMSE but covers 0.70; of the two in 0.85-0.95 the polynomial's
    # RMSE is the smaller
    assert choice["E_m"]["family"] == "bayesian_polynomial" and choice["E_m"]["meets"]
    lines = choice_lines(choice)
    assert lines[0].startswith("chosen for the mechanism: gaussian_process, probabilities temperature-scaled")
    assert "none in" not in " ".join(lines)


def test_choose_families_says_when_nothing_meets_the_rule():
    scores = scores_table(ece=(0.09, 0.10, 0.12), ece_t=(0.08, 0.06, 0.07), log_loss=(1.0, 0.95, 0.80),
                          log_loss_t=(0.90, 0.93, 0.85), rmse=(0.10, 0.08, 0.05), coverage=(0.97, 0.80, 0.70))
    choice = choose_families(scores)
    # no ECE <= 0.05: the least log loss of all six candidates, random forest as it is (0.80); no coverage in
    # 0.85-0.95: the least RMSE of the three, random forest (0.05)
    assert choice["mechanism"] == {"family": "random_forest", "temperature": None, "ece": 0.12, "log_loss": 0.80,
                                   "meets": False}
    assert (choice["E_K"]["family"], choice["E_K"]["meets"]) == ("random_forest", False)
    lines = choice_lines(choice)
    assert "no candidate reaches ECE <= 0.05" in lines[0] and "none in 0.85-0.95" in lines[1]
    with pytest.raises(ValueError, match="coverage_band must hold 0.9"):
        choose_families(scores, coverage_band=(0.92, 0.95))
    with pytest.raises(ValueError, match="ece_max must be a number in"):
        choose_families(scores, ece_max=2.0)


def test_choose_families_counts_the_rule_s_ends_as_inside_and_never_takes_a_score_that_is_not_a_number():
    # ECE exactly 0.05 and coverage exactly 0.85 and 0.95 qualify; a NaN log loss or RMSE never wins
    scores = scores_table(ece=(float("nan"), 0.05, 0.12), ece_t=(0.01, 0.30, 0.30), log_loss=(0.5, 0.95, 0.80),
                          log_loss_t=(float("nan"), 0.90, 0.85), rmse=(float("nan"), 0.08, 0.09),
                          coverage=(0.90, 0.95, 0.85))
    choice = choose_families(scores)
    assert (choice["mechanism"]["family"], choice["mechanism"]["temperature"]) == ("logistic", None)
    assert choice["mechanism"]["meets"]
    assert choice["E_m"] == {"family": "bayesian_polynomial", "rmse": 0.08, "coverage": 0.95, "meets": True}
    bare = pd.DataFrame({"target": ["E_m"], "family": ["x"], "rmse": [0.1]})
    with pytest.raises(ValueError, match="scores of E_m lack the columns coverage_90_calibrated"):
        choose_families(bare)
    with pytest.raises(ValueError, match="columns target and family"):
        choose_families(pd.DataFrame())
    with pytest.raises(ValueError, match="ece_max must be a number in"):
        choose_families(scores, ece_max=True)


def test_the_reliability_of_the_choice_is_that_of_its_probabilities_as_chosen():
    from designkit.selection import reliability_of_choice

    table = pd.DataFrame({"mechanism": ["R", "R", "B", "I"]})
    # as they are: top letters R (0.9), R (0.6), B (0.7), R (0.55, wrong); scaled: other confidences
    plain = np.array([[0.9, 0.05, 0.03, 0.02], [0.6, 0.2, 0.1, 0.1], [0.1, 0.1, 0.7, 0.1], [0.55, 0.05, 0.1, 0.3]])
    scaled = np.array([[0.7, 0.1, 0.1, 0.1], [0.45, 0.2, 0.2, 0.15], [0.2, 0.2, 0.5, 0.1], [0.2, 0.1, 0.1, 0.6]])
    kept = {"gaussian_process": (plain, scaled)}
    as_they_are = {"mechanism": {"family": "gaussian_process", "temperature": None}}
    tempered = {"mechanism": {"family": "gaussian_process", "temperature": 1.8}}
    a = reliability_of_choice(table, as_they_are, kept, bins=2).set_index("bin_low")
    b = reliability_of_choice(table, tempered, kept, bins=2).set_index("bin_low")
    # bins [0, 0.5) and [0.5, 1]: as they are all four in the upper bin, 3 of 4 right
    assert (a.loc[0.0, "count"], a.loc[0.5, "count"]) == (0, 4) and a.loc[0.5, "accuracy"] == 0.75
    # scaled: 0.45 in the lower bin (right), 0.7, 0.5, 0.6 in the upper (all right)
    assert (b.loc[0.0, "count"], b.loc[0.5, "count"]) == (1, 3) and b.loc[0.5, "accuracy"] == 1.0
    assert b.loc[0.5, "confidence"] == pytest.approx((0.7 + 0.5 + 0.6) / 3)
