"""The adaptive campaign (designkit.adaptive) on a fake scene whose answer is a known step in S/r."""
import dataclasses
import json
import math
from pathlib import Path

import pandas as pd
import pytest

from database.sweep import parse_sweep
from designkit.adaptive import adaptive_campaign, sweep_text
from tests.database.test_database import PROV, FakeParameters

EDGE = 5.0  # the fake barrier retains (R, E_m 0.9) up to S/r = EDGE and lets through (I, E_m 0.05) above


@dataclasses.dataclass(frozen=True)
class StepScene:
    """run_slit_dam's signature; mechanism and E_m a step in S/r at EDGE, E_K 0.5."""

    calls: str
    fail_at: float | None = None  # S/r at which every barrier run raises
    outcomes: bool = True         # False: runs that end before the front reaches the barrier (no E_m, no letter)
    wall: float = 0.0             # wall seconds each run reports

    def __call__(self, params, out_dir, *, threads=1, progress=False, undisturbed=None):
        settings = dataclasses.asdict(params)
        with open(self.calls, "a") as fh:
            fh.write(json.dumps(settings) + "\n")
        if not params.no_barrier and params.s_over_r == self.fail_at:
            raise RuntimeError(f"fake failure at S/r {self.fail_at}")
        barrier = not params.no_barrier
        retains = barrier and params.s_over_r <= EDGE
        measured = barrier and self.outcomes
        result = {"settings": settings, **PROV, "host": "fake", "start_utc": "2025-01-01T00:00:00Z",
                  "end_utc": "2025-01-01T00:00:01Z", "wall_seconds": self.wall, "particle_steps": 1, "ended_by": "rest",
                  "mechanism": ("R" if retains else "I") if measured else None, "v_f": 1.0, "h_f": 0.2, "Fr": 0.7,
                  "t0": 0.3, "m_tot": 100.0, "m_stop": 90.0 if retains else 5.0, "m_base": 0.0 if barrier else None,
                  "E_m": (0.9 if retains else 0.05) if measured else math.nan, "E_K": 0.5 if barrier else math.nan,
                  "t_stop": [math.nan] * 10, "t_stop_z": [0.135 * (j + 0.5) for j in range(10)],
                  "kinetic_energy": {"t": [0.0, 0.1], "K": [1.0, 0.5]}, "status": "ok", "error": None}
        (Path(out_dir) / "result.json").write_text(json.dumps(result))
        return result


INITIAL = """
name = "step"
fidelity = "smoke"
[grid]
theta = 30.0
phi = 30.0
s_over_r = [2.0, 4.0, 8.0]
seed = [1, 2, 3]
max_time = 7.0
"""


def campaign(tmp_path, fail_at=None, outcomes=True, wall=0.0, progress=False, **kwargs):
    calls = tmp_path / "calls.jsonl"
    kwargs.setdefault("workers", 0)
    kwargs.setdefault("provenance", PROV)
    return adaptive_campaign(parse_sweep(INITIAL), root=tmp_path / "store", batch_dir=tmp_path / "batches",
                             scene_fn=StepScene(str(calls), fail_at, outcomes, wall), parameters_cls=FakeParameters,
                             progress=progress, **kwargs), calls


def test_the_campaign_closes_in_on_the_step_and_stops_when_done(tmp_path):
    import database
    report, calls = campaign(tmp_path, budget=100)
    assert report.ended_by == "done"
    runs = database.load(database.WORKING, root=tmp_path / "store", physics_version=1)
    barrier = runs[~runs["no_barrier"]]
    # 4 | 8 brackets the step: 6 (I), then 4 | 6: 5 (R); 5 | 6 is within min_gap: done
    assert sorted(set(barrier["s_over_r"])) == [2.0, 4.0, 5.0, 6.0, 8.0]
    assert len(barrier) == 15 and report.barrier_runs == 15
    assert set(barrier["max_time"]) == {7.0}  # new points carry their line's overrides
    assert [Path(b).name for b in report.batches[1:]] == ["step-batch1.toml", "step-batch2.toml"]
    n_calls = len(calls.read_text().splitlines())
    again, _ = campaign(tmp_path, budget=100)  # resumed: the batch files are run again, nothing is rerun
    assert again.ended_by == "done" and len(calls.read_text().splitlines()) == n_calls


