"""The time of each wall's first contact (``Simulation.wall_first_contacts``), found at every step.

Expected times come from ballistics: a grain whose surface is a gap d from a plane and that approaches it at
speed u under acceleration a (along the normal) first overlaps it at t = (−u + sqrt(u² + 2 a d)) / a (t = d/u
without gravity). The engine evaluates forces at the end of each step, so the recorded time is the first step
end at or after t: within [t, t + dt] (the free flight of velocity Verlet is exact for constant gravity; the
bound allows for rounding of 1e-12 s).
"""
import math

import numpy as np
import pytest

import dem
from tests.dem.conftest import G, K_N, R, RHO, add_box_of_planes

ROUNDING = 1e-12  # [s]


def grain_above_floor(gap, u=0.0, threads=None):
    """One grain with its surface ``gap`` [m] above a floor plane, moving down at ``u`` [m/s] under gravity."""
    sim = dem.Simulation(gravity=(0.0, 0.0, -G), threads=threads)
    sim.set_contact(k_n=K_N, restitution=0.5, mu_s=0.5, mu_r=0.05)
    sim.add_plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0))
    sim.add_plane((0.0, 0.0, 5.0), (0.0, 0.0, -1.0))  # a lid never reached
    sim.add_spheres([[0.0, 0.0, R + gap]], radii=R, density=RHO, velocities=[[0.0, 0.0, -u]])
    return sim


@pytest.mark.parametrize("gap, u", [(0.2, 0.0), (0.013, 1.7), (1e-4, 0.0)])
def test_first_contact_of_a_falling_grain_is_its_ballistic_arrival(gap, u):
    sim = grain_above_floor(gap, u)
    dt = 1e-5
    assert np.all(np.isinf(sim.wall_first_contacts))  # nothing touched yet
    # one chunk over the whole impact and rebound: no observation sees the contact itself
    sim.run(0.5, dt=dt, chunk_steps=10**9)
    t_hit = (-u + math.sqrt(u * u + 2.0 * G * gap)) / G
    first = sim.wall_first_contacts
    assert t_hit - ROUNDING <= first[0] <= t_hit + dt + ROUNDING, (first[0], t_hit)
    assert math.isinf(first[1])  # the lid


def test_a_rebound_between_observations_is_found():
    # no gravity: the grain flies 0.05 m to a side wall at 2 m/s, touches it for one contact duration
    # (about 2 ms at this stiffness) and flies back; observations 20 ms apart never see it touching
    sim = dem.Simulation(gravity=(0.0, 0.0, 0.0))
    sim.set_contact(k_n=K_N, restitution=0.8, mu_s=0.0, mu_r=0.0)
    wall = sim.add_plane((0.5, 0.0, 0.0), (-1.0, 0.0, 0.0))
    sim.add_spheres([[0.5 - R - 0.05, 0.0, 0.0]], radii=R, density=RHO, velocities=[[2.0, 0.0, 0.0]])
    dt = 2e-5
    seen_touching = []
    sim.run(0.2, dt=dt, chunk_steps=1000, callback=lambda s: seen_touching.append(bool(s.wall_overlaps.any())))
    assert not any(seen_touching), "the contact should fall between observations in this set-up"
    assert sim.velocities[0, 0] < 0.0, "the grain must have rebounded"
    assert 0.025 - ROUNDING <= sim.wall_first_contacts[wall] <= 0.025 + dt + ROUNDING


def test_first_contact_is_kept_and_new_walls_start_untouched():
    sim = grain_above_floor(0.01)
    sim.run(0.2, dt=1e-5)
    first = sim.wall_first_contacts[0]
    assert math.isfinite(first)
    sim.run(0.2, dt=1e-5)  # the grain rests on the floor: still in contact, the first time stays
    assert sim.wall_first_contacts[0] == first
    sim.remove_particles(np.array([True]))
    new = sim.add_plane((0.0, 0.0, 2.0), (0.0, 0.0, -1.0))
    assert sim.wall_first_contacts[0] == first and math.isinf(sim.wall_first_contacts[new])


def test_first_contacts_are_the_same_serial_and_threaded(numba_threads):
    # a box of grains poured on a floor: many walls touched at many steps, by grains in several threads
    def poured(threads):
        rng = np.random.default_rng(3)
        sim = dem.Simulation(gravity=(0.0, 0.0, -G), threads=threads, parallel_threshold=1)
        sim.set_contact(k_n=K_N, restitution=0.5, mu_s=0.5, mu_r=0.05)
        add_box_of_planes(sim, (0.0, 0.0, 0.0), (0.6, 0.6, 2.0))
        g = 0.07 + np.arange(5) * 0.11
        grid = np.stack(np.meshgrid(g, g, 0.1 + np.arange(4) * 0.11, indexing="ij"), -1).reshape(-1, 3)
        sim.add_spheres(grid, radii=R, density=RHO, velocities=rng.normal(0.0, 1.0, grid.shape))
        sim.run(0.3, dt=2e-5)
        return sim.wall_first_contacts

    serial, threaded = poured(1), poured(2)
    assert np.all(np.isfinite(serial))  # every wall was reached
    np.testing.assert_array_equal(serial, threaded)
