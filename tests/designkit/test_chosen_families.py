"""The surrogate answers with the families the selection rule picks: one regressor family per target, and
mechanism probabilities temperature-scaled by a temperature fitted to the release (designkit.surrogate,
designkit.selection.families_of_choice)."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

import designkit.surrogate as surrogate_module
from designkit.common import apply_temperature
from designkit.data import training_table
from designkit.fitted import SurrogateFits
from designkit.selection import choose_families, compare_families, families_in_use, families_of_choice
from designkit.surrogate import (N_BOOTSTRAP, CalibrationCacheWarning, Surrogate, calibration_key,
                                 classifier_temperature, load_surrogate, read_temperature, regressor_families,
                                 resolve_families, temperature_key, write_temperature)
from tests.designkit.test_selection_calibration import scores_table

S = [2.0, 4.0, 6.0, 9.0, 12.0]


def test_regressor_families_take_one_name_or_one_per_target_and_name_what_is_wrong():
    assert regressor_families("random_forest") == {"E_m": "random_forest", "E_K": "random_forest"}
    assert regressor_families({"E_K": "gaussian_process", "E_m": "bayesian_polynomial"}) == {
        "E_m": "bayesian_polynomial", "E_K": "gaussian_process"}
    with pytest.raises(ValueError, match="regressor_family of E_K must be one of"):
        regressor_families({"E_m": "gaussian_process", "E_K": "spline"})
    with pytest.raises(ValueError, match="regressor_family must be a family name or a mapping of E_m and E_K"):
        regressor_families({"E_m": "gaussian_process"})
    with pytest.raises(ValueError, match="regressor_family must be"):
        regressor_families(None)


def test_each_regressor_is_of_its_own_family_and_calibrated_as_such(synthetic_store, monkeypatch):
    asked = []

    def factor(table, target, family, link):
        asked.append((target, family))
        return {"E_m": 1.5, "E_K": 2.0}[target]

    monkeypatch.setattr(surrogate_module, "calibration_factor", factor)
    table = training_table(root=synthetic_store)
    surrogate = Surrogate(table, "v0", regressor_family={"E_m": "bayesian_polynomial", "E_K": "gaussian_process"})
    assert (surrogate.E_m_model.family, surrogate.E_K_model.family) == ("bayesian_polynomial", "gaussian_process")
    assert sorted(asked) == [("E_K", "gaussian_process"), ("E_m", "bayesian_polynomial")]
    assert surrogate.regressor_families == {"E_m": "bayesian_polynomial", "E_K": "gaussian_process"}
    pred = surrogate.predict(28.0 / 30.0, 30.0, S)
    assert np.all((pred["E_m_low"] <= pred["E_m"]) & (pred["E_m"] <= pred["E_m_high"]))
    # the bootstrap refits keep each target's family
    refit = surrogate.bootstrap()[0]
    assert (refit["E_m"].family, refit["E_K"].family) == ("bayesian_polynomial", "gaussian_process")
    with pytest.raises(ValueError, match="the fits given are of the families"):
        Surrogate(table, "v0", fits=SurrogateFits(surrogate.classifier, surrogate.E_m_model, surrogate.E_K_model))


def test_the_caches_name_one_family_for_both_as_its_mapping_and_tell_mappings_apart(synthetic_store):
    table = training_table(root=synthetic_store)
    same = {"E_m": "gaussian_process", "E_K": "gaussian_process"}
    assert calibration_key(table, "gaussian_process") == calibration_key(table, same)
    other = calibration_key(table, {"E_m": "gaussian_process", "E_K": "random_forest"})
    assert other != calibration_key(table, {"E_m": "random_forest", "E_K": "gaussian_process"})
    assert other not in (calibration_key(table, "gaussian_process"), calibration_key(table, "random_forest"))
    assert temperature_key(table, "gaussian_process") != temperature_key(table, "logistic")


def _pair(table, temperature):
    """A surrogate as it is and one of the same fits and refits scaled by ``temperature``."""
    plain = Surrogate(table, "v0")
    fits = SurrogateFits(plain.classifier, plain.E_m_model, plain.E_K_model, plain.bootstrap())
    scaled = Surrogate(table, "v0", fits=fits, interval_scale=plain.interval_scale, temperature_scaled=True,
                       temperature=temperature)
    return plain, scaled


@pytest.mark.parametrize("temperature", [0.5, 3.0])
def test_probabilities_are_scaled_by_the_temperature_everywhere_they_are_answered(synthetic_store, temperature):
    plain, scaled = _pair(training_table(root=synthetic_store), temperature)
    a, b = plain.predict(28.0 / 30.0, 30.0, S), scaled.predict(28.0 / 30.0, 30.0, S)
    np.testing.assert_allclose(b["proba"], apply_temperature(a["proba"], temperature), rtol=0, atol=1e-15)
    # by hand: p^(1/T) over the row's sum
    root = a["proba"] ** (1.0 / temperature)
    np.testing.assert_allclose(b["proba"], root / root.sum(axis=1, keepdims=True), rtol=1e-12, atol=1e-15)
    assert not np.allclose(a["proba"], b["proba"])
    for target in ("E_m", "E_K", "E_m_low", "E_K_high"):
        np.testing.assert_array_equal(a[target], b[target])          # the regressors are not touched
    refits = plain.bootstrap_predict(28.0 / 30.0, 30.0, S), scaled.bootstrap_predict(28.0 / 30.0, 30.0, S)
    assert len(refits[0]) == len(refits[1]) == N_BOOTSTRAP
    for pa, pb in zip(*refits):
        np.testing.assert_allclose(pb["proba"], apply_temperature(pa["proba"], temperature), rtol=0, atol=1e-15)
        np.testing.assert_array_equal(pa["E_m"], pb["E_m"])


def test_a_scaled_surrogate_fits_its_temperature_out_of_fold_to_its_release(synthetic_store, monkeypatch):
    table = training_table(root=synthetic_store)
    # the temperature the selection table reports and the rule chooses by, down to two slopes
    slopes = sorted(table["theta_over_phi"].round(6).unique())
    for part in (table, table[table["theta_over_phi"].round(6).isin(slopes[:2])]):
        scores = compare_families(part).set_index(["target", "family"])
        assert classifier_temperature(part, "logistic") == scores.loc[("mechanism", "logistic"), "temperature"]
    # one slope leaves no slope out: the probabilities stay as they are
    assert classifier_temperature(table[table["theta_over_phi"].round(6) == slopes[0]], "logistic") == 1.0
    asked = []
    monkeypatch.setattr(surrogate_module, "classifier_temperature",
                        lambda table, family: asked.append(family) or 2.5)
    assert Surrogate(table, "v0", classifier_family="logistic", temperature_scaled=True).temperature == 2.5
    assert asked == ["logistic"]
    assert Surrogate(table, "v0").temperature is None and asked == ["logistic"]   # not scaled: not fitted


def test_bad_temperature_arguments_are_refused_by_name(synthetic_store):
    table = training_table(root=synthetic_store)
    with pytest.raises(ValueError, match="a temperature is given but temperature_scaled is False"):
        Surrogate(table, "v0", temperature=2.0)
    with pytest.raises(ValueError, match="temperature_scaled must be True or False"):
        Surrogate(table, "v0", temperature_scaled="yes")
    for bad in (0.0, -1.0, float("nan"), True):
        with pytest.raises(ValueError, match="temperature must be a finite number > 0"):
            Surrogate(table, "v0", temperature_scaled=True, temperature=bad)
    with pytest.raises(TypeError, match="unexpected keyword argument 'temperature'"):
        Surrogate.from_release(root=synthetic_store, temperature=2.0)


def test_the_temperature_is_cached_checked_and_refitted_when_its_entry_is_damaged(synthetic_store, tmp_path,
                                                                                 monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    calls = []
    fit = surrogate_module.classifier_temperature
    monkeypatch.setattr(surrogate_module, "classifier_temperature",
                        lambda table, family: calls.append(family) or fit(table, family))
    first = Surrogate.from_release(root=synthetic_store, temperature_scaled=True)
    (entry_path,) = (tmp_path / "xdg" / "slitdam" / "designkit").glob("temperature-*.json")
    assert json.loads(entry_path.read_text())["temperature"] == first.temperature and len(calls) == 1
    with warnings.catch_warnings():
        warnings.simplefilter("error", CalibrationCacheWarning)
        again = Surrogate.from_release(root=synthetic_store, temperature_scaled=True)
    assert again.temperature == first.temperature and len(calls) == 1          # read, not fitted again
    entry = json.loads(entry_path.read_text())
    entry_path.write_text(json.dumps({**entry, "temperature": 7.0}))            # edited, checksum not resealed
    with pytest.warns(CalibrationCacheWarning, match="checksum does not match"):
        mended = Surrogate.from_release(root=synthetic_store, temperature_scaled=True)
    assert mended.temperature == first.temperature and len(calls) == 2
    assert json.loads(entry_path.read_text())["temperature"] == first.temperature


def test_the_rule_s_choice_becomes_the_surrogate_s_families(synthetic_store, monkeypatch):
    # the rule picks the GP classifier temperature-scaled, the polynomial for E_m and E_K (as in
    # test_choose_families_takes_the_least_log_loss_among_the_calibrated)
    scores = scores_table(ece=(0.09, 0.04, 0.12), ece_t=(0.03, 0.06, 0.07), log_loss=(1.0, 0.95, 0.80),
                          log_loss_t=(0.90, 0.93, 0.85), rmse=(0.10, 0.08, 0.05), coverage=(0.90, 0.87, 0.70))
    choice = choose_families(scores)
    assert families_of_choice(choice) == {"classifier_family": "gaussian_process", "temperature_scaled": True,
                                          "regressor_family": "bayesian_polynomial"}
    # E_K apart: the forest's coverage now qualifies it, and its RMSE is the least
    scores.loc[(scores["target"] == "E_K") & (scores["family"] == "random_forest"), "coverage_90_calibrated"] = 0.9
    kwargs = families_of_choice(choose_families(scores))
    assert kwargs["regressor_family"] == {"E_m": "bayesian_polynomial", "E_K": "random_forest"}
    surrogate = load_surrogate(root=synthetic_store, **kwargs)
    assert (surrogate.E_m_model.family, surrogate.E_K_model.family) == ("bayesian_polynomial", "random_forest")
    assert surrogate.temperature is not None
    assert load_surrogate(root=synthetic_store, **kwargs) is surrogate          # kept in memory by its families
    with pytest.raises(ValueError, match="the choice has no family for E_K"):
        families_of_choice({k: v for k, v in choice.items() if k != "E_K"})
    monkeypatch.setattr(surrogate_module, "DEFAULT_TEMPERATURE_SCALED", True)
    monkeypatch.setattr(surrogate_module, "DEFAULT_REGRESSOR", {"E_m": "bayesian_polynomial", "E_K": "random_forest"})
    assert families_in_use() == ("in use by designkit: gaussian_process for the mechanism (probabilities "
                                 "temperature-scaled), bayesian_polynomial for E_m, random_forest for E_K "
                                 "(designkit.surrogate)")


def test_the_defaults_are_read_when_a_surrogate_is_made_and_name_the_same_surrogate_as_their_names(
        synthetic_store, tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))          # no temperature cached by other tests
    monkeypatch.setattr(surrogate_module, "_CACHE", {})
    table = training_table(root=synthetic_store)
    monkeypatch.setattr(surrogate_module, "classifier_temperature", lambda table, family: 1.7)
    monkeypatch.setattr(surrogate_module, "DEFAULT_TEMPERATURE_SCALED", True)
    assert Surrogate(table, "v0").temperature == 1.7 == load_surrogate(root=synthetic_store).temperature
    monkeypatch.setattr(surrogate_module, "DEFAULT_TEMPERATURE_SCALED", False)
    plain = load_surrogate(root=synthetic_store)
    assert plain.temperature is None                                          # not served the scaled one
    same = {"E_m": "gaussian_process", "E_K": "gaussian_process"}
    assert load_surrogate(root=synthetic_store, regressor_family="gaussian_process") is plain
    assert load_surrogate(root=synthetic_store, regressor_family=same, classifier_family="gaussian_process") is plain
    assert resolve_families() == ("gaussian_process", same, False)


def test_a_default_per_target_family_reaches_the_interval_factors(synthetic_store, monkeypatch):
    asked = []
    monkeypatch.setattr("designkit.selection.out_of_fold_regression",
                        lambda table, target, family, link: asked.append((target, family)) or (
                            np.zeros(len(table)), np.ones(len(table))))
    monkeypatch.setattr(surrogate_module, "DEFAULT_REGRESSOR", {"E_m": "random_forest", "E_K": "gaussian_process"})
    table = training_table(root=synthetic_store)
    for target in ("E_m", "E_K"):
        surrogate_module.calibration_factor(table, target, link="logit")
    assert asked == [("E_m", "random_forest"), ("E_K", "gaussian_process")]


@pytest.mark.parametrize("arguments, named", [
    ({"regressor_family": ["gaussian_process"]}, "regressor_family must be a family name or a mapping"),
    ({"regressor_family": {"E_m": "gaussian_process", 1: "gaussian_process"}}, "regressor_family must be"),
    ({"classifier_family": "svm"}, "classifier_family must be one of"),
    ({"temperature_scaled": 1}, "temperature_scaled must be True or False"),
])
def test_load_surrogate_names_the_argument_it_refuses(synthetic_store, arguments, named):
    with pytest.raises(ValueError, match=named):
        load_surrogate(root=synthetic_store, **arguments)


def test_a_damaged_temperature_entry_says_the_temperature_is_recomputed(synthetic_store, tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    key = temperature_key(training_table(root=synthetic_store), "gaussian_process")
    write_temperature(key, 2.0)
    assert read_temperature(key) == 2.0
    path = tmp_path / "xdg" / "slitdam" / "designkit" / f"temperature-{key}.json"
    path.write_text("{")
    with pytest.warns(CalibrationCacheWarning, match="recomputing the temperature and rewriting the file"):
        assert read_temperature(key) is None
    with pytest.raises(ValueError, match="temperature must be a finite number > 0"):
        write_temperature(key, float("inf"))


def test_the_answer_says_which_models_answered(synthetic_store, tmp_path, monkeypatch):
    import designkit
    from designkit.report import answer_text

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    monkeypatch.setattr(surrogate_module, "_CACHE", {})
    plain = designkit.recommend_slit(0.4, 28.0, 30.0, root=synthetic_store, on_outside="raise")
    assert plain.models == {"classifier": "gaussian_process", "temperature": None, "E_m": "gaussian_process",
                            "E_K": "gaussian_process"}
    assert ("  models: gaussian_process for the mechanism (probabilities as the classifier gives them), "
            "gaussian_process for E_m and E_K") in answer_text(plain)
    monkeypatch.setattr(surrogate_module, "classifier_temperature", lambda table, family: 0.5)
    monkeypatch.setattr(surrogate_module, "DEFAULT_TEMPERATURE_SCALED", True)
    monkeypatch.setattr(surrogate_module, "DEFAULT_REGRESSOR", {"E_m": "gaussian_process", "E_K": "random_forest"})
    scaled = designkit.recommend_slit(0.4, 28.0, 30.0, root=synthetic_store, on_outside="raise")
    assert scaled.to_dict()["models"] == {"classifier": "gaussian_process", "temperature": 0.5,
                                          "E_m": "gaussian_process", "E_K": "random_forest"}
    assert ("  models: gaussian_process for the mechanism (probabilities temperature-scaled, T = 0.50), "
            "gaussian_process for E_m, random_forest for E_K") in answer_text(scaled)
    # T = 0.5 squares the probabilities before normalising: the band's most probable letter is more probable
    assert scaled.probability > plain.probability
