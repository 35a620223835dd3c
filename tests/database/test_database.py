"""Tests of the run store, its releases and the campaign runner.

The store tests write synthetic result dicts; the campaign tests run a fake scene with the real scene's
signature, so they do not depend on the engine. Fake outcomes are computed from the fake's inputs by a
rule stated in ``FakeScene``; the tests recompute what each stored number must be from the stored
inputs rather than from values copied out of the code. One slow test runs the real scene at the "smoke"
fidelity.

Tolerances: values that pass through Parquet unchanged are compared exactly (float64 round trips
bit for bit); sums recomputed from stored series use rel=1e-12.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import re
import multiprocessing
import os
import signal
import subprocess
import sys
import textwrap
import time
import uuid
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

import database
import dem
from database import MixedPhysicsError, ReleaseError, SchemaVersionError, Store, create_release, verify
from database.__main__ import main as cli_main
from database.campaign import RunQueue, plan_runs, run_campaign
from database.provenance import compute_run_id, run_id_of_result
from database.sweep import FIDELITIES, Sweep, SweepError, load_sweep, parse_sweep
from tests.conftest import synthetic_provenance

REPO = Path(__file__).resolve().parents[2]  # for child processes that import this module
EXACT = 1e-12

PROV = synthetic_provenance(physics_version=1)


# ---------------------------------------------------------------------------------------------------
# synthetic results for the store tests
# ---------------------------------------------------------------------------------------------------


def make_result(i: int, *, physics_version: int = 1, status: str = "ok", n_samples: int = 5) -> dict:
    """A result dict shaped like run_slit_dam's, distinct for each ``i``."""
    settings = {
        "theta": 10.0 + i, "phi": 30.0, "s_over_r": 4.0 + 0.5 * i, "seed": i, "fidelity": "quick",
        "no_barrier": False, "mu_s": 0.58, "mu_r": 0.068, "r": 0.05, "W": 1.9, "H": 1.35,
        "barrier_thickness": 0.2, "dt": 1e-4, "max_time": 100.0, "n_grains": 7640, "channel_length": 20.0,
        "k_n": 1e6, "restitution": 0.8, "gravity": [0.0, 0.0, -9.81],
    }
    t = [0.1 * k for k in range(n_samples)]
    return {
        "settings": settings, **dict(PROV, physics_version=physics_version),
        "host": "test-host", "start_utc": "2025-03-01T10:00:00Z", "end_utc": "2025-03-01T10:05:00+00:00",
        "wall_seconds": 300.0 + i, "particle_steps": 10_000 * (i + 1), "ended_by": "rest",
        "E_m": 0.1 * i, "E_K": 0.3 + 0.01 * i, "mechanism": "RPBI"[i % 4], "v_f": 4.0, "h_f": 0.4,
        "Fr": 4.0 / math.sqrt(9.81 * 0.4), "t0": 0.7, "m_tot": 1.0e4, "m_stop": 5.0e3, "m_base": 1.0e3,
        "t_stop": [0.5 * k if k < 7 else float("nan") for k in range(10)],
        "t_stop_z": [1.35 * (k + 0.5) / 10 for k in range(10)],
        "kinetic_energy": {"t": t, "K": [1000.0 * (i + 1) * math.exp(-x) for x in t]},
        "status": status, "error": None if status == "ok" else "synthetic failure",
        "n_contacts_max": 123 + i,  # an outcome the schema does not name
        "front_profile": [1.0, 2.0],  # a non-scalar outcome the schema does not name
    }


def _write_runs(root: str, first: int, count: int, start) -> None:
    """Append ``count`` results, one part each, once every writer is ready (runs in a child process)."""
    start.wait(60)
    store = Store(root)
    for i in range(first, first + count):
        store.append(make_result(i))


# ---------------------------------------------------------------------------------------------------
# store: round trip, ids, skipping
# ---------------------------------------------------------------------------------------------------


def test_append_and_load_round_trip(tmp_path):
    store = Store(tmp_path)
    results = [make_result(i) for i in range(3)]
    results[1]["E_K"] = float("nan")  # undefined outcome
    results[1]["m_base"] = None
    results[2]["mechanism"] = None
    ids = [store.append(r).run_id for r in results]

    runs = database.load(database.WORKING, root=tmp_path).set_index("run_id")
    assert sorted(runs.index) == sorted(ids)
    for run_id, result in zip(ids, results):
        row = runs.loc[run_id]
        for key in ("theta", "phi", "s_over_r", "seed", "fidelity", "no_barrier", "k_n", "dt", "W", "H"):
            assert row[key] == result["settings"][key], key
        assert row["restitution"] == result["settings"]["restitution"]  # unknown setting -> own column
        assert row["n_contacts_max"] == result["n_contacts_max"]  # unknown outcome -> own column
        assert row["particle_steps"] == result["particle_steps"]
        assert row["physics_version"] == 1 and row["git_commit"] == PROV["git_commit"]
        assert row["start_utc"] == pd.Timestamp("2025-03-01T10:00:00Z")
        assert row["status"] == "ok"
        assert json.loads(row["settings_json"]) == result["settings"]
    assert math.isnan(runs.loc[ids[1], "E_K"]) and math.isnan(runs.loc[ids[1], "m_base"])
    assert pd.isna(runs.loc[ids[2], "mechanism"])

    back = store.get_result(ids[0])
    original = results[0]
    for key, value in original.items():
        if key in ("start_utc", "end_utc"):
            assert pd.Timestamp(back[key]) == pd.Timestamp(value)
        elif key == "t_stop":
            assert np.array_equal(back[key], value, equal_nan=True)
        else:
            assert back[key] == value, key
    assert store.get_result(ids[1])["m_base"] is None

    ke = database.load_series("kinetic_energy", database.WORKING, root=tmp_path)
    for run_id, result in zip(ids, results):
        rows = ke[ke["run_id"] == run_id]
        assert rows["t"].tolist() == result["kinetic_energy"]["t"]
        assert rows["K"].tolist() == result["kinetic_energy"]["K"]
    ts = database.load_series("t_stop", database.WORKING, root=tmp_path)
    rows = ts[ts["run_id"] == ids[0]]
    assert rows["layer"].tolist() == list(range(10))
    assert rows["z"].tolist() == results[0]["t_stop_z"]
    assert np.array_equal(rows["t_stop"].to_numpy(), np.array(results[0]["t_stop"]), equal_nan=True)


def test_run_id_hashes_the_inputs_not_their_spelling():
    result = make_result(0)
    base = compute_run_id(result["settings"], **PROV)
    respelled = dict(result["settings"], theta=int(result["settings"]["theta"]), seed=np.int64(0),
                     mu_s=np.float64(0.58), gravity=(0.0, 0.0, -9.81))
    assert compute_run_id(respelled, **PROV) == base
    assert len(base) == 16 and int(base, 16) >= 0
    for key, value in (("physics_version", 2), ("git_dirty", True), ("git_commit", "1" * 40),
                       ("engine_version", "0.0-other")):
        assert compute_run_id(result["settings"], **dict(PROV, **{key: value})) != base, key
    assert compute_run_id(dict(result["settings"], s_over_r=4.5), **PROV) != base


