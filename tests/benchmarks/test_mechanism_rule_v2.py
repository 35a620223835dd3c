"""benchmarks/mechanism_rule_v2.py on a synthetic store of five barrier runs whose v2 letters are worked out by hand.

The runs (θ = 35°, φ = 30°, H = 1.35 m, time unit sqrt(H/g) = 0.370965 s; t_stop in seconds, tau in units):

  S/r  stored v1  t_stop                                   E_m   rule v2 (classify_mechanism_v2's docstring)
  2    R          all ten layers at 2 s (tau 5.39)          0.95  h 1.0 by tau 5.39 <= 135: rule 2       -> R
  5    P          layer 0 at 5 s, layers 1-5 at 5.6677 s    0.7   h 0.1 at 13.48, 0.6 at 15.28: growth 1.80
                  (5 + 1.8 x 0.370965)                            > sqrt 2 = 1.414: rule 4               -> P
  6    P          layers 0-5 at 10 s (tau 26.96)            0.6   h 0.6 in one event, early: rule 5      -> B
  8    I          none                                      0.2   rule 1                                 -> I
  10   B          layer 0 at 40 s (tau 107.8)               0.05  h 0.1 < 0.5 and E_m < 0.1: rule 3      -> I

so v1 counts R 1, P 2, B 1, I 1 and v2 R 1, P 1, B 1, I 2, differing on S/r = 6 and 10.
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

import database
import dem
from benchmarks import mechanism_rule_v2 as bench
from tests.conftest import synthetic_provenance

NAN = math.nan
UNIT = math.sqrt(1.35 / 9.81)  # 0.370965 s

RUNS = {  # S/r: (stored v1 letter, t_stop [s], E_m)
    2.0: ("R", [2.0] * 10, 0.95),
    5.0: ("P", [5.0] + [5.0 + 1.8 * UNIT] * 5 + [NAN] * 4, 0.7),
    6.0: ("P", [10.0] * 6 + [NAN] * 4, 0.6),
    8.0: ("I", [NAN] * 10, 0.2),
    10.0: ("B", [40.0] + [NAN] * 9, 0.05),
}
V2 = {2.0: "R", 5.0: "P", 6.0: "B", 8.0: "I", 10.0: "I"}


def _result(s_over_r):
    no_barrier = s_over_r is None
    v1, t_stop, E_m = (None, [NAN] * 10, None) if no_barrier else RUNS[s_over_r]
    settings = {"theta": 35.0, "phi": 30.0, "s_over_r": 4.0 if no_barrier else s_over_r, "seed": 1,
                "fidelity": "quick", "no_barrier": no_barrier, "r": 0.05, "W": 1.9, "H": 1.35,
                "barrier_thickness": 0.2, "dt": 2e-4, "max_time": 60.0, "n_grains": 7640}
    return {"settings": settings, **synthetic_provenance(dem.PHYSICS_VERSION),
            "host": "test-host", "start_utc": "2026-01-01T00:00:00Z", "end_utc": "2026-01-01T00:01:00Z",
            "wall_seconds": 60.0, "particle_steps": 1000, "ended_by": "rest", "E_m": E_m,
            "E_K": None if no_barrier else 0.5, "mechanism": v1, "v_f": 4.0, "h_f": 0.4, "t0": 0.9,
            "m_tot": 1e4, "m_stop": 5e3, "m_base": 0.0, "t_stop": t_stop,
            "t_stop_z": [0.0675 * (2 * k + 1) for k in range(10)],
            "kinetic_energy": {"t": [0.0, 0.1], "K": [1.0, 0.5]}, "status": "ok", "error": None}


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    root = tmp_path_factory.mktemp("mechanism_store")
    s = database.Store(root)
    s.append_many([_result(None)] + [_result(sr) for sr in RUNS])
    database.create_release(s, "v0", note="development release: synthetic runs for the mechanism rule v2 test")
    return root


@pytest.fixture(scope="module")
def rows(store):
    return bench.barrier_runs("v0", store)


def test_barrier_runs_reads_the_release(rows):
    assert [r["s_over_r"] for r in rows] == [2.0, 5.0, 6.0, 8.0, 10.0]
    assert [r["v1"] for r in rows] == ["R", "P", "P", "I", "B"]
    assert all(r["t_stop"].shape == (10,) for r in rows)
    assert rows[4]["t_stop"][0] == 40.0 and np.isnan(rows[4]["t_stop"][1:]).all()
    assert rows[0]["theta_over_phi"] == 1.17


def test_state_diagram_and_counts_by_hand(rows):
    out = bench.summary(rows)
    assert [r["v2"] for r in out["runs"]] == [V2[sr] for sr in RUNS]
    assert out["counts"]["v1"] == {"R": 1, "P": 2, "B": 1, "I": 1}
    assert out["counts"]["v2"] == {"R": 1, "P": 1, "B": 1, "I": 2}
    assert out["n_v1_v2_differ"] == 2 and out["n_with_history"] == 0
    assert all(r["v2_history"] is None for r in out["runs"])
    assert out["runs"][1]["growth"] == pytest.approx(1.8, rel=1e-9)


# Each threshold moved alone, worked out from the table in the module docstring:
# - full_height 0.45: S/r 5 reaches h 0.6 >= 0.45 at tau 15.28 and S/r 6 at 26.96, both <= 135: P > R, B > R.
# - full_height 1.35 -> clipped to 1.0: S/r 2 has h 1.0 at tau 5.39: still R; nothing changes.
# - rapid_time 67.5 or 202.5: only S/r 2 reaches full height (tau 5.39); tau_top of S/r 5 and 6 (15.28,
#   26.96) stay under 67.5, and S/r 10 is rule 3 either way: nothing changes.
# - significant_height 0.25: S/r 6 (h 0.6, one event) stays B, S/r 10 (h 0.1 < 0.25) stays I: none.
# - significant_height 0.75: S/r 5 has h 0.6 < 0.75 with E_m 0.7 >= 0.1: P > B.
# - small_retention 0.05: S/r 10 has E_m 0.05, not < 0.05: I > B. 0.15: S/r 8 is I by rule 1 anyway and
#   S/r 6 is not a low clog (h 0.6): none.
# - step_time 0.707: S/r 6 has growth 0: stays B; none. 2.121: S/r 5's growth 1.80 <= 2.121: P > B.
EXPECTED_MOVES = {
    ("full_height", "-50%"): {5.0: ("P", "R"), 6.0: ("B", "R")},
    ("full_height", "+50%"): {},
    ("rapid_time", "-50%"): {},
    ("rapid_time", "+50%"): {},
    ("significant_height", "-50%"): {},
    ("significant_height", "+50%"): {5.0: ("P", "B")},
    ("small_retention", "-50%"): {10.0: ("I", "B")},
    ("small_retention", "+50%"): {},
    ("step_time", "-50%"): {},
    ("step_time", "+50%"): {5.0: ("P", "B")},
}


def test_sensitivity_table_by_hand(rows):
    table = bench.sensitivity(rows)
    assert [(s["threshold"], s["change"]) for s in table] == list(EXPECTED_MOVES)
    for s in table:
        moves = {c["s_over_r"]: (c["from"], c["to"]) for c in s["changed"]}
        assert moves == EXPECTED_MOVES[(s["threshold"], s["change"])], s["threshold"] + " " + s["change"]
        assert s["n_changed"] == len(moves)
    values = {(s["threshold"], s["change"]): (s["value"], s["clipped"]) for s in table}
    assert values[("full_height", "+50%")] == (1.0, True)
    assert values[("full_height", "-50%")] == (pytest.approx(0.45), False)
    assert values[("rapid_time", "+50%")] == (pytest.approx(202.5), False)
    assert values[("step_time", "-50%")][0] == pytest.approx(math.sqrt(2.0) / 2)


def _write_history(folder, times, rows):
    folder.mkdir(parents=True)
    with open(folder / "clogging.csv", "w") as fh:
        fh.write("t," + ",".join(f"layer_{k}" for k in range(10)) + "\n")
        for t, row in zip(times, rows):
            fh.write(f"{t}," + ",".join(str(int(c)) for c in row) + "\n")


def _history_of_s_over_r_6():
    # samples from t0 = 0.9 s. Layer 0 clogged at 1.0 s, open at 1.7 s: a locking of 0.7 s = 1.887 units
    # (>= sqrt 2 = 1.414, < 2.121); layers 0-5 clogged for good from 10 s, as the run's t_stop says.
    times = [0.9, 1.0, 1.7, 10.0, 11.0]
    low = [1] + [0] * 9
    final = [1] * 6 + [0] * 4
    return times, [[0] * 10, low, [0] * 10, final, final]


def test_histories_of_the_release_runs_change_their_letter(rows, tmp_path):
    run6 = next(r for r in rows if r["s_over_r"] == 6.0)
    _write_history(tmp_path / run6["run_id"], *_history_of_s_over_r_6())
    histories = bench.release_histories(rows, tmp_path)
    assert list(histories) == [run6["run_id"]]
    t, c = histories[run6["run_id"]]
    assert t.tolist() == [0.9, 1.0, 1.7, 10.0, 11.0] and c.dtype == bool and c.shape == (5, 10)
    out = bench.summary(rows, histories)
    # S/r 6: one unlocking (layer 0, 1.887 units >= 1.414): rule 4 -> P; the others have no history
    assert [r["v2_history"] for r in out["runs"]] == [None, None, "P", None, None]
    assert out["runs"][2]["n_unlockings"] == 1 and out["n_with_history"] == 1
    assert out["counts"]["v2_with_histories"] == {"R": 1, "P": 2, "B": 0, "I": 2}
    moves = {(s["threshold"], s["change"]): {c["s_over_r"]: (c["from"], c["to"]) for c in s["changed"]}
             for s in out["sensitivity"]}
    # with the history S/r 6 is P at the defaults; min_lock_time 0.707: still an unlocking, none change;
    # 2.121: the 1.887-unit locking no longer counts, S/r 6 falls back to B
    assert moves[("min_lock_time", "-50%")] == {}
    assert moves[("min_lock_time", "+50%")] == {6.0: ("P", "B")}
    # full_height 0.45 makes S/r 6 R (h 0.6 by tau 26.96) from P now; significant_height 0.75 makes it B
    assert moves[("full_height", "-50%")] == {5.0: ("P", "R"), 6.0: ("P", "R")}
    assert moves[("significant_height", "+50%")] == {5.0: ("P", "B"), 6.0: ("P", "B")}


def test_main_writes_the_table_and_reads_run_folders(store, rows, tmp_path, capsys):
    runs_dir = tmp_path / "runs"
    run6 = next(r for r in rows if r["s_over_r"] == 6.0)
    _write_history(runs_dir / run6["run_id"], *_history_of_s_over_r_6())
    # a folder of a run outside the release: θ = 40°, S/r 5, the same clog as S/r 6 above, E_m 0.5
    other = runs_dir / "other_run"
    _write_history(other, *_history_of_s_over_r_6())
    result = {"settings": {"theta": 40.0, "phi": 30.0, "s_over_r": 5.0, "seed": 2, "fidelity": "quick", "H": 1.35},
              "ended_by": "rest", "E_m": 0.5, "mechanism": "P", "t_stop": [9.1] * 6 + [NAN] * 4}
    (other / "result.json").write_text(json.dumps(result))
    out_path = tmp_path / "out.json"
    assert bench.main(["--root", str(store), "--runs", str(runs_dir), "--out", str(out_path)]) == 0
    written = json.loads(out_path.read_text())
    assert written["counts"]["v2"] == {"R": 1, "P": 1, "B": 1, "I": 2}   # from t_stop alone
    assert written["counts"]["v2_with_histories"] == {"R": 1, "P": 2, "B": 0, "I": 2}   # S/r 6: P
    assert written["runs"][3]["tau_first"] is None                        # NaN written as null
    # the outside folder, from its own result.json: layers 0-5 at 9.1 s (one event, h 0.6, tau 24.5) -> B; with
    # its history (the same early locking of 1.887 units, undone) -> P
    assert [(f["folder"], f["v1"], f["v2"], f["v2_history"]) for f in written["folders"]] == [
        ("other_run", "P", "B", "P")]
    printed = capsys.readouterr().out
    assert "v1 and v2 differ on 2 runs" in printed and "min_lock_time" in printed


def test_main_refuses_a_missing_runs_folder(store, tmp_path):
    with pytest.raises(SystemExit):
        bench.main(["--root", str(store), "--runs", str(tmp_path / "absent"), "--out", str(tmp_path / "o.json")])


def test_read_history_refuses_other_columns(tmp_path):
    (tmp_path / "clogging.csv").write_text("t,K\n0.0,1.0\n")
    with pytest.raises(ValueError, match="layer_0"):
        bench.read_history(tmp_path / "clogging.csv")
