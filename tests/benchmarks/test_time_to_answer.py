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
    assert first == {"wall_seconds": 10.0} and len(calls) == 1
    written = json.loads((tmp_path / "run_1.json").read_text())
    assert written["engine_commit"] == "c1" and written["cpu"] == "cpu A"
    # another commit whose timed code is the same reads the run back
    assert tta.recorded(tmp_path, "run_1", "c2", "cpu A", make) == first and len(calls) == 1
    # another CPU, other timed code, or uncommitted code (None): timed again
    assert tta.reusable(tmp_path, "run_1", "c2", "cpu B") is None
    assert tta.reusable(tmp_path, "run_1", "c3", "cpu A") is None
    assert tta.reusable(tmp_path, "run_1", None, "cpu A") is None
    assert tta.recorded(tmp_path, "run_1", "c3", "cpu A", make) == {"wall_seconds": 20.0} and len(calls) == 2
    assert json.loads((tmp_path / "run_1.json").read_text())["engine_commit"] == "c3"


def test_the_timed_code_key_follows_the_engine_and_the_timed_script():
    # the key is read from git; at HEAD it exists when the repository is a git work tree
    key = tta.timed_code_key("HEAD")
    if key is None:
        pytest.skip("not a git work tree")
    assert tta.timed_code_key("HEAD") == key and len(key) == 64
    source = (tta.ROOT / tta.SCRIPT).read_text()
    pieces = [m.group(0) for m in tta.TIMED_CODE.finditer(source)]
    firsts = [p.split("\n")[0] for p in pieces]
    assert [f.split(" = ")[0] for f in firsts[:4]] == ["PHI", "SEED", "PEER_DT", "ENGINE_RUN"]
    assert [f.split("(")[0] for f in firsts[4:]] == ["def engine_run", "def start_engine", "def liggghts_run",
                                                     "def throughput"]
    assert "run_slit_dam" in pieces[3] and '"phi": PHI' in pieces[3] and "--steps" in pieces[6]
    assert all("TIMED_CODE" not in p and "def _git" not in p for p in pieces)  # each stops where it ends


def test_repeats_are_one_count_or_one_per_point():
    assert tta.parse_repeats("3") == [3] and tta.parse_repeats("3,1,1") == [3, 1, 1]
    with pytest.raises(Exception, match="at least 1"):
        tta.parse_repeats("2,0")