def test_stored_run_is_skipped_and_failed_attempts_are_kept(tmp_path):
    store = Store(tmp_path)
    first = store.append(make_result(0))
    again = store.append(make_result(0))
    assert first.written and not again.written and again.run_id == first.run_id
    assert len(store.attempts()) == 1

    failed = store.append(make_result(1, status="failed"))
    retried = store.append(make_result(1))
    assert failed.written and retried.written and failed.run_id == retried.run_id
    attempts = store.attempts(failed.run_id)
    assert attempts["status"].tolist() == ["failed", "ok"]
    assert store.run_status() == {first.run_id: "ok", failed.run_id: "ok"}
    # a success is never shadowed by a later failure
    assert not store.append(make_result(1, status="failed")).written
    assert len(database.load(database.WORKING, root=tmp_path)) == 2


@pytest.mark.parametrize("change, named", [
    ({"E_m": float("-inf")}, "E_m is -inf"),
    ({"E_K": float("inf")}, "E_K is inf"),
    ({"ended_by": "error", "error": "NaN in the positions at step 12"}, "carries an error"),
    ({"ended_by": "max_steps"}, "ended_by is 'max_steps'"),
    ({"ended_by": None}, "ended_by is None"),
    ({"m_tot": 0.0}, "m_tot is 0.0"),
    ({"kinetic_energy": {"t": [0.0, 0.1], "K": [1.0, float("nan")]}}, "non-finite values"),
    ({"kinetic_energy": {"t": [0.0, 0.1], "K": [1.0, None]}}, "non-finite values"),
])
def test_a_run_marked_ok_that_blew_up_is_refused_and_nothing_is_written(tmp_path, change, named):
    store = Store(tmp_path)
    kept = store.append(make_result(0))
    with pytest.raises(ValueError, match=re.escape(named)):
        store.append({**make_result(1), **change})
    assert store.run_status() == {kept.run_id: "ok"}           # the earlier run is untouched, nothing added
    assert database.verify(tmp_path).ok
    # stored as what it is, a failed run, it is kept
    assert store.append({**make_result(1), **change, "status": "failed", "error": "blew up"}).written


def test_verify_flags_a_stored_run_marked_ok_that_blew_up(tmp_path, monkeypatch):
    import database.store

    # a part written by a store without the check (an older version of this code, say)
    monkeypatch.setattr(database.store, "problems_of_successful_run", lambda row, kinetic_energy=None: [])
    Store(tmp_path).append({**make_result(0), "E_m": float("inf"), "ended_by": "max_steps"})
    monkeypatch.undo()
    report = database.verify(tmp_path)
    assert not report.ok and any("marked ok but E_m is inf" in p for p in report.problems)
    assert any("ended_by is 'max_steps'" in p for p in report.problems)


def test_an_undefined_efficiency_is_not_garbage():
    from database.store import problems_of_successful_run

    row = {"no_barrier": False, "ended_by": "rest", "E_m": 0.4, "E_K": float("nan"), "m_tot": 1e4, "error": None}
    assert problems_of_successful_run(row) == []  # E_K undefined: the run ended before its window closed
    assert problems_of_successful_run({**row, "no_barrier": True, "E_m": None, "E_K": None}) == []
    assert problems_of_successful_run({**row, "E_K": float("inf")}) == ["E_K is inf"]


def test_two_processes_writing_at_once_lose_nothing(tmp_path):
    ctx = multiprocessing.get_context("spawn")
    start = ctx.Barrier(3)  # both writers and this process: the writes begin together
    writers = [ctx.Process(target=_write_runs, args=(str(tmp_path), k * 100, 12, start)) for k in range(2)]
    for w in writers:
        w.start()
    start.wait(60)
    for w in writers:
        w.join(60)
        assert w.exitcode == 0
    runs = database.load(database.WORKING, root=tmp_path)
    expected = {run_id_of_result(make_result(i)) for k in range(2) for i in range(k * 100, k * 100 + 12)}
    assert set(runs["run_id"]) == expected and len(runs) == 24
    assert len(database.load_series("kinetic_energy", database.WORKING, root=tmp_path)) == 24 * 5
    assert verify(tmp_path).ok


_KILLED_WRITER = textwrap.dedent("""
    import pathlib, sys, time
    sys.path.insert(0, sys.argv[1])
    from tests.database import test_database as t
    import database.store as store_module
    root, marker, mode = sys.argv[2:5]
    store = store_module.Store(root)
    for i in range(3):
        store.append(t.make_result(i))

    def stall():
        pathlib.Path(marker).write_text("stalled")
        time.sleep(120)

    if mode == "before_rename":
        store_module._publish = lambda tmp, final: stall()
    else:  # leave a half-written Parquet file behind
        write_table = store_module.pq.write_table
        def half_write(table, path, **kw):
            write_table(table, path, **kw)
            data = pathlib.Path(path).read_bytes()
            pathlib.Path(path).write_bytes(data[: len(data) // 2])
            stall()
        store_module.pq.write_table = half_write
    store.append(t.make_result(3))
    """)


@pytest.mark.parametrize("mode", ["before_rename", "mid_file"])
def test_writer_killed_mid_write_loses_no_earlier_run(tmp_path, mode):
    root, marker = tmp_path / "store", tmp_path / "marker"
    writer = subprocess.Popen([sys.executable, "-c", _KILLED_WRITER, str(REPO), str(root), str(marker), mode])
    try:
        deadline = time.monotonic() + 60
        while not marker.exists():
            assert writer.poll() is None, "writer ended before reaching the stall"
            assert time.monotonic() < deadline, "writer never reached the stall"
            time.sleep(0.05)
        os.kill(writer.pid, signal.SIGKILL)
        writer.wait(30)
    finally:
        if writer.poll() is None:
            writer.kill()
    assert writer.returncode == -signal.SIGKILL

    store = Store(root)
    earlier = {run_id_of_result(make_result(i)) for i in range(3)}
    assert set(database.load(database.WORKING, root=root)["run_id"]) == earlier
    report = verify(root)
    assert report.ok, report.summary()
    assert len(report.warnings) == 1 and "temporary" in report.warnings[0]
    # the store takes new runs, and the killed writer's leftover can be cleared
    store.append(make_result(3))
    assert len(database.load(database.WORKING, root=root)) == 4
    assert len(store.remove_stale_temporaries()) == 1
    assert verify(root).warnings == []


# ---------------------------------------------------------------------------------------------------
# verify
# ---------------------------------------------------------------------------------------------------