def test_the_campaign_prints_runs_done_runs_left_and_the_time_left(tmp_path, capsys):
    report, _ = campaign(tmp_path, budget=100, wall=120.0, progress=True)
    lines = [line for line in capsys.readouterr().out.splitlines() if line.startswith("campaign step:")]
    # before the initial sweep (nothing stored yet), then before each proposal: after the 9 initial runs,
    # after batch 1 (S/r 6) and after batch 2 (S/r 5)
    assert lines[0] == "campaign step: 0 of 100 barrier runs done, 100 left; time left unknown until a run has finished"
    assert lines[1] == ("campaign step: 9 of 100 barrier runs done, 91 left; "
                        "about 3.0 h left at 120 s a run (mean of 9, median 120 s), 1 at once")
    assert lines[-1].startswith(f"campaign step: {report.barrier_runs} of 100 barrier runs done, "
                                f"{100 - report.barrier_runs} left;")
    assert len(lines) == 4
    again, _ = campaign(tmp_path, budget=100, wall=120.0, progress=True)  # resumed: a line before each batch file
    lines = [line for line in capsys.readouterr().out.splitlines() if line.startswith("campaign step:")]
    assert len(lines) == 4 and all(f"{report.barrier_runs} of 100" in line for line in lines[1:])


def test_progress_line_spreads_the_runs_left_over_the_runs_at_once():
    from designkit.adaptive import progress_line
    assert progress_line("v1", 10, 20, [100.0, 300.0, 200.0], 2) == (
        "campaign v1: 10 of 20 barrier runs done, 10 left; about 0.3 h left at 200 s a run (mean of 3, median "
        "200 s), 2 at once")
    # one run left on two workers still takes a whole run
    assert "about 0.1 h left at 360 s" in progress_line("v1", 19, 20, [360.0], 2)
    assert progress_line("v1", 25, 20, [100.0], 2).startswith("campaign v1: 25 of 20 barrier runs done, 0 left;")
    assert progress_line("v1", 1, 20, [float("nan"), 50.0], None) == (
        "campaign v1: 1 of 20 barrier runs done, 19 left; 50 s a run (mean of 1, median 50 s)")


def test_the_time_left_is_priced_at_the_mean_run_so_that_the_slow_tail_counts():
    from designkit.adaptive import progress_line
    # nine quick runs and one at its time limit: the median (100 s) would say 0.6 h for the 40 left on two cores,
    # the sum of 40 such runs is 40 * 370 s on two cores, 2.1 h
    line = progress_line("v1", 10, 50, [100.0] * 9 + [2800.0], 2)
    assert "about 2.1 h left at 370 s a run (mean of 10, median 100 s), 2 at once" in line


def test_the_budget_and_max_batches_end_the_campaign(tmp_path):
    report, _ = campaign(tmp_path / "a", budget=12)
    assert report.ended_by == "budget" and report.barrier_runs == 12
    report, _ = campaign(tmp_path / "c", budget=11)  # the next proposal (3 runs) does not fit in the 2 left
    assert report.ended_by == "budget" and report.barrier_runs == 9
    report, _ = campaign(tmp_path / "b", budget=100, max_batches=1)
    assert report.ended_by == "max_batches" and len(report.batches) == 2


def test_a_batch_whose_runs_all_fail_stops_the_campaign_instead_of_being_proposed_again(tmp_path):
    report, calls = campaign(tmp_path, fail_at=6.0, budget=100)
    assert report.ended_by == "stalled" and len(report.batches) == 2  # the initial sweep and batch 1 (S/r 6)
    n_calls = len(calls.read_text().splitlines())
    again, _ = campaign(tmp_path, fail_at=6.0, budget=100)  # resumed: batch 1 is skipped (failed), no batch 2
    assert again.ended_by == "stalled" and len(calls.read_text().splitlines()) == n_calls
    assert sorted(p.name for p in (tmp_path / "batches").iterdir()) == ["step-batch1.toml"]


def test_a_design_without_outcomes_says_so_rather_than_done(tmp_path):
    report, _ = campaign(tmp_path, outcomes=False, budget=100)
    assert report.ended_by == "no_outcomes" and report.barrier_runs == 0 and len(report.batches) == 1


def test_bad_arguments_are_refused_before_any_run(tmp_path):
    with pytest.raises(ValueError, match="budget must be an integer >= 1"):
        campaign(tmp_path, budget=0)
    with pytest.raises(ValueError, match="max_batches must be an integer >= 0"):
        campaign(tmp_path, budget=10, max_batches=-1)
    assert not (tmp_path / "store").exists()


