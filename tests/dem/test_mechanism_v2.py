"""Tests of the clogging-mechanism rule v2 (dem.measurements.classify_mechanism_v2) on hand-made t_stop(z).

The rule as classify_mechanism_v2's docstring states it, with its default thresholds (h = the lasting clogged
height, the top of the highest layer clogged for good, as a fraction of H; tau = t / sqrt(H/g)):

  1. no layer clogged at the end                                        -> I
  2. tau_full <= 135 (h reached 0.9 by then)                            -> R
  3. h_end < 0.5 and E_m < 0.1                                          -> I
  4. h_end >= 0.5 and (growth > sqrt(2) or tau_top > 135
     or n_unlockings >= 1)                                              -> P
  5. otherwise                                                          -> B

growth = tau_top - tau_first (when the final height was reached, minus the first lasting clog); an unlocking
is a clogged period of a layer that lasted at least sqrt(2) and ended before the last sample. Every expected
letter and number below is worked out by hand from this list, first rule that holds, and the working is in
the comment beside it.

Devices: H = g makes the time unit sqrt(H/g) exactly 1 s, so t_stop in seconds is tau to the last bit and
np.nextafter steps one representable number past a threshold; a t_stop of 10^7 layers (all NaN but a few)
puts h at threshold * (1 +- 1e-6) exactly (h = (k + 1) / 10^7); with ten layers (the article's) h takes the
values 0.1 ... 1.0, and 5/10 and 9/10 are the same doubles as 0.5 and 0.9.
"""

import math

import numpy as np
import pytest

from dem.measurements import (
    classify_mechanism_v2,
    clogging_height,
    clogging_history_features,
    mechanism_features_v2,
)

NAN = math.nan
UNIT_H = 9.81           # H = g [m]: sqrt(H/g) = 1 s exactly
H_DAM = 1.35            # the article's barrier height [m]
T_UNIT = math.sqrt(H_DAM / 9.81)   # 0.37097 s
SQRT2 = math.sqrt(2.0)  # default step_time and min_lock_time: sqrt(2 H / g) / sqrt(H / g)
FINE = 10_000_000       # layers of a fine t_stop: h steps by 1e-7
REL = 1e-6


def _ten(taus):
    """t_stop [s] of ten layers at H = g, from the floor up (NaN: not clogged at the end)."""
    t = np.array(taus, dtype=float)
    assert t.size == 10
    return t


def _fine(layer_taus):
    """t_stop [s] of FINE layers at H = g, NaN except {layer index: tau}."""
    t = np.full(FINE, NAN)
    for k, tau in layer_taus.items():
        t[k] = tau
    return t


def _rule(t_stop, E_m, **kwargs):
    return classify_mechanism_v2(t_stop, E_m, H=UNIT_H, **kwargs)


# ---------------------------------------------------------------------------------------------------
# the clogged height h(tau)
# ---------------------------------------------------------------------------------------------------

def test_clogging_height_staircase_by_hand():
    # layers 0, 1 at tau 5 (h = 0.2), layer 2 at 7 (h = 0.3), layer 3 never, layer 4 at 9 (h = 0.5)
    tau, h = clogging_height(_ten([5, 5, 7, NAN, 9, NAN, NAN, NAN, NAN, NAN]), H=UNIT_H)
    assert tau.tolist() == [5.0, 7.0, 9.0]
    assert h.tolist() == [0.2, 0.3, 0.5]


def test_clogging_height_ignores_a_lower_layer_that_clogs_later():
    # layer 1 at tau 5 makes h = 0.2; layer 0 at tau 12 is below it: h does not change
    tau, h = clogging_height(_ten([12, 5] + [NAN] * 8), H=UNIT_H)
    assert tau.tolist() == [5.0] and h.tolist() == [0.2]