def test_verify_detects_a_corrupted_part_file(tmp_path):
    store = Store(tmp_path)
    parts = [store.append(make_result(i)).part for i in range(2)]
    create_release(store, "v0")
    assert verify(tmp_path).ok
    path = tmp_path / "parts" / parts[1] / "kinetic_energy.parquet"
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF  # one flipped byte, file size unchanged
    path.write_bytes(bytes(data))

    report = verify(tmp_path)
    assert not report.ok
    checksum = [p for p in report.problems if "checksum" in p]
    assert any(parts[1] in p and "part.json" in p for p in checksum)
    assert any(parts[1] in p and "release manifest" in p for p in checksum)
    assert not any(parts[0] in p for p in report.problems)
    assert cli_main(["verify", "--root", str(tmp_path)]) == 1


def test_verify_detects_a_schema_mismatch(tmp_path):
    store = Store(tmp_path)
    part = store.append(make_result(0)).part
    assert cli_main(["verify", "--root", str(tmp_path)]) == 0
    folder = tmp_path / "parts" / part
    table = pq.read_table(folder / "runs.parquet")
    column = table.schema.get_field_index("theta")
    table = table.set_column(column, "theta", pa.array([str(v) for v in table["theta"].to_pylist()]))
    pq.write_table(table, folder / "runs.parquet")
    # keep the recorded checksum consistent, so that only the schema check can notice
    meta = json.loads((folder / "part.json").read_text())
    meta["files"]["runs.parquet"] = hashlib.sha256((folder / "runs.parquet").read_bytes()).hexdigest()
    (folder / "part.json").write_text(json.dumps(meta))

    report = verify(tmp_path)
    assert [p for p in report.problems if "checksum" in p] == []
    assert any("'theta'" in p and "string" in p and "double" in p for p in report.problems)


def test_store_of_another_schema_version_is_refused(tmp_path):
    store = Store(tmp_path)
    store.append(make_result(0))
    meta = json.loads(store.meta_path.read_text())
    meta["schema_version"] = database.SCHEMA_VERSION + 1
    store.meta_path.write_text(json.dumps(meta))
    assert any("schema version" in p for p in verify(tmp_path).problems)
    with pytest.raises(SchemaVersionError):
        database.load(database.WORKING, root=tmp_path)
    with pytest.raises(SchemaVersionError):
        store.append(make_result(1))


# ---------------------------------------------------------------------------------------------------
# releases
# ---------------------------------------------------------------------------------------------------


def test_releases_newest_by_default_and_older_still_readable(tmp_path):
    store = Store(tmp_path)
    first = {store.append(make_result(i)).run_id for i in range(2)}
    v0 = create_release(store, "v0", note="development release")
    later = {store.append(make_result(i)).run_id for i in range(2, 5)}
    store.append(make_result(5, status="failed"))
    create_release(store, "v1")

    assert set(database.load(root=tmp_path)["run_id"]) == first | later  # v1, failed run left out
    assert set(database.load("v0", root=tmp_path)["run_id"]) == first
    assert set(database.load_series("t_stop", root=tmp_path)["run_id"]) == first | later
    assert set(database.load_series("kinetic_energy", "v0", root=tmp_path)["run_id"]) == first

    manifest = json.loads((tmp_path / "releases" / "v0.json").read_text())
    assert manifest == v0
    assert manifest["note"] == "development release" and manifest["physics_version"] == 1
    assert manifest["schema_version"] == database.SCHEMA_VERSION
    assert {r["run_id"] for r in manifest["runs"]} == first
    for rel_path, digest in manifest["files"].items():
        assert hashlib.sha256((tmp_path / rel_path).read_bytes()).hexdigest() == digest
    assert len(manifest["files"]) == 3 * len(first)  # three tables per part, one part per run here

    with pytest.raises(ReleaseError, match="already exists"):
        create_release(store, "v0")
    with pytest.raises(ReleaseError, match="no release 'v9'"):
        database.load("v9", root=tmp_path)


def test_release_leaves_out_runs_superseded_by_a_longer_time_limit(tmp_path):
    store = Store(tmp_path)
    short = make_result(0)
    short["settings"]["max_time"] = 60.0
    short["ended_by"] = "max_time"
    long = make_result(0)
    long["settings"]["max_time"] = 150.0
    same_again = make_result(0)  # equal settings, another commit: both kept
    same_again["settings"]["max_time"] = 150.0
    same_again["git_commit"] = "1" * 40
    other = make_result(1)
    other["settings"]["max_time"] = 60.0  # no longer run of its experiment: kept
    ids = {name: store.append(run).run_id for name, run in
           (("short", short), ("long", long), ("same_again", same_again), ("other", other))}
    manifest = create_release(store, "v1")
    assert {r["run_id"] for r in manifest["runs"]} == {ids["long"], ids["same_again"], ids["other"]}
    assert manifest["superseded"] == [{"run_id": ids["short"], "by": sorted([ids["long"], ids["same_again"]])}]
    assert set(database.load("v1", root=tmp_path)["run_id"]) == {ids["long"], ids["same_again"], ids["other"]}


def test_load_without_any_release_says_how_to_make_one(tmp_path):
    Store(tmp_path).append(make_result(0))
    with pytest.raises(ReleaseError, match="no release"):
        database.load(root=tmp_path)
    assert cli_main(["release", "v0", "--root", str(tmp_path), "--note", "first"]) == 0
    assert len(database.load(root=tmp_path)) == 1


def test_physics_versions_are_never_mixed(tmp_path):
    store = Store(tmp_path)
    v1 = {store.append(make_result(i, physics_version=1)).run_id for i in range(2)}
    v2 = {store.append(make_result(i, physics_version=2)).run_id for i in range(3)}
    assert not v1 & v2  # the physics version is part of the run's identity

    with pytest.raises(MixedPhysicsError, match=r"\[1, 2\]"):
        create_release(store, "v0")
    with pytest.raises(MixedPhysicsError, match="physics_version"):
        database.load(database.WORKING, root=tmp_path)
    assert cli_main(["release", "v0", "--root", str(tmp_path)]) == 2

    create_release(store, "v0", physics_version=2)
    runs = database.load(root=tmp_path)
    assert set(runs["run_id"]) == v2 and set(runs["physics_version"]) == {2}
    with pytest.raises(MixedPhysicsError):
        database.load("v0", root=tmp_path, physics_version=1)
    assert set(database.load(database.WORKING, root=tmp_path, physics_version=1)["run_id"]) == v1


# ---------------------------------------------------------------------------------------------------
# campaign with a fake scene
# ---------------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class FakeParameters:
    """Stand-in for SlitDamParameters with the same keywords and resolved settings."""

    theta: float
    phi: float
    s_over_r: float
    seed: int
    fidelity: str
    no_barrier: bool
    dt: float = 1e-4
    max_time: float = 10.0
    n_grains: int = 50
    channel_length: float = 2.0
    mu_s: float = 0.58
    mu_r: float = 0.068
    r: float = 0.05
    W: float = 1.9
    H: float = 1.35
    barrier_thickness: float = 0.2
    k_n: float = 1e6

    def __post_init__(self):
        if self.fidelity not in FIDELITIES:
            raise ValueError(f"unknown fidelity {self.fidelity!r}")


