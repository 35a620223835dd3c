"""A sweep's physics_version: every run takes that version's measurement settings and is planned as a run of
that version (its run id is computed with it), so that fresh runs can join a release of an earlier version."""
import pytest

import dem
from database.campaign import plan_runs
from database.provenance import compute_run_id, current_provenance
from database.sweep import Sweep, SweepError, parse_sweep

POINT = "[[points]]\ntheta = 35.0\nphi = 30.0\ns_over_r = 6.0\nseed = 1\n"


def test_a_sweep_of_physics_2_plans_version_2_runs_with_its_readings():
    sweep = parse_sweep('fidelity = "quick"\nphysics_version = 2\n' + POINT)
    assert sweep.physics_version == 2
    prov = current_provenance()
    for run in plan_runs(sweep):
        p = run.params
        # physics 2's readings, as dem.PHYSICS_VERSION's comment and the README state them
        assert (p.t0_from, p.front_velocity, p.front_height_quantile, p.mechanism_rule) == (
            "observation", "mean", 0.95, "v1")
        assert run.run_id == compute_run_id(run.settings, prov["engine_version"], 2, prov["git_commit"],
                                            prov["git_dirty"])


def test_without_physics_version_the_runs_are_of_the_engines_own():
    sweep = parse_sweep('fidelity = "quick"\n' + POINT)
    prov = current_provenance()
    for run in plan_runs(sweep):
        assert run.params.t0_from == "contact" and run.params.mechanism_rule == "v2"
        assert run.run_id == compute_run_id(run.settings, prov["engine_version"], dem.PHYSICS_VERSION,
                                            prov["git_commit"], prov["git_dirty"])


@pytest.mark.parametrize("value", [1, 5, "2", 2.5, True])
def test_a_version_the_engine_cannot_make_is_refused_naming_the_key(value):
    with pytest.raises(SweepError, match="physics_version.*allowed values: 2, 3, 4"):
        Sweep(name="s", fidelity="quick", points=[{"theta": 35.0, "phi": 30.0, "s_over_r": 6.0, "seed": 1}],
              physics_version=value)


@pytest.fixture
def a_version_with_the_heaps_map():
    """The world since the heaps' map was adopted: version 4 is today's, with the heaps' map as the default;
    versions 2 and 3 took Eq. 6's friction."""
    from dem import constitutive
    from dem.scenes.slit_dam import MATERIAL_MAP_OF_PHYSICS, MEASUREMENTS_OF_PHYSICS
    assert dem.PHYSICS_VERSION == 4 and constitutive.DEFAULT_MATERIAL_MAP == "heaps"
    assert MATERIAL_MAP_OF_PHYSICS == {2: "eq6", 3: "eq6", 4: "heaps"} and MEASUREMENTS_OF_PHYSICS[4] == {}
    return constitutive


def test_only_the_earlier_versions_are_given_their_maps_friction(a_version_with_the_heaps_map):
    from dem.scenes.slit_dam import friction_of_physics
    eq6 = a_version_with_the_heaps_map.friction_from_repose_angle(30.0, "eq6")
    assert friction_of_physics(4, 30.0) == {}
    assert friction_of_physics(2, 30.0) == friction_of_physics(3, 30.0) == {"mu_s": eq6[0], "mu_r": eq6[1]}
    with pytest.raises(ValueError, match="physics version must be one of 2, 3, 4"):
        friction_of_physics(5, 30.0)


def test_after_a_map_change_a_sweep_of_an_earlier_version_gets_that_versions_friction(a_version_with_the_heaps_map):
    constitutive = a_version_with_the_heaps_map
    eq6 = constitutive.friction_from_repose_angle(30.0, "eq6")
    heaps = constitutive.friction_from_repose_angle(30.0, "heaps")
    assert abs(eq6[0] - heaps[0]) > 1e-3  # the two maps differ at 30 deg
    prov = current_provenance()
    for version, friction, readings in ((2, eq6, "v1"), (3, eq6, "v2"), (None, heaps, "v2")):
        text = 'fidelity = "quick"\n' + (f"physics_version = {version}\n" if version else "") + POINT
        for run in plan_runs(parse_sweep(text)):
            p = run.params
            assert (p.mu_s, p.mu_r) == pytest.approx(friction, rel=1e-12) and p.mechanism_rule == readings
            assert (p.wall_mu_s, p.wall_mu_r) == pytest.approx((friction[0], 2.0 * friction[1]), rel=1e-12)
            assert p.physics_version == (version or 4)
            assert run.run_id == compute_run_id(run.settings, prov["engine_version"], version or 4,
                                                prov["git_commit"], prov["git_dirty"])
    # a point that sets its own friction keeps it (a frictionless check), and is a run of the current version
    point = {"theta": 35.0, "phi": 30.0, "s_over_r": 6.0, "seed": 1, "mu_s": 0.0, "mu_r": 0.0}
    for run in plan_runs(Sweep(name="s", fidelity="quick", points=[point], physics_version=3)):
        assert (run.params.mu_s, run.params.mu_r) == (0.0, 0.0) and run.params.physics_version == 4