def test_clogging_height_one_step_when_layers_clog_together():
    # layers 0-2 at tau 3, the order of the layers in time is a tie: one step to h = 0.3
    tau, h = clogging_height(_ten([3, 3, 3] + [NAN] * 7), H=UNIT_H)
    assert tau.tolist() == [3.0] and h.tolist() == [0.3]


def test_clogging_height_an_arch_over_an_empty_layer():
    # only layer 1 clogged (at tau 4): h = 2/10 although layer 0 holds no grain at rest
    tau, h = clogging_height(_ten([NAN, 4] + [NAN] * 8), H=UNIT_H)
    assert tau.tolist() == [4.0] and h.tolist() == [0.2]


def test_clogging_height_nothing_clogged_is_empty():
    tau, h = clogging_height(np.full(10, NAN), H=UNIT_H)
    assert tau.size == 0 and h.size == 0


def test_clogging_height_scales_time_by_sqrt_h_over_g():
    # H = 1.35 m: tau = t / sqrt(1.35 / 9.81) = t / 0.370965; 3.70965 s -> 10.0
    tau, h = clogging_height(np.array([3.70965] + [NAN] * 9), H=H_DAM)
    assert tau[0] == pytest.approx(10.0, rel=1e-5) and h.tolist() == [0.1]


def test_mechanism_features_v2_by_hand():
    # h: 0.2 at tau 20 (layers 0-1), 0.4 at 30 (layers 2-3), 0.6 at 45 (layer 5); layer 4 never clogs
    f = mechanism_features_v2(_ten([20, 20, 30, 30, NAN, 45, NAN, NAN, NAN, NAN]), 0.6, H=UNIT_H)
    assert f["n_layers"] == 10 and f["n_clogged"] == 5
    assert f["h_end"] == 0.6
    assert f["tau_first"] == 20.0 and f["tau_top"] == 45.0 and f["growth"] == 25.0
    assert math.isnan(f["tau_full"])          # h never reaches 0.9
    assert f["n_unlockings"] is None and f["E_m"] == 0.6
    # full height: layer 8 (top 0.9) at tau 12, layer 9 (top 1.0) at tau 14 -> tau_full = 12
    g = mechanism_features_v2(_ten([5] * 8 + [12, 14]), 0.9, H=UNIT_H)
    assert g["tau_full"] == 12.0 and g["tau_top"] == 14.0 and g["h_end"] == 1.0 and g["growth"] == 9.0
    none = mechanism_features_v2(np.full(10, NAN), 0.3, H=UNIT_H)
    assert none["n_clogged"] == 0 and none["h_end"] == 0.0 and none["growth"] == 0.0
    assert math.isnan(none["tau_first"]) and math.isnan(none["tau_top"]) and math.isnan(none["tau_full"])


# ---------------------------------------------------------------------------------------------------
# the four mechanisms, typical cases
# ---------------------------------------------------------------------------------------------------

def test_rapid_full_height_within_a_few_time_units():
    # h reaches 0.9 at tau 7 (layer 8) <= 135: rule 2 -> R
    assert _rule(_ten([3, 3, 4, 4, 5, 5, 6, 6, 7, 8]), 0.95) == "R"


def test_rapid_with_the_top_layer_and_a_middle_layer_empty():
    # layers 5 and 9 never clog; layer 8 (top 0.9) at tau 8: tau_full = 8 <= 135 -> R
    assert _rule(_ten([12, 5, 12, 7, 7, NAN, 8, 8, 8, NAN]), 0.96) == "R"


def test_progressive_height_grown_in_steps():
    # the article's Fig. 13: h = 0.1 at tau 19, then 0.8 at 28 (growth 9 > sqrt 2), never 0.9 -> rule 4 P
    assert _rule(_ten([19, 27.5, 27.5, 27.6, 27.9, 28, NAN, 28.2, NAN, NAN]), 0.88) == "P"