@dataclasses.dataclass(frozen=True)
class FakeScene:
    """A scene with run_slit_dam's signature whose outcomes follow simple stated rules.

    K(t) = A exp(-t) at t = 0, 0.1, ... 0.9 s with A = 100 theta for the undisturbed run and
    A = 100 theta s_over_r / 10 with a barrier; E_K = 1 - sum(K) / sum(K_undisturbed);
    m_stop = 10 (undisturbed) or 100 - 5 s_over_r; m_base = undisturbed m_stop; E_m by Eq. 9 with
    m_tot = 100. It raises if a barrier run does not get the matching undisturbed result, or if the
    settings match every item of ``fail_when``. Each call leaves a file in ``log_dir``.
    """

    provenance: dict
    log_dir: str | None = None
    delay: float = 0.0
    fail_when: tuple = ()

    def __call__(self, params, out_dir, *, threads=1, progress=False, undisturbed=None):
        assert threads == 1 and not progress
        settings = dataclasses.asdict(params)
        if self.log_dir:
            Path(self.log_dir, f"{uuid.uuid4().hex}.call").write_text(json.dumps(settings))
        time.sleep(self.delay)
        if self.fail_when and all(settings[k] == v for k, v in self.fail_when):
            raise RuntimeError("fake failure for " + ", ".join(f"{k}={v}" for k, v in self.fail_when))
        t = [0.1 * k for k in range(10)]
        if params.no_barrier:
            if undisturbed is not None:
                raise AssertionError("an undisturbed run was given a reference")
            amplitude, m_stop, outcomes = 100.0 * params.theta, 10.0, {"E_K": float("nan"), "E_m": float("nan")}
        else:
            ref = undisturbed["settings"]
            if not ref["no_barrier"] or any(ref[k] != settings[k] for k in ("theta", "phi", "seed", "mu_s")):
                raise AssertionError(f"barrier run got the wrong reference {ref}")
            amplitude, m_stop = 100.0 * params.theta * params.s_over_r / 10.0, 100.0 - 5.0 * params.s_over_r
            m_base = undisturbed["m_stop"]
            outcomes = {"E_m": (m_stop - m_base) / (100.0 - m_base)}
        k = [amplitude * math.exp(-x) for x in t]
        if not params.no_barrier:
            outcomes["E_K"] = 1.0 - sum(k) / sum(undisturbed["kinetic_energy"]["K"])
        result = {
            "settings": settings, **self.provenance, "host": "fake", "start_utc": "2025-01-01T00:00:00Z",
            "end_utc": "2025-01-01T00:00:01Z", "wall_seconds": self.delay, "particle_steps": 10 * params.n_grains,
            "ended_by": "rest", "mechanism": None if params.no_barrier else "P", "v_f": 1.0, "h_f": 0.2,
            "Fr": 1.0 / math.sqrt(9.81 * 0.2), "t0": 0.3, "m_tot": 100.0, "m_stop": m_stop,
            "m_base": None if params.no_barrier else undisturbed["m_stop"], **outcomes,
            "t_stop": [float("nan")] * 10, "t_stop_z": [0.135 * (j + 0.5) for j in range(10)],
            "kinetic_energy": {"t": t, "K": k}, "status": "ok", "error": None,
        }
        (Path(out_dir) / "result.json").write_text(json.dumps(result))
        return result


SWEEP = """
name = "test"
fidelity = "smoke"
[grid]
theta = [20.0, 30.0]
phi = 30.0
s_over_r = [4.0, 6.0]
seed = [1]
"""


def _calls(log_dir: Path) -> list[dict]:
    return [json.loads(p.read_text()) for p in sorted(log_dir.glob("*.call"))]


def _check_campaign_store(root: Path, sweep_text: str) -> pd.DataFrame:
    """Assert that the store holds every run of the sweep with outcomes consistent with its references."""
    sweep = parse_sweep(sweep_text)
    runs = database.load(database.WORKING, root=root)
    barrier, reference = runs[~runs["no_barrier"]], runs[runs["no_barrier"]]
    assert len(barrier) == len(sweep.points)
    assert len(reference) == len({(p["theta"], p["phi"], p["seed"]) for p in sweep.points})
    assert set(runs["status"]) == {"ok"}
    ke = database.load_series("kinetic_energy", database.WORKING, root=root).groupby("run_id")["K"].sum()
    for _, row in barrier.iterrows():
        ref = reference[(reference["theta"] == row["theta"]) & (reference["phi"] == row["phi"])
                        & (reference["seed"] == row["seed"])]
        assert len(ref) == 1
        ref = ref.iloc[0]
        assert row["E_K"] == pytest.approx(1.0 - ke[row["run_id"]] / ke[ref["run_id"]], rel=EXACT)
        assert row["m_base"] == ref["m_stop"]
        assert row["E_m"] == pytest.approx((row["m_stop"] - ref["m_stop"]) / (row["m_tot"] - ref["m_stop"]),
                                           rel=EXACT)
    return runs


def _campaign(root, log_dir, **kwargs):
    scene = kwargs.pop("scene", None) or FakeScene(PROV, log_dir=str(log_dir))
    return run_campaign(parse_sweep(kwargs.pop("sweep", SWEEP)), root=root, scene_fn=scene,
                        parameters_cls=FakeParameters, provenance=PROV, progress=False, **kwargs)


def test_campaign_on_a_process_pool_runs_each_missing_run_once(tmp_path):
    log = tmp_path / "log"
    log.mkdir()
    report = _campaign(tmp_path / "store", log, workers=2)
    assert report.planned == 6 and report.skipped == 0 and len(report.succeeded) == 6 and not report.failed
    runs = _check_campaign_store(tmp_path / "store", SWEEP)
    calls = _calls(log)
    assert len(calls) == 6
    # the store holds exactly the runs the scene was asked for
    assert {compute_run_id(c, **PROV) for c in calls} == set(runs["run_id"])
    again = _campaign(tmp_path / "store", log, workers=2)
    assert again.skipped == 6 and not again.succeeded and len(_calls(log)) == 6
    assert verify(tmp_path / "store").ok


def test_campaign_on_a_dask_local_cluster(tmp_path):
    distributed = pytest.importorskip("distributed")
    log = tmp_path / "log"
    log.mkdir()
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        report = _campaign(tmp_path / "store", log, client=client)
    assert len(report.succeeded) == 6 and not report.failed
    _check_campaign_store(tmp_path / "store", SWEEP)
    assert len(_calls(log)) == 6


