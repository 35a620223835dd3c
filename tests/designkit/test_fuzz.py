"""Fuzzing recommend_slit and the designkit command line with non-finite, negative, huge, wrongly typed and empty
values and releases and stores that do not exist: each input gives a clear error naming the argument and its
allowed range (a ValueError, a ReleaseError for a release or store that cannot be read, an argparse error naming
the flag), a correct result, or, for a valid query outside the sampled region, the fresh runs it asks for; never
a traceback from inside a library, never a silent result for garbage, and never a DEM run.

Fresh runs are stopped where they would start: the campaign runner raises :class:`FreshRunsRequested` with the
sweep it was given, which the tests check (every argument valid, the sweep the one asked for); the slit-dam scene
itself raises if anything calls it. The interval calibration is set to 1 (these tests are not about it), so the
surrogate of the synthetic store is fitted once per worker process.
"""
from __future__ import annotations

import json
import math
import numbers

import pandas as pd
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

import database
import dem
import designkit
from designkit.__main__ import main as designkit_main
from designkit.recommend import FRESH_RUN_FIDELITIES, OBJECTIVES, ON_OUTSIDE, R_STAR_RANGE
from dem.constitutive import repose_angle_range
from dem.scenes.slit_dam import MATERIAL_MAP_OF_PHYSICS
from tests.designkit.conftest import make_store, tree_digest

ODD = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True), st.integers(min_value=-10**30, max_value=10**30),
    st.sampled_from([0, -1, 1, 10**400, -10**400, 2**63, 1e308, -1e308, 1e-320, float("nan"), float("inf"),
                     float("-inf"), "", "0.5", "abc", "v0", "a\0b", None, True, False, [], [1.0], (1, 2), {"a": 1},
                     b"v0"]),
    st.text(max_size=5))
