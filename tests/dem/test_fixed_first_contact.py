"""The time of each fixed sphere's first contact with a free grain (``Simulation.fixed_first_contacts``).

Expected times come from ballistics, as for the walls (tests/dem/test_wall_first_contact.py): a grain whose
surface is a gap d from a fixed sphere's surface along the line of their centres, approaching at speed u under
acceleration a along that line, first overlaps it at t = (−u + sqrt(u² + 2 a d)) / a (t = d/u without gravity).
Forces are evaluated at the end of each step, so the recorded time is the first step end at or after t: within
[t, t + dt] (the free flight of velocity Verlet is exact for constant gravity; 1e-12 s allows for rounding).
"""
import math

import numpy as np
import pytest

import dem
from tests.dem.conftest import G, K_N, R, RHO

ROUNDING = 1e-12  # [s]


def grain_above_fixed_sphere(gap, u=0.0, fixed_first=True, threads=None):
    """A fixed sphere at the origin and a grain straight above it, surfaces ``gap`` [m] apart, moving down at
    ``u`` [m/s] under gravity; a second fixed sphere far off that no grain reaches. ``fixed_first`` adds the
    fixed spheres before the grain (else after), so that both orders of a listed pair are met."""
    sim = dem.Simulation(gravity=(0.0, 0.0, -G), threads=threads)
    sim.set_contact(k_n=K_N, restitution=0.5, mu_s=0.5, mu_r=0.05)
    fixed = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]
    grain = [[0.0, 0.0, 2 * R + gap]]
    if fixed_first:
        sim.add_spheres(fixed, radii=R, density=RHO, fixed=True)
    sim.add_spheres(grain, radii=R, density=RHO, velocities=[[0.0, 0.0, -u]])
    if not fixed_first:
        sim.add_spheres(fixed, radii=R, density=RHO, fixed=True)
    return sim


@pytest.mark.parametrize("fixed_first", [True, False])
@pytest.mark.parametrize("gap, u", [(0.2, 0.0), (0.013, 1.7), (1e-4, 0.0)])
def test_first_contact_of_a_grain_falling_on_a_fixed_sphere_is_its_ballistic_arrival(gap, u, fixed_first):
    sim = grain_above_fixed_sphere(gap, u, fixed_first)
    dt = 1e-5
    assert np.all(np.isinf(sim.fixed_first_contacts))  # nothing touched yet
    # one chunk over the impact and the rebounds: no observation sees the contact itself
    sim.run(0.5, dt=dt, chunk_steps=10**9)
    t_hit = (-u + math.sqrt(u * u + 2.0 * G * gap)) / G
    first = sim.fixed_first_contacts
    fixed = sim.fixed
    hit, far = np.flatnonzero(fixed)
    assert t_hit - ROUNDING <= first[hit] <= t_hit + dt + ROUNDING, (first[hit], t_hit)
    assert math.isinf(first[far])  # 1 m away: never reached
    assert np.all(np.isinf(first[~fixed]))  # a free grain carries no first-contact time


def test_a_rebound_on_a_fixed_sphere_between_observations_is_found():
    # no gravity: the grain flies a gap of 0.05 m to a fixed sphere at 2 m/s, touches it for one contact
    # duration (about 2 ms) and flies back; observations 20 ms apart never see it touching
    sim = dem.Simulation(gravity=(0.0, 0.0, 0.0))
    sim.set_contact(k_n=K_N, restitution=0.8, mu_s=0.0, mu_r=0.0)
    sim.add_spheres([[0.0, 0.0, 0.0]], radii=R, density=RHO, fixed=True)
    sim.add_spheres([[-2 * R - 0.05, 0.0, 0.0]], radii=R, density=RHO, velocities=[[2.0, 0.0, 0.0]])
    dt = 2e-5
    seen_touching = []
    sim.run(0.2, dt=dt, chunk_steps=1000, callback=lambda s: seen_touching.append(s.n_contacts > 0))
    assert not any(seen_touching), "the contact should fall between observations in this set-up"
    assert sim.velocities[1, 0] < 0.0, "the grain must have rebounded"
    assert 0.025 - ROUNDING <= sim.fixed_first_contacts[0] <= 0.025 + dt + ROUNDING


def test_first_contact_is_kept_through_rest_and_removal_and_follows_its_sphere():
    sim = grain_above_fixed_sphere(0.01, fixed_first=False)  # grain 0, fixed spheres 1 and 2
    sim.run(0.3, dt=1e-5)
    first = sim.fixed_first_contacts[1]
    assert math.isfinite(first)
    sim.run(0.2, dt=1e-5)  # the grain rests (or rolls off): the first time stays
    assert sim.fixed_first_contacts[1] == first
    sim.remove_particles(np.array([True, False, False]))  # the grain goes; the spheres move up one index
    got = sim.fixed_first_contacts
    assert got.shape == (2,) and got[0] == first and math.isinf(got[1])
    new = sim.add_spheres([[3.0, 0.0, 0.0]], radii=R, density=RHO, fixed=True)
    assert new.size == 1 and math.isinf(sim.fixed_first_contacts[-1])


def test_first_contacts_survive_a_checkpoint_and_a_resumed_run_is_bitwise_the_same(tmp_path):
    dt = 1e-5
    whole = grain_above_fixed_sphere(0.02)
    whole.run(0.15, dt=dt)
    part = grain_above_fixed_sphere(0.02)
    part.run(0.05, dt=dt)  # before the impact (t = sqrt(2 · 0.02 / g) = 0.064 s)
    assert np.all(np.isinf(part.fixed_first_contacts))
    part.save_checkpoint(tmp_path / "before.npz")
    resumed = dem.Simulation.load_checkpoint(tmp_path / "before.npz")
    resumed.run(0.10, dt=dt)
    np.testing.assert_array_equal(resumed.fixed_first_contacts, whole.fixed_first_contacts)
    np.testing.assert_array_equal(resumed.positions, whole.positions)
    assert math.isfinite(whole.fixed_first_contacts[0])
    # after the impact: the time recorded is carried by the checkpoint and its state
    whole.save_checkpoint(tmp_path / "after.npz")
    loaded = dem.Simulation.load_checkpoint(tmp_path / "after.npz")
    np.testing.assert_array_equal(loaded.state.fixed_first_contact, whole.fixed_first_contacts)


def test_fixed_first_contacts_are_the_same_serial_and_threaded(numba_threads):
    # grains rained on a bed of fixed spheres: many spheres first touched at many steps, in several threads
    def poured(threads):
        rng = np.random.default_rng(5)
        sim = dem.Simulation(gravity=(0.0, 0.0, -G), threads=threads, parallel_threshold=1)
        sim.set_contact(k_n=K_N, restitution=0.5, mu_s=0.5, mu_r=0.05)
        g = np.arange(6) * 2.0 * R
        bed = np.stack(np.meshgrid(g, g, [0.0], indexing="ij"), -1).reshape(-1, 3)
        sim.add_spheres(bed, radii=R, density=RHO, fixed=True)
        c = R + np.arange(5) * 2.1 * R
        rain = np.stack(np.meshgrid(c, c, 3 * R + np.arange(3) * 2.1 * R, indexing="ij"), -1).reshape(-1, 3)
        sim.add_spheres(rain, radii=R, density=RHO, velocities=rng.normal(0.0, 0.3, rain.shape))
        sim.run(0.3, dt=2e-5)
        return sim.fixed_first_contacts

    serial, threaded = poured(1), poured(2)
    assert np.isfinite(serial).sum() >= 16  # the bed under the 5 x 5 columns was reached
    np.testing.assert_array_equal(serial, threaded)