def test_bidimensional_low_late_arch_holding_a_fair_mass():
    # h_end = 0.3 (< 0.5) but E_m 0.3 >= 0.1: not rule 3; h < 0.5: not rule 4 -> B
    assert _rule(_ten([146, 159, 150] + [NAN] * 7), 0.3) == "B"


def test_bidimensional_half_height_in_one_event_on_a_gentle_slope():
    # h = 0.2 at tau 4.6, 0.5 at 5.84: growth 1.24 <= sqrt 2, tau_top 5.84 <= 135, no history -> B
    assert _rule(_ten([4.6, 4.6, 6.38, 6.38, 5.84] + [NAN] * 5), 1.0) == "B"


def test_ineffective_nothing_clogged():
    # rule 1, whatever the retention (here nearly all the mass stopped before reaching the slit)
    assert _rule(np.full(10, NAN), 0.997) == "I"


def test_ineffective_late_floor_arch_holding_little():
    # "a small amount of material ... behind the wings": h_end 0.1 < 0.5 and E_m 0.098 < 0.1 -> rule 3 I
    assert _rule(_ten([124] + [NAN] * 9), 0.098) == "I"


# ---------------------------------------------------------------------------------------------------
# each threshold just either side of its border
# ---------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("top_layer, expected", [
    # h = 8,999,991 / 10^7 < 0.9: no tau_full; h >= 0.5; growth 0; tau_top 10 <= 135 -> B
    (8_999_990, "B"),
    # h = 0.9 exactly, at tau 10 <= 135: rule 2                                          -> R
    (8_999_999, "R"),
    # h = 9,000,009 / 10^7 > 0.9: rule 2                                                 -> R
    (9_000_008, "R"),
])
def test_full_height_border(top_layer, expected):
    assert _rule(_fine({0: 10.0, top_layer: 10.0}), 0.9) == expected


def test_full_height_border_with_ten_layers():
    # 9 of 10 layers at tau 10: h = 0.9 -> R; 8 of 10: h = 0.8, one event, early -> B
    assert _rule(_ten([10] * 9 + [NAN]), 0.9) == "R"
    assert _rule(_ten([10] * 8 + [NAN] * 2), 0.9) == "B"


@pytest.mark.parametrize("tau, expected", [
    # all ten layers at tau: h = 1 at tau
    (135.0 * (1 - REL), "R"),                  # tau_full <= 135                                    -> R
    (135.0, "R"),                              # "<=" holds at 135                                  -> R
    (np.nextafter(135.0, np.inf), "P"),        # not rule 2; h 1 >= 0.5 and tau_top > 135: rule 4   -> P
    (135.0 * (1 + REL), "P"),
])
def test_rapid_time_border(tau, expected):
    assert _rule(_ten([tau] * 10), 0.9) == expected


def test_rapid_time_is_the_articles_fifty_seconds():
    # H = 1.35 m: 50 s / 0.370965 s = 134.78 <= 135 -> R; 51 s / 0.370965 s = 137.48 > 135 -> not R, and
    # tau_top = 137.48 > 135 -> P
    assert classify_mechanism_v2(np.full(10, 50.0), 0.9, H=H_DAM) == "R"
    assert classify_mechanism_v2(np.full(10, 51.0), 0.9, H=H_DAM) == "P"


def test_rapid_time_is_read_when_h_reaches_full_height_not_at_the_last_layer():
    # layer 8 (h 0.9) at tau 100, layer 9 (h 1.0) at tau 200: tau_full = 100 <= 135 -> R
    assert _rule(_ten([1] * 8 + [100, 200]), 0.9) == "R"
    # layer 8 at 136, layer 9 at 137: tau_full = 136 > 135; h_end 1, tau_top 137 > 135 -> P
    assert _rule(_ten([1] * 8 + [136, 137]), 0.9) == "P"


