"""Fuzzing the engine's public entry points with non-finite, negative, huge, wrongly typed and empty values:
each input gives a clear error naming the argument, or a correct result; never a traceback from inside a
library (a TypeError from numpy, an OverflowError, a numba error) and never a silent non-finite state."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import dem
from dem.scenes.cli import main

ODD = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True), st.integers(min_value=-10**30, max_value=10**30),
    st.sampled_from([0, -1, 1e300, -1e300, 1e-300, float("nan"), float("inf"), "", "1", "abc", None, True, [], [1.0],
                     (1.0, 2.0), {"a": 1}]),
    st.text(max_size=4), st.lists(st.floats(), max_size=4))
FUZZ = settings(derandomize=True, max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
CLI_FUZZ = settings(derandomize=True, max_examples=4, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


def assert_named(exc: Exception, *names: str) -> None:
    assert isinstance(exc, (ValueError, TypeError)), f"{type(exc).__name__}: {exc}"
    assert any(name in str(exc) for name in names), f"the error names none of {names}: {exc}"


SIMULATION_ARGS = ("gravity", "skin", "time_step_fraction", "initial_overlap_tolerance", "energy_tolerance", "threads",
                   "parallel_threshold")


@pytest.mark.parametrize("name", SIMULATION_ARGS)
@FUZZ
@given(value=ODD)
def test_simulation_settings(name, value):
    try:
        sim = dem.Simulation(**{name: value})
    except Exception as exc:  # noqa: BLE001 - the point: which exception, and what it says
        assert_named(exc, name)
        return
    assert isinstance(sim, dem.Simulation)


CONTACT_ARGS = ("k_n", "k_t", "restitution", "mu_s", "mu_r", "alpha_t", "wall_restitution", "wall_mu_s", "wall_mu_r",
                "max_overlap_fraction")


@pytest.mark.parametrize("name", CONTACT_ARGS)
@FUZZ
@given(value=ODD)
def test_contact_parameters(name, value):
    sim = dem.Simulation()
    try:
        sim.set_contact(**{name: value})
    except Exception as exc:  # noqa: BLE001
        assert_named(exc, name)
        return
    assert math.isfinite(getattr(sim.contact, name)) and getattr(sim.contact, name) >= 0.0


@pytest.mark.parametrize("name", ["positions", "radii", "density", "velocities", "angular_velocities"])
@FUZZ
@given(value=ODD)
def test_adding_spheres(name, value):
    sim = dem.Simulation(gravity=(0.0, 0.0, -9.81))
    sim.add_plane((0, 0, 0), (0, 0, 1))
    kwargs = {"positions": [[0.0, 0.0, 0.1]], "radii": 0.05, "density": 2500.0, name: value}
    try:
        sim.add_spheres(**kwargs)
    except Exception as exc:  # noqa: BLE001
        assert_named(exc, name)
        return
    if sim.n_particles:
        try:
            sim.run(0.01)
        except dem.SimulationError as exc:  # a clear diagnostic of what the input does (a 1e3 m/s impact, say)
            assert exc.kind in ("overlap", "energy", "nan") and str(exc)
            return
        except ValueError as exc:  # refused at the start of the run: an overlap with the floor, a dt bound
            assert_named(exc, "positions", "dt")
            return
        assert np.all(np.isfinite(sim.positions)) and np.all(np.isfinite(sim.velocities))


@pytest.mark.parametrize("method, names", [("add_plane", ("point", "normal")), ("add_box", ("lower", "upper"))])
@FUZZ
@given(value=ODD, which=st.integers(0, 1))
def test_adding_walls(method, names, value, which):
    sim = dem.Simulation()
    args = [(0.0, 0.0, 0.0), (0.0, 0.0, 1.0)] if method == "add_plane" else [(0.0, 0.0, 0.0), (1.0, 1.0, 1.0)]
    args[which] = value
    try:
        getattr(sim, method)(*args)
    except Exception as exc:  # noqa: BLE001
        assert_named(exc, *names, "normal")
        return
    assert len(sim.walls) == 1


@pytest.mark.parametrize("name", ["duration", "dt", "chunk_steps"])
@FUZZ
@given(value=ODD)
def test_running(name, value):
    sim = dem.Simulation(gravity=(0.0, 0.0, -9.81))
    sim.add_plane((0, 0, 0), (0, 0, 1))
    sim.add_spheres([[0.0, 0.0, 0.06]], radii=0.05, density=2500.0)
    kwargs = {"duration": 0.001, name: value}
    number = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if number and ((name == "duration" and value > 0.02) or (name == "dt" and 0 < value < 1e-6)):
        return  # a valid long run: nothing to learn from it but time
    try:
        sim.run(**kwargs)
    except Exception as exc:  # noqa: BLE001
        assert_named(exc, name)
        return
    assert np.all(np.isfinite(sim.positions))


CLI_FLAGS = ["--theta", "--phi", "--s-over-r", "--seed", "--dt", "--max-time", "--n-grains", "--max-steps", "--threads",
             "--vtk-every", "--fidelity"]


@pytest.mark.parametrize("flag", CLI_FLAGS)
@CLI_FUZZ
@given(text=st.one_of(st.sampled_from(["nan", "inf", "-inf", "-1", "0", "1e300", "", "abc", "1e-300", "3.5"]),
                      st.text(max_size=5)))
def test_the_slit_dam_command_line(flag, text, tmp_path_factory, capsys):
    out = tmp_path_factory.mktemp("run")
    argv = ["run", "slit-dam", "--fidelity", "tiny", "--n-grains", "2", "--max-steps", "3", "--no-barrier",
            "--no-progress", "--out", str(out), flag, text]
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse refuses a value of the wrong type or choice, naming the flag
        code = exc.code
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert code in (0, 1, 2), code
    if code == 2:
        assert err.strip(), "an error must be printed"
    else:
        assert (out / "result.json").exists()