_INTERRUPTED_CAMPAIGN = textwrap.dedent("""
    import sys
    sys.path.insert(0, sys.argv[1])
    from tests.database import test_database as t
    from database.campaign import run_campaign
    from database.sweep import parse_sweep
    run_campaign(parse_sweep(t.LONG_SWEEP), root=sys.argv[2], workers=0, progress=False, provenance=t.PROV,
                 scene_fn=t.FakeScene(t.PROV, delay=0.5), parameters_cls=t.FakeParameters)
    """)

LONG_SWEEP = """
fidelity = "smoke"
[grid]
theta = [20.0, 25.0]
phi = 30.0
s_over_r = [3.0, 4.0, 5.0, 6.0]
seed = 0
"""


def test_campaign_resumes_after_being_killed(tmp_path):
    root, log = tmp_path / "store", tmp_path / "log"
    log.mkdir()
    runner = subprocess.Popen([sys.executable, "-c", _INTERRUPTED_CAMPAIGN, str(REPO), str(root)])
    try:
        deadline = time.monotonic() + 60
        while len(Store(root).run_status()) < 3:
            assert runner.poll() is None, "campaign ended before it could be interrupted"
            assert time.monotonic() < deadline
            time.sleep(0.05)
        os.kill(runner.pid, signal.SIGKILL)
        runner.wait(30)
    finally:
        if runner.poll() is None:
            runner.kill()
    before = set(Store(root).run_status())
    total = len(plan_runs(parse_sweep(LONG_SWEEP), FakeParameters, PROV))
    assert 3 <= len(before) < total == 10

    report = _campaign(root, log, sweep=LONG_SWEEP, workers=0)
    assert report.skipped == len(before) and len(report.succeeded) == total - len(before)
    assert {compute_run_id(c, **PROV) for c in _calls(log)}.isdisjoint(before)  # nothing done twice
    _check_campaign_store(root, LONG_SWEEP)
    assert Store(root).attempts()["run_id"].is_unique
    assert verify(root).ok


def test_failed_run_is_recorded_and_retried_on_request(tmp_path):
    root, log = tmp_path / "store", tmp_path / "log"
    log.mkdir()
    failing = FakeScene(PROV, log_dir=str(log), fail_when=(("theta", 30.0), ("s_over_r", 6.0)))
    report = _campaign(root, log, scene=failing, workers=0)
    assert len(report.failed) == 1 and len(report.succeeded) == 5
    (failed_id, error), = report.failed.items()
    assert "fake failure for theta=30.0, s_over_r=6.0" in error
    runs = database.load(database.WORKING, root=root, include_failed=True).set_index("run_id")
    assert runs.loc[failed_id, "status"] == "failed" and "fake failure" in runs.loc[failed_id, "error"]
    assert (runs.loc[failed_id, "theta"], runs.loc[failed_id, "s_over_r"]) == (30.0, 6.0)
    assert failed_id not in set(database.load(database.WORKING, root=root)["run_id"])

    calls = len(_calls(log))
    assert _campaign(root, log, scene=failing, workers=0).skipped == 6  # not retried unasked
    assert len(_calls(log)) == calls
    retry = _campaign(root, log, workers=0, retry_failed=True)
    assert retry.succeeded == [failed_id] and len(_calls(log)) == calls + 1
    assert Store(root).attempts(failed_id)["status"].tolist() == ["failed", "ok"]
    _check_campaign_store(root, SWEEP)


def test_failed_reference_fails_its_barrier_runs_without_running_them(tmp_path):
    root, log = tmp_path / "store", tmp_path / "log"
    log.mkdir()
    report = _campaign(root, log, scene=FakeScene(PROV, log_dir=str(log), fail_when=(("no_barrier", True),)),
                       workers=0)
    assert len(report.failed) == 6 and not report.succeeded
    assert all(c["no_barrier"] for c in _calls(log)) and len(_calls(log)) == 2
    runs = database.load(database.WORKING, root=root, include_failed=True)
    refs = set(runs.loc[runs["no_barrier"], "run_id"])
    for _, row in runs[~runs["no_barrier"]].iterrows():
        assert any(ref in row["error"] for ref in refs)
    retry = _campaign(root, log, workers=0, retry_failed=True)
    assert len(retry.succeeded) == 6
    _check_campaign_store(root, SWEEP)


def _recording_scene(order):
    """A FakeScene that appends (theta, seed, no_barrier, s_over_r) of each run it is asked for to ``order``."""
    scene = FakeScene(PROV)

    def recording(params, out_dir, **kwargs):
        order.append((params.theta, params.seed, params.no_barrier, params.s_over_r))
        return scene(params, out_dir, **kwargs)
    return recording


def _lines(sweep_text):
    """The (theta, seed) of the sweep's lines in plan order, and each line's barrier openings in plan order."""
    plan = plan_runs(parse_sweep(sweep_text), FakeParameters, PROV)
    lines = [(p.settings["theta"], p.settings["seed"]) for p in plan if p.settings["no_barrier"]]
    openings = {line: [p.settings["s_over_r"] for p in plan if not p.settings["no_barrier"]
                       and (p.settings["theta"], p.settings["seed"]) == line] for line in lines}
    return lines, openings


def test_campaign_completes_each_line_before_the_next_reference(tmp_path):
    # one run at a time: each reference is followed by its own barrier runs before the next reference starts
    order = []
    sweep = SWEEP.replace("seed = [1]", "seed = [1, 2]")
    report = _campaign(tmp_path / "store", tmp_path, sweep=sweep, scene=_recording_scene(order), workers=0)
    assert len(report.succeeded) == 12 and len(order) == 12
    lines, openings = _lines(sweep)
    assert len(lines) == 4
    expected = []
    for theta, seed in lines:
        expected.append((theta, seed, True, 4.0))
        expected += [(theta, seed, False, s) for s in openings[(theta, seed)]]
    assert order == expected
    _check_campaign_store(tmp_path / "store", sweep)


def test_a_resumed_campaign_finishes_the_line_it_cut_first(tmp_path):
    # a first campaign stored the first line's reference and one of its two barrier runs (a sub-sweep of the
    # same points gives the same run ids); the full campaign then starts with that line's other barrier run
    sweep = SWEEP.replace("seed = [1]", "seed = [1, 2]")
    lines, openings = _lines(sweep)
    (theta, seed), done = lines[0], openings[lines[0]][0]
    first = _campaign(tmp_path / "store", tmp_path, workers=0, scene=_recording_scene([]),
                      sweep=SWEEP.replace("theta = [20.0, 30.0]", f"theta = [{theta}]")
                      .replace("s_over_r = [4.0, 6.0]", f"s_over_r = [{done}]")
                      .replace("seed = [1]", f"seed = [{seed}]"))
    assert len(first.succeeded) == 2
    order = []
    report = _campaign(tmp_path / "store", tmp_path, sweep=sweep, scene=_recording_scene(order), workers=0)
    assert report.skipped == 2 and len(order) == 10
    rest = [s for s in openings[lines[0]] if s != done]
    assert order[:len(rest)] == [(theta, seed, False, s) for s in rest]
    assert [(th, se) for th, se, no_barrier, _ in order if no_barrier] == lines[1:]
    _check_campaign_store(tmp_path / "store", sweep)