def test_sweep_text_reads_back_as_the_same_points():
    points = [{"theta": 20.0, "phi": 30.0, "s_over_r": 6.5, "seed": 4, "max_time": 60.0}]
    sweep = parse_sweep(sweep_text("b1", "quick", points, physics_version=3, comment="two\nlines"))
    assert sweep.points == tuple(points) and sweep.physics_version == 3 and sweep.name == "b1"
    with pytest.raises(ValueError, match="must be finite"):
        sweep_text("b", "quick", [{"theta": math.nan}])


def test_the_command_line_refuses_a_bad_budget_with_its_name(tmp_path, capsys):
    from designkit.__main__ import main
    (tmp_path / "initial.toml").write_text(INITIAL)
    code = main(["adaptive", str(tmp_path / "initial.toml"), "--budget", "0", "--batch-dir", str(tmp_path / "b"),
                 "--root", str(tmp_path / "store")])
    assert code == 2 and "budget must be an integer >= 1" in capsys.readouterr().err


def test_the_same_campaign_on_a_dask_local_cluster_stores_the_same_runs(tmp_path, capsys):
    # two worker processes of a LocalCluster against the process pool of two workers: the scene and its
    # parameters cross to other processes both ways, and the two stores hold the same runs with the same outcomes
    import database
    distributed = pytest.importorskip("distributed")
    pool, _ = campaign(tmp_path / "pool", budget=100, workers=2)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        calls = tmp_path / "dask_calls.jsonl"
        report = adaptive_campaign(parse_sweep(INITIAL), root=tmp_path / "dask" / "store",
                                   batch_dir=tmp_path / "dask" / "batches", scene_fn=StepScene(str(calls), wall=60.0),
                                   parameters_cls=FakeParameters, provenance=PROV, client=client, progress=True,
                                   budget=100)
    assert report.ended_by == pool.ended_by == "done"
    columns = ["run_id", "status", "no_barrier", "s_over_r", "seed", "mechanism", "E_m", "E_K"]
    rows = [database.load(database.WORKING, root=root, physics_version=1)[columns].sort_values("run_id")
            .reset_index(drop=True) for root in (tmp_path / "pool" / "store", tmp_path / "dask" / "store")]
    pd.testing.assert_frame_equal(rows[0], rows[1])
    assert len(rows[0]) == 15 + 3, len(rows[0])  # the barrier runs and one undisturbed run per seed
    # the cluster's two worker threads are the runs at once of the time left (85 runs left after the last batch:
    # 43 rounds of 60 s)
    lines = [line for line in capsys.readouterr().out.splitlines() if line.startswith("campaign step:")]
    assert len(lines) == 4 and all(line.endswith("2 at once") for line in lines[1:])
    assert lines[-1].endswith("85 left; about 0.7 h left at 60 s a run (mean of 15, median 60 s), 2 at once")


def test_the_initial_design_of_v1_is_the_books_plan():
    from designkit.adaptive import initial_design
    sparse = initial_design((22.0, 38.0, 44.0), scaling_holds=True)
    full = initial_design((22.0, 38.0, 44.0), scaling_holds=False)
    at = lambda sweep, phi: [p for p in sweep.points if p["phi"] == phi]  # noqa: E731
    assert len(at(sparse, 30.0)) == len(at(full, 30.0)) == 7 * 7 * 3 == 147
    assert len(sparse.points) == 147 + 3 * 60 and len(full.points) == 4 * 147
    assert {p["theta"] for p in at(sparse, 30.0)} == {10.0, 15.0, 20.0, 25.0, 30.0, 35.0, 40.0}
    assert max(p["theta"] for p in full.points) == pytest.approx(4 / 3 * 44.0, abs=1e-6)
    assert {p["s_over_r"] for p in at(sparse, 44.0)} == {2.0, 4.0, 6.0, 10.0, 23.0}
    with pytest.raises(ValueError, match="angles of repose must differ"):
        initial_design((30.0,), scaling_holds=True)
    with pytest.raises(ValueError, match="scaling_holds must be True or False"):
        initial_design((25.0,), scaling_holds="yes")