@pytest.mark.parametrize("top_layer, E_m, expected", [
    # h = 4,999,999 / 10^7 < 0.5 and E_m 0.05 < 0.1: rule 3                              -> I
    (4_999_998, 0.05, "I"),
    # h = 0.5 exactly: not < 0.5; rule 4: growth 0, tau_top 10, no history: no         -> B
    (4_999_999, 0.05, "B"),
    # h = 5,000,001 / 10^7: as at 0.5                                                  -> B
    (5_000_000, 0.05, "B"),
])
def test_significant_height_border_for_a_low_clog(top_layer, E_m, expected):
    assert _rule(_fine({0: 10.0, top_layer: 10.0}), E_m) == expected


@pytest.mark.parametrize("top_layer, expected", [
    # layer 0 at tau 10, top layer at tau 30: growth 20 > sqrt 2
    (4_999_998, "B"),   # h < 0.5: not rule 4 (E_m 0.5 >= 0.1: not rule 3)                    -> B
    (4_999_999, "P"),   # h = 0.5: rule 4                                                     -> P
    (5_000_000, "P"),
])
def test_significant_height_border_for_progressive(top_layer, expected):
    assert _rule(_fine({0: 10.0, top_layer: 30.0}), 0.5) == expected


def test_significant_height_border_with_ten_layers():
    # layer 0 at tau 10, layer 3 (h 0.4) or 4 (h 0.5) at tau 30; E_m 0.5
    assert _rule(_ten([10, NAN, NAN, 30] + [NAN] * 6), 0.5) == "B"
    assert _rule(_ten([10, NAN, NAN, NAN, 30] + [NAN] * 5), 0.5) == "P"


@pytest.mark.parametrize("E_m, expected", [
    # h_end = 0.2 at tau 300 (< 0.5)
    (0.1 * (1 - REL), "I"),                # E_m < 0.1: rule 3                                  -> I
    (np.nextafter(0.1, 0.0), "I"),
    (0.1, "B"),                            # not "<": h < 0.5 so not rule 4                     -> B
    (0.1 * (1 + REL), "B"),
])
def test_small_retention_border(E_m, expected):
    assert _rule(_ten([300, 300] + [NAN] * 8), E_m) == expected


@pytest.mark.parametrize("tau_top, expected", [
    # layer 0 at tau 0, layer 5 (h 0.6) at tau_top: growth = tau_top exactly, E_m 0.8
    (SQRT2 * (1 - REL), "B"),
    (SQRT2, "B"),                          # growth = sqrt 2, not > sqrt 2; tau_top < 135          -> B
    (np.nextafter(SQRT2, np.inf), "P"),    # growth > sqrt 2: rule 4                              -> P
    (SQRT2 * (1 + REL), "P"),
])
def test_step_time_border(tau_top, expected):
    assert _rule(_ten([0, NAN, NAN, NAN, NAN, tau_top] + [NAN] * 4), 0.8) == expected


def test_step_time_is_the_fall_through_the_barrier_height():
    # H = 1.35 m: sqrt(2 H / g) = sqrt(2.7 / 9.81) = 0.52462 s. Layer 5 clogging 0.52 s after layer 0:
    # growth 0.52 / 0.370965 = 1.4017 <= 1.4142 -> B; 0.53 s: 1.4287 > 1.4142 -> P
    assert classify_mechanism_v2(np.array([2.0, NAN, NAN, NAN, NAN, 2.52] + [NAN] * 4), 0.8, H=H_DAM) == "B"
    assert classify_mechanism_v2(np.array([2.0, NAN, NAN, NAN, NAN, 2.53] + [NAN] * 4), 0.8, H=H_DAM) == "P"


@pytest.mark.parametrize("tau, expected", [
    # layers 0-5 (h 0.6) all at tau: no growth, never 0.9
    (135.0, "B"),                          # tau_top = 135, not > 135                             -> B
    (np.nextafter(135.0, np.inf), "P"),    # a significant height, late: rule 4                   -> P
])
def test_late_significant_clog_border(tau, expected):
    assert _rule(_ten([tau] * 6 + [NAN] * 4), 0.5) == expected


