"""The band rules of recommend_slit (designkit.recommend.select_band) and the caveats of an answer, on hand-made
arrays: each rule, each border (a probability exactly at the threshold, just above, just below), thresholds
other than 0.5, no opening meeting the objective, the fallbacks and the band-edge notes. Every expected band
is read off the arrays by hand from the rules of designkit.recommend's docstring."""

from __future__ import annotations

import numpy as np
import pytest

from designkit.recommend import (BAND_RULES, GENTLE_SLOPE, HOLDING_E_M, _interval, caveats, select_band)

EPS = 1e-9
S = np.array([2.0, 3.0, 4.0, 5.0, 6.0, 7.0])   # six scanned openings, S/r


def proba(*rows):
    """Rows of (P(R), P(P), P(B)); P(I) is the rest."""
    out = np.array([[r, p, b, 1.0 - r - p - b] for r, p, b in rows], dtype=float)
    assert np.all(out >= -1e-12)
    return np.clip(out, 0.0, 1.0)


def edge_notes(band):
    return [n for n in band.notes if "sampled opening S/r" in n]


# -- full retention -------------------------------------------------------------------------------------------


def test_full_retention_ends_where_rapid_clogging_falls_under_the_threshold():
    # P(R) 0.9, 0.7, 0.5 (exactly the threshold: it counts), 0.4999 (just below), then 0.8 again
    p = proba((0.9, 0.1, 0.0), (0.7, 0.2, 0.1), (0.5, 0.3, 0.2), (0.5 - EPS, 0.3, 0.2), (0.8, 0.1, 0.1),
              (0.2, 0.2, 0.2))
    band = select_band("full_retention", S, p)
    assert (band.i, band.j, band.rule) == (0, 2, "as_asked")
    assert (band.s_over_r_min, band.s_over_r_max) == (2.0, 4.0)
    assert band.notes == ()                          # ends inside the scan; full retention starts at 0 by rule
    # a threshold a hair above P(R) = 0.5 at S/r = 4: the band stops at S/r = 3
    assert select_band("full_retention", S, p, threshold=0.5 + EPS).j == 1


@pytest.mark.parametrize("threshold, j", [(0.3, 2), (0.69, 1), (0.7, 1), (0.7 + EPS, 0), (0.9, 0)])
def test_full_retention_at_other_thresholds(threshold, j):
    p = proba((0.9, 0.1, 0.0), (0.7, 0.2, 0.1), (0.3, 0.4, 0.3), (0.1, 0.3, 0.2), (0.0, 0.1, 0.1), (0.0, 0.0, 0.1))
    band = select_band("full_retention", S, p, threshold=threshold)
    assert (band.i, band.j, band.rule) == (0, j, "as_asked")


def test_full_retention_over_the_whole_scan_says_it_reaches_the_widest_opening():
    p = proba(*[(0.9, 0.1, 0.0)] * 6)
    band = select_band("full_retention", S, p)
    assert (band.i, band.j) == (0, 5)
    assert edge_notes(band) == ["the band reaches the widest sampled opening S/r = 7; wider ones were not sampled"]


def test_full_retention_falls_back_to_the_narrowest_opening_when_none_clogs_rapidly():
    p = proba(*[(0.5 - EPS, 0.3, 0.2)] + [(0.2, 0.4, 0.3)] * 5)   # just below the threshold at the narrowest
    band = select_band("full_retention", S, p)
    assert (band.i, band.j, band.rule) == (0, 0, "narrowest_opening")
    assert band.notes == ("no sampled opening clogs rapidly with probability >= 0.5; the band is the narrowest "
                          "sampled opening, where P(R) = 0.50",)


def test_full_retention_fallback_does_not_claim_that_no_opening_clogs_rapidly_when_a_wider_one_does():
    # not monotone: P(R) under the threshold at S/r = 2, above it at S/r = 4
    p = proba((0.4, 0.4, 0.2), (0.45, 0.4, 0.15), (0.6, 0.3, 0.1), (0.2, 0.5, 0.3), (0.0, 0.3, 0.5), (0.0, 0.0, 0.3))
    band = select_band("full_retention", S, p)
    assert (band.i, band.j, band.rule) == (0, 0, "narrowest_opening")
    assert not any(n.startswith("no sampled opening clogs rapidly") for n in band.notes)
    assert "probability 0.40 < 0.5 at the narrowest" in band.notes[0] and "from S/r = 4" in band.notes[0]


# -- progressive: as asked ------------------------------------------------------------------------------------


