"""The objective rules of recommend_slit (designkit.recommend.select_band) and the caveats of an answer, on
hand-made arrays: each rule at its borders (values exactly at a level, just above, just below), parameters
other than the defaults, no opening meeting the objective (the nearest alternative and why), and the notes.
Every expected band is read off the arrays by hand from the rules of designkit.recommend's docstring."""

from __future__ import annotations

import numpy as np
import pytest

from designkit.recommend import (BAND_RULES, GENTLE_SLOPE, NEAREST_TOLERANCE, OBJECTIVE_DEFAULTS, caveats,
                                 select_band, stop_probability)

EPS = 1e-9
S = np.array([2.0, 3.0, 4.0, 5.0, 6.0, 7.0])   # six scanned openings, S/r
FLAT = np.full(6, 0.5)


def proba(*rows):
    """Rows of (P(R), P(P), P(B)); P(I) is the rest."""
    out = np.array([[r, p, b, 1.0 - r - p - b] for r, p, b in rows], dtype=float)
    assert np.all(out >= -1e-12)
    return np.clip(out, 0.0, 1.0)


def test_defaults_are_documented():
    assert OBJECTIVE_DEFAULTS == {"full_retention": {"probability": 0.9, "holding": 0.9},
                                  "progressive": {"retained": (0.3, 0.9)}, "energy_breaking": {"E_K_level": 0.5}}


# -- full retention -------------------------------------------------------------------------------------------


def test_stop_probability_counts_rapid_clogging_and_clogs_that_hold():
    p = proba((0.5, 0.3, 0.1), (0.5, 0.3, 0.1))
    np.testing.assert_allclose(stop_probability(p, [0.9, 0.9 - EPS], 0.9), [0.9, 0.5])


def test_full_retention_runs_to_the_widest_opening_that_stops_the_boulders():
    # P(stop): 0.95, 0.9 (exactly: counts), 0.9 via a clog holding E_m = 0.9, 0.9 - eps, then 0.2
    p = proba((0.95, 0.0, 0.0), (0.9, 0.0, 0.0), (0.4, 0.3, 0.2), (0.4, 0.3, 0.2 - EPS), (0.2, 0.0, 0.0),
              (0.1, 0.0, 0.0))
    E_m = np.array([1.0, 1.0, 0.9, 0.95, 0.5, 0.3])
    band = select_band("full_retention", S, p, E_m, FLAT)
    assert (band.i, band.j, band.rule, band.met, band.why) == (0, 2, "as_asked", True, "")
    assert band.notes == ()
    # a clog that holds a hair less than asked does not count
    assert select_band("full_retention", S, p, E_m, FLAT, holding=0.9 + EPS).j == 1
    # a lower level reaches further: 0.5 at S/r = 5 counts with probability 0.5
    assert select_band("full_retention", S, p, E_m, FLAT, probability=0.5).j == 3