# ---------------------------------------------------------------------------------------------------
# the clogged history: lockings undone
# ---------------------------------------------------------------------------------------------------

def _history(rows, times=None):
    c = np.array(rows, dtype=bool)
    t = np.arange(c.shape[0], dtype=float) if times is None else np.array(times, dtype=float)
    return t, c


def test_history_features_by_hand():
    # H = g, samples at t = 0, 1, 2, 3, 4, 5 s. Layer 0: clogged at 0-1, open at 2 (a locking of
    # 2 - 0 = 2 >= sqrt 2, undone at t = 2), clogged 3-5 (lasting). Layer 1: clogged at 1 only, open at 2
    # (2 - 1 = 1 < sqrt 2, does not count), clogged 4-5 (lasting). Layer 2: clogged 0-2, open 3-5
    # (3 - 0 = 3 >= sqrt 2, undone at t = 3).
    t, c = _history([[1, 0, 1], [1, 1, 1], [0, 0, 1], [1, 0, 0], [1, 1, 0], [1, 1, 0]])
    f = clogging_history_features(t, c, H=UNIT_H)
    assert f["n_unlockings"] == 2
    assert f["unlocked_layers"] == (0, 2)
    assert f["t_unlockings"] == [2.0, 3.0]


def test_history_a_layer_that_locks_twice_and_ends_open():
    # one layer, samples every 2 s: clogged 0-2, open 4, clogged 6-8, open 10: two lockings of 4 s each
    t, c = _history([[1], [1], [0], [1], [1], [0]], times=[0, 2, 4, 6, 8, 10])
    assert clogging_history_features(t, c, H=UNIT_H)["n_unlockings"] == 2


@pytest.mark.parametrize("t_open, counted", [
    (SQRT2, 1),                            # clogged from t = 0, open at sqrt 2: lasted sqrt 2 >= sqrt 2
    (np.nextafter(SQRT2, 0.0), 0),         # one representable number shorter: does not count
])
def test_min_lock_time_border(t_open, counted):
    t, c = _history([[1], [0], [1]], times=[0.0, t_open, 10.0])
    assert clogging_history_features(t, c, H=UNIT_H)["n_unlockings"] == counted


def test_min_lock_time_in_the_articles_units():
    # H = 1.35 m: sqrt 2 time units = 1.41421 * 0.370965 s = 0.52462 s; locked 0.52 s -> no, 0.53 s -> yes
    for t_open, counted in ((0.52, 0), (0.53, 1)):
        t, c = _history([[1], [0], [1]], times=[0.0, t_open, 5.0])
        assert clogging_history_features(t, c, H=H_DAM)["n_unlockings"] == counted


def test_unlocking_in_the_history_makes_a_one_event_clog_progressive():
    # layers 0-5 (h 0.6) clog for good together at t = 10 (growth 0, tau_top 10: B without history); before,
    # layer 0 was clogged from 2 to 6 and opened at 6 (4 >= sqrt 2)
    t_stop = _ten([10] * 6 + [NAN] * 4)
    times = [0.0, 2.0, 6.0, 10.0, 12.0]
    rows = [[0] * 10, [1] + [0] * 9, [0] * 10, [1] * 6 + [0] * 4, [1] * 6 + [0] * 4]
    t, c = _history(rows, times)
    assert _rule(t_stop, 0.5) == "B"
    assert _rule(t_stop, 0.5, times=t, clogged_history=c) == "P"
    # the same history with the early locking shortened to 1 s (< sqrt 2): not an unlocking -> B
    t_short, c_short = _history(rows, [0.0, 2.0, 3.0, 10.0, 12.0])
    assert _rule(t_stop, 0.5, times=t_short, clogged_history=c_short) == "B"
    # ... or counted with min_lock_time = 0.5
    assert _rule(t_stop, 0.5, times=t_short, clogged_history=c_short, min_lock_time=0.5) == "P"