def test_run_queue_keeps_lines_in_order_with_several_workers():
    # two workers: both first references start; the second line's reference finishes first, then the first's.
    # The first line's barrier runs still all start before the second line's, and the third reference only
    # when no barrier run of an earlier line is waiting.
    sweep = parse_sweep(SWEEP.replace("theta = [20.0, 30.0]", "theta = [20.0, 30.0, 40.0]"))
    plan = plan_runs(sweep, FakeParameters, PROV)
    refs = [p for p in plan if p.reference is None]
    of = {r.run_id: [p for p in plan if p.reference == r.run_id] for r in refs}
    queue = RunQueue(plan)
    for ref in reversed(refs):  # pushed in any order, popped in the plan's
        queue.push(ref)
    assert [queue.pop(), queue.pop()] == refs[:2]
    for p in of[refs[1].run_id] + of[refs[0].run_id]:  # the second line's reference finished first
        queue.push(p)
    started = [queue.pop() for _ in range(len(queue))]
    assert started == of[refs[0].run_id] + of[refs[1].run_id] + [refs[2]]


def test_references_are_planned_once_per_theta_phi_seed():
    sweep = parse_sweep(SWEEP.replace("seed = [1]", "seed = [1, 2]"))
    plan = plan_runs(sweep, FakeParameters, PROV)
    references = [p for p in plan if p.settings["no_barrier"]]
    assert len(references) == 2 * 2 and len(plan) == 4 + 2 * 2 * 2
    first_barrier = next(i for i, p in enumerate(plan) if not p.settings["no_barrier"])
    assert all(p.settings["no_barrier"] for p in plan[:first_barrier])  # references come first
    # without reference_s_over_r or a default in the parameters, references use the sweep's smallest opening
    assert {p.settings["s_over_r"] for p in references} == {4.0}
    for p in plan[first_barrier:]:
        ref = next(r for r in references if r.run_id == p.reference)
        assert (ref.settings["theta"], ref.settings["seed"]) == (p.settings["theta"], p.settings["seed"])
    explicit = parse_sweep('reference_s_over_r = 5.0\n' + SWEEP)
    assert {p.settings["s_over_r"] for p in plan_runs(explicit, FakeParameters, PROV) if p.reference is None} == {5.0}

    @dataclasses.dataclass(frozen=True, kw_only=True)
    class WithDefaultOpening(FakeParameters):
        s_over_r: float = 3.0

    by_default = plan_runs(sweep, WithDefaultOpening, PROV)
    assert {p.settings["s_over_r"] for p in by_default if p.reference is None} == {3.0}


# ---------------------------------------------------------------------------------------------------
# sweep files
# ---------------------------------------------------------------------------------------------------

_GRID = '[grid]\ntheta = [30.0]\nphi = 30.0\ns_over_r = 4\nseed = 0\n'


@pytest.mark.parametrize("text, expected", [
    (_GRID, ["missing key 'fidelity'", "smoke, tiny, quick, standard, paper"]),
    ('fidelity = "fast"\n' + _GRID, ["'fidelity' = 'fast'", "smoke, tiny, quick, standard, paper"]),
    ('fidelity = "quick"\n', ["exactly one of [grid]", "[[points]]"]),
    ('fidelity = "quick"\nseeds = [1]\n' + _GRID, ["unknown key 'seeds'", "fidelity"]),
    ('fidelity = "quick"\n' + _GRID + "thta = 3\n", ["[grid]", "unknown key 'thta'", "allowed keys: theta"]),
    ('fidelity = "quick"\n' + _GRID.replace("theta = [30.0]", "theta = []"), ["'theta' is an empty list"]),
    ('fidelity = "quick"\n' + _GRID.replace("theta = [30.0]", "theta = [30.0, 95.0]"),
     ["'theta' = 95.0", "out of range", "0.0 <= theta < 90.0", "deg"]),
    ('fidelity = "quick"\n' + _GRID.replace("seed = 0", "seed = 1.5"), ["'seed' = 1.5", "integer"]),
    ('fidelity = "quick"\n' + _GRID.replace("phi = 30.0", 'phi = "steep"'), ["'phi' = 'steep'", "number"]),
    ('fidelity = "quick"\n' + _GRID.replace("seed = 0\n", ""), ["missing required key 'seed'"]),
    ('fidelity = "quick"\n[[points]]\ntheta = 30.0\nphi = 30.0\ns_over_r = 4.0\n',
     ["[[points]] #1", "missing required key 'seed'"]),
    ('fidelity = "quick"\n' + _GRID + '[[points]]\ntheta = 1.0\n', ["both were given"]),
    ('fidelity = "quick"\n[grid\n', ["not valid TOML"]),
])
def test_sweep_validation_errors_name_the_key_and_what_is_allowed(text, expected):
    with pytest.raises(SweepError) as info:
        parse_sweep(text, source="bad.toml")
    message = str(info.value)
    assert message.startswith("bad.toml: ")
    for fragment in expected:
        assert fragment in message, (fragment, message)


def test_sweep_takes_the_scenes_extremes_and_names_a_rejected_reference():
    closed = parse_sweep('fidelity = "quick"\n[grid]\ntheta = 0.0\nphi = 30.0\ns_over_r = 0.0\nseed = 1\n')
    assert closed.points[0]["s_over_r"] == 0.0 and closed.points[0]["theta"] == 0.0
    plan = plan_runs(closed, provenance=PROV)
    assert [p.params.no_barrier for p in plan] == [True, False]
    steep = parse_sweep('fidelity = "quick"\n[grid]\ntheta = 20.0\nphi = 40.0\ns_over_r = 4.0\nseed = 1\n')
    with pytest.raises(SweepError, match=r"the undisturbed reference run of point .*'phi': 40\.0.*phi must lie"):
        plan_runs(steep, provenance=PROV)


def test_sweep_grid_and_points_expand_to_the_same_points():
    grid = parse_sweep('fidelity = "paper"\n[grid]\ntheta = [20, 30]\nphi = 30\ns_over_r = [4, 5, 6]\n'
                       'seed = [0, 1]\nmax_time = 120\n')
    assert len(grid.points) == 2 * 3 * 2
    assert all(isinstance(p["theta"], float) and isinstance(p["seed"], int) for p in grid.points)
    points = "\n".join(f"[[points]]\ntheta = {p['theta']}\nphi = {p['phi']}\ns_over_r = {p['s_over_r']}\n"
                       f"seed = {p['seed']}\nmax_time = {p['max_time']}" for p in grid.points)
    listed = parse_sweep('fidelity = "paper"\n' + points + "\n" + points)  # every point twice
    assert listed.points == grid.points


