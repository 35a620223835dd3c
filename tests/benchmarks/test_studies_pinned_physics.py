"""The finished studies whose runs are committed keep recognising them after the default material map changed
(physics 4): each pins the physics version of its runs, so its settings are those stored with them, Eq. 6's
friction for φ = 30° included. Cost: reads a few committed result files."""
from pathlib import Path

import pytest

from benchmarks import barrier_comparison, energy_breaking_study, sleep_study
from dem.constitutive import friction_from_repose_angle

RESULTS = Path(__file__).resolve().parents[2] / "benchmarks" / "results"


@pytest.mark.parametrize("study, folder, name, args", [
    (barrier_comparison, "barrier_comparison_runs", "theta20_seed1_undisturbed", (20.0, None, 1, None, "quick")),
    (barrier_comparison, "barrier_comparison_runs", "theta20_sr10_seed1_boxes", (20.0, 10.0, 1, "boxes", "quick")),
    (sleep_study, "sleep_study_runs", "theta35_seed1_undisturbed", (35.0, None, 1, None, "quick")),
    (sleep_study, "sleep_study_runs", "theta35_sr4_seed1_sleep5mm", (35.0, 4.0, 1, "sleep5mm", "quick")),
], ids=lambda v: v if isinstance(v, str) else None)
def test_a_study_of_physics_3_recognises_its_committed_runs(study, folder, name, args):
    params = study.parameters(*args)
    assert (params.mu_s, params.mu_r) == friction_from_repose_angle(30.0, "eq6") and params.physics_version == 3
    assert barrier_comparison.finished_result(RESULTS / folder / name, params) is not None


def test_the_energy_breaking_study_recognises_every_committed_run():
    work = RESULTS / "energy_breaking_runs"
    folders = {p.name for p in work.iterdir() if (p / "result.json").exists()}
    found = {task["key"] for task in energy_breaking_study.plan()
             if energy_breaking_study.finished(work / task["key"],
                                               energy_breaking_study.parameters(task["theta"], task["s_over_r"]))}
    assert folders and found == folders