def test_full_retention_band_runs_from_the_narrowest_opening_even_where_the_models_dip():
    p = proba((0.8, 0.0, 0.0), (0.95, 0.0, 0.0), (0.1, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    band = select_band("full_retention", S, p, FLAT, FLAT)
    assert (band.i, band.j, band.met) == (0, 1, True)


def test_full_retention_over_the_whole_scan_says_a_wider_opening_may_do_too():
    band = select_band("full_retention", S, proba(*[(0.95, 0.0, 0.0)] * 6), FLAT, FLAT)
    assert (band.i, band.j) == (0, 5)
    assert len(band.notes) == 1 and "widest sampled opening S/r = 7" in band.notes[0] and "run wider" in band.notes[0]


def test_no_opening_stops_the_boulders_gives_the_nearest_alternative_and_why():
    p = proba((0.5, 0.3, 0.0), (0.65, 0.3, 0.0), (0.7, 0.2, 0.0), (0.3, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    E_m = np.array([1.0, 1.0, 0.5, 0.2, 0.1, 0.1])
    # P(stop): 0.8, 0.95, 0.7 (its clog holds E_m 0.5 only), 0.3, 0, 0
    band = select_band("full_retention", S, p, E_m, FLAT)
    assert band.met and band.j == 1
    band = select_band("full_retention", S, p, E_m, FLAT, probability=0.96)
    assert (band.met, band.rule, band.i, band.j) == (False, "highest_stop_probability", 0, 1)
    assert "P(stop) = 0.95 at S/r = 3" in band.why and "Lower the probability level" in band.why


def test_a_flat_stop_probability_gives_the_widest_opening_as_high_within_the_tolerance():
    # P(stop) = P(R) + P(P) + P(B) (every clog holds E_m = 1): 0.88, 0.885, 0.87, 0.866, 0.5, 0.2; none reaches 0.9,
    # the highest is 0.885 at S/r 3, and 0.87 (S/r 4) and 0.866 (S/r 5) are within 0.02 of it
    p = proba((0.1, 0.4, 0.38), (0.1, 0.4, 0.385), (0.1, 0.4, 0.37), (0.1, 0.4, 0.366), (0.1, 0.2, 0.2),
              (0.1, 0.05, 0.05))
    band = select_band("full_retention", S, p, np.ones(6), FLAT)
    assert (band.met, band.rule, band.i, band.j) == (False, "highest_stop_probability", 0, 3)
    assert "P(stop) = 0.89 at S/r = 3, and within 0.02 of it up to S/r = 5" in band.why
    assert NEAREST_TOLERANCE == 0.02


# -- progressive ------------------------------------------------------------------------------------------------


def test_progressive_is_where_p_is_most_probable_and_e_m_in_range_borders_included():
    p = proba((0.7, 0.2, 0.1), (0.3, 0.4, 0.2), (0.3, 0.3, 0.3), (0.1, 0.6, 0.2), (0.1, 0.6, 0.2), (0.0, 0.1, 0.2))
    E_m = np.array([1.0, 0.9, 0.6, 0.3, 0.3 - EPS, 0.1])
    band = select_band("progressive", S, p, E_m, FLAT)
    # S/r 3 (E_m 0.9 exactly), 4 (a tie counts), 5 (E_m 0.3 exactly); S/r 6 has E_m just under 0.3
    assert (band.i, band.j, band.rule, band.met) == (1, 3, "as_asked", True)
    assert select_band("progressive", S, p, E_m, FLAT, retained=(0.5, 0.95)).s_over_r_max == 4.0


def test_progressive_of_two_ranges_takes_the_larger_summed_p():
    p = proba((0.1, 0.5, 0.2), (0.6, 0.2, 0.1), (0.1, 0.6, 0.2), (0.1, 0.7, 0.1), (0.6, 0.2, 0.1), (0.0, 0.0, 0.1))
    band = select_band("progressive", S, p, FLAT, FLAT)
    assert (band.i, band.j) == (2, 3)


def test_progressive_that_retains_everything_is_no_answer_but_the_nearest_alternative():
    p = proba((0.2, 0.5, 0.2), (0.2, 0.5, 0.2), (0.6, 0.2, 0.1), (0.6, 0.2, 0.1), (0.0, 0.1, 0.8), (0.0, 0.0, 0.1))
    E_m = np.array([1.0, 0.99, 0.98, 0.5, 0.3, 0.1])
    band = select_band("progressive", S, p, E_m, FLAT)
    assert (band.met, band.rule, band.i, band.j) == (False, "p_most_probable_outside_range", 0, 1)
    assert "above 0.9" in band.why and "full_retention" in band.why
    # that passes most of the mass
    band = select_band("progressive", S, p, np.full(6, 0.1), FLAT)
    assert not band.met and "below 0.3" in band.why


def test_progressive_nowhere_most_probable_retaining_part_takes_the_openings_in_the_range():
    # R, R, R, B, I, I most probable, P never; E_m in [0.3, 0.9] at S/r 3-4 and 6-7: of the two ranges the first
    # (as long; the narrower on a tie), whose most probable mechanism other than P, on average, is R
    p = proba((0.7, 0.2, 0.1), (0.6, 0.3, 0.1), (0.5, 0.35, 0.1), (0.1, 0.2, 0.6), (0.0, 0.1, 0.2), (0.0, 0.0, 0.1))
    E_m = np.array([0.95, 0.9, 0.6, 0.9 + EPS, 0.4, 0.3])
    band = select_band("progressive", S, p, E_m, FLAT)
    assert (band.met, band.rule, band.i, band.j) == (False, "retained_in_range", 1, 2)
    assert "At S/r = 3 to 4, the nearest alternative, the barrier still retains E_m = 0.60 to 0.90" in band.why
    assert "of the other mechanisms R is the most probable there on average (P(P) up to 0.35)" in band.why
    # a range up to 0.95 holds every opening; one of [0.2, 0.5] only S/r 6-7 (E_m 0.4 and 0.3), where I
    band = select_band("progressive", S, p, E_m, FLAT, retained=(0.3, 0.95))
    assert (band.rule, band.i, band.j) == ("retained_in_range", 0, 5)
    band = select_band("progressive", S, p, E_m, FLAT, retained=(0.2, 0.5))
    assert (band.rule, band.i, band.j) == ("retained_in_range", 4, 5) and "mechanisms I is" in band.why
    # the longer range wins whatever its summed P(P): S/r 6-7 (P(P) 0.1 in all) over S/r 4 (0.35)
    band = select_band("progressive", S, p, np.array([0.95, 0.95, 0.5, 0.95, 0.5, 0.5]), FLAT)
    assert (band.i, band.j) == (4, 5)
    # of ranges as long the narrower, whatever its P(P): S/r 2 (0.2) before S/r 4 (0.35)
    band = select_band("progressive", S, p, np.array([0.5, 0.95, 0.5, 0.95, 0.95, 0.95]), FLAT)
    assert (band.i, band.j) == (0, 0)
    # a single opening in the range
    band = select_band("progressive", S, p, np.array([0.95, 0.95, 0.95, 0.95, 0.6, 0.95]), FLAT)
    assert (band.rule, band.i, band.j) == ("retained_in_range", 4, 4) and "E_m = 0.60 of the mass" in band.why


def test_the_mechanism_quoted_beside_progressive_clogging_is_another():
    # P second at every opening (R, then B, ahead), but first on average over the band: the reason names R or B
    p = proba(*[(0.5, 0.45, 0.05), (0.05, 0.45, 0.5)] * 3)
    band = select_band("progressive", S, p, FLAT, FLAT)
    assert (band.rule, band.i, band.j) == ("retained_in_range", 0, 5)
    assert "of the other mechanisms R is the most probable" in band.why   # R and B tie at 0.275: the first


def test_progressive_with_e_m_nowhere_in_the_range_takes_the_openings_closest_to_it():
    # P nowhere the most probable, E_m above 0.9 everywhere, falling with S/r: the widest openings come closest
    # (0.92 at S/r 7, and 0.93 at S/r 6 within 0.02 as close)
    p = proba((0.7, 0.2, 0.1), (0.6, 0.3, 0.1), (0.5, 0.35, 0.1), (0.1, 0.2, 0.6), (0.0, 0.1, 0.2), (0.0, 0.0, 0.1))
    band = select_band("progressive", S, p, np.array([1.0, 0.99, 0.97, 0.95, 0.93, 0.92]), FLAT)
    assert (band.met, band.rule, band.i, band.j) == (False, "e_m_nearest_range", 4, 5)
    assert "(P(P) at most 0.35)" in band.why and "where E_m = 0.92 comes closest to it and I is" in band.why
    assert "full_retention" in band.why
    # E_m below 0.3 everywhere: the narrowest opening, alone (0.25; 0.2 at S/r 3 is 0.05 further)
    band = select_band("progressive", S, p, np.array([0.25, 0.2, 0.1, 0.05, 0.05, 0.0]), FLAT)
    assert (band.rule, band.i, band.j) == ("e_m_nearest_range", 0, 0) and "most of the mass passes" in band.why
    # E_m jumping over the range between two openings: the closer side, and the reason says it jumps
    band = select_band("progressive", S, p, np.array([1.0, 0.98, 0.95, 0.2, 0.1, 0.0]), FLAT)
    assert (band.rule, band.i, band.j) == ("e_m_nearest_range", 2, 2) and "passes from one side" in band.why
    assert "full_retention" not in band.why and "most of the mass passes" not in band.why


def test_the_alternative_closest_to_the_range_is_the_range_around_the_closest():
    # distances to [0.3, 0.9]: 0.05, 0.1, 0.06, 0.06, 0.06, 0.1; within 0.02 of the closest: S/r 2 and 4-6 (the
    # longer); the band is the range around the closest, S/r 2 alone, whose E_m the reason quotes
    p = proba(*[(0.6, 0.3, 0.0)] * 6)
    band = select_band("progressive", S, p, np.array([0.95, 1.0, 0.96, 0.96, 0.96, 1.0]), FLAT)
    assert (band.rule, band.i, band.j) == ("e_m_nearest_range", 0, 0) and "S/r = 2, where E_m = 0.95" in band.why
    band = select_band("progressive", S, p, np.array([0.95, 0.96, 0.96, 0.96, 0.965, 1.0]), FLAT)
    assert (band.i, band.j) == (0, 4) and "S/r = 2 to 6 (E_m within 0.02 as close)" in band.why


# -- energy breaking --------------------------------------------------------------------------------------------


def test_energy_breaking_is_where_e_k_reaches_its_level():
    E_K = np.array([0.7, 0.6, 0.5, 0.5 - EPS, 0.3, 0.2])
    p = proba(*[(0.3, 0.3, 0.3)] * 6)
    band = select_band("energy_breaking", S, p, FLAT, E_K)
    assert (band.i, band.j, band.rule, band.met) == (0, 2, "as_asked", True)
    assert select_band("energy_breaking", S, p, FLAT, E_K, E_K_level=0.2).j == 5
    band = select_band("energy_breaking", S, p, FLAT, E_K, E_K_level=0.8)
    assert (band.met, band.rule, band.i, band.j) == (False, "highest_E_K", 0, 0) and "E_K = 0.70" in band.why


def test_energy_breaking_of_two_ranges_takes_the_longer():
    E_K = np.array([0.6, 0.2, 0.6, 0.6, 0.6, 0.2])
    assert (lambda b: (b.i, b.j))(select_band("energy_breaking", S, proba(*[(0.3, 0.3, 0.3)] * 6), FLAT, E_K)) == (2, 4)


def test_energy_breaking_below_its_level_on_a_flat_e_k_takes_the_range_as_high_around_the_highest():
    # E_K 0.45, 0.46, 0.2, 0.45, 0.445, 0.448; highest 0.46 at S/r 3; within 0.02: S/r 2-3 and 5-7, the longer
    # range not holding the highest: the alternative is the range around it
    E_K = np.array([0.45, 0.46, 0.2, 0.45, 0.445, 0.448])
    band = select_band("energy_breaking", S, proba(*[(0.3, 0.3, 0.3)] * 6), FLAT, E_K)
    assert (band.met, band.rule, band.i, band.j) == (False, "highest_E_K", 0, 1)
    assert "E_K = 0.46 at S/r = 3; the nearest alternative is S/r = 2 to 3" in band.why


# -- every rule, the arguments ----------------------------------------------------------------------------------


def test_every_rule_is_named():
    assert set(BAND_RULES) == {"as_asked", "highest_stop_probability", "p_most_probable_outside_range",
                               "retained_in_range", "e_m_nearest_range", "highest_E_K"}


def test_a_single_opening_is_both_ends():
    band = select_band("progressive", [4.0], proba((0.0, 0.9, 0.0)), [0.5], [0.5])
    assert (band.i, band.j, band.met) == (0, 0, True)


@pytest.mark.parametrize("kwargs, name", [
    ({"objective": "cheapest"}, "objective"),
    ({"s_over_r": [3.0, 2.0, 4.0, 5.0, 6.0, 7.0]}, "s_over_r"),
    ({"proba": np.zeros((6, 3))}, "proba"),
    ({"E_m": np.full(6, 1.5)}, "E_m"),
    ({"E_K": None}, "E_K"),
    ({"probability": 0.0}, "probability"),
    ({"holding": 2.0}, "holding"),
    ({"retained": (0.5, 0.5)}, "retained"),
    ({"E_K_level": 0.5}, "E_K_level"),
])
def test_select_band_names_a_bad_argument(kwargs, name):
    args = {"objective": "full_retention", "s_over_r": S, "proba": proba(*[(0.9, 0.0, 0.0)] * 6), "E_m": FLAT,
            "E_K": FLAT, **kwargs}
    with pytest.raises(ValueError, match=name):
        select_band(**args)


# -- the caveats of an answer ---------------------------------------------------------------------------------


COMMON = dict(release="v1", note="reviewed campaign", fidelities=["paper"], origin="shipped")


def test_gentle_slope_warning_starts_just_below_its_border_and_says_what_to_do():
    assert caveats(GENTLE_SLOPE, **COMMON) == []
    (warning,) = caveats(GENTLE_SLOPE - EPS, **COMMON)
    assert "theta is well below phi" in warning and "choose it by" in warning


def test_one_warning_for_a_development_release_or_another_fidelity():
    assert caveats(1.0, **{**COMMON, "fidelities": ["paper", "paper"]}) == []
    (warning,) = caveats(1.0, **{**COMMON, "fidelities": ["paper", "quick"]})
    assert "fidelity paper, quick" in warning and "confirm" in warning
    (warning,) = caveats(1.0, **{**COMMON, "release": "v0", "note": "Development release: partial",
                                 "fidelities": ["quick"]})
    assert "development release" in warning and "fidelity quick" in warning


def test_user_data_says_so_and_how_to_get_the_shipped_answer():
    (warning,) = caveats(1.0, **{**COMMON, "origin": "user", "release": "mine"}, store="/home/me/store")
    assert "your own runs" in warning and "/home/me/store" in warning and "--root" in warning
