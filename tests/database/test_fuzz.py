"""Fuzzing the store's public functions and its command line with non-finite, negative, huge, wrongly typed and
empty values and paths that do not exist: each input gives a clear error naming the argument (a TypeError or
ValueError, a ReleaseError for a release name, an argparse error naming the flag), or a correct result; never a
traceback from inside a library (pathlib, pyarrow, DuckDB, distributed), never a silent result for garbage, never
a DEM run.

Every test works on stores in temporary folders and runs from a temporary working folder (a relative path the
fuzzer makes up lands there); the shipped store is checked to be unchanged at the end.
"""
from __future__ import annotations

import hashlib
import math
import os
import uuid
from pathlib import Path

import pandas as pd
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

import database
import database.campaign
from database import ReleaseError, Store, create_release
from database.__main__ import main as cli_main
from database.sweep import POINT_KEYS, Sweep, SweepError
from tests.database.test_database import make_result

ODD = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True), st.integers(min_value=-10**30, max_value=10**30),
    st.sampled_from([0, -1, 1, 10**400, -10**400, 2**63, 1e308, -1e308, float("nan"), float("inf"), float("-inf"), "",
                     "1", "abc", "v0", "working", "../v0", "a\0b", None, True, False, [], [1.0], ("v0",), {"a": 1},
                     b"v0"]),
    st.text(max_size=5))
