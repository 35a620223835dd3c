"""Bad input to the engine and the scenes' command line: a clear error naming the argument (or file) and what is
allowed, nothing already computed lost, never a traceback from inside a library and never a silent result."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

import dem
from dem.scenes.cli import main
from dem.scenes.runner import CHECKPOINT, CheckpointExists, Interrupted, RunSetupError
from dem.scenes.slit_dam import SlitDamParameters, run_slit_dam
from tests.dem.conftest import RHO, R, interrupt_after


def run_cli(argv, capsys):
    """Exit code, stdout and stderr of ``python -m dem ARGV``; argparse's own exits count as codes too."""
    try:
        code = main(argv)
    except SystemExit as exc:
        code = exc.code
    out = capsys.readouterr()
    return code, out.out, out.err


# ---------------------------------------------------------------------------------------------------- engine
def test_adding_no_spheres_changes_nothing_and_later_grains_rest_on_the_floor():
    sim = dem.Simulation(gravity=(0.0, 0.0, -9.81))
    sim.add_plane((0, 0, 0), (0, 0, 1))
    assert sim.add_spheres(np.zeros((0, 3)), radii=R, density=RHO).size == 0
    assert sim.skin is None and sim.n_particles == 0
    sim.add_spheres([[0.0, 0.0, 2 * R]], radii=R, density=RHO)
    assert math.isfinite(sim.skin) and sim.skin > 0.0
    sim.run(0.5)
    z = sim.positions[0, 2]
    assert 0.98 * R < z < 2.0 * R  # bouncing on the floor (c = 0.8), never through it (with a NaN skin it fell)


@pytest.mark.parametrize("kwargs, match", [
    ({"energy_tolerance": math.nan}, "energy_tolerance must be a number > 0"),
    ({"energy_tolerance": -0.1}, "energy_tolerance must be a number > 0"),
    ({"energy_tolerance": 0.0}, "energy_tolerance must be a number > 0"),
    ({"initial_overlap_tolerance": math.nan}, "initial_overlap_tolerance must lie in \\[0, 1\\]"),
    ({"initial_overlap_tolerance": -1e-3}, "initial_overlap_tolerance must lie in \\[0, 1\\]"),
    ({"threads": 0}, "threads must be an integer in \\[1, "),
    ({"threads": 10**4}, "threads must be an integer in \\[1, "),
    ({"threads": 1.5}, "threads must be an integer in \\[1, "),
    ({"parallel_threshold": -1}, "parallel_threshold must be an integer >= 0"),
])
def test_simulation_settings_out_of_range_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        dem.Simulation(**kwargs)


def test_the_energy_check_can_be_switched_off_with_infinity_only():
    assert dem.Simulation(energy_tolerance=math.inf).energy_tolerance == math.inf


def test_positions_that_are_not_numbers_are_refused_naming_them():
    sim = dem.Simulation()
    with pytest.raises(ValueError, match="positions must be numbers"):
        sim.add_spheres([["a", 0, 0]], radii=R, density=RHO)
    with pytest.raises(ValueError, match="radii must be numbers"):
        sim.add_spheres([[0, 0, 0]], radii="big", density=RHO)


@pytest.mark.parametrize("content", [b"not a checkpoint", b"PK\x03\x04 truncated zip"])
def test_a_foreign_or_damaged_checkpoint_is_refused_naming_the_file(tmp_path, content):
    path = tmp_path / "state.npz"
    path.write_bytes(content)
    with pytest.raises(ValueError, match="state.npz is not a readable checkpoint") as info:
        dem.Simulation.load_checkpoint(path)
    assert "pickle" not in str(info.value)


def test_a_numpy_file_that_is_no_checkpoint_is_refused(tmp_path):
    np.savez(tmp_path / "other.npz", a=np.arange(3))
    with pytest.raises(ValueError, match="other.npz is not a readable checkpoint"):
        dem.Simulation.load_checkpoint(tmp_path / "other.npz")


# ---------------------------------------------------------------------------------------------------- scenes
def test_zero_steps_are_refused_not_reported_as_a_result(tmp_path):
    with pytest.raises(RunSetupError, match="max_steps must be an integer >= 1"):
        run_slit_dam(SlitDamParameters(fidelity="tiny", n_grains=30), tmp_path, max_steps=0)
    assert not (tmp_path / "result.json").exists()


def test_a_run_stopped_before_the_front_reaches_the_barrier_measures_nothing(tmp_path):
    # the tiny block starts 0.3 m from the barrier: after 0.05 s it has not reached it
    result = run_slit_dam(SlitDamParameters(fidelity="tiny", n_grains=30, max_time=0.05), tmp_path)
    assert result["status"] == "ok" and result["ended_by"] == "max_time"
    assert math.isnan(result["t0"]) and math.isnan(result["E_m"]) and math.isnan(result["E_K"])
    assert result["mechanism"] is None
    assert any("before the flow front reached the barrier" in w for w in result["warnings"])


def test_a_folder_holding_a_checkpoint_is_not_overwritten_without_resume(tmp_path):
    params = SlitDamParameters(fidelity="tiny", n_grains=30, no_barrier=True)
    (tmp_path / CHECKPOINT).write_bytes(b"the checkpoint of an interrupted run")
    with pytest.raises(CheckpointExists, match="--resume"):
        run_slit_dam(params, tmp_path)
    assert (tmp_path / CHECKPOINT).read_bytes() == b"the checkpoint of an interrupted run"


