"""Tests of the store's defences against damaged or tampered data.

Every test builds its own store in a temporary folder (never the shipped one) from the synthetic results and
the fake scene of ``tests.database.test_database``, damages it the way a disk, an editor or a kill would, and
checks that reads refuse the damage with an error naming the file and the command to run, or leave out a
damaged part that no release needs, while everything else stays readable.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

import database
from database import DamagedPartWarning, IntegrityError, Store, create_release, verify
from database.provenance import run_id_of_result
from tests.database.test_database import make_result

VERIFY = "python -m database verify --root"


def _flip_byte(path: Path) -> None:
    """Flip one byte in the middle of ``path``, keeping its size."""
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))


def _truncate(path: Path) -> None:
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])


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
    pq.write_table(table.set_column(column, "E_m", pa.array([0.987], pa.float64())), path)
    if keep_part_json_consistent:  # an edit that also fixed the part's own checksum: only the release knows
        meta = json.loads((path.parent / "part.json").read_text())
        meta["files"]["runs.parquet"] = database.release.sha256_file(path)
        (path.parent / "part.json").write_text(json.dumps(meta))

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


def test_a_release_of_chosen_runs_records_the_runs_it_leaves_out(tmp_path):
    store = Store(tmp_path)
    ids = [o.run_id for o in store.append_many([make_result(i) for i in range(3)])]
    manifest = create_release(store, "some", run_ids=ids[:2])
    assert [entry["run_id"] for entry in manifest["left_out"]] == [ids[2]]
    assert verify(tmp_path).ok
    assert set(database.load(root=tmp_path)["run_id"]) == set(ids[:2])


def test_a_part_with_an_unreadable_part_json_is_left_out(tmp_path):
    store = Store(tmp_path)
    kept = store.append(make_result(0)).run_id
    broken = store.append(make_result(1)).part
    (tmp_path / "parts" / broken / "part.json").write_text('{"schema_version": 1, "fi')
    with pytest.warns(DamagedPartWarning, match="part.json cannot be read"):
        assert store.run_status() == {kept: "ok"}