def test_progressive_band_is_where_p_reaches_the_threshold_borders_included():
    # P(P): 0.2, 0.5 (exactly: counts), 0.6, 0.5 + eps (just above), 0.5 - eps (just below), 0.1
    p = proba((0.7, 0.2, 0.1), (0.3, 0.5, 0.2), (0.1, 0.6, 0.3), (0.0, 0.5 + EPS, 0.4), (0.0, 0.5 - EPS, 0.5),
              (0.0, 0.1, 0.2))
    band = select_band("progressive", S, p)
    assert (band.i, band.j, band.rule) == (1, 3, "as_asked")
    assert band.notes == ()                          # inside the scan at both ends


@pytest.mark.parametrize("threshold, ij", [(0.15, (0, 5)), (0.3, (1, 4)), (0.55, (2, 2)), (0.6, (2, 2))])
def test_progressive_band_at_other_thresholds(threshold, ij):
    p = proba((0.7, 0.2, 0.1), (0.3, 0.5, 0.2), (0.1, 0.6, 0.3), (0.0, 0.5, 0.4), (0.0, 0.45, 0.5), (0.0, 0.2, 0.2))
    band = select_band("progressive", S, p, threshold=threshold)
    assert ((band.i, band.j), band.rule) == (ij, "as_asked")


def test_progressive_band_of_two_ranges_takes_the_larger_summed_probability():
    # ranges [0, 1] (0.6 + 0.6 = 1.2) and [3, 3] (0.9): the wider range wins on summed probability
    p = proba((0.3, 0.6, 0.1), (0.3, 0.6, 0.1), (0.5, 0.1, 0.4), (0.0, 0.9, 0.1), (0.0, 0.1, 0.5), (0.0, 0.0, 0.1))
    band = select_band("progressive", S, p)
    assert (band.i, band.j) == (0, 1)
    # [0, 0] (0.55) against [3, 3] (0.9): the more probable
    q = proba((0.3, 0.55, 0.15), (0.5, 0.1, 0.4), (0.5, 0.1, 0.4), (0.0, 0.9, 0.1), (0.0, 0.1, 0.5), (0.0, 0.0, 0.1))
    band = select_band("progressive", S, q)
    assert (band.i, band.j) == (3, 3)
    # a tie (0.6 and 0.6): the narrower
    t = proba((0.5, 0.1, 0.4), (0.3, 0.6, 0.1), (0.5, 0.1, 0.4), (0.0, 0.6, 0.4), (0.0, 0.1, 0.5), (0.0, 0.0, 0.1))
    band = select_band("progressive", S, t)
    assert (band.i, band.j) == (1, 1)


# -- progressive: P the most probable, under the threshold --------------------------------------------------------


def test_progressive_falls_back_to_where_p_is_most_probable():
    # P(P) under 0.5 everywhere; P most probable at S/r 4 and 5 (0.45, 0.4), tied with B at S/r 6 (0.35 = 0.35:
    # a tie counts), and just below B at S/r 7
    p = proba((0.6, 0.3, 0.1), (0.5, 0.3, 0.2), (0.3, 0.45, 0.25), (0.2, 0.4, 0.3), (0.0, 0.35, 0.35),
              (0.0, 0.35 - EPS, 0.35))
    band = select_band("progressive", S, p)
    assert (band.i, band.j, band.rule) == (2, 4, "p_most_probable")
    assert band.notes[0] == ("progressive clogging (P) is the most probable mechanism in this band, but with "
                             "probability 0.45 at most, under the threshold 0.5")


def test_p_tied_with_rapid_clogging_counts_as_most_probable():
    p = proba((0.6, 0.3, 0.1), (0.4, 0.4, 0.2), (0.6, 0.3, 0.1), (0.6, 0.3, 0.1), (0.6, 0.3, 0.1), (0.6, 0.3, 0.1))
    band = select_band("progressive", S, p)
    assert (band.i, band.j, band.rule) == (1, 1, "p_most_probable")


def test_p_most_probable_note_gives_the_probability_in_the_band_not_elsewhere():
    # P most probable at S/r 2 alone (0.45, summed 0.45) and at S/r 5-6 (0.4 + 0.4 = 0.8): the band is 5-6, whose
    # largest P(P) is 0.40; the 0.45 at S/r = 2 is outside it
    p = proba((0.3, 0.45, 0.25), (0.6, 0.3, 0.1), (0.6, 0.3, 0.1), (0.3, 0.4, 0.3), (0.3, 0.4, 0.3), (0.6, 0.3, 0.1))
    band = select_band("progressive", S, p)
    assert (band.i, band.j, band.rule) == (3, 4, "p_most_probable")
    assert "probability 0.40 at most" in band.notes[0]


