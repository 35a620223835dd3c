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


@pytest.mark.parametrize("value", [1, 4, "2", 2.5, True])
def test_a_version_the_engine_cannot_make_is_refused_naming_the_key(value):
    with pytest.raises(SweepError, match="physics_version.*allowed values: 2, 3"):
        Sweep(name="s", fidelity="quick", points=[{"theta": 35.0, "phi": 30.0, "s_over_r": 6.0, "seed": 1}],
              physics_version=value)