def test_history_must_end_where_t_stop_says():
    t_stop = _ten([10] * 6 + [NAN] * 4)
    t, c = _history([[0] * 10, [1] * 5 + [0] * 5])        # last sample: 5 layers clogged, t_stop says 6
    with pytest.raises(ValueError, match="clogged_history"):
        _rule(t_stop, 0.5, times=t, clogged_history=c)
    with pytest.raises(ValueError, match="together"):
        _rule(t_stop, 0.5, times=t)
    with pytest.raises(ValueError, match="one column per layer"):
        _rule(t_stop, 0.5, times=[0.0, 1.0], clogged_history=np.ones((2, 9), dtype=bool))


# ---------------------------------------------------------------------------------------------------
# rule order: which rule wins when two apply
# ---------------------------------------------------------------------------------------------------

def test_order_rapid_before_low_clog_ineffective():
    # full_height = 0.3, h = 0.3 at tau 5 <= 135 (rule 2), also h < 0.5 and E_m 0.05 < 0.1 (rule 3): 2 wins
    assert _rule(_ten([5, 5, 5] + [NAN] * 7), 0.05, full_height=0.3) == "R"
    # the same clog with the default full_height 0.9: rule 2 does not hold, rule 3 does -> I
    assert _rule(_ten([5, 5, 5] + [NAN] * 7), 0.05) == "I"


def test_order_rapid_before_progressive_steps():
    # h 0.1 at tau 1, 0.9 at 100: grew in steps (growth 99 > sqrt 2, rule 4) but reached 0.9 by 135 -> R
    assert _rule(_ten([1] + [50] * 7 + [100, NAN]), 0.9) == "R"


def test_order_rapid_before_progressive_unlocking():
    # ten layers clog for good at t = 5 (tau_full 5: rule 2); layer 0 locked 0-3 and opened at 3 (rule 4) -> R
    t, c = _history([[1] + [0] * 9, [0] * 10, [1] * 10], times=[0.0, 3.0, 5.0])
    assert _rule(_ten([5] * 10), 0.9, times=t, clogged_history=c) == "R"


def test_order_low_clog_ineffective_before_bidimensional():
    # h 0.2 at tau 300: E_m 0.05 -> rule 3 I; E_m 0.3 -> rule 5 B
    assert _rule(_ten([300, 300] + [NAN] * 8), 0.05) == "I"
    assert _rule(_ten([300, 300] + [NAN] * 8), 0.3) == "B"


def test_order_low_retention_does_not_stop_progressive():
    # h_end 0.6 >= 0.5, so rule 3 does not apply although E_m 0.05 < 0.1; growth 20 > sqrt 2: rule 4 -> P
    assert _rule(_ten([10, NAN, NAN, NAN, NAN, 30] + [NAN] * 4), 0.05) == "P"


def test_order_nothing_clogged_before_everything():
    # rule 1 even with full_height and significant_height at their smallest and E_m = 1
    assert _rule(np.full(10, NAN), 1.0, full_height=1e-9, significant_height=1e-9) == "I"


def test_order_progressive_before_bidimensional_each_way():
    # h 0.6 in one event at tau 10, E_m 0.5: B; the same height grown in steps, or late, or unlocked: P
    base = _ten([10] * 6 + [NAN] * 4)
    assert _rule(base, 0.5) == "B"
    assert _rule(_ten([8] + [10] * 5 + [NAN] * 4), 0.5) == "P"            # growth 2 > sqrt 2
    assert _rule(_ten([140] * 6 + [NAN] * 4), 0.5) == "P"                 # tau_top 140 > 135
    assert _rule(base, 0.5, rapid_time=5.0) == "P"                         # tau_top 10 > rapid_time 5


