"""Tests of the store's defences against damaged or tampered data, abandoned temporaries and orphaned workers.

Every test builds its own store in a temporary folder (never the shipped one) from the synthetic results and
the fake scene of ``tests.database.test_database``, damages it the way a disk, an editor or a kill would, and
checks that reads refuse the damage with an error naming the file and the command to run, or leave out a
damaged part that no release needs, while everything else stays readable.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

import database
from database import DamagedPartWarning, IntegrityError, Store, create_release, verify
from database.__main__ import main as cli_main
from database.provenance import run_id_of_result
from tests.database.test_database import REPO, _campaign, make_result

VERIFY = "python -m database verify --root"


def _later(path: Path, before: os.stat_result) -> None:
    """Give ``path`` a modification time 1 s after ``before``'s, as any later edit has: a file rewritten within
    one tick of the file system's clock (milliseconds) would otherwise keep its stamp, and the digests cached
    by stamp would not see the damage, on a machine fast enough to write it within that tick."""
    os.utime(path, ns=(before.st_atime_ns, before.st_mtime_ns + 10**9))


def _flip_byte(path: Path) -> None:
    """Flip one byte in the middle of ``path``, keeping its size."""
    before = path.stat()
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))
    _later(path, before)


def _truncate(path: Path) -> None:
    before = path.stat()
    path.write_bytes(path.read_bytes()[: before.st_size // 2])
    _later(path, before)


def _released_store(root: Path, n: int = 3) -> tuple[Store, list[str]]:
    """A store of ``n`` runs, one part each, released as v0."""
    store = Store(root)
    parts = [store.append(make_result(i)).part for i in range(n)]
    create_release(store, "v0")
    return store, parts


# ---------------------------------------------------------------------------------------------------
# part files changed or damaged after their release
# ---------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("keep_part_json_consistent", [False, True])
def test_a_rewritten_released_part_is_refused_naming_the_file(tmp_path, keep_part_json_consistent):
    store, parts = _released_store(tmp_path)
    path = tmp_path / "parts" / parts[1] / "runs.parquet"
    table = pq.read_table(path)
    column = table.schema.get_field_index("E_m")
    before = path.stat()
    pq.write_table(table.set_column(column, "E_m", pa.array([0.987], pa.float64())), path)
    _later(path, before)
    if keep_part_json_consistent:  # an edit that also fixed the part's own checksum: only the release knows
        part_json = path.parent / "part.json"
        meta, before = json.loads(part_json.read_text()), part_json.stat()
        meta["files"]["runs.parquet"] = database.release.sha256_file(path)
        part_json.write_text(json.dumps(meta))
        _later(part_json, before)

    for read in (lambda: database.load(root=tmp_path), lambda: database.load("v0", root=tmp_path),
                 lambda: database.load_series("kinetic_energy", root=tmp_path)):
        with pytest.raises(IntegrityError) as info:
            read()
        message = str(info.value)
        assert str(path) in message and "v0" in message and f"{VERIFY} {tmp_path}" in message
    if keep_part_json_consistent:
        # the working store trusts the part's own checksums, which agree: the edit is the release's business
        assert 0.987 in set(database.load(database.WORKING, root=tmp_path)["E_m"])
    else:
        with pytest.raises(IntegrityError, match=re.escape(str(path.parent))):
            database.load(database.WORKING, root=tmp_path)  # a released part is never silently left out
    assert any(parts[1] in p and "release manifest" in p for p in verify(tmp_path).problems)


def test_a_flipped_byte_in_a_released_series_is_refused(tmp_path):
    store, parts = _released_store(tmp_path)
    path = tmp_path / "parts" / parts[2] / "kinetic_energy.parquet"
    _flip_byte(path)
    with pytest.raises(IntegrityError, match=re.escape(str(path))):
        database.load_series("kinetic_energy", root=tmp_path)
    with pytest.raises(IntegrityError, match=re.escape(str(path))):
        database.load(root=tmp_path)  # every file of the parts a release reads is checked, not only runs
    with pytest.raises(IntegrityError, match="python -m database verify"):
        store.get_result(run_id_of_result(make_result(2)))


def test_a_missing_released_file_is_refused_naming_it(tmp_path):
    store, parts = _released_store(tmp_path)
    path = tmp_path / "parts" / parts[0] / "t_stop.parquet"
    path.unlink()
    with pytest.raises(IntegrityError, match=re.escape(str(path)) + " is missing"):
        database.load_series("t_stop", root=tmp_path)


def test_an_intact_release_loads_and_its_hashes_are_cached(tmp_path, monkeypatch):
    # the files were written a moment ago: their stamps count as settled here (the rule itself is tested below)
    monkeypatch.setattr(database.release, "RACY_NS", 0)
    store, parts = _released_store(tmp_path)
    first = database.load(root=tmp_path)
    calls = []
    original = database.release.sha256_file
    monkeypatch.setattr(database.release, "sha256_file", lambda path, *a: calls.append(path) or original(path, *a))
    assert database.load(root=tmp_path).equals(first)
    assert len(database.load_series("kinetic_energy", root=tmp_path)) == 3 * 5
    assert calls == []  # hashed once per process
    _flip_byte(tmp_path / "parts" / parts[0] / "runs.parquet")  # a changed file is hashed again
    with pytest.raises(IntegrityError):
        database.load(root=tmp_path)
    assert len(calls) == 1


def test_a_file_changed_within_a_clock_tick_or_two_is_hashed_at_every_read(tmp_path, monkeypatch):
    # a rewrite of the same size within one tick of the file system's clock keeps the stamps a cache would be
    # keyed by; so a file changed less than RACY_NS ago is never cached by them, here whatever the clock's tick
    store, parts = _released_store(tmp_path)
    path = tmp_path / "parts" / parts[0] / "runs.parquet"
    calls = []
    original = database.release.sha256_file
    monkeypatch.setattr(database.release, "sha256_file", lambda p, *a: calls.append(p) or original(p, *a))
    os.utime(path)                                                   # changed now: not settled
    for _ in range(2):
        database.release.file_digest(path)
    assert len(calls) == 2
    old = path.stat()
    os.utime(path, ns=(old.st_atime_ns, old.st_mtime_ns - 10**10))  # an old mtime, a new ctime (as cp -p leaves)
    for _ in range(2):
        database.release.file_digest(path)
    assert len(calls) == 4
    monkeypatch.setattr(database.release, "RACY_NS", -10**18)        # every stamp settled: cached
    for _ in range(2):
        database.release.file_digest(path)
    assert len(calls) == 5
    monkeypatch.setattr(database.release, "RACY_NS", 10**18)         # none settled: the part's verdict neither
    monkeypatch.setattr(database.store, "_PART_VERDICTS", {})        # nothing judged before in this process
    verdicts = []
    monkeypatch.setattr(database.store, "_part_problem", lambda folder: verdicts.append(folder))
    for _ in range(2):
        store.part_problem(parts[1])
    assert len(verdicts) == 2
    monkeypatch.setattr(database.release, "RACY_NS", -10**18)
    for _ in range(2):
        store.part_problem(parts[1])
    assert len(verdicts) == 3                                        # settled: judged once, then cached


# ---------------------------------------------------------------------------------------------------
# a run dropped from a manifest
# ---------------------------------------------------------------------------------------------------


def _drop_run(root: Path, release: str, index: int) -> str:
    """Remove one run from a manifest and adjust n_runs, as a careful edit would (dropping the per-preset,
    per-commit and per-point counts, which a manifest may lack, so that it still agrees with itself); return the
    run id."""
    path = root / "releases" / f"{release}.json"
    manifest = json.loads(path.read_text())
    dropped = manifest["runs"].pop(index)["run_id"]
    manifest["n_runs"] = len(manifest["runs"])
    for key in ("points", "fidelities", "git_commits"):
        manifest.pop(key, None)
    path.write_text(json.dumps(manifest, indent=1))
    return dropped


def test_a_run_dropped_from_a_manifest_is_found(tmp_path):
    _released_store(tmp_path)
    dropped = _drop_run(tmp_path, "v0", 1)
    report = verify(tmp_path)
    assert not report.ok
    assert any(dropped in p and "v0.json does not list" in p for p in report.problems), report.summary()
    with pytest.raises(IntegrityError, match=r"v0\.json contradicts itself.*no run of it is listed"):
        database.load(root=tmp_path)
    assert cli_main(["verify", "--root", str(tmp_path)]) == 1


def test_a_run_dropped_from_a_part_of_several_runs_is_found(tmp_path):
    store = Store(tmp_path)
    store.append_many([make_result(i) for i in range(3)])  # one part, three runs
    create_release(store, "v0")
    assert verify(tmp_path).ok
    dropped = _drop_run(tmp_path, "v0", 0)  # the manifest still agrees with itself
    assert any(dropped in p and "does not list" in p for p in verify(tmp_path).problems)
    with pytest.raises(IntegrityError, match=f"successful run {dropped}.*does not list"):
        database.load(root=tmp_path)


def test_a_release_of_chosen_runs_records_the_runs_it_leaves_out(tmp_path):
    store = Store(tmp_path)
    ids = [o.run_id for o in store.append_many([make_result(i) for i in range(3)])]
    manifest = create_release(store, "some", run_ids=ids[:2])
    assert [entry["run_id"] for entry in manifest["left_out"]] == [ids[2]]
    assert verify(tmp_path).ok
    assert set(database.load(root=tmp_path)["run_id"]) == set(ids[:2])


# ---------------------------------------------------------------------------------------------------
# damaged manifests
# ---------------------------------------------------------------------------------------------------


def _two_releases(root: Path) -> Store:
    store = Store(root)
    store.append(make_result(0))
    create_release(store, "v0")
    store.append(make_result(1))
    create_release(store, "v1")
    return store


def test_a_truncated_older_manifest_blocks_only_its_own_release(tmp_path, capsys):
    store = _two_releases(tmp_path)
    damaged = tmp_path / "releases" / "v0.json"
    _truncate(damaged)

    report = verify(tmp_path)
    assert not report.ok and report.n_releases == 2
    assert [p for p in report.problems if str(damaged) in p and "not valid JSON" in p]
    assert cli_main(["verify", "--root", str(tmp_path)]) == 1

    assert cli_main(["list", "--root", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert re.search(r"release v1 .* 2 runs", out) and "v0" in out and "DAMAGED" in out and str(damaged) in out

    assert len(database.load(root=tmp_path)) == 2  # the newest release, v1
    assert len(database.load("v1", root=tmp_path)) == 2
    with pytest.raises(IntegrityError, match=re.escape(str(damaged)) + ".*" + re.escape(f"{VERIFY} {tmp_path}")):
        database.load("v0", root=tmp_path)
    with pytest.raises(IntegrityError, match=re.escape(str(damaged))):
        create_release(store, "v2")  # it could not be numbered after v0
    with pytest.warns(database.DamagedReleaseWarning, match=re.escape(str(damaged))):
        assert [m["name"] for m in database.list_releases(tmp_path)] == ["v1"]


def test_a_damaged_newest_manifest_is_not_mistaken_for_an_older_one(tmp_path):
    _two_releases(tmp_path)
    damaged = tmp_path / "releases" / "v1.json"
    _truncate(damaged)
    with pytest.raises(IntegrityError, match=re.escape(str(damaged)) + ".*may be newer than 'v0'"):
        database.load(root=tmp_path)
    assert len(database.load("v0", root=tmp_path)) == 1


@pytest.mark.parametrize("damage", [
    lambda m: m.pop("runs"),
    lambda m: m.update(n_runs="2"),
    lambda m: m["runs"][0].update(part="../../elsewhere"),
])
def test_a_manifest_missing_a_field_is_reported_not_a_crash(tmp_path, damage):
    _two_releases(tmp_path)
    path = tmp_path / "releases" / "v0.json"
    manifest = json.loads(path.read_text())
    damage(manifest)
    path.write_text(json.dumps(manifest))
    assert any(str(path) in p and "damaged" in p for p in verify(tmp_path).problems)
    with pytest.raises(IntegrityError, match=re.escape(str(path))):
        database.load("v0", root=tmp_path)
    assert len(database.load(root=tmp_path)) == 2


# ---------------------------------------------------------------------------------------------------
# a damaged part outside every release
# ---------------------------------------------------------------------------------------------------


def test_a_truncated_part_outside_every_release_blocks_nothing(tmp_path, capsys):
    root, log = tmp_path / "store", tmp_path / "log"
    log.mkdir()
    store, _ = _released_store(root, n=2)
    loose = store.append(make_result(7)).part
    damaged = root / "parts" / loose / "runs.parquet"
    _truncate(damaged)

    with pytest.warns(DamagedPartWarning, match=re.escape(str(damaged.parent)) + ".*no release names it"):
        assert len(database.load(database.WORKING, root=root)) == 2
    assert len(database.load(root=root)) == 2
    assert cli_main(["list", "--root", str(root)]) == 0  # the warning goes to stderr, plainly
    captured = capsys.readouterr()
    assert "2 runs (2 ok, 0 failed)" in captured.out and "release v0" in captured.out
    assert re.search(f"^warning: part .*{loose} is left out", captured.err, re.M)
    with pytest.warns(DamagedPartWarning):
        report = _campaign(root, log, workers=0)
    assert len(report.succeeded) == 6 and not report.failed
    report = verify(root)
    assert [p for p in report.problems if loose in p] and not [p for p in report.problems if loose not in p]


def test_a_part_with_an_unreadable_part_json_is_left_out(tmp_path):
    store = Store(tmp_path)
    kept = store.append(make_result(0)).run_id
    broken = store.append(make_result(1)).part
    (tmp_path / "parts" / broken / "part.json").write_text('{"schema_version": 1, "fi')
    with pytest.warns(DamagedPartWarning, match="part.json cannot be read"):
        assert store.run_status() == {kept: "ok"}


def test_a_damaged_store_json_is_reported_naming_it(tmp_path):
    _released_store(tmp_path, n=1)
    _truncate(tmp_path / "store.json")
    assert any(str(tmp_path / "store.json") in p for p in verify(tmp_path).problems)
    with pytest.raises(IntegrityError, match=re.escape(str(tmp_path / "store.json")) + " is damaged"):
        database.load(root=tmp_path)


# ---------------------------------------------------------------------------------------------------
# python -m database clean
# ---------------------------------------------------------------------------------------------------


def _temporary(store: Store, name: str, age: float = 0.0) -> Path:
    entry = store.tmp_dir / name
    entry.mkdir(parents=True)
    (entry / "runs.parquet").write_bytes(b"PAR1 half written")
    if age:
        then = time.time() - age
        for path in (entry / "runs.parquet", entry):
            os.utime(path, (then, then))
    return entry


def test_clean_removes_only_abandoned_temporaries(tmp_path, capsys):
    from database.store import _new_part_name, _safe_host

    store = Store(tmp_path)
    store.append(make_result(0))
    ended = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    dead_pid, here = int(ended.stdout), _safe_host(__import__("socket").gethostname())
    stamp = _new_part_name().split("-", 1)[0]
    own = _new_part_name()  # named after this process, which runs: kept, however old
    entries = {
        "dead writer": _temporary(store, f"{stamp}-{here}-{dead_pid}-0000dead"),
        "reused pid": _temporary(store, f"20200101T000000000000Z-{here}-{os.getpid()}-00reused"),
        "old, other host": _temporary(store, f"{stamp}-elsewhere-12-0000old0", age=7200),
        "old, unnamed": _temporary(store, "store.json.0123abcd", age=7200),
        "live writer": _temporary(store, own, age=7200),
        "young, other host": _temporary(store, f"{stamp}-elsewhere-13-000young"),
    }
    removed = ["dead writer", "reused pid", "old, other host", "old, unnamed"]

    assert cli_main(["clean", "--root", str(tmp_path), "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert all(entry.exists() for entry in entries.values())
    assert all(f"would remove tmp/{entries[k].name}" in out for k in removed)

    assert cli_main(["clean", "--root", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    for key, entry in entries.items():
        assert entry.exists() == (key not in removed), key
        assert (f"removed tmp/{entry.name}" in out) == (key in removed), key
    assert f"process {dead_pid} on this host, has ended" in out and "started after the entry was made" in out
    assert "s old (more than 3600 s), from host elsewhere" in out and "not named after a writer" in out
    assert len(database.load(database.WORKING, root=tmp_path)) == 1  # nothing committed is touched
    assert cli_main(["clean", "--root", str(tmp_path), "--min-age", "0"]) == 0
    assert sorted(p.name for p in store.tmp_dir.iterdir()) == [own]
    assert cli_main(["clean", "--root", str(tmp_path / "absent")]) == 2


# ---------------------------------------------------------------------------------------------------
# campaign workers die with their parent
# ---------------------------------------------------------------------------------------------------

_ORPHANED_CAMPAIGN = textwrap.dedent("""
    import sys
    sys.path.insert(0, sys.argv[1])
    from tests.database import test_database as t
    from database.campaign import run_campaign
    from database.sweep import parse_sweep
    run_campaign(parse_sweep(t.SWEEP), root=sys.argv[2], workers=1, progress=False, provenance=t.PROV,
                 scene_fn=t.FakeScene(t.PROV, log_dir=sys.argv[3], delay=float(sys.argv[4])),
                 parameters_cls=t.FakeParameters)
    """)


def test_a_part_refused_at_the_last_moment_never_becomes_visible(tmp_path):
    store = Store(tmp_path)
    kept = store.append(make_result(0)).run_id

    def parent_gone():
        raise SystemExit(1)

    with pytest.raises(SystemExit):
        store.append(make_result(1), before_commit=parent_gone)
    assert store.run_status() == {kept: "ok"} and len(store.part_names()) == 1
    assert len(list(store.tmp_dir.iterdir())) == 1  # the written part waits in tmp/ for `clean`


_WATCHED_WORKER = textwrap.dedent("""
    import os, subprocess, sys, time
    if sys.argv[2] == "parent":
        worker = subprocess.Popen([sys.executable, "-c", sys.argv[1], sys.argv[1], "worker", sys.argv[3]])
        time.sleep(120)
    else:
        import types
        import database.campaign as campaign
        campaign.sys = types.SimpleNamespace(platform="elsewhere")  # no prctl: the watchdog thread alone
        campaign._die_with_parent(os.getppid())
        open(sys.argv[3], "w").write(str(os.getpid()))
        time.sleep(120)
    """)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads the process tree from /proc")
def test_without_prctl_the_watchdog_ends_a_worker_whose_parent_died(tmp_path):
    marker = tmp_path / "worker.pid"
    parent = subprocess.Popen([sys.executable, "-c", _WATCHED_WORKER, _WATCHED_WORKER, "parent", str(marker)],
                              cwd=REPO)
    try:
        deadline = time.monotonic() + 60
        while not (marker.exists() and marker.read_text()):
            assert parent.poll() is None and time.monotonic() < deadline, "the worker never started"
            time.sleep(0.05)
        worker = int(marker.read_text())
        assert _running(worker)
        os.kill(parent.pid, signal.SIGKILL)
        parent.wait(30)
        # the watchdog looks every 0.5 s; the wait ends when the worker does, and a loaded machine gets 30 s
        # (the worker would otherwise sleep its 120 s)
        deadline = time.monotonic() + 30.0
        while _running(worker) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not _running(worker), "the worker outlived its parent"
    finally:
        if parent.poll() is None:
            parent.kill()
        if marker.exists() and marker.read_text() and _running(int(marker.read_text())):
            os.kill(int(marker.read_text()), signal.SIGKILL)


def _children(pid: int) -> list[int]:
    """Process ids whose parent is ``pid`` (Linux /proc)."""
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except (OSError, IndexError):
            continue
        if int(fields[1]) == pid:
            found.append(int(stat.parent.name))
    return found


def _running(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads the process tree from /proc")
def test_campaign_workers_die_with_their_parent_and_store_nothing(tmp_path):
    root, log, delay = tmp_path / "store", tmp_path / "log", 12.0
    log.mkdir()
    runner = subprocess.Popen([sys.executable, "-c", _ORPHANED_CAMPAIGN, str(REPO), str(root), str(log),
                               str(delay)])
    try:
        deadline = time.monotonic() + 120
        while not list(log.glob("*.call")):  # the worker is inside the (slow) scene
            assert runner.poll() is None, "campaign ended before its worker started a run"
            assert time.monotonic() < deadline, "the worker never started a run"
            time.sleep(0.05)
        started = time.monotonic()
        family = _children(runner.pid)
        family += [grandchild for child in family for grandchild in _children(child)]
        assert family, "the campaign started no worker process"
        parts_before = Store(root).part_names()
        os.kill(runner.pid, signal.SIGKILL)
        runner.wait(30)
    finally:
        if runner.poll() is None:
            runner.kill()
    try:
        deadline = time.monotonic() + 30.0  # ends when they do
        while any(_running(pid) for pid in family) and time.monotonic() < deadline:
            time.sleep(0.1)
        survivors = [pid for pid in family if _running(pid)]
        assert not survivors, f"processes of the killed campaign still run: {survivors}"
        # ended by their parent's death (prctl or the watchdog), not by finishing their run: a worker that
        # outlived its parent would end by itself after its run, refusing to store it
        assert time.monotonic() < started + delay, "the workers ended only when their run did"
        time.sleep(max(0.0, started + delay + 2.0 - time.monotonic()))  # past the end of the run in flight
        assert Store(root).part_names() == parts_before  # the orphaned run was never stored
        assert len(list(log.glob("*.call"))) == 1
    finally:
        for pid in family:
            if _running(pid):
                os.kill(pid, signal.SIGKILL)