def test_the_command_line_writes_the_initial_design_once_and_refuses_a_phi_outside_the_map(tmp_path, capsys):
    from database.sweep import load_sweep
    from designkit.__main__ import main

    out = tmp_path / "v1.toml"
    assert main(["initial-design", "--other-phis", "20,25,35", "--scaling", "not-shown", "--physics-version", "4",
                 "--out", str(out)]) == 0
    sweep = load_sweep(out)
    assert len(sweep.points) == 4 * 147 and sweep.physics_version == 4 and sweep.fidelity == "quick"
    assert "--scaling not-shown" in out.read_text().splitlines()[1]  # the command that wrote it, in its header
    sparse = tmp_path / "sparse.toml"
    assert main(["initial-design", "--other-phis", "20,25,35", "--scaling", "holds", "--out", str(sparse)]) == 0
    assert len(load_sweep(sparse).points) == 147 + 3 * 60
    capsys.readouterr()
    assert main(["initial-design", "--other-phis", "20", "--scaling", "holds", "--out", str(out)]) == 2
    assert "exists" in capsys.readouterr().err  # never overwritten
    assert main(["initial-design", "--other-phis", "20,45", "--scaling", "holds", "--physics-version", "4",
                 "--out", str(tmp_path / "x.toml")]) == 2
    err = capsys.readouterr().err
    assert "--other-phis" in err and "45" in err and "36.96" in err and not (tmp_path / "x.toml").exists()


# the fake scene reports the provenance it was given, which the campaign's plan does not foresee here
@pytest.mark.filterwarnings("ignore:.*stored under another run_id than planned")
def test_a_campaign_at_another_commit_warns_that_the_stored_runs_do_not_count(tmp_path):
    import warnings
    first, _ = campaign(tmp_path, budget=9, max_batches=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")                      # the same commit again: nothing to warn of
        campaign(tmp_path, budget=9, max_batches=0)
    later = {**PROV, "git_commit": "1" * 40}
    with pytest.warns(RuntimeWarning, match=r"the store holds 9 barrier runs of this campaign's lines at another "
                                            r"commit or work-tree state \(0000000 \(9\)\), which do not count here "
                                            r"\(1111111\)"):
        campaign(tmp_path, budget=9, max_batches=0, provenance=later)
    assert first.barrier_runs == 9
    # the same commit from a work tree with changes: its run ids differ too, and its table leaves the clean runs out
    clean, _ = campaign(tmp_path / "other", budget=9, max_batches=0)
    with pytest.warns(RuntimeWarning, match=r"\(0000000 \(9\)\), which do not count here \(0000000, with changes\)"):
        campaign(tmp_path / "other", budget=9, max_batches=0, provenance={**PROV, "git_dirty": True})


def test_the_campaign_table_keeps_the_runs_of_one_commit_and_work_tree_state(tmp_path):
    import database
    from designkit.adaptive import campaign_table
    campaign(tmp_path, budget=9, max_batches=0)
    runs = database.load(database.WORKING, root=tmp_path / "store", physics_version=1)
    sweep = parse_sweep(INITIAL)
    assert len(campaign_table(runs, sweep, PROV["git_commit"])) == 9
    assert len(campaign_table(runs, sweep, PROV["git_commit"], dirty=False)) == 9
    assert len(campaign_table(runs, sweep, PROV["git_commit"], dirty=True)) == 0     # none from a tree with changes
    assert len(campaign_table(runs, sweep, "1" * 40)) == 0


def test_a_batch_keeps_its_lines_slope_and_undisturbed_runs(tmp_path):
    # θ/φ is rounded to 6 digits in the acquisition: 35/30 read back as 1.166667 gave θ = 35.00001 for the new
    # openings, so another slope in the store and another undisturbed run for every seed of the line
    import database

    sweep = INITIAL.replace("theta = 30.0", "theta = 35.0")
    calls = tmp_path / "calls.jsonl"
    report = adaptive_campaign(parse_sweep(sweep), root=tmp_path / "store", batch_dir=tmp_path / "batches",
                               scene_fn=StepScene(str(calls)), parameters_cls=FakeParameters, progress=False,
                               workers=0, provenance=PROV, budget=100)
    runs = database.load(database.WORKING, root=tmp_path / "store", physics_version=1)
    assert report.ended_by == "done" and len(report.batches) > 1                   # batches were placed
    assert set(runs["theta"]) == {35.0}
    assert len(runs[runs["no_barrier"]]) == 3                                      # the initial's, one per seed
