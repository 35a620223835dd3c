"""The cache of the fitted models on disk (designkit.model_cache).

A surrogate read back from the cache must answer as the refit does, to the last bit (equalities here are exact,
``np.testing.assert_array_equal``); an entry is used only for the inputs it was fitted from, and a damaged one is
refused, refitted and rewritten; an answer from the cache imports no scikit-learn. That the fitted form predicts
as the scikit-learn estimators is tested in test_fitted.py.
"""

from __future__ import annotations

import json
import logging
import os
import re
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

import designkit
import designkit.model_cache as model_cache
import designkit.surrogate as surrogate_module
from designkit.__main__ import main as designkit_main
from designkit.data import design_matrix, training_table
from designkit.common import CLASSIFIER_FAMILIES, REGRESSOR_FAMILIES
from designkit.fitted import (FITTED_CLASSIFIER_FAMILIES, FITTED_REGRESSOR_FAMILIES, FittedClassifier, FittedRegressor,
                              SurrogateFits)
from designkit.model_cache import ModelCacheWarning, model_cache_key, read_fits, write_fits
from designkit.points import DesignPoints
from designkit.surrogate import BOOTSTRAP_SEED, EFFICIENCY_LINK, N_BOOTSTRAP, Surrogate, temperature_key
from tests.designkit.conftest import make_store

REPOSITORY = Path(__file__).resolve().parents[2]


def points_of(table) -> int:
    """The number of distinct design points of a training table."""
    return len(DesignPoints(design_matrix(table)))


def key_of(table, classifier="gaussian_process", regressor="gaussian_process", link=EFFICIENCY_LINK,
           n_bootstrap=N_BOOTSTRAP, seed=BOOTSTRAP_SEED) -> str:
    return model_cache_key(table, classifier, regressor, link=link, n_bootstrap=n_bootstrap, bootstrap_seed=seed)


@pytest.fixture
def models_dir(tmp_path, monkeypatch):
    """A model cache of this test's own (the calibration cache stays the worker's, computed once per content)."""
    folder = tmp_path / "models"
    monkeypatch.setattr(model_cache, "model_cache_dir", lambda: folder)
    monkeypatch.setattr(surrogate_module, "_CACHE", {})
    return folder


@pytest.fixture
def fits_counted(monkeypatch):
    """The number of times a surrogate fits its models (the classifier and regressors; the bootstrap refits)."""
    calls = {"models": 0, "bootstrap": 0}
    fit, fit_bootstrap = surrogate_module._fit, Surrogate._fit_bootstrap

    def counted_fit(*args, **kwargs):
        calls["models"] += 1
        return fit(*args, **kwargs)

    def counted_bootstrap(self, *args, **kwargs):
        calls["bootstrap"] += 1
        return fit_bootstrap(self, *args, **kwargs)

    monkeypatch.setattr(surrogate_module, "_fit", counted_fit)
    monkeypatch.setattr(Surrogate, "_fit_bootstrap", counted_bootstrap)
    return calls


def assert_same_predictions(a: Surrogate, b: Surrogate) -> None:
    for theta_over_phi in (10 / 30, 0.5, 20 / 30, 0.8, 35 / 30):
        grid = np.arange(2.0, 12.01, 0.1)
        pa, pb = a.predict(theta_over_phi, 30.0, grid), b.predict(theta_over_phi, 30.0, grid)
        assert pa.keys() == pb.keys()
        for name in pa:
            np.testing.assert_array_equal(pa[name], pb[name], err_msg=name)
        refits_a, refits_b = a.bootstrap_predict(theta_over_phi, 30.0, grid), b.bootstrap_predict(theta_over_phi, 30.0,
                                                                                                  grid)
        assert len(refits_a) == len(refits_b) == N_BOOTSTRAP
        for ra, rb in zip(refits_a, refits_b):
            for name in ("proba", "E_m", "E_K"):
                np.testing.assert_array_equal(ra[name], rb[name], err_msg=name)


# -- the cache ---------------------------------------------------------------------------------------------------