# ---------------------------------------------------------------------------------------------------- command line
TINY = ["run", "slit-dam", "--fidelity", "tiny", "--n-grains", "30", "--no-barrier", "--no-progress"]


@pytest.mark.parametrize("extra, match", [
    (["--max-steps", "0"], "--max-steps: must be an integer >= 1"),
    (["--threads", "99999"], "--threads: must be an integer in [1, "),
    (["--vtk-every", "-1"], "--vtk-every: must be a finite time > 0"),
    (["--vtk-every", "nan"], "--vtk-every: must be a finite time > 0"),
    (["--theta", "95"], "theta must lie in [0.0, 90.0)"),
])
def test_cli_options_out_of_range_exit_2_naming_them(tmp_path, capsys, extra, match):
    code, out, err = run_cli(TINY + ["--out", str(tmp_path / "run")] + extra, capsys)
    assert code == 2 and match in err and "Traceback" not in err
    assert not (tmp_path / "run" / "result.json").exists()


def test_cli_output_folders_that_cannot_be_used_exit_2_naming_them(tmp_path, capsys):
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    for out, match in ((str(a_file), "is an existing file"), (str(a_file / "below"), "cannot be made"),
                       ("", "out_dir must name a folder")):
        code, _, err = run_cli(TINY + ["--out", out], capsys)
        assert code == 2 and match in err and "Traceback" not in err, (out, err)
    assert a_file.read_text() == "x"


def test_cli_resume_of_a_damaged_checkpoint_or_state_exits_2_naming_the_file(tmp_path, capsys):
    run = tmp_path / "run"
    run.mkdir()
    (run / "checkpoint.npz").write_bytes(b"PK\x03\x04 cut short")
    (run / "scene_state.json").write_text('{"settings": {}}')
    code, _, err = run_cli(TINY + ["--resume", str(run)], capsys)
    assert code == 2 and "checkpoint.npz is not a readable checkpoint" in err and "Traceback" not in err
    (run / "scene_state.json").write_text('{"settings": {"thet')
    code, _, err = run_cli(TINY + ["--resume", str(run)], capsys)
    assert code == 2 and "scene_state.json cannot be read" in err
    assert (run / "checkpoint.npz").exists()  # nothing removed: the user decides


def test_half_a_checkpoint_is_refused_and_kept(tmp_path, capsys):
    # a run stopped between writing its checkpoint and its scene state leaves one of the two: resuming must
    # not start over silently (nor delete what is there)
    for present in ("checkpoint.npz", "scene_state.json"):
        run = tmp_path / present.split(".")[0]
        run.mkdir()
        (run / present).write_bytes(b"x")
        code, _, err = run_cli(TINY + ["--resume", str(run)], capsys)
        assert code == 2 and f"{present} has no" in err and "Traceback" not in err, err
        assert (run / present).read_bytes() == b"x" and not (run / "result.json").exists()


def test_a_scene_state_of_another_moment_than_its_checkpoint_is_refused(tmp_path, capsys, monkeypatch):
    # a kill between the two writes of a periodic checkpoint: the new simulation with the old scene state
    run = tmp_path / "run"
    stop = interrupt_after(monkeypatch, 3)
    with pytest.raises(Interrupted):
        run_slit_dam(SlitDamParameters(fidelity="tiny", no_barrier=True), run)
    stop()
    state = json.loads((run / "scene_state.json").read_text())
    state["checkpoint_step"] -= 1
    (run / "scene_state.json").write_text(json.dumps(state))
    code, _, err = run_cli(["run", "slit-dam", "--fidelity", "tiny", "--no-barrier", "--no-progress",
                            "--resume", str(run)], capsys)
    assert code == 2 and "stopped between writing the two" in err, err


def test_cli_prints_the_warnings_of_a_run_to_stderr(tmp_path, capsys):
    code, out, err = run_cli(["run", "slit-dam", "--fidelity", "tiny", "--n-grains", "30", "--max-time", "0.05",
                              "--no-progress", "--out", str(tmp_path / "run")], capsys)
    assert code == 0 and "warning: stopped by max_time" in err


def test_cli_material_map_turns_phi_into_that_maps_friction_and_refuses_its_out_of_range_phi(tmp_path, capsys):
    from dem.constitutive import friction_from_repose_angle, repose_angle_range
    code, _, _ = run_cli(TINY + ["--max-steps", "1", "--phi", "25", "--material-map", "heaps", "--out",
                                 str(tmp_path / "heaps")], capsys)
    settings = json.loads((tmp_path / "heaps" / "result.json").read_text())["settings"]
    assert code == 0 and (settings["mu_s"], settings["mu_r"]) == friction_from_repose_angle(25.0, "heaps")
    code, _, err = run_cli(TINY + ["--phi", str(repose_angle_range("heaps")[1] + 1.0), "--material-map", "heaps",
                                   "--out", str(tmp_path / "far")], capsys)
    assert code == 2 and "heaps' map on the ratio line" in err and "Traceback" not in err