_POINT = {"theta": 30.0, "phi": 30.0, "s_over_r": 4.0, "seed": 0}


@pytest.mark.parametrize("change, expected", [
    ({"fidelity": "fast"}, ["'fidelity' = 'fast'", "smoke, tiny, quick, standard, paper"]),
    ({"fidelity": None}, ["missing key 'fidelity'", "smoke, tiny, quick, standard, paper"]),
    ({"name": 3}, ["key 'name' must be a string"]),
    ({"reference_s_over_r": -1}, ["'reference_s_over_r' = -1.0", "out of range", "0.0 <= reference_s_over_r"]),
    ({"points": []}, ["[[points]] must be a non-empty list", "a non-empty sequence of dicts"]),
    ({"points": _POINT}, ["[[points]] must be a non-empty list"]),
    ({"points": [_POINT, dict(_POINT, thta=3.0)]}, ["[[points]] #2", "unknown key 'thta'", "allowed keys: theta"]),
    ({"points": [dict(_POINT, theta=95.0)]}, ["'theta' = 95.0", "out of range", "0.0 <= theta < 90.0", "deg"]),
    ({"points": [dict(_POINT, phi=0.0)]}, ["'phi' = 0.0", "out of range", "0.0 < phi < 90.0", "deg"]),
    ({"points": [dict(_POINT, seed=1.5)]}, ["'seed' = 1.5", "integer"]),
    ({"points": [dict(_POINT, phi="steep")]}, ["'phi' = 'steep'", "number"]),
    ({"points": [dict(_POINT, k_n=True)]}, ["'k_n' = True", "number with 0.0 < k_n <= 1000000000000.0 [N/m]"]),
    ({"points": [_POINT, {k: v for k, v in _POINT.items() if k != "seed"}]},
     ["[[points]] #2", "missing required key 'seed'", "required keys: theta, phi, s_over_r, seed"]),
])
def test_a_sweep_built_in_python_is_refused_naming_the_key_and_what_is_allowed(change, expected):
    with pytest.raises(SweepError) as info:
        Sweep(**{"name": "direct", "fidelity": "quick", "points": [_POINT], "source": "built.py", **change})
    message = str(info.value)
    assert message.startswith("built.py: ")
    for fragment in expected:
        assert fragment in message, (fragment, message)


def test_a_sweep_built_in_python_equals_the_parsed_one():
    parsed = parse_sweep('name = "direct"\nfidelity = "quick"\nreference_s_over_r = 4\n'
                         '[grid]\ntheta = [20, 30]\nphi = 30\ns_over_r = [4, 6.5]\nseed = 1\n')
    # ints for floats, a float and a numpy integer for the integer seed, every point twice
    given = [{"theta": theta, "phi": 30, "s_over_r": s_over_r, "seed": seed}
             for theta in (20, 30) for s_over_r, seed in ((4, 1.0), (6.5, np.int64(1)))] * 2
    built = Sweep(name="direct", fidelity="quick", points=given, reference_s_over_r=4)
    assert built == parsed and len(built.points) == 4
    assert isinstance(built.points, tuple) and isinstance(built.reference_s_over_r, float)
    for point in built.points:
        assert all(type(point[k]) is float for k in ("theta", "phi", "s_over_r")) and type(point["seed"]) is int
    assert type(given[0]["theta"]) is int and type(given[0]["seed"]) is float  # the caller's points as given
    assert plan_runs(built, FakeParameters, PROV) == plan_runs(parsed, FakeParameters, PROV)


def test_shipped_sweep_files_are_valid():
    # planned with the scene's own parameters (planning builds them, it runs nothing): a sweep of an earlier
    # physics version (the v0 block's files state physics_version = 2) takes that version's readings and friction
    from dem.scenes.slit_dam import SlitDamParameters
    shipped = sorted((Path(database.__file__).parent / "sweeps").glob("*.toml"))
    assert shipped
    for path in shipped:
        sweep = load_sweep(path)
        runs = plan_runs(sweep, SlitDamParameters, PROV)
        assert sweep.points and runs
        assert {run.params.physics_version for run in runs} == {sweep.physics_version or dem.PHYSICS_VERSION}, path


def test_cli_rejects_a_bad_sweep_file_and_lists_the_store(tmp_path, capsys):
    sweep = tmp_path / "sweep.toml"
    sweep.write_text('fidelity = "fast"\n' + _GRID)
    assert cli_main(["campaign", str(sweep), "--root", str(tmp_path / "store")]) == 2
    assert "allowed values" in capsys.readouterr().err
    store = Store(tmp_path / "store")
    ids = [store.append(make_result(i)).run_id for i in range(2)]
    store.append(make_result(2, status="failed"))
    assert cli_main(["release", "v0", "--root", str(store.root), "--note", "development release"]) == 0
    assert cli_main(["list", "--runs", "--root", str(store.root)]) == 0
    out = capsys.readouterr().out
    assert "3 runs (2 ok, 1 failed)" in out and "release v0" in out and "development release" in out
    assert all(run_id in out for run_id in ids)
    assert cli_main(["schema"]) == 0
    assert f"version {database.SCHEMA_VERSION}" in capsys.readouterr().out


def test_cli_refuses_negative_workers_and_a_missing_store_writing_nothing(tmp_path, capsys):
    sweep = tmp_path / "sweep.toml"
    sweep.write_text('fidelity = "quick"\n' + _GRID)
    with pytest.raises(SystemExit) as info:
        cli_main(["campaign", str(sweep), "--workers", "-1", "--root", str(tmp_path / "store")])
    assert info.value.code == 2 and "--workers: must be an integer >= 0" in capsys.readouterr().err
    assert not (tmp_path / "store").exists()
    with pytest.raises(ValueError, match="workers must be an integer >= 0"):
        run_campaign(sweep, root=tmp_path / "store", workers=-1)
    assert not (tmp_path / "store").exists()
    for command in ("verify", "list"):
        assert cli_main([command, "--root", str(tmp_path / "no-such-store")]) == 2
        assert "no such store folder" in capsys.readouterr().err



# ---------------------------------------------------------------------------------------------------
# the real scene
# ---------------------------------------------------------------------------------------------------


@pytest.mark.slow
def test_campaign_with_the_real_scene_at_smoke_fidelity(tmp_path):
    pytest.importorskip("dem.scenes.slit_dam")
    sweep = parse_sweep('fidelity = "smoke"\n[grid]\ntheta = 35.0\nphi = 30.0\ns_over_r = 4.0\nseed = 0\n')
    report = run_campaign(sweep, root=tmp_path, workers=0, progress=False)
    assert report.planned == 2 and not report.unexpected_ids, report
    runs = database.load(database.WORKING, root=tmp_path, include_failed=True)
    assert len(runs) == 2 and set(runs["status"]) == {"ok"}, runs["error"].tolist()
    assert len(database.load_series("kinetic_energy", database.WORKING, root=tmp_path)) > 0
    assert verify(tmp_path).ok
    assert run_campaign(sweep, root=tmp_path, workers=0, progress=False).skipped == 2