def test_a_cached_load_answers_as_the_refit_to_the_last_bit(synthetic_store, models_dir, fits_counted):
    refit = Surrogate.from_release(root=synthetic_store)
    assert fits_counted == {"models": 1, "bootstrap": 1}                  # the entry holds the refits too
    (entry,) = models_dir.glob("*.npz")
    assert entry.name == f"{key_of(refit.table)}.npz"
    with warnings.catch_warnings():
        warnings.simplefilter("error", ModelCacheWarning)
        cached = Surrogate.from_release(root=synthetic_store)
    assert fits_counted == {"models": 1, "bootstrap": 1}                  # nothing fitted again
    assert isinstance(cached.classifier, FittedClassifier) and isinstance(cached.E_m_model, FittedRegressor)
    assert cached.interval_scale == refit.interval_scale
    assert_same_predictions(refit, cached)
    # the answers, through load_surrogate's in-memory cache: one surrogate refitted, one read back
    answers = []
    for _ in range(2):
        surrogate_module._CACHE.clear()
        for objective in ("progressive", "full_retention", "energy_breaking"):
            answers.append(designkit.recommend_slit(0.4, 28.0, 30.0, objective=objective, root=synthetic_store,
                                                    on_outside="raise").to_dict())
        models_dir.joinpath(entry.name).unlink()                        # the second round refits
    assert answers[:3] == answers[3:]
    assert fits_counted == {"models": 2, "bootstrap": 2}


def test_an_entry_serves_the_same_runs_in_another_store(tmp_path, models_dir, fits_counted):
    first = Surrogate.from_release(root=make_store(tmp_path / "a"))
    twin = Surrogate.from_release(root=make_store(tmp_path / "twin"))
    assert fits_counted["models"] == 1 and len(list(models_dir.glob("*.npz"))) == 1
    assert_same_predictions(first, twin)


def test_other_runs_are_another_entry(tmp_path, models_dir, fits_counted):
    # a release of other runs (fewer here; other outcomes below) is another training table, so another key
    Surrogate.from_release(root=make_store(tmp_path / "a"))
    Surrogate.from_release(root=make_store(tmp_path / "fewer", replicates=False))
    Surrogate.from_release(root=make_store(tmp_path / "other", E_m_of=lambda theta, s: 0.9 - 0.05 * s))
    assert fits_counted["models"] == 3 and len(list(models_dir.glob("*.npz"))) == 3


def test_the_key_names_every_input_of_the_fits(synthetic_store, monkeypatch):
    table = training_table(root=synthetic_store)
    key = key_of(table)
    assert key_of(table.copy()) == key
    other_outcome = table.assign(E_K=table["E_K"].to_numpy() + 1e-12)
    other_mechanism = table.assign(mechanism=table["mechanism"].where(table.index != 3, "I"))
    others = [key_of(other_outcome), key_of(other_mechanism), key_of(table.iloc[1:]),
              key_of(table, classifier="logistic"), key_of(table, regressor="random_forest"),
              key_of(table, link="identity"), key_of(table, n_bootstrap=10), key_of(table, seed=1)]
    versions = model_cache.library_versions()
    for name, value in (("MODEL_FORMAT", model_cache.MODEL_FORMAT + 1),
                        ("library_versions", lambda: {**versions, "sklearn": "0.1"}),
                        ("_blas", lambda: ["openblas 0.0 Prescott"])):
        with monkeypatch.context() as patched:
            patched.setattr(model_cache, name, value)
            others.append(key_of(table))
    assert len(set(others) | {key}) == len(others) + 1


def test_a_new_model_version_refits(synthetic_store, models_dir, fits_counted, monkeypatch):
    Surrogate.from_release(root=synthetic_store)
    monkeypatch.setattr(model_cache, "MODEL_FORMAT", model_cache.MODEL_FORMAT + 1)
    Surrogate.from_release(root=synthetic_store)
    assert fits_counted["models"] == 2 and len(list(models_dir.glob("*.npz"))) == 2
    # an entry of the old version under the new key is refused, not read
    (old,) = [p for p in models_dir.glob("*.npz") if json.loads(_entry(p)[0])["format"] != model_cache.MODEL_FORMAT]
    table = training_table(root=synthetic_store)
    new_key = key_of(table)
    old.replace(models_dir / f"{new_key}.npz")
    with pytest.warns(ModelCacheWarning, match="its format is"):
        assert read_fits(new_key, len(table), N_BOOTSTRAP, n_points=points_of(table)) is None


# the other families of designkit.models, in mixes that designkit.selection.choose_families may pick
OTHER_MIXES = [
    {"classifier_family": "logistic"},
    {"regressor_family": "bayesian_polynomial"},
    {"regressor_family": {"E_m": "gaussian_process", "E_K": "bayesian_polynomial"}},
    {"classifier_family": "logistic", "regressor_family": {"E_m": "bayesian_polynomial", "E_K": "gaussian_process"},
     "temperature_scaled": True},
    {"classifier_family": "random_forest", "regressor_family": {"E_m": "gaussian_process", "E_K": "random_forest"}},
]


