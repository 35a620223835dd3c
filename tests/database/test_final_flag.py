"""The ``final`` flag in the store: a documented runs column, written with every new run, derived from
``ended_by`` for part files written before it (the shipped releases'), recorded per release as ``not_final``,
checked by verify, and filtered by ``final_runs``."""
from __future__ import annotations

import json

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

import database
import database.store
from database import Store, create_release
from database.__main__ import main as cli_main
from database.release import IntegrityError, final_runs, manifest_problems, not_final_runs, read_manifest_file
from database.schema import DERIVED_COLUMNS, RUNS_COLUMNS, check_arrow_schema, runs_arrow_schema
from tests.database.test_database import make_result

# how each synthetic run ends, and whether its outcomes are final (rest, drained and settled are; a run cut by
# the time limit is not, nor a failed one)
ENDINGS = {0: ("rest", True), 1: ("max_time", False), 2: ("settled", True), 3: ("drained", True),
           4: ("max_time", False)}


def result(i: int, **change) -> dict:
    return {**make_result(i), "ended_by": ENDINGS[i][0], **change}


def without_final(extra=None):
    """The runs schema of a store from before the flag."""
    return pa.schema([f for f in runs_arrow_schema(extra) if f.name != "final"])


def test_final_is_a_documented_derived_bool_column_of_the_runs_table():
    column = {c.name: c for c in RUNS_COLUMNS}["final"]
    assert column.type == pa.bool_() and column.group == "outcome" and column.unit == "-"
    assert "ended_by" in column.derived and DERIVED_COLUMNS == ("final",)
    # a part file may lack it, but no other fixed column
    assert check_arrow_schema("runs", without_final()) == []
    no_ended_by = pa.schema([f for f in runs_arrow_schema() if f.name != "ended_by"])
    assert check_arrow_schema("runs", no_ended_by) == ["runs: missing column 'ended_by'"]


def test_every_new_run_is_stored_with_its_final_flag(tmp_path):
    store = Store(tmp_path)
    store.append_many([result(i) for i in range(4)] + [result(4, status="failed", ended_by="error")])
    (part,) = store.part_names()
    stored = pq.read_table(store.parts_dir / part / "runs.parquet", columns=["run_id", "final"]).to_pylist()
    stored_final = {r["run_id"]: r["final"] for r in stored}
    runs = database.load("working", root=tmp_path, include_failed=True).sort_values("seed")
    assert runs["final"].tolist() == [True, False, True, True, False]  # the last one failed
    assert {r: f for r, f in zip(runs["run_id"], runs["final"])} == stored_final
    assert runs["final"].dtype == bool
    assert database.verify(tmp_path).ok


def test_a_result_whose_final_flag_contradicts_its_ending_is_refused(tmp_path):
    with pytest.raises(ValueError, match="final"):
        Store(tmp_path).append(result(1, final=True))  # cut by max_time, yet final
    with pytest.raises(ValueError, match="final"):
        Store(tmp_path).append(result(0, status="failed", error="blew up", final=True))
    assert not Store(tmp_path).part_names()


def test_runs_stored_before_the_flag_get_it_from_how_they_ended(tmp_path, monkeypatch):
    # two parts written as a store from before the flag wrote them, then one with it
    monkeypatch.setattr(database.store, "runs_arrow_schema", without_final)
    store = Store(tmp_path)
    store.append(result(0))
    store.append(result(1))
    monkeypatch.undo()
    store.append(result(2))
    old = store.part_names()[0]
    assert "final" not in pq.read_schema(store.parts_dir / old / "runs.parquet").names
    assert database.verify(tmp_path).ok
    runs = database.load("working", root=tmp_path).sort_values("seed")
    assert runs["final"].tolist() == [True, False, True]
    assert store.attempts().sort_values("seed")["final"].tolist() == [True, False, True]
    assert [store.get_result(r)["final"] for r in runs["run_id"]] == [True, False, True]
    # and a release of them records the one cut by the time limit
    manifest = create_release(store, "v0")
    assert manifest["not_final"] == [runs["run_id"].iloc[1]]
    assert database.load("v0", root=tmp_path)["final"].tolist() == runs["final"].tolist()


