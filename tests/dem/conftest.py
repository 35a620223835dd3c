"""Shared by the engine tests: the article's grain, and the small systems more than one module builds from it.

The test modules import these by name (``from tests.dem.conftest import R, add_box_of_planes``); the folders
are packages, so this is the module pytest loaded as the folder's conftest, not a second copy.
"""
import math

import numba
import numpy as np
import pytest

import dem

G = 9.81  # gravity [m/s²]
R = 0.05  # grain radius [m]
RHO = 2500.0  # grain density [kg/m³]
MASS = RHO * 4.0 / 3.0 * math.pi * R**3  # mass of one grain [kg]
K_N = 1.0e6  # normal contact stiffness [N/m]


def add_box_of_planes(sim, lower, upper, top=False):
    """Planes on the faces of the box [lower, upper] facing inwards (floor and four sides, optionally a lid)."""
    for axis in range(3):
        for side, corner in ((1.0, lower), (-1.0, upper)):
            if axis == 2 and side < 0 and not top:
                continue
            normal = np.zeros(3)
            normal[axis] = side
            sim.add_plane(corner, normal)


def head_on_pair(restitution, v0=0.5, **contact):
    """Two grains 2 mm apart closing head-on at 2 v0 [m/s] along x, no gravity, frictionless unless told."""
    sim = dem.Simulation(gravity=(0.0, 0.0, 0.0))
    contact.setdefault("mu_s", 0.0)
    contact.setdefault("mu_r", 0.0)
    sim.set_contact(k_n=K_N, restitution=restitution, **contact)
    sim.add_spheres([[-R - 1e-3, 0, 0], [R + 1e-3, 0, 0]], radii=R, density=RHO,
                    velocities=[[v0, 0, 0], [-v0, 0, 0]])
    return sim


def incline_gravity(theta_deg):
    """Gravity [m/s²] in the frame of a floor inclined by theta_deg [deg] down along +x."""
    th = math.radians(theta_deg)
    return (G * math.sin(th), 0.0, -G * math.cos(th))


def interrupt_after(monkeypatch, n_observations):
    """Make the scene runner's observation loop raise Ctrl-C after ``n_observations`` records; returns a function
    that undoes it."""
    from dem.scenes import runner

    original = runner.observe
    calls = {"n": 0}

    def interrupting_observe(sim, **kw):
        record = kw["record"]

        def record_then_interrupt(s):
            record(s)
            calls["n"] += 1
            if calls["n"] == n_observations:
                raise KeyboardInterrupt
        kw["record"] = record_then_interrupt
        return original(sim, **kw)

    monkeypatch.setattr(runner, "observe", interrupting_observe)
    return lambda: monkeypatch.setattr(runner, "observe", original)


@pytest.fixture
def numba_threads():
    """For a test that runs ``Simulation(threads=2)``: skipped when numba allows fewer than 2 threads (a
    one-core machine, or NUMBA_NUM_THREADS=1), and numba's thread count restored after it."""
    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("needs numba to allow at least 2 threads")
    before = numba.get_num_threads()
    yield
    numba.set_num_threads(before)