@pytest.mark.parametrize("families", OTHER_MIXES, ids=lambda f: "-".join(map(str, f.values())))
def test_a_cached_load_of_the_other_families_answers_as_the_refit_to_the_last_bit(synthetic_store, models_dir,
                                                                                 fits_counted, families):
    refit = Surrogate.from_release(root=synthetic_store, **families)
    (entry,) = models_dir.glob("*.npz")
    regressor = families.get("regressor_family", "gaussian_process")
    assert entry.name == f"{key_of(refit.table, refit.classifier_family, regressor)}.npz"
    with warnings.catch_warnings():
        warnings.simplefilter("error", ModelCacheWarning)
        cached = Surrogate.from_release(root=synthetic_store, **families)
    assert fits_counted == {"models": 1, "bootstrap": 1}                  # nothing fitted again
    assert cached.models == refit.models
    for name in ("classifier", "E_m_model", "E_K_model"):
        assert type(getattr(cached, name)) is type(getattr(refit, name))
    assert {type(refit.classifier).__name__, type(refit.E_m_model).__name__, type(refit.E_K_model).__name__} & {
        "FittedLogistic", "FittedPolynomialRegressor", "FittedForestClassifier", "FittedForestRegressor"}
    assert_same_predictions(refit, cached)


def test_every_family_has_a_fitted_form_the_cache_keeps():
    assert set(FITTED_CLASSIFIER_FAMILIES) == set(CLASSIFIER_FAMILIES)
    assert set(FITTED_REGRESSOR_FAMILIES) == set(REGRESSOR_FAMILIES)


def test_a_model_not_in_its_fitted_form_cannot_be_written(synthetic_store, models_dir):
    from designkit.models import EfficiencyRegressor

    table = training_table(root=synthetic_store)
    surrogate = Surrogate(table, "v0", interval_scale={"E_m": 1.0, "E_K": 1.0})
    estimator = EfficiencyRegressor("random_forest", n_estimators=5).fit(design_matrix(table), table["E_K"].to_numpy())
    with pytest.raises(ValueError, match="fitted form"):
        write_fits("ab" * 32, SurrogateFits(surrogate.classifier, surrogate.E_m_model, estimator, []))


# -- damaged entries ----------------------------------------------------------------------------------------------


def _entry(path: Path) -> tuple[str, dict]:
    """The header text and the blobs of an entry."""
    with np.load(path, allow_pickle=False) as data:
        blobs = {name: data[name] for name in data.files}
    return str(blobs.pop("header")), blobs


def _rewrite(path: Path, edit, reseal: bool = True) -> None:
    """Apply ``edit(header, arrays)`` to the entry's header and unpacked arrays, pack them again and, with
    ``reseal``, recompute the checksum, as an editor who knew the format would."""
    text, blobs = _entry(path)
    header = json.loads(text)
    arrays = {name: a.copy() for name, a in model_cache._unpack(header["index"], blobs).items()}
    header, arrays = edit(header, arrays)
    header["index"], blobs = model_cache._pack(arrays)
    if reseal:
        header["sha256"] = model_cache._checksum(header, blobs)
    with open(path, "wb") as f:
        np.savez(f, header=np.array(json.dumps(header)), **blobs)


def _edited(name, value):
    def edit(header, arrays):
        arrays[name] = value(arrays[name])
        return header, arrays
    return edit


def _without(name):
    def edit(header, arrays):
        del arrays[name]
        return header, arrays
    return edit


def _flip_a_byte(path: Path) -> None:
    text, blobs = _entry(path)
    blob = blobs["blob_f8"].copy()
    blob.view(np.uint8)[1001] ^= 0x10
    with open(path, "wb") as f:
        np.savez(f, header=np.array(text), **{**blobs, "blob_f8": blob})


def _pickled(path: Path) -> None:
    text, blobs = _entry(path)
    with open(path, "wb") as f:
        np.savez(f, header=np.array(text), **blobs, extra=np.array([{"a": 1}], dtype=object))


def _saved(path: Path, *, header=None, blobs=None, npy=None) -> None:
    """Replace the entry by an .npz of ``header`` (text) and ``blobs``, or by the .npy array ``npy``."""
    with open(path, "wb") as f:
        if npy is not None:
            np.save(f, npy)
        else:
            np.savez(f, **({} if header is None else {"header": np.array(header)}), **blobs)