def test_after_a_map_change_designkit_keeps_an_earlier_versions_runs_as_material_runs(a_version_with_the_heaps_map):
    from dem.scenes.slit_dam import SlitDamParameters, friction_of_physics
    from designkit.data import _friction_is_the_materials
    old = SlitDamParameters(theta=35.0, phi=30.0, **friction_of_physics(3, 30.0))
    new = SlitDamParameters(theta=35.0, phi=30.0)
    assert old.physics_version == 3 and new.physics_version == 4

    def row(p, version):
        return {"phi": 30.0, "physics_version": version, "mu_s": p.mu_s, "mu_r": p.mu_r, "wall_mu_s": p.wall_mu_s,
                "wall_mu_r": p.wall_mu_r}
    assert _friction_is_the_materials(row(old, 3)) and _friction_is_the_materials(row(new, 4))
    assert not _friction_is_the_materials(row(old, 4)) and not _friction_is_the_materials(row(new, 3))


def test_after_a_map_change_version_2_readings_take_version_2_friction_and_refuse_another_maps(
        a_version_with_the_heaps_map):
    from dem.scenes.slit_dam import PHYSICS2_MEASUREMENTS, SlitDamParameters
    constitutive = a_version_with_the_heaps_map
    old = SlitDamParameters(theta=35.0, phi=30.0, **PHYSICS2_MEASUREMENTS)  # no friction given: version 2's map
    assert (old.mu_s, old.mu_r) == constitutive.friction_from_repose_angle(30.0, "eq6") and old.physics_version == 2
    by_hand = SlitDamParameters(theta=35.0, phi=30.0, mu_s=0.0, mu_r=0.0, **PHYSICS2_MEASUREMENTS)
    assert by_hand.physics_version == 2 and by_hand.material_maps_of_friction() == ()
    mu_s, mu_r = constitutive.friction_from_repose_angle(30.0, "heaps")
    with pytest.raises(ValueError, match="heaps map's friction for phi = 30.0, but the measurement settings are "
                                         "physics version 2's"):
        SlitDamParameters(theta=35.0, phi=30.0, mu_s=mu_s, mu_r=mu_r, **PHYSICS2_MEASUREMENTS)
    # today's readings: set by hand is a run of today's version, as before
    assert SlitDamParameters(theta=35.0, phi=30.0, mu_s=0.0, mu_r=0.0).physics_version == 4


def test_where_the_two_maps_give_the_same_friction_a_run_is_of_todays_version(a_version_with_the_heaps_map):
    from scipy.optimize import brentq
    from dem.scenes.slit_dam import SlitDamParameters
    constitutive = a_version_with_the_heaps_map

    def gap(phi):
        return constitutive.friction_from_repose_angle(phi, "heaps")[0] - constitutive.friction_from_repose_angle(
            phi, "eq6")[0]
    tie = brentq(gap, 20.0, 35.9, xtol=1e-14)
    p = SlitDamParameters(theta=35.0, phi=tie)
    assert set(p.material_maps_of_friction()) == {"eq6", "heaps"}  # both on the ratio line: mu_r ties too
    assert p.physics_version == 4


def test_designkit_checks_phi_against_the_releases_own_map(a_version_with_the_heaps_map):
    from designkit.recommend import check_phi_for_release
    from designkit.stores import Located
    constitutive = a_version_with_the_heaps_map
    lo, hi = constitutive.repose_angle_range("heaps")
    v3 = Located(root=None, manifest={"name": "v0", "physics_version": 3}, origin="shipped")
    v4 = Located(root=None, manifest={"name": "v1", "physics_version": 4}, origin="shipped")
    check_phi_for_release(lo - 1.0, v3)  # Eq. 6 reaches it
    with pytest.raises(ValueError, match=r"phi must lie in \(0, 35.95\] degrees .*, for release 'v0' \(physics "
                                         r"version 3, whose runs take the eq6"):
        check_phi_for_release(35.96, v3)
    check_phi_for_release(hi, v4)
    with pytest.raises(ValueError, match=r"phi must lie in \[%.2f, %.2f\] degrees .*, for release 'v1'" % (lo, hi)):
        check_phi_for_release(lo - 1.0, v4)
    check_phi_for_release(80.0, Located(root=None, manifest={"name": "old", "physics_version": 1}, origin="user"))


def test_after_a_map_change_designkits_first_check_spans_both_maps(a_version_with_the_heaps_map):
    import designkit.recommend as rec
    constitutive = a_version_with_the_heaps_map
    assert rec._material_maps() == ("eq6", "heaps")
    top = max(constitutive.max_repose_angle("eq6"), constitutive.max_repose_angle("heaps"))
    args = ("progressive", "simulate", {}, "quick", None, (1,), None, False, None, None)
    rec._check_inputs(0.5, 20.0, 5.0, *args)  # below the heaps' map, inside Eq. 6: left to the release's own check
    with pytest.raises(ValueError, match=r"phi must lie in \(0, %.2f\].*material maps of the releases" % top):
        rec._check_inputs(0.5, 20.0, top + 0.01, *args)
    with pytest.raises(ValueError, match="too small: the friction Eq. 6 derives from it underflows"):
        rec._check_inputs(0.5, 1e-300, 1e-300, *args)


def test_after_a_map_change_a_phi_outside_an_earlier_versions_map_is_refused_before_any_run(
        a_version_with_the_heaps_map):
    top = a_version_with_the_heaps_map.max_repose_angle("eq6")
    point = {"theta": 35.0, "phi": top + 0.5, "s_over_r": 6.0, "seed": 1}  # inside the heaps' map, beyond Eq. 6
    with pytest.raises(SweepError, match=r"the undisturbed reference run of point .*has no friction of physics "
                                         r"version 3: phi must lie in \(0, 35.95\]"):
        plan_runs(Sweep(name="s", fidelity="quick", points=[point], physics_version=3))
    assert len(plan_runs(Sweep(name="s", fidelity="quick", points=[point]))) == 2  # today's version takes it
