"""The settled stop rule (the outflow through the slit stays below a rate for a time) and the final flag of a
slit-dam result: the rule on hand-made mass histories at and either side of its thresholds, and tiny scene runs
that end "settled" with it on and as before with it off, also across an interruption."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from dem.constitutive import friction_from_repose_angle
from dem.measurements import retention_settled
from dem.scenes.runner import Interrupted
from dem.scenes.slit_dam import FINAL_ENDINGS, SlitDamParameters, is_final, run_slit_dam
from tests.dem.conftest import interrupt_after

# a history in exact binary numbers: m_tot = 8 kg, 0.25 of it per second over D = 2 s is 0.25 · 8 · 2 = 4 kg
T = [0.0, 1.0, 2.0, 3.0, 4.0]
M_TOT, FRACTION, D = 8.0, 0.25, 2.0


@pytest.mark.parametrize("m_last, settled", [
    (8.5, True),    # 12 - 8.5 = 3.5 kg lost over the last 2 s: below 4 kg
    (8.0, False),   # 12 - 8 = 4 kg: at the rate, which does not settle (strict)
    (7.5, False),   # 4.5 kg: above
])
def test_the_rule_compares_the_mass_lost_over_the_duration_with_the_rate(m_last, settled):
    # the observation D = 2 s before t = 4 s is t = 2 s, where 12 kg were upstream
    m = [16.0, 16.0, 12.0, 10.0, m_last]
    assert retention_settled(T, m, M_TOT, FRACTION, D) is settled


def test_a_mass_that_grew_counts_as_no_outflow():
    assert retention_settled(T, [16.0, 16.0, 12.0, 12.5, 13.0], M_TOT, FRACTION, D)


def test_the_duration_must_have_passed_since_the_start_of_the_window():
    m = [16.0, 16.0, 12.0, 12.0, 12.0]  # nothing left since t = 2 s
    assert retention_settled(T, m, M_TOT, FRACTION, D, t_start=2.0)  # 2 s of no outflow from t = 2 s to 4 s
    assert not retention_settled(T, m, M_TOT, FRACTION, D, t_start=2.5)  # only 1.5 s since t_start
    assert not retention_settled(T[:2], m[:2], M_TOT, FRACTION, D)  # 1 s of history is less than D


def test_an_observation_d_before_within_rounding_is_taken_as_d_before():
    # 0.3 - 0.2 is 0.09999999999999998 in floating point: the observation at 0.1 s is still the one D before.
    # Lost since 0.1 s: 0 kg < 0.5 · 10 · 0.2 = 1 kg (settled); since 0 s it would be 1 kg, not below 1 kg.
    t = [0.0, 0.1, 0.2, 0.3]
    assert retention_settled(t, [10.0, 9.0, 9.0, 9.0], 10.0, 0.5, 0.2)


@pytest.mark.parametrize("kwargs, name", [
    ({"settle_fraction": 0.0}, "settle_fraction"),
    ({"settle_fraction": 1.5}, "settle_fraction"),
    ({"settle_duration": 0.0}, "settle_duration"),
    ({"settle_duration": -1.0}, "settle_duration"),
    ({"m_tot": 0.0}, "m_tot"),
    ({"m_upstream": [16.0, 16.0, 12.0, -1.0, 1.0]}, "m_upstream"),
    ({"m_upstream": [16.0, 16.0]}, "m_upstream"),
    ({"t": [0.0, 1.0, 1.0, 3.0, 4.0]}, "t must be strictly increasing"),
    ({"t_start": math.nan}, "t_start"),
])
def test_bad_input_is_refused_naming_the_parameter(kwargs, name):
    args = {"t": T, "m_upstream": [16.0, 16.0, 12.0, 10.0, 9.0], "m_tot": M_TOT, "settle_fraction": FRACTION,
            "settle_duration": D, **kwargs}
    t_start = args.pop("t_start", None)
    with pytest.raises(ValueError, match=name):
        retention_settled(**args, t_start=t_start)


def test_the_rule_is_off_by_default_and_its_two_settings_go_together():
    params = SlitDamParameters(fidelity="tiny")
    assert params.settle_fraction is None and params.settle_duration is None
    with pytest.raises(ValueError, match="settle_fraction and settle_duration must be given together"):
        SlitDamParameters(fidelity="tiny", settle_fraction=1e-3)
    with pytest.raises(ValueError, match="settle_duration must be at least observe_interval"):
        SlitDamParameters(fidelity="tiny", settle_fraction=1e-3, settle_duration=0.01)  # observations 0.02 s apart


def test_final_endings_are_rest_drained_and_settled():
    assert set(FINAL_ENDINGS) == {"rest", "drained", "settled"}
    assert [is_final(e) for e in ("rest", "drained", "settled", "max_time", "max_steps", "error")] == [
        True, True, True, False, False, False]
    assert not is_final("rest", "failed")


# -- tiny scene runs ---------------------------------------------------------------------------------------------
# tiny, theta = 35 deg, S/r = 10: the front hits the barrier at t0 < 0.5 s and the slit stops passing grains well
# before the E_K window ends at t0 + 10 sqrt(1.35 / 9.81) = t0 + 3.71 s. A rest level of 1e-12 J per grain is
# never reached (the few grains left upstream keep ~1e-5 J), so without the settled rule the run goes to
# max_time = 4.5 s; with 1e-3 of m_tot per second over 0.2 s (0.079 kg of 392.6 kg, less than one grain of
# 1.1-1.5 kg) it ends at the first observation 0.2 s after the window, which opens within one observation
# (0.02 s) of its end. These are properties of one realization, read with the scene's grains unsorted: the runs
# here keep the sort off (dem.scenes.slit_dam.SORT_INTERVAL), which changes the realization, not the rule; and
# with the friction they were read with, Eq. 6's for phi = 30 deg, given explicitly (the default map's friction,
# since physics 4, is another realization, in which the run at the preset's rest level is cut by max_time).
FRICTION = dict(zip(("mu_s", "mu_r"), friction_from_repose_angle(30.0, "eq6")))
SETTLE = {"settle_fraction": 1e-3, "settle_duration": 0.2}
NEVER_AT_REST = {"rest_energy_per_grain": 1e-12}
WINDOW = 10.0 * math.sqrt(1.35 / 9.81)  # [s]


def tiny(**kw):
    return SlitDamParameters(fidelity="tiny", theta=35.0, s_over_r=10.0, **FRICTION, **kw)


@pytest.fixture(scope="module", autouse=True)
def unsorted_realization():
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr("dem.scenes.slit_dam.SORT_INTERVAL", None)
        yield


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    return run_slit_dam(SlitDamParameters(fidelity="tiny", theta=35.0, no_barrier=True, **FRICTION),
                        tmp_path_factory.mktemp("reference"))


@pytest.fixture(scope="module")
def draining_off(reference, tmp_path_factory):
    return run_slit_dam(tiny(**NEVER_AT_REST), tmp_path_factory.mktemp("off"), undisturbed=reference)


@pytest.fixture(scope="module")
def draining_on(reference, tmp_path_factory):
    out = tmp_path_factory.mktemp("on")
    return run_slit_dam(tiny(**NEVER_AT_REST, **SETTLE), out, undisturbed=reference), out


def test_a_run_that_stops_passing_grains_ends_settled_when_the_rule_is_on(draining_on):
    result, out = draining_on
    assert result["ended_by"] == "settled" and result["final"] is True
    window_end = result["t0"] + WINDOW
    assert window_end + 0.2 - 1e-9 <= result["t_end"] <= window_end + 0.2 + 0.02 + 1e-9
    assert not any(w.startswith("not final") for w in result["warnings"])
    # what the rule saw: the upstream mass of the last 0.2 s, in the new column of kinetic_energy.csv
    rows = np.loadtxt(out / "kinetic_energy.csv", delimiter=",", skiprows=1)
    assert (out / "kinetic_energy.csv").read_text().startswith("t,K,n_upstream,m_upstream,K_all\n")
    last = rows[rows[:, 0] >= result["t_end"] - 0.2 - 1e-9]
    assert last[0, 3] - last[-1, 3] < 1e-3 * result["m_tot"] * 0.2


def test_the_same_run_without_the_rule_goes_to_max_time_unchanged(draining_off, draining_on):
    on, _ = draining_on
    off = draining_off
    assert off["ended_by"] == "max_time" and off["final"] is False
    assert off["t_end"] == pytest.approx(4.5, abs=0.02)
    assert any(w.startswith("not final: stopped by max_time") and "settle_fraction" in w for w in off["warnings"])
    # the rule only stops the run: up to its stop the settled run is the same run, bit for bit
    n = len(on["kinetic_energy"]["t"])
    assert off["kinetic_energy"]["t"][:n] == on["kinetic_energy"]["t"]
    assert off["kinetic_energy"]["K"][:n] == on["kinetic_energy"]["K"]
    assert on["t0"] == off["t0"]


def test_with_the_rule_on_a_run_that_comes_to_rest_ends_as_before(reference, tmp_path):
    # at the preset's rest level the grains upstream are at rest when the window closes: rest comes first
    off = run_slit_dam(tiny(), tmp_path / "off", undisturbed=reference)
    on = run_slit_dam(tiny(**SETTLE), tmp_path / "on", undisturbed=reference)
    assert off["ended_by"] == on["ended_by"] == "rest"
    for key in ("t_end", "E_m", "E_K", "mechanism", "t_stop", "m_stop", "kinetic_energy", "warnings", "final"):
        assert json.dumps(on[key]) == json.dumps(off[key]), key


def test_a_settling_run_interrupted_after_the_impact_resumes_to_the_same_outcome(reference, draining_on, tmp_path,
                                                                                monkeypatch):
    straight, _ = draining_on
    params = tiny(**NEVER_AT_REST, **SETTLE)
    # 200 observations of 0.02 s after the start's: t = 4.0 s, past t0 and the window's end (t0 + 3.71 s) but
    # before the rule can hold (0.2 s later)
    restore = interrupt_after(monkeypatch, 200)
    with pytest.raises(Interrupted):
        run_slit_dam(params, tmp_path, undisturbed=reference)
    saved = json.loads((tmp_path / "scene_state.json").read_text())
    assert saved["t0"] is not None and saved["t"][-1] > saved["t0"] + WINDOW
    assert len(saved["m_upstream"]) == len(saved["t"])
    restore()
    resumed = run_slit_dam(params, tmp_path, undisturbed=reference, resume=True)
    for key in ("ended_by", "final", "t_end", "t0", "E_m", "E_K", "mechanism", "t_stop", "m_stop", "kinetic_energy",
                "particle_steps", "warnings"):
        assert json.dumps(resumed[key]) == json.dumps(straight[key]), key