def test_thresholds_are_keywords():
    # significant_height 0.7: h 0.6 grown in steps (growth 20) is below it; E_m 0.5 -> B
    assert _rule(_ten([10, NAN, NAN, NAN, NAN, 30] + [NAN] * 4), 0.5, significant_height=0.7) == "B"
    # small_retention 0.4: the late floor arch with E_m 0.3 -> I
    assert _rule(_ten([300] + [NAN] * 9), 0.3, small_retention=0.4) == "I"
    # step_time 25: growth 20 is one event; tau_top 30 <= 135 -> B
    assert _rule(_ten([10, NAN, NAN, NAN, NAN, 30] + [NAN] * 4), 0.5, step_time=25.0) == "B"
    # rapid_time 5: full height at tau 7 is late -> P (tau_top 8 > 5)
    assert _rule(_ten([3, 3, 4, 4, 5, 5, 6, 6, 7, 8]), 0.95, rapid_time=5.0) == "P"


# ---------------------------------------------------------------------------------------------------
# bad arguments
# ---------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("kwargs, match", [
    ({"full_height": 0.0}, "full_height"),
    ({"full_height": 1.5}, "full_height"),
    ({"significant_height": 0.0}, "significant_height"),
    ({"significant_height": 1.01}, "significant_height"),
    ({"rapid_time": 0.0}, "rapid_time"),
    ({"rapid_time": NAN}, "rapid_time"),
    ({"small_retention": -0.1}, "small_retention"),
    ({"small_retention": 1.1}, "small_retention"),
    ({"step_time": -1.0}, "step_time"),
    ({"step_time": "long"}, "step_time"),
    ({"min_lock_time": -1.0}, "min_lock_time"),
    ({"min_lock_time": -1.0, "times": [0.0], "clogged_history": [[True] * 10]}, "min_lock_time"),
    ({"H": 0.0}, "H"),
    ({"g": -9.81}, "g"),
])
def test_classify_mechanism_v2_rejects_bad_arguments(kwargs, match):
    kwargs = {"H": UNIT_H, **kwargs}
    t_stop = _ten([1.0] * 10)
    with pytest.raises(ValueError, match=match):
        classify_mechanism_v2(t_stop, 0.5, **kwargs)


@pytest.mark.parametrize("t_stop, E_m, match", [
    ([1.0, -1.0], 0.5, "t_stop"),
    ([1.0, np.inf], 0.5, "t_stop"),
    ([[1.0, 2.0]], 0.5, "t_stop"),
    ([1.0, 2.0], 1.5, "E_m"),
    ([1.0, 2.0], NAN, "E_m"),
])
def test_classify_mechanism_v2_rejects_bad_data(t_stop, E_m, match):
    with pytest.raises(ValueError, match=match):
        classify_mechanism_v2(np.array(t_stop), E_m, H=UNIT_H)


@pytest.mark.parametrize("kwargs", [
    {"full_height": 1.0}, {"significant_height": 1.0}, {"small_retention": 0.0}, {"small_retention": 1.0},
    {"step_time": 0.0}, {"min_lock_time": 0.0},
])
def test_classify_mechanism_v2_accepts_the_ends_of_the_ranges(kwargs):
    # ten layers at tau 1: h = 1 >= full_height (at most 1) by tau 1 <= 135 -> R whatever the other ends
    assert classify_mechanism_v2(_ten([1.0] * 10), 0.5, H=UNIT_H, **kwargs) == "R"


@pytest.mark.parametrize("times, history, match", [
    ([0.0, 0.0], [[True], [True]], "times"),
    ([0.0, np.nan], [[True], [True]], "times"),
    ([0.0, 1.0], [[1], [1]], "boolean"),
    ([0.0, 1.0], [[True]], "clogged_history"),
])
def test_clogging_history_features_rejects_bad_histories(times, history, match):
    with pytest.raises(ValueError, match=match):
        clogging_history_features(times, np.array(history), H=UNIT_H)
