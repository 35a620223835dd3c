"""designkit: estimators, sampled region, model selection, recommend_slit inside the sampled region.

The tests use stores of synthetic runs whose mechanism follows a known rule in S/r (tests/designkit/conftest.py),
so the expected bands are known, and the shipped release, of which they assert only what its rules imply. The
band rules on hand-made arrays are in test_band.py, the calibration in test_calibration.py, fresh runs outside
the region in test_fresh_runs.py, the checks of every input in test_inputs.py.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from sklearn.utils.estimator_checks import estimator_checks_generator

import database
import dem
import designkit
from designkit.data import training_table
from designkit.models import MECHANISMS, EfficiencyRegressor, MechanismClassifier
from designkit.region import SampledRegion
from designkit.selection import (apply_temperature, calibration_table, choose_families, compare_families,
                                 out_of_fold_probabilities)
from tests.designkit.conftest import THETAS, synthetic_result

# ---------------------------------------------------------------------------------------------------
# estimators
# ---------------------------------------------------------------------------------------------------

def _check_id(estimator, check) -> str:
    keywords = getattr(check, "keywords", {})
    args = f"({','.join(f'{k}={v}' for k, v in keywords.items())})" if keywords else ""
    return f"{estimator!r}-{getattr(check, 'func', check).__name__}{args}"


def sklearn_checks(estimators, *, costly=(), marks=()):
    """scikit-learn's estimator checks of ``estimators`` as pytest parameters (estimator, check); a check whose
    (estimator repr, check name) is in ``costly``, and every check when ``marks`` are given, carries the marks
    ``sklearn`` and ``slow`` (``python -m pytest -m sklearn`` runs them)."""
    params = []
    for est in estimators:
        for estimator, check in estimator_checks_generator(est, mark="xfail"):
            name = getattr(check, "func", check).__name__
            heavy = marks or (repr(est), name) in costly
            params.append(pytest.param(estimator, check, id=_check_id(est, check),
                                       marks=[pytest.mark.sklearn, pytest.mark.slow] if heavy else []))
    return params


# Every model family, the default ones (Gaussian processes) included, in the default suite: the forests with 10
# trees and the Gaussian-process regressor without optimiser restarts, settings that set only their cost, since
# scikit-learn's checks test the estimators' interface. Left to the `sklearn` marker (python -m pytest -n 2 -m
# sklearn): the Gaussian-process classifier's check_classifiers_train (three fits on 300 points, a minute on two
# busy cores) and the checks at the shipped settings (200 trees, two restarts).
@pytest.mark.parametrize("estimator, check", sklearn_checks(
    [MechanismClassifier(), MechanismClassifier("logistic"), MechanismClassifier("random_forest", n_estimators=10),
     EfficiencyRegressor(n_restarts=0), EfficiencyRegressor("bayesian_polynomial"),
     EfficiencyRegressor("random_forest", n_estimators=10)],
    costly={("MechanismClassifier()", "check_classifiers_train")}))
def test_estimators_follow_scikit_learn(estimator, check):
    check(estimator)


@pytest.mark.parametrize("estimator, check", sklearn_checks(
    [MechanismClassifier("random_forest"), EfficiencyRegressor(), EfficiencyRegressor("random_forest")],
    marks=True))
def test_estimators_at_their_shipped_settings_follow_scikit_learn(estimator, check):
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
    # the factor only widens, so the widened interval covers at least what the regressor's own one does, and
    # (a check of the fit, in sample) the fitted temperature's log loss is at most that of the raw probabilities
    for target in ("E_m", "E_K"):
        rows = scores[scores["target"] == target]
        assert np.all(rows["coverage_90_calibrated"] >= rows["coverage_90"]), target
    for family in mech.index:
        proba = out_of_fold_probabilities(table, family)
        labels = table["mechanism"].to_numpy()
        assert log_loss_of(labels, apply_temperature(proba, mech.loc[family, "temperature"])) <= (
            log_loss_of(labels, proba) + 1e-9)
    assert choose_families(scores)["mechanism"]["family"] in set(mech.index)


def log_loss_of(labels, proba):
    p_true = proba[np.arange(len(labels)), [MECHANISMS.index(label) for label in labels]]
    return float(-np.log(np.maximum(p_true, 1e-15)).mean())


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
    # the synthetic truth: R below S/r 3.9, then P with E_m = 1 - 0.08 S/r (0.69 at 3.9, under the held 0.9)
    rec = designkit.recommend_slit(0.5, 35.0, 30.0, objective="full_retention", probability=0.5,
                                   root=synthetic_store)
    assert rec.source == "surrogate" and rec.release == "v0" and rec.mechanism == "R"
    assert rec.origin == "user" and rec.band_rule == "as_asked" and rec.meets_objective
    assert rec.s_over_r_min == pytest.approx(2.0)
    assert 3.0 <= rec.s_over_r_max <= 4.5
    assert rec.s_min == pytest.approx(0.5 * rec.s_over_r_min) and rec.s_max == pytest.approx(0.5 * rec.s_over_r_max)
    assert rec.E_m_interval[0] <= rec.E_m <= rec.E_m_interval[1]
    assert any("development release" in w for w in rec.warnings)
    lo, hi = rec.s_over_r_max_interval
    assert lo <= hi and 2.0 <= lo and hi <= 5.0 and 0.0 <= rec.band_met_fraction <= 1.0


def test_progressive_band_sits_on_the_progressive_range(synthetic_store):
    # the truth: P from S/r 3.9 to 5.9, where E_m = 1 - 0.08 S/r is 0.69 to 0.53, inside the default range
    rec = designkit.recommend_slit(0.3, 35.0, 30.0, root=synthetic_store)
    assert rec.mechanism == "P" and rec.meets_objective and rec.band_rule == "as_asked"
    assert 3.5 <= rec.s_over_r_min <= 4.5 and 5.0 <= rec.s_over_r_max <= 6.5
    assert 0.0 <= rec.E_m_interval[0] <= rec.E_m <= rec.E_m_interval[1] <= 1.0
    json.dumps(rec.to_dict())                                # serialisable as promised
    # a retained range the truth never reaches there: no opening meets it, the P range is the alternative
    none = designkit.recommend_slit(0.3, 35.0, 30.0, retained=(0.8, 0.95), root=synthetic_store)
    assert not none.meets_objective and none.band_rule == "p_most_probable_outside_range"
    assert "below 0.8" in none.why


def test_energy_breaking_band_ends_where_e_k_falls_under_its_level(synthetic_store):
    # the truth: E_K = 0.6 - 0.03 S/r, 0.45 at S/r = 5
    rec = designkit.recommend_slit(0.5, 35.0, 30.0, objective="energy_breaking", E_K_level=0.45,
                                   root=synthetic_store)
    assert rec.meets_objective and rec.s_over_r_min == 2.0 and 4.0 <= rec.s_over_r_max <= 6.0


def test_a_lower_level_never_narrows_the_full_retention_band(synthetic_store):
    bands = [designkit.recommend_slit(0.5, 35.0, 30.0, objective="full_retention", probability=t, holding=0.5,
                                      root=synthetic_store, band_uncertainty=False)
             for t in (0.95, 0.8, 0.5, 0.2)]
    assert all(b.s_over_r_min == 2.0 for b in bands)
    assert [b.s_over_r_max for b in bands] == sorted(b.s_over_r_max for b in bands)


def test_bands_move_smoothly_with_the_slope_when_the_truth_does_not_depend_on_it(synthetic_store):
    # the synthetic truth ignores the slope: between sampled slopes the band edges stay within a step or two
    edges = [designkit.recommend_slit(0.3, 30.0 * top, 30.0, root=synthetic_store, band_uncertainty=False)
             for top in np.linspace(0.5, 1.3, 17)]
    highs = np.array([r.s_over_r_max for r in edges])
    assert np.all(np.abs(np.diff(highs)) <= 0.5 + 1e-9)


@pytest.mark.parametrize("objective", ["progressive", "full_retention", "energy_breaking"])
@pytest.mark.parametrize("theta", [10.0, 20.0, 25.0, 30.0, 35.0, 40.0])
def test_shipped_answers_meet_the_definition_of_their_rule(theta, objective):
    """The README's example (theta = 20 deg) and its neighbours on the shipped release: a band that meets the
    objective holds only openings that meet its rule (written out again here) and cannot grow; one that does
    not is refused for a reason, and then no opening meets the rule."""
    from database.release import newest_release

    from designkit.recommend import OBJECTIVE_DEFAULTS

    rec = designkit.recommend_slit(0.5, theta, 30.0, objective=objective, on_outside="raise",
                                   band_uncertainty=False)
    assert rec.origin == "shipped" and rec.release == newest_release(database.DEFAULT_ROOT)["name"]
    assert rec.parameters == OBJECTIVE_DEFAULTS[objective]
    surrogate = designkit.load_surrogate()
    sampled = surrogate.region.s_over_r_values(theta / 30.0, 30.0)
    grid = np.round(np.arange(sampled.min(), sampled.max() + 0.05, 0.1), 10)
    pred = surrogate.predict(theta / 30.0, 30.0, grid)
    proba, E_m, E_K = pred["proba"], pred["E_m"], pred["E_K"]
    assert np.all((0 <= E_m) & (E_m <= 1) & (0 <= E_K) & (E_K <= 1))
    i, j = int(np.argmin(abs(grid - rec.s_over_r_min))), int(np.argmin(abs(grid - rec.s_over_r_max)))
    R, P, B = proba[:, 0], proba[:, 1], proba[:, 2]
    meets = {"full_retention": R + (P + B) * (E_m >= 0.9) >= 0.9,
             "progressive": (P >= np.max(np.delete(proba, 1, axis=1), axis=1)) & (E_m >= 0.3) & (E_m <= 0.9),
             "energy_breaking": E_K >= 0.5}[objective]
    assert rec.meets_objective == bool(meets.any()) and (rec.why == "") == rec.meets_objective
    if not rec.meets_objective:
        assert rec.band_rule != "as_asked"
        return
    if objective == "full_retention":
        assert i == 0 and meets[j] and not meets[j + 1:].any()
    else:
        assert meets[i: j + 1].all() and (i == 0 or not meets[i - 1]) and (j == len(grid) - 1 or not meets[j + 1])


def test_gentle_slope_warns(synthetic_store):
    rec = designkit.recommend_slit(0.5, 10.0, 30.0, root=synthetic_store)
    assert any("theta is well below phi" in w for w in rec.warnings)


def test_outside_region_raises_with_the_coordinate(synthetic_store):
    with pytest.raises(designkit.OutsideSampledRegion, match="phi = 33") as info:
        designkit.recommend_slit(0.5, 33.0, 33.0, on_outside="raise", root=synthetic_store)
    assert info.value.reasons
    with pytest.raises(designkit.OutsideSampledRegion, match="theta/phi"):
        designkit.recommend_slit(0.5, 60.0, 30.0, on_outside="raise", root=synthetic_store)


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


def test_the_answer_names_the_friction_its_release_takes_for_phi(synthetic_store):
    from dem.constitutive import friction_from_repose_angle
    from dem.scenes.slit_dam import MATERIAL_MAP_OF_PHYSICS
    from designkit.report import answer_text
    from designkit.stores import locate

    rec = designkit.recommend_slit(0.5, 30.0, 30.0, root=synthetic_store)
    version = int(locate(None, synthetic_store).manifest["physics_version"])
    name = MATERIAL_MAP_OF_PHYSICS[version]
    mu_s, mu_r = friction_from_repose_angle(30.0, name)
    assert rec.material == {"mu_s": mu_s, "mu_r": mu_r, "map": name, "physics_version": version}
    line = next(line for line in answer_text(rec) if line.strip().startswith("material:"))
    assert f"mu_s = {mu_s:.3f}" in line and f"{name} map, physics {version}" in line
    assert rec.to_dict()["material"]["mu_r"] == mu_r


def test_the_figure_caption_keeps_the_answer_whole_and_its_lines_short(synthetic_store):
    import dataclasses

    from designkit.report import answer_text, figure_caption

    rec = designkit.recommend_slit(0.5, 30.0, 30.0, root=synthetic_store)
    why = ("no sampled opening has P the most probable mechanism with E_m in [0.3, 0.9]; P is the most probable "
           "mechanism at S/r = 2 to 3.3, but E_m there is 0.98, above 0.9: the barrier retains almost everything "
           "rather than filtering")
    missed = dataclasses.replace(rec, meets_objective=False, why=why, band_rule="some_rule")
    caption = figure_caption(missed, width=95).split("\n")
    assert max(len(line) for line in caption) <= 95
    # every word of the text answer is in the caption, in order, and the explanation is wrapped once: each of
    # its continuation lines is indented under "why:" and none is cut again into a short piece
    assert " ".join(caption).split() == " ".join(answer_text(missed, width=95)).split()
    text = answer_text(missed, width=95)

    def why_block(lines):
        first = next(k for k, line in enumerate(lines) if line.startswith("  why: "))
        last = next((k for k in range(first + 1, len(lines)) if not lines[k].startswith("       ")), len(lines))
        return lines[first:last]

    assert why_block(caption) == why_block(text) and len(why_block(text)) >= 2
