"""The time-to-answer benchmark's record of timed runs: read back only for the same timed code and CPU."""
import json

import pytest

from benchmarks import time_to_answer_vs_liggghts as tta


def test_a_run_is_timed_once_and_read_back_at_the_same_code(tmp_path, monkeypatch):
    monkeypatch.setattr(tta, "timed_code_key", lambda commit: {"c1": "k", "c2": "k", "c3": "other"}.get(commit))
    calls = []

    def make():
        calls.append(1)
        return {"wall_seconds": 10.0 * len(calls)}

    first = tta.recorded(tmp_path, "run_1", "c1", "cpu A", make)
    assert first["wall_seconds"] == 10.0 and first["timed_at_commit"] == "c1" and len(calls) == 1
    written = json.loads((tmp_path / "run_1.json").read_text())
    assert written["engine_commit"] == "c1" and written["cpu"] == "cpu A"
    assert written["result"] == {"wall_seconds": 10.0}
    # another commit whose timed code is the same reads the run back, with the commit it was timed at
    assert tta.recorded(tmp_path, "run_1", "c2", "cpu A", make) == first and len(calls) == 1
    # another CPU, other timed code, uncommitted code (None) or a result refused: not reusable
    assert tta.reusable(tmp_path, "run_1", "c2", "cpu B") is None
    assert tta.reusable(tmp_path, "run_1", "c3", "cpu A") is None
    assert tta.reusable(tmp_path, "run_1", None, "cpu A") is None
    assert tta.reusable(tmp_path, "run_1", "c2", "cpu A", accept=lambda r: r["wall_seconds"] > 10.0) is None
    # uncommitted code is timed but leaves the record of committed code as it was
    assert tta.recorded(tmp_path, "run_1", None, "cpu A", make)["wall_seconds"] == 20.0 and len(calls) == 2
    assert json.loads((tmp_path / "run_1.json").read_text()) == written
    assert tta.recorded(tmp_path, "run_1", "c3", "cpu A", make)["wall_seconds"] == 30.0 and len(calls) == 3
    assert json.loads((tmp_path / "run_1.json").read_text())["engine_commit"] == "c3"


def test_the_timed_code_is_the_engine_tree_and_the_timed_pieces_of_the_script():
    source = (tta.ROOT / tta.SCRIPT).read_text()
    pieces = [m.group(0) for m in tta.TIMED_CODE.finditer(source)]
    firsts = [p.split("\n")[0] for p in pieces]
    assert [f.split(" = ")[0] for f in firsts[:4]] == ["PHI", "SEED", "PEER_DT", "ENGINE_RUN"]
    assert [f.split("(")[0] for f in firsts[4:]] == ["def engine_run", "def start_engine", "def liggghts_run",
                                                     "def throughput"]
    assert "run_slit_dam" in pieces[3] and '"phi": PHI' in pieces[3] and "--steps" in pieces[6]
    assert all("TIMED_CODE" not in p and "def _git" not in p for p in pieces)  # each stops where it ends
    key = tta.key_of("tree1", source)
    # a change outside the timed pieces keeps the key; a change inside one, or another engine tree, does not
    assert tta.key_of("tree1", source.replace("def parse_points", "def parse_points_renamed")) == key
    assert tta.key_of("tree1", source.replace("SEED = 1", "SEED = 2")) != key
    assert tta.key_of("tree1", source.replace('"--steps"', '"--steps" ')) != key
    assert tta.key_of("tree2", source) != key


def test_a_resumed_benchmark_reads_its_runs_back_and_keeps_extra_ones(tmp_path, monkeypatch):
    monkeypatch.setattr(tta, "engine_commit", lambda: "c1")
    monkeypatch.setattr(tta, "timed_code_key", lambda commit: "k" if commit == "c1" else None)
    calls = {"engine": 0, "liggghts": 0}

    def fake_engine(theta, s_over_r, fidelity, sleep, threads=1):
        calls["engine"] += 1
        return {"wall_seconds": 10.0 * calls["engine"], "undisturbed_wall_seconds": 1.0, "t_end": theta / 10.0,
                "ended_by": "rest"}

    def fake_liggghts(peer, theta, s_over_r, duration):
        calls["liggghts"] += 1
        return {"loop_seconds": 30.0, "steps": int(round(duration / tta.PEER_DT))}

    monkeypatch.setattr(tta, "engine_run", fake_engine)
    monkeypatch.setattr(tta, "liggghts_run", fake_liggghts)
    out = tmp_path / "summary.json"
    argv = ["--points", "35:4,20:10", "--work", str(tmp_path / "runs"), "--out", str(out)]
    assert tta.main(argv + ["--repeats", "2,1"]) == 0
    assert calls == {"engine": 1 + 3, "liggghts": 3}  # a warm-up, then three timed runs of each engine
    first = json.loads(out.read_text())
    assert [len(p["engine"]) for p in first["points"]] == [2, 1]
    assert first["points"][0]["engine_wall_median"] == 25.0  # runs of 20 and 30 s (the warm-up took 10)
    assert first["points"][0]["ratio"] == 30.0 / 25.0
    # again with one run asked at each point: nothing is rerun, and the first point keeps its second run
    assert tta.main(argv + ["--repeats", "1"]) == 0
    assert calls == {"engine": 4, "liggghts": 3}
    again = json.loads(out.read_text())
    assert [len(p["engine"]) for p in again["points"]] == [2, 1]
    assert again["points"][0]["engine"][0]["timed_at_commit"] == "c1"
    # a recorded LIGGGHTS run of another duration is not taken for this engine run's
    record = tmp_path / "runs" / "quick_theta20_sr10_liggghts_1.json"
    data = json.loads(record.read_text())
    data["result"]["steps"] += 1
    record.write_text(json.dumps(data))
    assert tta.main(argv + ["--repeats", "1"]) == 0
    assert calls == {"engine": 4, "liggghts": 4}
    with pytest.raises(SystemExit):
        tta.main(argv + ["--repeats", "1,2,3"])


def test_repeats_are_one_count_or_one_per_point():
    assert tta.parse_repeats("3") == [3] and tta.parse_repeats("3,1,1") == [3, 1, 1]
    with pytest.raises(Exception, match="at least 1"):
        tta.parse_repeats("2,0")