def test_p_most_probable_also_answers_a_threshold_above_every_probability():
    # P(P) = 0.8 reaches the default threshold, not 0.9: at 0.9 the band is where P is most probable
    p = proba((0.9, 0.1, 0.0), (0.1, 0.8, 0.1), (0.1, 0.8, 0.1), (0.0, 0.2, 0.7), (0.0, 0.1, 0.2), (0.0, 0.0, 0.1))
    assert select_band("progressive", S, p).rule == "as_asked"
    band = select_band("progressive", S, p, threshold=0.9)
    assert (band.i, band.j, band.rule) == (1, 2, "p_most_probable")
    assert "under the threshold 0.9" in band.notes[0]


# -- progressive: delayed clogging that holds ------------------------------------------------------------------------


def test_progressive_falls_back_to_delayed_clogging_that_holds_back_the_mass():
    # P never most probable; P + B: 0.2, 0.5 (exactly), 0.6, 0.9, 0.9, 0.9; E_m: 0.9, 0.5 (exactly HOLDING_E_M),
    # 0.7, 0.5 - eps (a late low arch), 0.1, 0.05
    assert HOLDING_E_M == 0.5
    p = proba((0.8, 0.1, 0.1), (0.5, 0.1, 0.4), (0.4, 0.1, 0.5), (0.1, 0.1, 0.8), (0.1, 0.0, 0.9), (0.1, 0.0, 0.9))
    E_m = np.array([0.9, 0.5, 0.7, 0.5 - EPS, 0.1, 0.05])
    band = select_band("progressive", S, p, E_m=E_m)
    assert (band.i, band.j, band.rule) == (1, 2, "delayed_clogging")
    assert band.notes[0].startswith("the surrogate predicts bidimensional (B) rather than progressive (P)")
    # P + B just below the threshold at S/r = 3: the band shrinks to S/r = 4
    p2 = p.copy()
    p2[1] = [0.5 + EPS, 0.1, 0.4 - EPS, 0.0]
    band = select_band("progressive", S, p2, E_m=E_m)
    assert (band.i, band.j) == (2, 2)
    # without the E_m condition the most probable range of delayed clogging wins: S/r 3 to 7 (sum 3.8)
    band = select_band("progressive", S, p)
    assert (band.i, band.j, band.rule) == (1, 5, "delayed_clogging")


def test_delayed_clogging_at_another_threshold():
    p = proba((0.8, 0.1, 0.1), (0.5, 0.1, 0.4), (0.4, 0.1, 0.5), (0.1, 0.1, 0.8), (0.1, 0.0, 0.9), (0.1, 0.0, 0.9))
    E_m = np.full(6, 0.9)
    band = select_band("progressive", S, p, threshold=0.85, E_m=E_m)
    assert (band.i, band.j, band.rule) == (3, 5, "delayed_clogging")   # P + B = 0.9 from S/r = 5


# -- progressive: nothing meets the objective ---------------------------------------------------------------------


def test_progressive_with_no_opening_meeting_any_rule_takes_the_opening_of_highest_p():
    # R or I most probable everywhere; P + B under 0.5; P(P) highest (0.3) at S/r 4 and 6: the narrower
    p = proba((0.8, 0.1, 0.1), (0.6, 0.2, 0.1), (0.4, 0.3, 0.1), (0.2, 0.2, 0.1), (0.0, 0.3, 0.1), (0.0, 0.1, 0.1))
    band = select_band("progressive", S, p, E_m=np.full(6, 0.9))
    assert (band.i, band.j, band.rule) == (2, 2, "highest_p")
    assert band.notes[0] == ("no sampled opening clogs with delay (P or B) with probability >= 0.5 and holds back "
                             "E_m >= 0.5; the band is the opening of highest P(P) = 0.30")


def test_highest_p_when_delayed_clogging_never_holds():
    # delayed clogging is likely (P + B = 0.9) only where nothing is held back
    p = proba((0.9, 0.05, 0.05), (0.9, 0.05, 0.05), (0.1, 0.2, 0.7), (0.1, 0.2, 0.7), (0.1, 0.1, 0.8),
              (0.1, 0.1, 0.8))
    band = select_band("progressive", S, p, E_m=np.array([1.0, 1.0, 0.3, 0.2, 0.1, 0.1]))
    assert (band.i, band.j, band.rule) == (2, 2, "highest_p")
    assert "and holds back E_m >= 0.5" in band.notes[0]
    # without an E_m condition the same probabilities give delayed clogging at S/r 4 to 7
    assert select_band("progressive", S, p).rule == "delayed_clogging"


def test_every_rule_is_named():
    assert set(BAND_RULES) == {"as_asked", "narrowest_opening", "p_most_probable", "delayed_clogging", "highest_p"}


# -- band edges ---------------------------------------------------------------------------------------------------