def test_sweep_fidelities_are_the_scene_presets():
    from dem.scenes.presets import SLIT_DAM_PRESETS as SCENE_FIDELITIES

    assert set(FIDELITIES) == set(SCENE_FIDELITIES)


class _RecordingScene:
    """The real scene, noting whether each call was asked to resume."""

    def __init__(self):
        self.resumed = []

    def __call__(self, params, out_dir, **kwargs):
        from dem.scenes.slit_dam import run_slit_dam

        self.resumed.append(bool(kwargs.get("resume", False)))
        return run_slit_dam(params, out_dir, **kwargs)


def test_campaign_continues_a_run_stopped_part_way_from_its_checkpoint(tmp_path, monkeypatch):
    from dem.scenes import runner
    from dem.scenes.runner import Interrupted

    sweep = parse_sweep('fidelity = "smoke"\n[grid]\ntheta = 35.0\nphi = 30.0\ns_over_r = 4.0\nseed = 0\n')
    straight = run_campaign(sweep, root=tmp_path / "straight", workers=0, progress=False,
                            work_dir=tmp_path / "straight_work")
    assert len(straight.succeeded) == 2

    # the reference run's process ends after four observations, leaving its periodic checkpoint behind
    reference = next(p for p in plan_runs(sweep) if p.params.no_barrier)
    out_dir = tmp_path / "work" / reference.run_id
    original = runner.observe

    def observe_then_stop(sim, **kw):
        record, calls = kw["record"], []

        def record_then_stop(s):
            record(s)
            calls.append(s.time)
            if len(calls) == 4:
                raise KeyboardInterrupt
        kw["record"] = record_then_stop
        return original(sim, **kw)

    # Ctrl-C in the reference run: the campaign stops, stores nothing, and keeps the checkpoint
    monkeypatch.setattr(runner, "observe", observe_then_stop)
    with pytest.raises(Interrupted):
        run_campaign(sweep, root=tmp_path / "resumed", workers=0, progress=False, work_dir=tmp_path / "work")
    monkeypatch.setattr(runner, "observe", original)
    assert Store(tmp_path / "resumed").run_status() == {}
    saved = json.loads((out_dir / "scene_state.json").read_text())
    steps_per_observation = round(reference.params.observe_interval / reference.params.dt)
    assert saved["wall_seconds"] > 0.0
    assert saved["particle_steps"] == 4 * reference.params.n_grains * steps_per_observation

    scene = _RecordingScene()
    report = run_campaign(sweep, root=tmp_path / "resumed", workers=0, progress=False, scene_fn=scene,
                          work_dir=tmp_path / "work")
    assert len(report.succeeded) == 2 and not report.failed
    assert sorted(scene.resumed) == [False, True]  # the reference resumed, the barrier run started afresh
    assert not (out_dir / "checkpoint.npz").exists()
    runs = {root: database.load(database.WORKING, root=tmp_path / root).set_index("run_id")
            for root in ("straight", "resumed")}
    assert set(runs["straight"].index) == set(runs["resumed"].index)
    for column in ("E_m", "E_K", "m_stop", "particle_steps", "t_end"):
        assert runs["resumed"][column].equals(runs["straight"][column].loc[runs["resumed"].index]), column
    series = {root: database.load_series("kinetic_energy", database.WORKING, root=tmp_path / root)
              .sort_values(["run_id", "t"]).reset_index(drop=True) for root in ("straight", "resumed")}
    assert len(series["straight"]) > 10
    pd.testing.assert_frame_equal(series["resumed"], series["straight"])  # bitwise: K(t) of both runs
    assert runs["resumed"].loc[reference.run_id, "wall_seconds"] >= saved["wall_seconds"]


def test_host_names_the_cpu_the_kernels_are_compiled_for(monkeypatch):
    # runs are bitwise reproducible only on the same CPU, so the store must say which one ran each run
    import socket

    from database.provenance import host_name
    from dem.provenance import cpu_name

    import llvmlite.binding as llvm
    import numba
    # the engine's default (dem/__init__.py, checked in a fresh interpreter by the next test), set here so that a
    # NUMBA_CPU_NAME of the environment running the tests does not decide this test
    monkeypatch.setattr(numba.config, "CPU_NAME", "generic")
    assert cpu_name() == "generic" and host_name() == f"{socket.gethostname()} (generic)"
    monkeypatch.setattr(numba.config, "CPU_NAME", None)  # as under NUMBA_CPU_NAME=host or an older default
    monkeypatch.delenv("NUMBA_CPU_NAME", raising=False)
    assert cpu_name() == llvm.get_host_cpu_name()
    assert host_name() == f"{socket.gethostname()} ({llvm.get_host_cpu_name()})"


def test_kernels_compile_for_generic_x86_64_unless_the_user_names_a_cpu():
    # in fresh interpreters: no NUMBA_CPU_NAME gives generic code without optional features; a user's choice wins
    import os
    import subprocess
    import sys
    code = "import dem, numba; print(numba.config.CPU_NAME, repr(numba.config.CPU_FEATURES))"
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CPU_NAME", "NUMBA_CPU_FEATURES")}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env)
    assert out.stdout.split() == ["generic", "''"]
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env=dict(env, NUMBA_CPU_NAME="znver3"))
    assert out.stdout.split()[0] == "znver3"


def test_a_release_can_be_limited_to_the_clean_runs_of_one_commit(tmp_path, capsys):
    store = Store(tmp_path)
    of = {}
    for i, (commit, dirty) in enumerate((("abcd0" + "0" * 35, False), ("abcd0" + "0" * 35, False),
                                         ("abcd1" + "1" * 35, False), ("abcd0" + "0" * 35, True))):
        run = make_result(i)
        run.update(git_commit=commit, git_dirty=dirty)
        of.setdefault((commit[:5], dirty), set()).add(store.append(run).run_id)
    assert cli_main(["release", "v1", "--root", str(tmp_path), "--commit", "abcd0"]) == 0
    assert set(database.load("v1", root=tmp_path)["run_id"]) == of[("abcd0", False)]   # not the dirty one
    for commit, said in (("abcd", "names 2 commits"), ("ABCD0", "lowercase hex digits"), ("ab", "4 to 40"),
                         ("ffff", "no successful run of 'ffff'")):
        assert cli_main(["release", f"r{commit}", "--root", str(tmp_path), "--commit", commit]) == 2
        err = capsys.readouterr().err
        assert "--commit" in err and said in err, err
    assert [m["name"] for m in database.list_releases(tmp_path)] == ["v1"]             # nothing else made