FUZZ = settings(derandomize=True, max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
CLI_FUZZ = settings(derandomize=True, max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
RELEASE_MAP = MATERIAL_MAP_OF_PHYSICS[dem.PHYSICS_VERSION]  # the synthetic store's runs are of today's physics
INSIDE = dict(r_star=0.5, theta=35.0, phi=30.0)  # sampled by the synthetic store
OUTSIDE = dict(r_star=0.3, theta=20.0, phi=25.0)  # a material it did not sample
W_OVER_R = 1.9 / 0.05  # the widest slit of the scene's channel, over the grain radius


class FreshRunsRequested(Exception):
    """Raised where recommend_slit would start its fresh DEM runs."""

    def __init__(self, sweep, kwargs):
        super().__init__(f"fresh runs of {sweep.name}")
        self.sweep, self.kwargs = sweep, kwargs


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    """The synthetic store; its surrogates with interval factors of 1 (neither read from nor written to the
    calibration cache the worker's other tests use, and kept in a memory of this module's own); campaigns and the
    scene that raise."""
    import database.campaign
    import dem.scenes.slit_dam
    import designkit.surrogate

    def campaign(sweep, **kwargs):
        raise FreshRunsRequested(sweep, kwargs)

    def scene(*args, **kwargs):
        raise AssertionError("the slit-dam scene was called")

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(designkit.surrogate, "calibration_factor", lambda table, target, family=None, link=None: 1.0)
        patch.setattr(designkit.surrogate, "read_calibration", lambda key: None)
        patch.setattr(designkit.surrogate, "write_calibration", lambda key, interval_scale: None)
        patch.setattr(designkit.surrogate, "_CACHE", {})
        patch.setattr(database.campaign, "run_campaign", campaign)
        patch.setattr(dem.scenes.slit_dam, "run_slit_dam", scene)
        root = make_store(tmp_path_factory.mktemp("store"))
        before = tree_digest(root)
        yield root
        assert tree_digest(root) == before  # nothing was written: no fresh run, no release
    assert tree_digest(database.DEFAULT_ROOT) == SHIPPED


SHIPPED = tree_digest(database.DEFAULT_ROOT)


def number_in(value, low, high, *, low_open=False, high_open=False) -> bool:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        return False
    try:
        v = float(value)
    except OverflowError:
        return False
    return math.isfinite(v) and (low < v if low_open else low <= v) and (v < high if high_open else v <= high)


VALID = {
    "r_star": lambda v: number_in(v, *R_STAR_RANGE),
    "theta": lambda v: number_in(v, 0.0, 90.0, high_open=True),
    # the release's map (below 1e-150 deg Eq. 6's friction underflows)
    "phi": lambda v: number_in(v, max(1e-150, repose_angle_range(RELEASE_MAP)[0]), repose_angle_range(RELEASE_MAP)[1]),
    "probability": lambda v: v is None or number_in(v, 0.0, 1.0, low_open=True),
    "objective": lambda v: isinstance(v, str) and v in OBJECTIVES,
    "on_outside": lambda v: isinstance(v, str) and v in ON_OUTSIDE,
    "fidelity": lambda v: isinstance(v, str) and v in FRESH_RUN_FIDELITIES,
    "release": lambda v: v in (None, "v0"),
    "s_over_r_values": lambda v: (v is None or not isinstance(v, (str, bytes)) and hasattr(v, "__iter__") and len(v) > 0
                                  and all(number_in(x, 0.0, W_OVER_R, low_open=True) for x in v)),
    "seeds": lambda v: (not isinstance(v, (str, bytes)) and hasattr(v, "__iter__") and len(v) > 0
                        and all(isinstance(x, int) and not isinstance(x, bool) and 0 <= x < 2**63 for x in v)),
    "workers": lambda v: v is None or isinstance(v, int) and not isinstance(v, bool) and v >= 0,
    "progress": lambda v: isinstance(v, bool),
}


def assert_sound(rec: designkit.Recommendation, r_star) -> None:
    """What every answer must satisfy, whatever the query."""
    assert rec.r_star == float(r_star)
    numbers_ = [rec.s_min, rec.s_max, rec.s_over_r_min, rec.s_over_r_max, rec.probability, rec.E_m, rec.E_K,
                *rec.E_m_interval, *rec.E_K_interval]
    assert all(math.isfinite(x) for x in numbers_), rec
    assert 0 < rec.s_min <= rec.s_max and rec.s_min == pytest.approx(rec.s_over_r_min * rec.r_star)
    assert rec.s_max == pytest.approx(rec.s_over_r_max * rec.r_star)
    assert 0.0 <= rec.probability <= 1.0 and rec.mechanism in designkit.MECHANISMS
    assert 0.0 <= rec.E_m_interval[0] <= rec.E_m <= rec.E_m_interval[1] <= 1.0
    assert rec.E_K_interval[0] <= rec.E_K <= rec.E_K_interval[1] <= 1.0


def ask(store, name, value, query, **fixed):
    """recommend_slit at ``query`` with argument ``name`` set to ``value``: ("answer", rec), ("error", exc),
    ("outside", exc) or ("fresh", FreshRunsRequested)."""
    kwargs = {**query, "root": store, "progress": False, **fixed, name: value}
    try:
        return "answer", designkit.recommend_slit(kwargs.pop("r_star"), kwargs.pop("theta"), kwargs.pop("phi"),
                                                  **kwargs)
    except designkit.OutsideSampledRegion as exc:
        return "outside", exc
    except FreshRunsRequested as exc:
        return "fresh", exc
    except Exception as exc:  # noqa: BLE001 - the point: which exception, and what it says
        return "error", exc


def assert_named(exc: Exception, *names: str) -> None:
    assert isinstance(exc, (ValueError, database.ReleaseError)), f"{type(exc).__name__}: {exc}"
    assert any(name in str(exc) for name in names), f"the error names none of {names}: {exc}"


@pytest.mark.parametrize("name", ["r_star", "theta", "phi", "probability", "objective", "release"])
@FUZZ
@given(value=ODD)
@example(value=10**400)
@example(value=1e-320)
@example(value=float("nan"))
@example(value="")
def test_the_query(store, name, value):
    fixed = {"objective": "full_retention"} if name == "probability" else {}   # a parameter of that objective's rule
    outcome, what = ask(store, name, value, INSIDE, on_outside="raise", **fixed)
    if outcome == "error":
        assert_named(what, name)
        return
    assert VALID[name](value), f"{name}={value!r} was taken ({outcome})"
    if outcome == "answer":
        assert_sound(what, value if name == "r_star" else INSIDE["r_star"])
    else:
        assert name in ("theta", "phi") and what.reasons


@FUZZ
@given(value=st.one_of(ODD, st.sampled_from(["store", "nowhere", "store.json"])))
@example(value="")
@example(value="a\0b")
@example(value=5)
def test_the_root(store, tmp_path, value):
    value = {"store": store, "nowhere": tmp_path / "nowhere", "store.json": store / "store.json"}.get(value, value) \
        if isinstance(value, str) else value
    outcome, what = ask(store, "root", value, INSIDE, on_outside="raise")
    if outcome == "error":
        assert_named(what, "root", "store")
        return
    assert value is None or value == store, f"root={value!r} was taken ({outcome})"
    assert outcome == "answer" and what.origin == ("shipped" if value is None else "user")
    assert_sound(what, INSIDE["r_star"])


@pytest.mark.parametrize("name", ["on_outside", "fidelity", "s_over_r_values", "seeds", "workers", "progress"])
@FUZZ
@given(value=st.one_of(ODD, st.sampled_from([[3.0, 5.0], (1, 2), [2**63 - 1], [1e-300], [40.0], 0, "quick",
                                             "paper", "simulate", "raise"]),
                       st.builds(lambda: iter([3.0, 5.0])), st.builds(lambda: iter([1, 2]))))
@example(value=[2**63])
@example(value=[10**400])
@example(value=None)  # each argument's default
def test_the_fresh_runs(store, name, value):
    """Outside the sampled region the fresh-run arguments are used: garbage is refused before any run. An
    iterator is read once."""
    given_value = value
    if isinstance(value, type(iter([]))):
        value = list(value)
        given_value = iter(value)
    outcome, what = ask(store, name, given_value, OUTSIDE)
    if outcome == "error":
        assert_named(what, name, "s_over_r")
        return
    assert VALID[name](value), f"{name}={value!r} was taken ({outcome})"
    if outcome == "outside":
        assert name == "on_outside" and value == "raise"
        return
    assert outcome == "fresh", outcome
    points = what.sweep.points
    assert {(p["theta"], p["phi"]) for p in points} == {(OUTSIDE["theta"], OUTSIDE["phi"])}
    assert points  # None takes the defaults: some openings and seeds are planned either way
    if name == "s_over_r_values" and value is not None:
        assert sorted({p["s_over_r"] for p in points}) == sorted(map(float, value))
    if name == "seeds" and value is not None:
        assert sorted({p["seed"] for p in points}) == sorted(set(value))
    assert what.sweep.fidelity == (value if name == "fidelity" else "quick")
    assert what.kwargs["workers"] == (value if name == "workers" else None)


@settings(derandomize=True, max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(theta=st.floats(0.0, 90.0, exclude_max=True), phi=st.floats(*repose_angle_range(RELEASE_MAP)))
def test_every_valid_slope_is_answered_or_refused_as_unsampled(store, theta, phi):
    outcome, what = ask(store, "theta", theta, {**INSIDE, "phi": phi}, on_outside="raise")
    assert outcome in ("answer", "outside"), what
    if outcome == "answer":
        assert_sound(what, INSIDE["r_star"])
        assert phi == pytest.approx(30.0)  # the one material the store sampled
    else:
        assert what.reasons and all(isinstance(r, str) and r for r in what.reasons)


# -- the command line -----------------------------------------------------------------------------------------

TEXT = st.one_of(st.sampled_from(["", "nan", "inf", "-inf", "-1", "0", "1", "0.5", "1e400", "1e-320", "9" * 30, "abc",
                                  "v0", "a\0b", " ", "progressive", "raise", "simulate", "quick", "tiny"]),
                 st.text(max_size=5))
RECOMMEND_FLAGS = ["--r-star", "--theta", "--phi", "--objective", "--probability", "--on-outside", "--fidelity",
                   "--workers", "--release", "--root"]


def run_cli(argv, capsys):
    try:
        code = designkit_main(argv)
    except SystemExit as exc:  # argparse refuses a value of the wrong type or choice, naming the flag
        code = exc.code
    out, err = capsys.readouterr()
    assert "Traceback" not in err
    return code, out, err


@pytest.mark.parametrize("flag", RECOMMEND_FLAGS)
@CLI_FUZZ
@given(text=TEXT)
@example(text="")
@example(text="1e-320")
def test_recommend_command(store, capsys, monkeypatch, tmp_path, flag, text):
    monkeypatch.chdir(tmp_path)  # a relative --root the fuzzer makes up lands in an empty folder
    values = {"--r-star": "0.5", "--theta": "35", "--phi": "30", "--root": str(store), "--on-outside": "raise",
              flag: text}
    if flag == "--probability":
        values["--objective"] = "full_retention"   # a parameter of that objective's rule
    argv = ["recommend", "--json"] + [x for kv in values.items() for x in kv]
    try:
        code, out, err = run_cli(argv, capsys)
    except FreshRunsRequested:
        assert flag in ("--theta", "--phi", "--on-outside") and values["--on-outside"] == "simulate"
        return
    assert code in (0, 2, 3), (code, err)
    if code == 2:
        name = flag.lstrip("-").replace("-", "_")
        assert err.startswith(("error:", "usage:")) and (flag in err or name in err or "store" in err), err
    elif code == 3:
        assert flag in ("--theta", "--phi") and "outside the region" in err
    else:
        rec = json.loads(out, parse_constant=lambda c: pytest.fail(f"{c} in the answer"))
        assert rec["s_min"] > 0 and rec["release"] == "v0"


@pytest.mark.parametrize("flag", ["--release", "--root", "--out"])
@CLI_FUZZ
@given(text=TEXT)
@example(text="")
@example(text="a\0b")
def test_select_command(store, capsys, monkeypatch, tmp_path, flag, text):
    import designkit.selection

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(designkit.selection, "compare_families",  # the cross-validation is not the point here
                        lambda table, keep=None: pd.DataFrame({"target": ["E_m"], "family": ["x"], "rmse": [0.1],
                                                                 "coverage_90_calibrated": [0.9]}))
    values = {"--root": str(store), flag: text}
    code, out, err = run_cli(["select"] + [x for kv in values.items() for x in kv], capsys)
    assert code in (0, 2), (code, err)
    if code == 2:
        assert err.startswith(("error:", "usage:")) and (flag in err or "release" in err or "store" in err), err
    else:
        assert "release v0 of store" in out
        assert flag != "--out" or (tmp_path / text).is_file()