def test_band_edge_notes_exactly_at_the_ends_and_not_one_step_inside():
    def band_of(ij):
        pp = [0.9 if ij[0] <= k <= ij[1] else 0.1 for k in range(6)]
        return select_band("progressive", S, proba(*[(0.0, v, 0.0) for v in pp]))

    narrow = "the band reaches the narrowest sampled opening S/r = 2; narrower ones were not sampled"
    wide = "the band reaches the widest sampled opening S/r = 7; wider ones were not sampled"
    assert edge_notes(band_of((0, 2))) == [narrow]
    assert edge_notes(band_of((1, 2))) == []
    assert edge_notes(band_of((3, 5))) == [wide]
    assert edge_notes(band_of((3, 4))) == []
    assert edge_notes(band_of((0, 5))) == [narrow, wide]


def test_a_single_opening_is_both_ends():
    band = select_band("progressive", [4.0], proba((0.0, 0.9, 0.0)))
    assert (band.i, band.j, band.s_over_r_min, band.s_over_r_max) == (0, 0, 4.0, 4.0)
    assert len(edge_notes(band)) == 2
    band = select_band("full_retention", [4.0], proba((0.9, 0.0, 0.0)))
    assert edge_notes(band) == ["the band reaches the widest sampled opening S/r = 4; wider ones were not sampled"]


# -- inputs of the pure function ------------------------------------------------------------------------------


@pytest.mark.parametrize("kwargs, name", [
    ({"objective": "cheapest"}, "objective"), ({"threshold": 1.0}, "threshold"), ({"threshold": "0.5"}, "threshold"),
    ({"s_over_r": [2.0, 2.0, 4.0, 5.0, 6.0, 7.0]}, "s_over_r"), ({"s_over_r": []}, "s_over_r"),
    ({"proba": np.full((6, 3), 0.3)}, "proba"), ({"proba": np.full((6, 4), 1.5)}, "proba"),
    ({"E_m": np.ones(5)}, "E_m"), ({"E_m": np.full(6, np.nan)}, "E_m")])
def test_select_band_names_a_bad_argument(kwargs, name):
    args = {"objective": "progressive", "s_over_r": S, "proba": proba(*[(0.0, 0.9, 0.0)] * 6), "threshold": 0.5,
            "E_m": None, **kwargs}
    with pytest.raises(ValueError, match=name):
        select_band(**args)


# -- the caveats of an answer ---------------------------------------------------------------------------------


def test_gentle_slope_warning_starts_just_below_its_border():
    common = dict(release="v9", note="", fidelities=["paper"], origin="shipped")
    assert GENTLE_SLOPE == 0.5
    assert caveats(0.5, **common) == []
    assert len(caveats(0.5 - EPS, **common)) == 1 and "theta is well below phi" in caveats(0.5 - EPS, **common)[0]


def test_fidelity_warning_unless_every_run_is_at_the_articles_fidelity():
    common = dict(release="v9", note="", origin="shipped")
    assert caveats(1.0, fidelities=["paper", "paper"], **common) == []
    warned = caveats(1.0, fidelities=["paper", "quick"], **common)
    assert warned == ["the runs behind this answer are at fidelity paper, quick, not the article's; see the book's "
                      "fidelity chapter for what that changes"]


def test_development_release_warning_comes_from_the_note():
    common = dict(fidelities=["paper"], origin="shipped")
    assert caveats(1.0, release="v1", note="reviewed campaign", **common) == []
    assert caveats(1.0, release="v0", note="Development release: partial", **common) == [
        "release 'v0' is a development release; its note: Development release: partial"]


def test_user_data_says_so_and_shipped_data_does_not():
    common = dict(note="", fidelities=["paper"])
    assert caveats(1.0, release="v0", origin="shipped", store="/shipped", **common) == []
    mine = caveats(1.0, release="mine", origin="user", store="/home/me/store", **common)
    assert mine == ["this answer comes from your own runs, not from the shipped database: release 'mine' of store "
                    "/home/me/store"]
    fresh = caveats(1.0, release="v0-dem1", origin="user", store="/u", fidelities=["paper"],
                    note="fresh DEM runs of designkit.recommend_slit: release 'v0' ...")
    assert "made by recommend_slit from an earlier release and fresh DEM runs" in fresh[0]


def test_intervals_are_mean_plus_minus_1645_sigma_clipped():
    # by hand: 0.5 ± 1.6448536 × 0.1 = 0.33551 to 0.66449
    assert _interval(0.5, 0.1, 0.0, 1.0) == pytest.approx((0.33551464, 0.66448536))
    assert _interval(0.95, 0.1, 0.0, 1.0) == pytest.approx((0.78551464, 1.0))      # clipped at 1
    assert _interval(0.05, 0.1, 0.0, 1.0) == pytest.approx((0.0, 0.21448536))      # clipped at 0
    assert _interval(-0.5, 1.0, None, 1.0) == pytest.approx((-2.1448536, 1.0))     # E_K: only at most 1