def _big_endian_integers(path: Path) -> None:
    """The blob of the integer arrays stored in the other byte order (big-endian), the checksum resealed."""
    text, blobs = _entry(path)
    header = json.loads(text)
    blobs = {**blobs, "blob_i8": blobs["blob_i8"].astype(">i8")}
    header["sha256"] = model_cache._checksum(header, blobs)
    _saved(path, header=json.dumps(header), blobs=blobs)


def _misplace(path: Path) -> None:
    """The index places an array past the end of its blob, the checksum resealed."""
    text, blobs = _entry(path)
    header = json.loads(text)
    header["index"]["E_m.alpha"][1] = int(blobs["blob_f8"].size)
    header["sha256"] = model_cache._checksum(header, blobs)
    _saved(path, header=json.dumps(header), blobs=blobs)


DAMAGES = {
    "truncated": lambda p: p.write_bytes(p.read_bytes()[: p.stat().st_size // 2]),
    "not an archive": lambda p: p.write_bytes(b"\xff\xfe\x00garbage" * 100),
    "empty": lambda p: p.write_bytes(b""),
    "an .npy array": lambda p: _saved(p, npy=np.zeros(3)),
    "a byte of a weight flipped": _flip_a_byte,
    "an object array to unpickle": _pickled,
    "no header": lambda p: _saved(p, blobs=_entry(p)[1]),
    "header not JSON": lambda p: _saved(p, header="{not json", blobs=_entry(p)[1]),
    "weights edited, checksum kept": lambda p: _rewrite(p, _edited("E_m.alpha", lambda a: a * 2), reseal=False),
    "another key, resealed": lambda p: _rewrite(p, lambda h, a: ({**h, "key": "0" * 64}, a)),
    "another format": lambda p: _rewrite(p, lambda h, a: ({**h, "format": 0}, a)),
    "checksum removed": lambda p: _rewrite(p, lambda h, a: ({k: v for k, v in h.items() if k != "sha256"}, a),
                                           reseal=False),
    "an array missing, resealed": lambda p: _rewrite(p, _without("classifier.binary2.L")),
    "an array of another shape, resealed": lambda p: _rewrite(p, _edited("E_K.L", lambda a: a[:-1, :-1])),
    "an array of another dtype, resealed": lambda p: _rewrite(p, _edited("E_K.alpha", lambda a: a.astype(np.float32))),
    "a NaN weight, resealed": lambda p: _rewrite(p, _edited("bootstrap3.E_m.weights", lambda a: a * np.nan)),
    "a negative length scale, resealed": lambda p: _rewrite(p, _edited("E_m.kernel.length_scale", lambda a: -a)),
    "rows outside the table, resealed": lambda p: _rewrite(p, _edited("bootstrap0.rows", lambda a: a + 1000)),
    "an extra array, resealed": lambda p: _rewrite(p, lambda h, a: (h, {**a, "E_m.extra": np.zeros(2)})),
    "a refit missing from the layout, resealed": lambda p: _rewrite(
        p, lambda h, a: ({**h, "layout": {**h["layout"], "bootstrap": h["layout"]["bootstrap"][:-1]}}, a)),
    "an index outside its blob, resealed": _misplace,
    "integers of the other byte order, resealed": _big_endian_integers,
}


def _written(tmp_path_factory, store, *families):
    """A valid entry of the synthetic release fitted with ``families`` (classifier, regressor; none: the
    defaults): its bytes, its key and the numbers of runs and design points of its table."""
    folder = tmp_path_factory.mktemp("entry")
    chosen = dict(zip(("classifier_family", "regressor_family"), families))
    surrogate = Surrogate(training_table(root=store), "v0", interval_scale={"E_m": 1.0, "E_K": 1.0}, **chosen)
    fits = SurrogateFits(surrogate.classifier, surrogate.E_m_model, surrogate.E_K_model, surrogate.bootstrap())
    key = key_of(surrogate.table, *families)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(model_cache, "model_cache_dir", lambda: folder)
        write_fits(key, fits)
    return (folder / f"{key}.npz").read_bytes(), key, len(surrogate.table), points_of(surrogate.table)


@pytest.fixture(scope="module")
def written_entry(tmp_path_factory, synthetic_store):
    """A valid entry of the synthetic release with the default families, as :func:`_written`."""
    return _written(tmp_path_factory, synthetic_store)


def test_a_written_entry_reads_back(written_entry, models_dir):
    data, key, n, p = written_entry
    models_dir.mkdir()
    (models_dir / f"{key}.npz").write_bytes(data)
    with warnings.catch_warnings():
        warnings.simplefilter("error", ModelCacheWarning)
        fits = read_fits(key, n, N_BOOTSTRAP, n_points=p)
        assert read_fits("cd" * 32, n, N_BOOTSTRAP, n_points=p) is None          # no entry: no warning either
    assert len(fits.bootstrap) == N_BOOTSTRAP and len(fits.classifier.binaries) == 4


@pytest.mark.parametrize("how", DAMAGES)
def test_a_damaged_entry_is_refused_with_a_warning_naming_its_file(written_entry, models_dir, how):
    data, key, n, p = written_entry
    models_dir.mkdir()
    path = models_dir / f"{key}.npz"
    path.write_bytes(data)
    DAMAGES[how](path)
    with pytest.warns(ModelCacheWarning, match=re.escape(f"model cache {path} failed its check")):
        assert read_fits(key, n, N_BOOTSTRAP, n_points=p) is None


def _layout_edited(path: tuple, value):
    """An edit of the header's layout at ``path`` (keys and list indices) to ``value``."""
    def edit(header, arrays):
        node = header["layout"]
        for step in path[:-1]:
            node = node[step]
        node[path[-1]] = value
        return header, arrays
    return edit


# damages of the arrays and layout of the logistic and Bayesian polynomial families, each resealed
POLYNOMIAL_DAMAGES = {
    "a power above degree 2": _edited("E_m.features.powers", lambda a: a + 1),
    "a negative feature scale": _edited("E_m.features.scale", lambda a: -a),
    "a noise precision of zero": _edited("E_m.alpha", lambda a: a * 0.0),
    "a posterior covariance of another shape": _edited("E_m.sigma", lambda a: a[:-1]),
    "class weights of another shape": _edited("classifier.coef", lambda a: a[:-1]),
    "a refit's weights missing": _without("bootstrap2.E_m.coef"),
    "a refit's classifier missing": _without("bootstrap4.classifier.coef"),
    "another family in the layout": _layout_edited(("E_m", "family"), "random_forest"),
    "no family in the layout": _layout_edited(("classifier", "family"), None),
    "a logistic refit said to be of one class": _layout_edited(("bootstrap", 1, "classifiers", "logistic",
                                                                "single"), True),
    "powers whose sum overflows": _edited("E_K.features.powers",
                                          lambda a: np.vstack([a[:-1], [[2 ** 62, 2 ** 62, 0]]]).astype(np.int64)),
    "a negated posterior covariance": _edited("E_K.sigma", lambda a: -a),
    "a class that is no mechanism": _edited("classifier.classes", lambda a: np.array(["X"] + list(a[1:]))),
    "a refit's classes other than the full fit's": _layout_edited(("bootstrap", 0, "classes"), ["B", "I", "P"]),
}


@pytest.fixture(scope="module")
def written_polynomial_entry(tmp_path_factory, synthetic_store):
    """A valid entry of the logistic classifier and Bayesian polynomial regressors, as :func:`_written`."""
    return _written(tmp_path_factory, synthetic_store, "logistic", "bayesian_polynomial")




def _first_inner(edit):
    """An edit of a node array at its first internal node (of the first tree) alone."""
    def at(a):
        a = a.copy()
        a[0] = edit(a[0])
        return a
    return at


def _last_root_past_the_nodes(header, arrays):
    """The last tree of the classifier starts one past its last node."""
    arrays["classifier.trees.roots"][-1] = len(arrays["classifier.trees.left"])
    return header, arrays


def _child_in_the_next_tree(header, arrays):
    """The first tree's root of a refit's regressor gets the second tree's root as its left child."""
    arrays["bootstrap1.E_K.trees.left"][0] = arrays["bootstrap1.E_K.trees.roots"][1]
    return header, arrays


# damages of the random forests' node arrays and layout, each resealed: the first ten would send a descent outside
# its tree, into a loop or onto an input that is not there, or give fractions that are not probabilities, if read;
# the others leave arrays of the wrong length or dtype, or missing, or a layout that does not match
FOREST_DAMAGES = {
    "a child before its parent (a loop)": _edited("E_K.trees.left", _first_inner(lambda v: 0)),
    "a child past the end of its tree": _edited("E_K.trees.right", _first_inner(lambda v: 10 ** 9)),
    "a child in the next tree": _child_in_the_next_tree,
    "a node with a single child": _edited("classifier.trees.right", _first_inner(lambda v: -1)),
    "a split on a fourth input": _edited("E_K.trees.feature", _first_inner(lambda v: 3)),
    "a split on a negative input": _edited("bootstrap0.classifier.trees.feature", _first_inner(lambda v: -1)),
    "roots out of order": _edited("bootstrap4.E_K.trees.roots", lambda a: a[::-1].copy()),
    "a last root past the nodes": _last_root_past_the_nodes,
    "a class fraction above one": _edited("classifier.trees.value", lambda a: a * 2.0),
    "thresholds of another length": _edited("E_K.trees.threshold", lambda a: a[:-1]),
    "node indices of another dtype": _edited("E_K.trees.left", lambda a: a.astype(np.int32)),
    "a refit's trees missing": _without("bootstrap2.E_K.trees.left"),
    "another family in the layout": _layout_edited(("E_K", "family"), "bayesian_polynomial"),
    "a forest refit said to be of one class": _layout_edited(("bootstrap", 1, "classifiers", "random_forest",
                                                              "single"), True),
}
OTHER_DAMAGES = ([("written_polynomial_entry", how, edit) for how, edit in POLYNOMIAL_DAMAGES.items()]
                 + [("written_forest_entry", how, edit) for how, edit in FOREST_DAMAGES.items()])


@pytest.fixture(scope="module")
def written_forest_entry(tmp_path_factory, synthetic_store):
    """A valid entry of the random-forest classifier and E_K regressor (E_m a Gaussian process), as :func:`_written`."""
    return _written(tmp_path_factory, synthetic_store, "random_forest",
                    {"E_m": "gaussian_process", "E_K": "random_forest"})


@pytest.mark.parametrize("entry, families", [
    ("written_polynomial_entry", ("logistic", "bayesian_polynomial", "bayesian_polynomial")),
    ("written_forest_entry", ("random_forest", "gaussian_process", "random_forest"))])
def test_a_written_entry_of_the_other_families_reads_back(request, models_dir, entry, families):
    data, key, n, p = request.getfixturevalue(entry)
    models_dir.mkdir()
    (models_dir / f"{key}.npz").write_bytes(data)
    with warnings.catch_warnings():
        warnings.simplefilter("error", ModelCacheWarning)
        fits = read_fits(key, n, N_BOOTSTRAP, n_points=p)
    assert (fits.classifier.family, fits.E_m.family, fits.E_K.family) == families
    assert len(fits.bootstrap) == N_BOOTSTRAP
    assert all(refit["classifiers"].family == families[0] and refit["E_K"].family == families[2]
               for refit in fits.bootstrap)


@pytest.mark.parametrize("entry", ["written_entry", "written_polynomial_entry", "written_forest_entry"])
def test_integers_of_the_other_byte_order_are_refused_in_every_family(request, models_dir, entry):
    data, key, n, p = request.getfixturevalue(entry)
    models_dir.mkdir()
    path = models_dir / f"{key}.npz"
    path.write_bytes(data)
    _big_endian_integers(path)
    with pytest.warns(ModelCacheWarning, match=r"failed its check: array .* is of dtype >i8"):
        assert read_fits(key, n, N_BOOTSTRAP, n_points=p) is None


@pytest.mark.parametrize("entry, how, edit", OTHER_DAMAGES, ids=[f"{e[8:-6]}: {h}" for e, h, _ in OTHER_DAMAGES])
def test_a_damaged_entry_of_the_other_families_is_refused(request, models_dir, entry, how, edit):
    data, key, n, p = request.getfixturevalue(entry)
    models_dir.mkdir()
    path = models_dir / f"{key}.npz"
    path.write_bytes(data)
    _rewrite(path, edit)
    with pytest.warns(ModelCacheWarning, match=re.escape(f"model cache {path} failed its check")):
        assert read_fits(key, n, N_BOOTSTRAP, n_points=p) is None


def test_an_entry_of_other_sizes_is_refused(written_entry, models_dir):
    data, key, n, p = written_entry
    models_dir.mkdir()
    (models_dir / f"{key}.npz").write_bytes(data)
    with pytest.warns(ModelCacheWarning, match="rows"):
        assert read_fits(key, n + 1, N_BOOTSTRAP, n_points=p) is None
    with pytest.warns(ModelCacheWarning, match="bootstrap refits"):
        assert read_fits(key, n, N_BOOTSTRAP - 1, n_points=p) is None
    with pytest.warns(ModelCacheWarning, match=r"bootstrap0\.classifier0\.weights.* has shape"):
        assert read_fits(key, n, N_BOOTSTRAP, n_points=p + 1) is None


def test_a_damaged_entry_is_refitted_and_rewritten_on_load(synthetic_store, models_dir, fits_counted):
    first = Surrogate.from_release(root=synthetic_store)
    (path,) = models_dir.glob("*.npz")
    _flip_a_byte(path)
    with pytest.warns(ModelCacheWarning, match=re.escape(f"model cache {path}")):
        again = Surrogate.from_release(root=synthetic_store)
    assert fits_counted == {"models": 2, "bootstrap": 2}                  # refitted, not trusted
    assert_same_predictions(first, again)
    with warnings.catch_warnings():
        warnings.simplefilter("error", ModelCacheWarning)
        Surrogate.from_release(root=synthetic_store)
    assert fits_counted == {"models": 2, "bootstrap": 2}                  # the rewritten entry passes its check


def test_an_unwritable_cache_costs_only_the_fits(synthetic_store, tmp_path, monkeypatch, fits_counted):
    blocked = tmp_path / "a file"
    blocked.write_text("not a folder")
    monkeypatch.setattr(model_cache, "model_cache_dir", lambda: blocked / "models")
    monkeypatch.setattr(surrogate_module, "_CACHE", {})
    for _ in range(2):
        Surrogate.from_release(root=synthetic_store)
    assert fits_counted["models"] == 2


# -- an answer from the cache needs no scikit-learn -----------------------------------------------------------


CHILD = """
import json, sys
import designkit
assert "sklearn" not in sys.modules, "import designkit imported scikit-learn"
designkit.surrogate.DEFAULT_TEMPERATURE_SCALED = sys.argv[2] == "scaled"
families = json.loads(sys.argv[3])
designkit.surrogate.DEFAULT_CLASSIFIER = families["classifier"]
designkit.surrogate.DEFAULT_REGRESSOR = families["regressor"]
rec = designkit.recommend_slit(0.4, 28.0, 30.0, root=sys.argv[1], on_outside="raise")
print(json.dumps({"answer": rec.to_dict(), "sklearn": sorted(m for m in sys.modules if m.split(".")[0] == "sklearn"),
                  "matplotlib": "matplotlib" in sys.modules, "scipy.optimize": "scipy.optimize" in sys.modules}))
"""


@pytest.mark.parametrize("probabilities, classifier, regressor", [
    ("as they are", "gaussian_process", "gaussian_process"),
    ("scaled", "gaussian_process", "gaussian_process"),
    ("as they are", "logistic", {"E_m": "gaussian_process", "E_K": "bayesian_polynomial"}),
    ("as they are", "random_forest", {"E_m": "gaussian_process", "E_K": "random_forest"}),
], ids=["gp", "gp-scaled", "logistic-mixed", "forests"])
def test_an_answer_from_the_cache_imports_no_scikit_learn_and_is_the_refit_answer(synthetic_store, tmp_path,
                                                                                  monkeypatch, probabilities,
                                                                                  classifier, regressor):
    # with temperature-scaled probabilities, the temperature comes from its cache as the factors do; the caches
    # are this test's own, so that what they hold is what this test wrote
    private_cache = tmp_path / "xdg"
    monkeypatch.setenv("XDG_CACHE_HOME", str(private_cache))
    monkeypatch.setattr(surrogate_module, "_CACHE", {})
    monkeypatch.setattr(surrogate_module, "DEFAULT_TEMPERATURE_SCALED", probabilities == "scaled")
    monkeypatch.setattr(surrogate_module, "DEFAULT_CLASSIFIER", classifier)
    monkeypatch.setattr(surrogate_module, "DEFAULT_REGRESSOR", regressor)
    here = designkit.recommend_slit(0.4, 28.0, 30.0, root=synthetic_store, on_outside="raise").to_dict()
    table = training_table(root=synthetic_store)
    assert list(model_cache.model_cache_dir().glob(f"{key_of(table, classifier, regressor)}.npz"))
    temperature_entry = surrogate_module.calibration_cache_dir() / (
        f"temperature-{temperature_key(table, classifier)}.json")
    assert temperature_entry.exists() == (probabilities == "scaled")
    if probabilities == "scaled":                                       # a temperature that changes the answer
        assert abs(json.loads(temperature_entry.read_text())["temperature"] - 1.0) > 0.05
    env = dict(os.environ, PYTHONPATH=str(REPOSITORY), XDG_CACHE_HOME=str(private_cache))
    families = json.dumps({"classifier": classifier, "regressor": regressor})
    done = subprocess.run([sys.executable, "-c", CHILD, str(synthetic_store), probabilities, families], env=env,
                          capture_output=True, text=True, check=True)
    child = json.loads(done.stdout.strip().splitlines()[-1])
    assert child["sklearn"] == [] and not child["matplotlib"] and not child["scipy.optimize"]   # slow imports
    assert child["answer"] == json.loads(json.dumps(here))


# -- a load says what it fits, so that a first load of a large release is not taken for a hang -----------------------

def _said(caplog) -> list[str]:
    return [r.getMessage() for r in caplog.records if r.name == "designkit"]


def test_a_load_says_what_it_fits_and_a_load_from_the_caches_says_nothing(tmp_path, monkeypatch, caplog):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))  # both caches empty
    monkeypatch.setattr(surrogate_module, "_CACHE", {})
    store = make_store(tmp_path / "store")
    n_runs = len(training_table("v0", root=store))
    with caplog.at_level(logging.INFO, logger="designkit"):
        Surrogate.from_release(root=store)
        first = _said(caplog)
        caplog.clear()
        Surrogate.from_release(root=store)
        again = _said(caplog)
        caplog.clear()
        Surrogate.from_release(root=store, regressor_family="random_forest")
        other = _said(caplog)
        caplog.clear()
        Surrogate.from_release(root=store, regressor_family="random_forest")
        other_again = _said(caplog)
    assert len(first) == 2 and re.fullmatch(r"fitted in \d+\.\d s", first[1])
    assert first[0].startswith("fitting the models and their bootstrap refits, the interval calibration")
    assert f"to release v0 ({n_runs} runs), once per machine and release" in first[0]
    assert again == []                                            # read back from both caches
    assert other[0].startswith("fitting the models and their bootstrap refits, the interval calibration")
    assert other_again == []                                      # the forests are read back from the caches too


