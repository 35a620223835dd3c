"""designkit: estimators, sampled region, model selection, recommend_slit (in region, outside, bad input), CLI.

The in-region tests use a store of synthetic runs whose mechanism follows a known rule in S/r
(tests/designkit/conftest.py), so the expected bands are known; the outside-region test makes real DEM runs at
the "tiny" fidelity. The interval calibration and its cache are tested in test_calibration.py.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from sklearn.utils.estimator_checks import parametrize_with_checks

import database
import dem
import designkit
from designkit.__main__ import main as designkit_main
from designkit.data import training_table
from designkit.models import EfficiencyRegressor, MechanismClassifier
from designkit.region import SampledRegion
from designkit.selection import calibration_table, compare_families
from tests.designkit.conftest import S_OVER_R, THETAS, synthetic_result

# ---------------------------------------------------------------------------------------------------
# estimators
# ---------------------------------------------------------------------------------------------------

@parametrize_with_checks([MechanismClassifier("logistic"), EfficiencyRegressor("bayesian_polynomial")])
def test_estimators_follow_scikit_learn(estimator, check):
    check(estimator)


@pytest.mark.slow
@parametrize_with_checks([MechanismClassifier(), MechanismClassifier("random_forest"), EfficiencyRegressor(),
                          EfficiencyRegressor("random_forest")])
def test_slow_estimator_families_follow_scikit_learn(estimator, check):
    check(estimator)


def test_unknown_family_is_refused():
    X = np.random.default_rng(0).uniform(size=(10, 3))
    with pytest.raises(ValueError, match="family"):
        MechanismClassifier("svm").fit(X, ["R", "I"] * 5)
    with pytest.raises(ValueError, match="family"):
        EfficiencyRegressor("svm").fit(X, X[:, 0])


def test_single_class_is_predicted_with_certainty():
    X = np.random.default_rng(0).uniform(size=(6, 3))
    model = MechanismClassifier().fit(X, ["B"] * 6)
    assert model.predict(X[:2]).tolist() == ["B", "B"]
    np.testing.assert_array_equal(model.predict_proba(X[:2]), [[1.0], [1.0]])


def test_classifier_learns_the_rule(synthetic_store):
    table = training_table(root=synthetic_store)
    X = table[["theta_over_phi", "s_over_r", "phi"]].to_numpy()
    model = MechanismClassifier().fit(X, table["mechanism"])
    s = np.array([2.5, 5.0, 7.5, 11.0])
    pred = model.predict(np.column_stack([np.full(4, 0.8), s, np.full(4, 30.0)]))
    assert pred.tolist() == ["R", "P", "B", "I"]


def test_regressor_interval_covers_the_noise(synthetic_store):
    table = training_table(root=synthetic_store)
    X = table[["theta_over_phi", "s_over_r", "phi"]].to_numpy()
    model = EfficiencyRegressor().fit(X, table["E_m"])
    mean, std = model.predict(X, return_std=True)
    assert np.all(std > 0)
    assert np.sqrt(np.mean((mean - table["E_m"]) ** 2)) < 0.05      # noise sd 0.02 on a linear trend
    assert np.mean(np.abs(mean - table["E_m"]) <= 1.645 * std) >= 0.8


# ---------------------------------------------------------------------------------------------------
# region and selection
# ---------------------------------------------------------------------------------------------------

def test_training_table_leaves_out_runs_whose_friction_was_set_by_hand(synthetic_store):
    from dem.constitutive import friction_from_repose_angle

    mu_s, mu_r = friction_from_repose_angle(30.0)
    runs = database.load(root=synthetic_store).assign(mu_s=mu_s, mu_r=mu_r, wall_mu_s=mu_s, wall_mu_r=2 * mu_r)
    n = len(training_table(runs=runs))
    assert n == int((~runs["no_barrier"]).sum())                # Eq. 6's friction for phi = 30: all kept
    frictionless = runs.copy()
    frictionless.loc[frictionless.index[~frictionless["no_barrier"]][0], "mu_s"] = 0.0
    assert len(training_table(runs=frictionless)) == n - 1      # its phi = 30 labels no material


def test_training_table_leaves_out_a_hand_set_friction_beyond_eq6(synthetic_store):
    runs = database.load(root=synthetic_store).assign(mu_s=0.5, mu_r=0.1, wall_mu_s=0.5, wall_mu_r=0.2)
    runs.loc[runs.index[~runs["no_barrier"]][0], "phi"] = 50.0   # no material of Eq. 6 has phi = 50
    assert len(training_table(runs=runs)) == 0                   # none matches Eq. 6; none raises


def test_region_single_material_names_the_coordinate_and_amount():
    pts = [(t / 30.0, 30.0) for t in THETAS]
    region = SampledRegion(pts)
    assert region.check(0.8, 30.0).inside                   # between sampled slopes
    assert region.check(40.0 / 30.0, 30.0).inside           # the steepest sampled slope itself
    beyond = region.check(41.0 / 30.0, 30.0)                # no extrapolation by default, not even 1 deg
    assert not beyond.inside and any("theta/phi = 1.367" in r and "0.0333 outside" in r for r in beyond.reasons)
    other = region.check(1.33, 30.5)                        # a material that was not sampled
    assert not other.inside and any("phi = 30.5" in r and "0.5 deg outside" in r for r in other.reasons)
    assert SampledRegion(pts, margin=0.1).check(1.33, 30.5).inside   # a margin of 0.1 scaled = 1 deg
    out = region.check(1.17, 36.0)
    assert not out.inside and any("phi = 36" in r and "6 deg outside" in r for r in out.reasons)
    steep = region.check(1.9, 30.0)
    assert not steep.inside and any("theta/phi = 1.9" in r for r in steep.reasons)


def test_region_two_materials_uses_the_hull():
    pts = [(a, p) for a in (0.4, 0.8, 1.2) for p in (26.0, 30.0)]
    region = SampledRegion(pts)
    assert region.check(0.8, 28.0).inside
    assert not region.check(0.6, 30.5).inside                # beyond the hull, however little
    assert SampledRegion(pts, margin=0.1).check(0.6, 30.5).inside   # within a margin of 0.1 scaled = 1 deg
    beyond = region.check(0.8, 33.0)                         # beyond the hull by 3 deg = 0.3 scaled
    assert not beyond.inside and any("hull" in r for r in beyond.reasons)
    assert not region.check(2.0, 28.0).inside


def test_compare_families_scores_every_family(synthetic_store):
    table = training_table(root=synthetic_store)
    scores = compare_families(table)
    assert set(scores["target"]) == {"mechanism", "E_m", "E_K"}
    mech = scores[scores["target"] == "mechanism"].set_index("family")
    assert np.all(np.isfinite(mech[["log_loss", "brier", "accuracy", "ece"]].to_numpy()))
    assert mech.loc["gaussian_process", "accuracy"] > 0.8   # the rule depends on S/r only: slopes transfer
    reg = scores[scores["target"] == "E_m"].set_index("family")
    assert reg.loc["gaussian_process", "rmse"] < 0.06


def test_calibration_table_counts_every_run():
    proba = np.array([[0.9, 0.05, 0.05, 0.0], [0.3, 0.4, 0.2, 0.1], [0.1, 0.1, 0.1, 0.7]])
    cal = calibration_table(["R", "B", "I"], proba, bins=5)
    assert cal["count"].sum() == 3
    def accuracy_of_bin(low):
        return cal.loc[np.isclose(cal["bin_low"], low), "accuracy"].item()
    # top probabilities 0.9 (right), 0.4 (wrong: P predicted, B true), 0.7 (right)
    assert accuracy_of_bin(0.8) == 1.0 and accuracy_of_bin(0.4) == 0.0 and accuracy_of_bin(0.6) == 1.0


# ---------------------------------------------------------------------------------------------------
# recommend_slit
# ---------------------------------------------------------------------------------------------------

def test_full_retention_band_ends_where_rapid_clogging_ends(synthetic_store):
    rec = designkit.recommend_slit(0.5, 35.0, 30.0, objective="full_retention", root=synthetic_store)
    assert rec.source == "surrogate" and rec.release == "v0" and rec.mechanism == "R"
    assert rec.s_over_r_min == pytest.approx(2.0)
    assert 3.0 <= rec.s_over_r_max <= 4.5                   # truth: R below 3.9
    assert rec.s_min == pytest.approx(0.5 * rec.s_over_r_min) and rec.s_max == pytest.approx(0.5 * rec.s_over_r_max)
    assert rec.probability >= 0.5
    assert rec.E_m_interval[0] <= rec.E_m <= rec.E_m_interval[1]
    assert any("development release" in w for w in rec.warnings)


def test_progressive_band_sits_on_the_progressive_range(synthetic_store):
    rec = designkit.recommend_slit(0.3, 35.0, 30.0, root=synthetic_store)
    assert rec.mechanism == "P"
    assert 3.5 <= rec.s_over_r_min <= 4.5 and 5.0 <= rec.s_over_r_max <= 6.5
    assert 0.0 <= rec.E_m_interval[0] <= rec.E_m <= rec.E_m_interval[1] <= 1.0
    json.dumps(rec.to_dict())                                # serialisable as promised


def test_progressive_fallback_to_b_needs_a_band_that_holds():
    from designkit.recommend import HOLDING_E_M, _band
    # columns R, P, B, I: P never likely; B likely at openings 1-2 (holding) and 4-6 (a late low arch)
    proba = np.array([[0.8, 0.1, 0.1, 0.0], [0.1, 0.3, 0.5, 0.1], [0.0, 0.3, 0.4, 0.3], [0.0, 0.1, 0.1, 0.8],
                      [0.0, 0.0, 0.9, 0.1], [0.0, 0.0, 0.9, 0.1], [0.0, 0.0, 0.9, 0.1]])
    # without an E_m condition the widest range wins on summed probability
    assert _band("progressive", proba, 0.5)[:2] == (4, 6)
    E_m = np.array([0.95, 0.8, 0.6, 0.3, 0.05, 0.03, 0.02])
    i, j, notes = _band("progressive", proba, 0.5, E_m)
    assert (i, j) == (1, 2) and any("bidimensional" in n for n in notes)
    assert E_m[i:j + 1].min() >= HOLDING_E_M
    # when no B range holds either, the band is the opening most likely to clog progressively
    i, j, notes = _band("progressive", proba, 0.5, np.full(7, 0.1))
    assert i == j == 1 and any("highest P(P)" in n for n in notes)


def test_gentle_slope_warns(synthetic_store):
    rec = designkit.recommend_slit(0.5, 10.0, 30.0, root=synthetic_store)
    assert any("theta is well below phi" in w for w in rec.warnings)


@pytest.mark.parametrize("args, name", [((0.0, 35.0, 30.0), "r_star"), ((-1.0, 35.0, 30.0), "r_star"),
                                        ((math.nan, 35.0, 30.0), "r_star"), ((0.5, 0.0, 30.0), "theta"),
                                        ((0.5, 90.0, 30.0), "theta"), ((0.5, math.nan, 30.0), "theta"),
                                        ((0.5, 35.0, -3.0), "phi"), ((0.5, 35.0, "30"), "phi"),
                                        ((0.5, 35.0, 40.0), r"phi must lie in \(0, 35\.95\]")])
def test_invalid_input_names_the_argument(synthetic_store, args, name):
    with pytest.raises(ValueError, match=name) as info:
        designkit.recommend_slit(*args, root=synthetic_store)
    assert not isinstance(info.value, designkit.OutsideSampledRegion)  # bad input, not an unsampled point


def test_bad_objective_and_policy_are_named(synthetic_store):
    with pytest.raises(ValueError, match="objective"):
        designkit.recommend_slit(0.5, 35.0, 30.0, objective="cheapest", root=synthetic_store)
    with pytest.raises(ValueError, match="on_outside"):
        designkit.recommend_slit(0.5, 35.0, 30.0, on_outside="guess", root=synthetic_store)


def test_outside_region_raises_with_the_coordinate(synthetic_store):
    with pytest.raises(designkit.OutsideSampledRegion, match="phi = 33") as info:
        designkit.recommend_slit(0.5, 33.0, 33.0, on_outside="raise", root=synthetic_store)
    assert info.value.reasons
    with pytest.raises(designkit.OutsideSampledRegion, match="theta/phi"):
        designkit.recommend_slit(0.5, 60.0, 30.0, on_outside="raise", root=synthetic_store)


def test_outside_region_simulates_stores_and_answers(tmp_path):
    root = tmp_path / "store"
    store = database.Store(root)
    store.append_many([synthetic_result(t, None) for t in THETAS]
                      + [synthetic_result(t, s) for t in THETAS for s in S_OVER_R])
    database.create_release(store, "v0", note="synthetic")
    v0_ids = set(database.load("v0", root=root)["run_id"])
    # after the release the store gains runs the new release must leave out: a replicate of another campaign
    # and a run of an older physics version (with it the store holds two versions)
    store.append(synthetic_result(35.0, 4.0, seed=2))
    older = synthetic_result(35.0, 5.0, seed=3)
    store.append({**older, "physics_version": dem.PHYSICS_VERSION - 1})
    rec = designkit.recommend_slit(0.5, 20.0, 25.0, root=root, fidelity="tiny", s_over_r_values=[3.0, 8.0],
                                   workers=0, progress=False)
    assert rec.source == "dem" and rec.release == "v0-dem1"
    runs = database.load(root=root)                          # the newest release is the new one
    fresh = runs[np.isclose(runs["phi"], 25.0)]
    assert len(fresh) == 3                                   # two openings and their undisturbed run
    assert set(runs["run_id"]) == v0_ids | set(fresh["run_id"])   # v0 as it was and the fresh runs, no other
    assert set(fresh["fidelity"]) == {"tiny"} and fresh["no_barrier"].sum() == 1
    assert set(database.load("v0", root=root)["run_id"]) == v0_ids     # the old release is untouched
    assert 3.0 <= rec.s_over_r_min <= rec.s_over_r_max <= 8.0
    again = designkit.recommend_slit(0.5, 20.0, 25.0, root=root, on_outside="raise")
    assert again.release == "v0-dem1" and again.source == "surrogate"


def test_outside_region_announces_the_runs_and_their_cost_at_the_nearest_slope(synthetic_store, capsys):
    from designkit.recommend import _announce

    _announce(20.0, 25.0, [3.0, 8.0], (1, 2), "quick", "v0", (20.0 / 30.0, 30.0), synthetic_store)
    message = capsys.readouterr().err
    assert "running 4 barrier runs (S/r 3, 8; seeds 1, 2)" in message
    # at theta/phi = 0.667 the release holds the two openings and the undisturbed run, 60 s each, once per seed
    assert "took 0.1 core-hours" in message and "fidelity quick" in message and "2 of the 2 openings" in message


def test_announced_cost_counts_one_undisturbed_run_per_slope(tmp_path, capsys):
    from designkit.recommend import _announce

    store = database.Store(tmp_path / "store")
    other_commit = {**synthetic_result(20.0, None), "git_commit": "1" * 40}  # the same reference, rerun
    store.append_many([synthetic_result(20.0, None), other_commit, synthetic_result(20.0, 3.0)])
    database.create_release(store, "v0")
    _announce(20.0, 25.0, [3.0, 9.0], (1,), "quick", "v0", (20.0 / 30.0, 30.0), tmp_path / "store")
    message = capsys.readouterr().err
    # one reference (60 s) and the one opening sampled there (60 s): 120 s, not 180 s
    assert f"took {120 / 3600:.2g} core-hours" in message and "1 of the 2 openings" in message


def test_outside_region_refuses_before_running_when_the_release_is_of_another_physics_version(tmp_path):
    root = tmp_path / "store"
    store = database.Store(root)
    old = [synthetic_result(t, None) for t in THETAS] + [synthetic_result(t, s) for t in THETAS for s in S_OVER_R]
    store.append_many([{**r, "physics_version": dem.PHYSICS_VERSION - 1} for r in old])
    database.create_release(store, "v0", note="synthetic, older physics")
    with pytest.raises(database.ReleaseError, match="physics version"):
        designkit.recommend_slit(0.5, 20.0, 25.0, root=root, fidelity="tiny", s_over_r_values=[3.0],
                                 workers=0, progress=False)
    assert len(database.Store(root).effective_runs()) == len(old)    # no run was made


def test_release_of_named_runs(tmp_path):
    store = database.Store(tmp_path / "store")
    results = [synthetic_result(35.0, s) for s in (3.0, 4.0, 5.0)]
    store.append_many(results + [{**synthetic_result(35.0, 6.0), "physics_version": dem.PHYSICS_VERSION - 1}])
    runs = store.effective_runs()
    ids = sorted(runs["run_id"])
    current = sorted(runs.loc[runs["physics_version"] == dem.PHYSICS_VERSION, "run_id"])
    manifest = database.create_release(store, "some", run_ids=current[:2])
    assert sorted(r["run_id"] for r in manifest["runs"]) == current[:2]
    with pytest.raises(database.MixedPhysicsError):
        database.create_release(store, "mixed", run_ids=ids)
    with pytest.raises(database.ReleaseError, match="not successful runs"):
        database.create_release(store, "absent", run_ids=[current[0], "no-such-run"])


def test_cli_prints_json(synthetic_store, capsys):
    assert designkit_main(["recommend", "--r-star", "0.5", "--theta", "35", "--phi", "30", "--json",
                           "--root", str(synthetic_store)]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("s_min", "s_max", "s_over_r_min", "s_over_r_max", "mechanism", "probability", "E_m", "E_K",
                "E_m_interval", "E_K_interval", "source", "release", "warnings"):
        assert key in out
    assert designkit_main(["recommend", "--r-star", "-1", "--theta", "35", "--phi", "30",
                           "--root", str(synthetic_store)]) == 2
    assert "r_star" in capsys.readouterr().err