def test_the_shipped_release_loads_with_its_not_final_runs_derived():
    # v0 records no not_final: its runs cut at 60 s are those with ended_by 'max_time' (13 barrier runs of 45, and
    # the two undisturbed runs at theta = 10 deg; book/design.md), the rest ended at rest or drained
    manifest = read_manifest_file(database.DEFAULT_ROOT / "releases" / "v0.json")
    assert "not_final" not in manifest
    runs = database.load("v0")
    cut = runs["ended_by"] == "max_time"
    assert (~runs["final"] == cut).all()
    assert int((~runs["final"] & ~runs["no_barrier"]).sum()) == 13
    assert int((~runs["final"]).sum()) == 15
    assert len(not_final_runs(manifest, runs)) == 15
    assert not_final_runs(manifest) is None  # not recorded, and no rows given
    assert len(final_runs(runs)) == 56 - 15


def test_a_release_records_its_not_final_runs_and_verify_checks_them(tmp_path):
    store = Store(tmp_path)
    store.append_many([result(i) for i in range(5)])
    manifest = create_release(store, "v0")
    runs = database.load("v0", root=tmp_path).sort_values("seed")
    cut = sorted(runs["run_id"].iloc[[1, 4]])  # the two cut by max_time
    assert manifest["not_final"] == cut
    assert not_final_runs(manifest) == cut
    assert sorted(final_runs(runs)["run_id"]) == sorted(runs["run_id"].iloc[[0, 2, 3]])
    assert database.verify(tmp_path).ok

    path = tmp_path / "releases" / "v0.json"
    edited = {**manifest, "not_final": cut[:1]}  # one of them dropped from the record
    path.write_text(json.dumps(edited))
    report = database.verify(tmp_path)
    assert not report.ok and any("not_final" in p for p in report.problems)
    assert manifest_problems({**manifest, "not_final": cut + ["0123456789abcdef"]}) == [
        "not_final names runs it does not list: 0123456789abcdef"]
    path.write_text(json.dumps({**manifest, "not_final": "all"}))
    with pytest.raises(IntegrityError, match="not_final"):
        read_manifest_file(path)


def test_final_runs_needs_the_flag():
    import pandas as pd

    with pytest.raises(ValueError, match="final"):
        final_runs(pd.DataFrame({"run_id": ["a"]}))


def test_the_command_line_shows_the_not_final_runs_of_each_release(tmp_path, capsys):
    store = Store(tmp_path)
    store.append_many([result(i) for i in range(5)])
    create_release(store, "v0")
    assert cli_main(["list", "--root", str(tmp_path), "--runs", "--release", "v0"]) == 0
    out = capsys.readouterr().out
    line = next(s for s in out.splitlines() if s.strip().startswith("release v0"))
    assert "5 runs" in line and "2 not final" in line
    header = next(s for s in out.splitlines() if "run_id" in s.split())
    assert "final" in header.split()


def test_a_release_records_its_presets_commits_and_the_runs_of_each_point(tmp_path):
    store = Store(tmp_path)
    replicate = result(0)
    replicate["settings"] = {**replicate["settings"], "seed": 7}  # a second seed of run 0's point
    reference = result(2)
    reference["settings"] = {**reference["settings"], "no_barrier": True, "seed": 9}
    store.append_many([result(0), replicate, result(1), reference])
    manifest = create_release(store, "v0")
    assert manifest["fidelities"] == {"quick": 4}
    assert list(manifest["git_commits"].values()) == [4]
    by_point = {(p["theta"], p["s_over_r"]): p for p in manifest["points"]}
    assert by_point[(10.0, 4.0)] == {"theta": 10.0, "phi": 30.0, "s_over_r": 4.0, "fidelity": "quick",
                                     "n_runs": 2, "n_final": 2, "seeds": [0, 7]}
    assert by_point[(11.0, 4.5)]["n_runs"] == 1 and by_point[(11.0, 4.5)]["n_final"] == 0  # cut by max_time
    assert by_point[(12.0, None)]["seeds"] == [9]  # the undisturbed run, without a slit
    assert [p["theta"] for p in manifest["points"]] == [10.0, 11.0, 12.0]
    assert database.verify(tmp_path).ok
    assert manifest_problems({**manifest, "points": manifest["points"][:1]}) == [
        "its points count 2 runs but 4 runs are listed",
        "its points count 2 final runs but 4 runs are listed, 1 of them not final"]
    assert manifest_problems({**manifest, "fidelities": {"quick": 3}}) == [
        "its fidelities count 3 runs but 4 runs are listed"]
    path = tmp_path / "releases" / "v0.json"
    for damaged in ({"points": [{"n_runs": None, "n_final": 1}]}, {"git_commits": {"abc": "x"}}):
        path.write_text(json.dumps({**manifest, **damaged}))
        with pytest.raises(IntegrityError, match=list(damaged)[0]):
            read_manifest_file(path)