def test_the_command_line_shows_what_a_load_fits_and_leaves_the_logger_as_it_was(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    monkeypatch.setattr(surrogate_module, "_CACHE", {})
    store = make_store(tmp_path / "store")
    log = logging.getLogger("designkit")
    handlers, level = list(log.handlers), log.level
    query = ["recommend", "--r-star", "0.5", "--theta", "20", "--phi", "30", "--root", str(store)]
    assert designkit_main(query) == 0
    err = capsys.readouterr().err
    assert "designkit: fitting the models" in err and re.search(r"designkit: fitted in \d+\.\d s", err)
    monkeypatch.setattr(surrogate_module, "_CACHE", {})          # a new process: the caches on disk answer
    assert designkit_main(query) == 0
    assert "designkit: fitt" not in capsys.readouterr().err
    assert (log.handlers, log.level) == (handlers, level)


def test_a_refit_of_another_shape_than_its_full_fit_is_refused(written_entry, models_dir):
    # read checks of what Surrogate.bootstrap never makes: a Gaussian process of several mechanisms is refitted as
    # binaries, never as one whole classifier; a Gaussian process of one mechanism, never as binaries
    from designkit.fitted import Standardisation, _check_refit

    data, key, n, p = written_entry
    models_dir.mkdir()
    (models_dir / f"{key}.npz").write_bytes(data)
    fits = read_fits(key, n, N_BOOTSTRAP, n_points=p)
    refit = dict(fits.bootstrap[0])
    _check_refit("bootstrap0", refit, fits.classifier, {"E_m": fits.E_m, "E_K": fits.E_K})      # as written
    single = FittedClassifier(["B"], Standardisation(np.zeros(3), np.ones(3)), None)
    with pytest.raises(ValueError, match="another family or classes"):
        _check_refit("bootstrap0", {**refit, "classifiers": single}, fits.classifier,
                     {"E_m": fits.E_m, "E_K": fits.E_K})
    with pytest.raises(ValueError, match="another family or classes"):
        _check_refit("bootstrap0", {**refit, "classes": ["B"], "classifiers": [1.0]}, single,
                     {"E_m": fits.E_m, "E_K": fits.E_K})
    with pytest.raises(ValueError, match="E_K regressor of another family"):
        _check_refit("bootstrap0", {**refit, "E_K": fits.E_K}, fits.classifier, {"E_m": fits.E_m, "E_K": fits.E_K})