FUZZ = settings(derandomize=True, max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
CLI_FUZZ = settings(derandomize=True, max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
TEXT = st.one_of(st.sampled_from(["", "nan", "inf", "-inf", "-1", "0", "1", "1e400", "9" * 30, "abc", "v0", "working",
                                  "a\0b", " ", "..", "/nonexistent/x", "store.json"]), st.text(max_size=5))


def _digest(root: Path) -> dict[str, str]:
    return {p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module", autouse=True)
def shipped_store_untouched():
    before = _digest(Path(database.DEFAULT_ROOT))
    yield
    assert _digest(Path(database.DEFAULT_ROOT)) == before


@pytest.fixture(scope="module")
def store_root(tmp_path_factory) -> Path:
    """A store of three runs released as v0 and one failed run."""
    root = tmp_path_factory.mktemp("store")
    store = Store(root)
    for i in range(3):
        store.append(make_result(i))
    store.append(make_result(3, status="failed"))
    create_release(store, "v0")
    return root


class RunsStarted(Exception):
    """Raised where a campaign would start its runs."""


@pytest.fixture(autouse=True)
def no_runs(monkeypatch, tmp_path):
    """No campaign may start a run: its executors raise RunsStarted. The working folder is a temporary one."""
    def refuse(*args, **kwargs):
        raise RunsStarted

    for name in ("_PoolExecutor", "_InlineExecutor", "_DaskExecutor"):
        monkeypatch.setattr(database.campaign, name, refuse)
    monkeypatch.chdir(tmp_path)


def assert_named(exc: Exception, *names: str) -> None:
    assert isinstance(exc, (ValueError, TypeError, ReleaseError)), f"{type(exc).__name__}: {exc}"
    assert any(name in str(exc) for name in names), f"the error names none of {names}: {exc}"


def is_int(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


# -- load and load_series -----------------------------------------------------------------------------------------


@FUZZ
@given(value=ODD)
def test_load_release(store_root, value):
    try:
        runs = database.load(value, root=store_root)
    except Exception as exc:  # noqa: BLE001 - the point: which exception, and what it says
        assert_named(exc, "release")
        return
    assert value in (None, "v0", database.WORKING), f"{value!r} read as a release"
    assert isinstance(runs, pd.DataFrame) and len(runs) == 3 and set(runs["status"]) == {"ok"}


@FUZZ
@given(value=st.one_of(ODD, st.sampled_from(["store", "/nonexistent/store", "store.json"])))
@example(value="")
@example(value="a\0b")
@example(value=5)
def test_load_root(store_root, value):
    if value == "store":
        value = store_root
    elif value == "store.json":
        value = store_root / "store.json"
    try:
        runs = database.load("v0", root=value)
    except Exception as exc:  # noqa: BLE001
        assert_named(exc, "root", "no release", "store")
        return
    assert value == store_root or value is None, f"root={value!r} was taken"
    assert len(runs) > 0


@pytest.mark.parametrize("release", ["v0", database.WORKING])
@FUZZ
@given(value=ODD)
@example(value=1.5)
@example(value="1")
@example(value=float("inf"))
def test_load_physics_version(store_root, release, value):
    try:
        runs = database.load(release, root=store_root, physics_version=value)
    except Exception as exc:  # noqa: BLE001
        assert_named(exc, "physics_version", "physics version")
        return
    assert value is None or is_int(value), f"physics_version={value!r} was taken"
    assert len(runs) == (3 if value in (None, 1) else 0)


@FUZZ
@given(value=ODD)
def test_load_include_failed(store_root, value):
    try:
        runs = database.load(database.WORKING, root=store_root, include_failed=value)
    except Exception as exc:  # noqa: BLE001
        assert_named(exc, "include_failed")
        return
    assert isinstance(value, bool), f"include_failed={value!r} was taken"
    assert len(runs) == (4 if value else 3)


@FUZZ
@given(name=st.one_of(ODD, st.sampled_from(["kinetic_energy", "t_stop"])), release=st.sampled_from([None, "v0", "x"]))
def test_load_series(store_root, name, release):
    try:
        series = database.load_series(name, release, root=store_root)
    except Exception as exc:  # noqa: BLE001
        assert_named(exc, "series", "release")
        return
    assert name in ("kinetic_energy", "t_stop") and release in (None, "v0")
    assert series["run_id"].nunique() == 3


# -- the other entry points: Store, verify, list_releases, create_release ---------------------------------------


@pytest.mark.parametrize("call", ["Store", "verify", "list_releases"])
@FUZZ
@given(value=ODD)
@example(value="")
@example(value="/nonexistent/store")
@example(value=5)
def test_functions_taking_a_root(call, value):
    try:
        outcome = getattr(database, call)(value)
    except Exception as exc:  # noqa: BLE001
        assert_named(exc, "root")
        return
    assert value is None or isinstance(value, str) and value and "\0" not in value, f"root={value!r} was taken"
    if call == "verify" and value is not None:
        # a folder without parts or releases is an empty store; a path that is not a folder holds none
        assert outcome.ok == Path(value).is_dir(), outcome.summary()


@pytest.fixture
def runs_to_release(tmp_path_factory) -> tuple[Store, list[str]]:
    """A store of two runs (one per test: the examples of a test share it, each release gets a new name)."""
    store = Store(tmp_path_factory.mktemp("release"))
    return store, [store.append(make_result(i)).run_id for i in range(2)]


def releases_of(root: Path) -> list[str]:
    return sorted(p.name for p in (root / "releases").glob("*.json"))


@pytest.mark.parametrize("name", ["name", "physics_version", "note", "run_ids", "store"])
@FUZZ
@given(value=ODD)
def test_create_release(runs_to_release, name, value):
    store, ids = runs_to_release
    before = releases_of(store.root)
    kwargs = {"store": store, "name": f"r{uuid.uuid4().hex[:6]}", **{name: value}}
    try:
        manifest = create_release(kwargs.pop("store"), kwargs.pop("name"), **kwargs)
    except Exception as exc:  # noqa: BLE001
        assert_named(exc, name, "release name", "physics version", "run")
        assert releases_of(store.root) == before
        return
    valid = {"name": isinstance(value, str), "physics_version": value is None or value == 1,
             "note": isinstance(value, str), "run_ids": value is None, "store": False}
    assert valid[name], f"{name}={value!r} was taken"
    again = database.load(manifest["name"], root=store.root)
    assert sorted(again["run_id"]) == sorted(ids) and manifest["note"] == (value if name == "note" else "")


@pytest.mark.parametrize("key, where", [("seed", "settings"), ("n_grains", "settings"), ("particle_steps", "result"),
                                        ("wall_seconds", "result")])
@settings(derandomize=True, max_examples=10, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(value=st.one_of(st.integers(-2**70, 2**70), st.sampled_from([2**63, -2**63 - 1, 10**400, 1e308, "x", [1]])))
def test_appending_numbers_beyond_the_columns(tmp_path_factory, key, where, value):
    result = make_result(0)
    (result["settings"] if where == "settings" else result)[key] = value
    store = Store(tmp_path_factory.mktemp("append"))
    try:
        outcome = store.append(result)
    except Exception as exc:  # noqa: BLE001
        assert_named(exc, key)
        assert not store.part_names()
        return
    stored = database.load(database.WORKING, root=store.root)
    got = stored.loc[stored["run_id"] == outcome.run_id, key].item()
    assert got == (float(value) if key == "wall_seconds" else value)


# -- sweeps --------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("key", sorted(POINT_KEYS))
@FUZZ
@given(value=ODD)
@example(value=10**400)
@example(value=2**63)
def test_sweep_points(key, value):
    point = {"theta": 30.0, "phi": 30.0, "s_over_r": 4.0, "seed": 1, key: value}
    try:
        sweep = Sweep(name="fuzz", fidelity="quick", points=[point])
    except SweepError as exc:
        assert repr(key) in str(exc), str(exc)
        return
    spec = POINT_KEYS[key]
    got = sweep.points[0][key]
    assert not isinstance(value, bool) and isinstance(value, (int, float)), f"{key}={value!r} was taken"
    assert math.isfinite(got) and spec.low <= got <= spec.high
    assert spec.kind is not int or got <= 2**63 - 1  # the store keeps integer settings as int64
    assert (is_int(got) and got == value) if spec.kind is int else (isinstance(got, float) and got == float(value))


@pytest.mark.parametrize("key", ["name", "fidelity", "reference_s_over_r"])
@FUZZ
@given(value=ODD)
def test_sweep_fields(key, value):
    fields = {"name": "fuzz", "fidelity": "quick", "reference_s_over_r": None, key: value}
    try:
        Sweep(points=[{"theta": 30.0, "phi": 30.0, "s_over_r": 4.0, "seed": 1}], **fields)
    except SweepError as exc:
        assert repr(key) in str(exc), str(exc)
        return
    assert {"name": isinstance(value, str), "fidelity": value in database.sweep.FIDELITIES,
            "reference_s_over_r": value is None or isinstance(value, (int, float)) and 0 <= value <= 1e6}[key]


# -- the command line ----------------------------------------------------------------------------------------

SWEEP = 'name = "fuzz"\nfidelity = "tiny"\n[grid]\ntheta = 35.0\nphi = 30.0\ns_over_r = 4.0\nseed = 1\n'


@pytest.fixture(scope="module")
def campaign_root(tmp_path_factory) -> tuple[Path, Path]:
    """A sweep file and a store that holds its every run already (made by a stand-in for the scene), so that a
    campaign of it has nothing to run."""
    from tests.designkit.conftest import FakeSlitDam

    folder = tmp_path_factory.mktemp("campaign")
    sweep = folder / "sweep.toml"
    sweep.write_text(SWEEP)
    report = database.campaign.run_campaign(sweep, root=folder / "store", workers=0, scene_fn=FakeSlitDam(),
                                            progress=False)
    assert report.planned == 2 and len(report.ok_run_ids) == 2
    return sweep, folder / "store"


def run_cli(argv, capsys) -> tuple[int | str, str, str]:
    """Exit status (or "runs" where a campaign would start runs), stdout and stderr of the command line."""
    try:
        code = cli_main(argv)
    except SystemExit as exc:  # argparse refuses a value of the wrong type or choice, naming the flag
        code = exc.code
    except RunsStarted:
        code = "runs"
    out, err = capsys.readouterr()
    assert "Traceback" not in err
    return code, out, err


def assert_cli_outcome(code, err: str, *names: str) -> None:
    assert code in (0, 2), (code, err)
    if code == 2:
        assert err.startswith(("error:", "usage:")), err
        assert any(name in err for name in names), f"the error names none of {names}: {err}"


def is_path(text: str) -> bool:
    return bool(text) and "\0" not in text


@pytest.mark.parametrize("command", [["list"], ["verify"], ["clean", "--dry-run"]])
@CLI_FUZZ
@given(text=TEXT)
@example(text="")
def test_a_root_to_read(capsys, command, text):
    code, out, err = run_cli(command + ["--root", text], capsys)
    assert_cli_outcome(code, err, "--root")
    if code == 0:
        assert is_path(text) and Path(text).is_dir()


@pytest.mark.parametrize("runs", [True, False])
@CLI_FUZZ
@given(text=TEXT)
def test_list_release(store_root, capsys, runs, text):
    code, out, err = run_cli(["list", "--root", str(store_root), "--release", text] + ["--runs"] * runs, capsys)
    assert_cli_outcome(code, err, "--release", "release")
    if code == 0:
        assert runs and text in ("v0", database.WORKING) and "4 runs (3 ok, 1 failed)" in out


@CLI_FUZZ
@given(text=TEXT)
def test_clean_min_age(store_root, capsys, text):
    code, out, err = run_cli(["clean", "--root", str(store_root), "--min-age", text], capsys)
    assert_cli_outcome(code, err, "--min-age")
    if code == 0:
        assert float(text) >= 0.0 and "removed 0 abandoned temporaries" in out


@pytest.mark.parametrize("flag", ["name", "--physics-version", "--note", "--root"])
@CLI_FUZZ
@given(text=TEXT)
def test_release_command(runs_to_release, capsys, flag, text):
    store, ids = runs_to_release
    before = releases_of(store.root)
    values = {"name": f"r{uuid.uuid4().hex[:6]}", "--physics-version": "1", "--note": "", "--root": str(store.root),
              flag: text}
    argv = ["release", values.pop("name")] + [x for kv in values.items() for x in kv]
    code, out, err = run_cli(argv, capsys)
    assert_cli_outcome(code, err, flag, "release", "physics version", "store")
    if code == 0:
        assert flag != "--root"  # the working folder holds no runs
        made = database.list_releases(store.root)[-1]
        assert made["n_runs"] == 2 and made["note"] == values["--note"] and made["physics_version"] == 1
        assert flag != "name" or made["name"] == text
    else:
        assert releases_of(store.root) == before


@pytest.mark.parametrize("flag", ["sweep", "--root", "--workers", "--work-dir", "--scheduler"])
@CLI_FUZZ
@given(text=TEXT)
@example(text="")
@example(text="a\0b")
def test_campaign_command(campaign_root, capsys, flag, text):
    sweep, root = campaign_root
    values = {"sweep": str(sweep), "--root": str(root), "--no-progress": None, flag: text}
    argv = ["campaign", values.pop("sweep")] + [x for kv in values.items() for x in kv if x is not None]
    code, out, err = run_cli(argv, capsys)
    if code == "runs":  # a new store in the working folder: the campaign would run the sweep there
        assert flag == "--root" and is_path(text) and not Path(text).is_file()
        return
    assert_cli_outcome(code, err, flag, "sweep", "store", "work_dir", "scheduler")
    if code == 0:
        # nothing to run in that store
        assert "2 runs planned, 2 already stored, 0 run now" in out
        assert flag != "sweep" and flag != "--root"
        assert flag != "--workers" or int(text) >= 0
        assert flag != "--work-dir" or is_path(text)
        assert flag != "--scheduler" or text and not any(c.isspace() or c == "\0" for c in text)
