"""Sleeping grains: islands of calm grains that are no longer integrated, and woken by any awake contact.

What must hold (``dem.Simulation``'s docstring states the rule): off, or on with thresholds nothing meets, a run
is bitwise that of the engine without sleep; a settled pile falls asleep; a grain landing on a sleeping layer
rests where it rests on an awake one and never passes through it; waking adds no energy; only the touched
island wakes; a resumed run is bitwise the uninterrupted one. Tolerances are stated with each assertion.
"""
import math

import numpy as np
import pytest

import dem
from tests.dem.conftest import G, MASS, R, RHO, add_box_of_planes

DT = 1e-4  # [s]: t_c ≈ 2.5e-3 s for these grains at k_n = 1e6 N/m
SLEEP = {"sleep_speed": 0.01, "sleep_duration": 0.1}  # [m/s], [s]


def make_sim(sleep=True, **kwargs):
    sim = dem.Simulation(gravity=(0.0, 0.0, -G), **(SLEEP if sleep is True else (sleep or {})), **kwargs)
    sim.set_contact(k_n=1e6, restitution=0.5, mu_s=0.5, mu_r=0.1)
    return sim


def layer(nx=4, ny=4, x0=0.0):
    """A square monolayer of touching grains resting on the floor, centres at z = R [m]."""
    gx, gy = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    z = R - MASS * G / 1e6  # the static overlap with the floor
    return np.column_stack([x0 + gx.ravel() * 2 * R, gy.ravel() * 2 * R, np.full(gx.size, z)])


def pile(seed=0):
    """36 grains dropped in a 0.3 m square box from a jittered lattice (a heap once settled)."""
    rng = np.random.default_rng(seed)
    g = np.stack(np.meshgrid(np.arange(3), np.arange(3), np.arange(4), indexing="ij"), -1).reshape(-1, 3)
    return 0.055 + 0.11 * g + rng.normal(0.0, 0.002, g.shape) * np.array([1, 1, 0])


def settled_pile(sleep=True, seconds=1.5):
    sim = make_sim(sleep)
    add_box_of_planes(sim, (0.0, 0.0, 0.0), (0.33, 0.33, 1.0))
    sim.add_spheres(pile(), radii=R, density=RHO)
    sim.run(seconds, dt=DT, chunk_steps=100)
    return sim


def test_bad_sleep_settings_are_refused_with_their_names():
    with pytest.raises(ValueError, match="sleep_speed and sleep_duration must be given together"):
        dem.Simulation(sleep_speed=0.01)
    with pytest.raises(ValueError, match="sleep_speed"):
        dem.Simulation(sleep_speed=-1.0, sleep_duration=0.1)
    with pytest.raises(ValueError, match="sleep_duration must be a finite time >= 0"):
        dem.Simulation(sleep_speed=0.01, sleep_duration=math.inf)
    with pytest.raises(ValueError, match="sleep is off"):
        dem.Simulation().update_sleep()


def test_sleep_that_never_triggers_leaves_the_run_bitwise_unchanged():
    # the same pile with sleep off and with a threshold no grain meets (1e-12 m/s): every array equal bit for bit
    off = settled_pile(sleep=None, seconds=0.6)
    on = settled_pile(sleep={"sleep_speed": 1e-12, "sleep_duration": 0.0}, seconds=0.6)
    assert not on.asleep.any()
    for name, value in off.state.arrays().items():
        np.testing.assert_array_equal(getattr(on.state, name), value, err_msg=name)
    assert on.awake_share == off.awake_share == 1.0


def test_a_settled_pile_falls_asleep_and_stops_being_integrated():
    sim = settled_pile()
    assert sim.asleep.all()  # 36 grains in one island, calm for 0.1 s within 1.5 s
    x = sim.positions
    assert sim.awake_share < 1.0
    share = sim.awake_share
    sim.run(0.5, dt=DT, chunk_steps=100)
    np.testing.assert_array_equal(sim.positions, x)  # not moved at all
    assert sim.kinetic_energy == 0.0
    assert sim.awake_share < share  # the 0.5 s asleep counted no awake grain-step


def drop_on_layer(sleep):
    """A grain released 0.05 m above the pocket of four grains of a monolayer; returns the simulation, the
    lowest height its centre reached [m] and the layer's heights before the drop [m]."""
    sim = make_sim(sleep)
    sim.add_plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0))
    sim.add_spheres(layer(), radii=R, density=RHO)
    sim.run(0.5, dt=DT, chunk_steps=100)
    z_layer = sim.positions[:, 2].copy()
    sim.add_spheres([[3 * R, 3 * R, 3.4 * R + 0.05]], radii=R, density=RHO)
    lowest = [math.inf]

    def watch(s):
        lowest[0] = min(lowest[0], s.positions[-1, 2])

    sim.run(1.0, dt=DT, chunk_steps=10, callback=watch)
    return sim, lowest[0], z_layer


def test_a_grain_landing_on_a_sleeping_layer_rests_as_on_an_awake_one_and_never_falls_through():
    asleep, low_asleep, z_asleep = drop_on_layer(True)
    awake, low_awake, _ = drop_on_layer(None)
    pocket = R + math.sqrt(2.0) * R  # the centre's height in the pocket of four touching grains
    # the impact at sqrt(2 g 0.05 m) ≈ 1 m/s overlaps the contacts by about v sqrt(m / k_n) ≈ 1.1 mm (0.02 R) at
    # most; a grain falling through would reach z = R, 1.4 R lower: the bound is the pocket less 0.1 R
    assert low_asleep > pocket - 0.1 * R
    # at rest where the same landing on an awake layer leaves it (the impact spreads the four a little, so
    # both sit about 1 mm below the pocket of touching grains)
    assert asleep.positions[-1, 2] == pytest.approx(awake.positions[-1, 2], abs=0.005 * R)
    # the layer was woken by the landing and stayed in place (within 0.01 R)
    np.testing.assert_allclose(asleep.positions[:-1, 2], z_asleep, atol=0.01 * R)
    assert low_awake > pocket - 0.1 * R


def test_waking_adds_no_energy():
    # a layer asleep; a grain placed at rest just above it falls 1 mm, touches it and wakes it: over that time
    # the total energy (kinetic, gravitational, elastic) may only fall. A woken grain given any speed would add
    # at least its ½ m v²; the margin is 1e-6 of the grain's m g R.
    sim = make_sim()
    sim.add_plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0))
    sim.add_spheres(layer(), radii=R, density=RHO)
    sim.run(0.5, dt=DT, chunk_steps=100)
    assert sim.asleep.all()
    sim.add_spheres([[R, R, R + math.sqrt(2.0) * R + 1e-3]], radii=R, density=RHO)
    before = sim.total_energy()
    energies = []
    sim.run(0.05, dt=DT, chunk_steps=5, callback=lambda s: energies.append(s.total_energy()))
    assert not sim.asleep[:-1].any()  # the landing woke the layer
    assert max(energies) <= before + 1e-6 * MASS * G * R


def pyramid(x0):
    """Five grains: four touching on the floor and one in their pocket, which links them into one island."""
    z = R - MASS * G / 1e6
    base = [[x0 + a * 2 * R, b * 2 * R, z] for a in (0, 1) for b in (0, 1)]
    return np.array(base + [[x0 + R, R, z + math.sqrt(2.0) * R - 1e-5]])


def test_only_the_touched_island_wakes():
    # two pyramids 1 m apart are two islands; a grain dropped on the first wakes it and leaves the second asleep
    sim = make_sim()
    sim.add_plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0))
    sim.add_spheres(np.vstack([pyramid(0.0), pyramid(1.0)]), radii=R, density=RHO)
    sim.run(0.5, dt=DT, chunk_steps=100)
    assert sim.asleep.all()
    labels = sim.state.island
    assert len(set(labels[:5])) == len(set(labels[5:])) == 1 and labels[0] != labels[5]
    second = sim.positions[5:].copy()
    top = sim.positions[4, 2]
    sim.add_spheres([[R, R, top + 2 * R + 0.02]], radii=R, density=RHO)
    woke = []
    sim.run(0.2, dt=DT, chunk_steps=10, callback=lambda s: woke.append(not s.asleep[:5].any()))
    assert any(woke)  # the first pyramid was awake at some check after the landing
    assert sim.asleep[5:10].all()  # the second never woke
    np.testing.assert_array_equal(sim.positions[5:10], second)


def test_moving_a_wall_wakes_every_grain():
    sim = make_sim()
    floor = sim.add_plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0))
    sim.add_spheres(layer(), radii=R, density=RHO)
    sim.run(0.5, dt=DT, chunk_steps=100)
    assert sim.asleep.all()
    sim.move_plane(floor, (0.0, 0.0, -0.01))
    assert not sim.asleep.any()
    sim.run(0.2, dt=DT, chunk_steps=100)
    assert np.all(sim.positions[:, 2] < R - 0.005)  # they followed the floor down


def test_nothing_sleeps_before_the_last_wall_removal():
    sim = make_sim()
    sim.add_plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0))
    sim.add_plane((1.0, 0.0, 0.0), (-1.0, 0.0, 0.0), remove_at=0.4)  # a gate no grain touches
    sim.add_spheres(layer(), radii=R, density=RHO)
    asleep_at = []
    sim.run(0.7, dt=DT, chunk_steps=100, callback=lambda s: asleep_at.append((s.time, s.asleep.any())))
    assert all(not a for t, a in asleep_at if t <= 0.4 + 1e-9)
    assert asleep_at[-1][1]


def test_a_resumed_run_with_sleep_is_bitwise_the_uninterrupted_one(tmp_path):
    straight = settled_pile(seconds=1.6)
    first = settled_pile(seconds=0.8)
    path = first.save_checkpoint(tmp_path / "half.npz")
    resumed = dem.Simulation.load_checkpoint(path)
    assert resumed.sleep_speed == SLEEP["sleep_speed"]
    resumed.run(0.8, dt=DT, chunk_steps=100)
    for name, value in straight.state.arrays().items():
        np.testing.assert_array_equal(getattr(resumed.state, name), value, err_msg=name)


def test_a_checkpoint_without_sleep_fields_loads_awake(tmp_path):
    import json
    sim = settled_pile(sleep=None, seconds=0.1)
    path = sim.save_checkpoint(tmp_path / "old.npz")
    with np.load(path) as data:
        meta = json.loads(str(data["meta"]))
        arrays = {k: data[k] for k in data.files if k not in ("meta", "asleep", "island", "calm_since")}
    for name in ("grain_steps", "awake_grain_steps"):
        del meta["state"][name]
    for name in ("sleep_speed", "sleep_duration"):
        del meta["settings"][name]
    np.savez(path, meta=np.array(json.dumps(meta)), **arrays)
    old = dem.Simulation.load_checkpoint(path)
    assert not old.asleep.any() and old.sleep_speed is None
    old.run(0.1, dt=DT, chunk_steps=100)
    sim.run(0.1, dt=DT, chunk_steps=100)
    np.testing.assert_array_equal(old.positions, sim.positions)


def test_removing_grains_keeps_the_sleeping_islands_usable():
    sim = make_sim()
    sim.add_plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0))
    sim.add_spheres(np.vstack([layer(), layer(x0=1.0)]), radii=R, density=RHO)
    sim.run(0.5, dt=DT, chunk_steps=100)
    assert sim.asleep.all()
    sim.remove_particles(np.arange(32) < 16)  # the first layer goes
    assert sim.asleep.all() and sim.state.island.max() < sim.n_particles
    sim.add_spheres([[1.0 + 3 * R, 3 * R, 3.4 * R + 0.02]], radii=R, density=RHO)
    sim.run(0.2, dt=DT, chunk_steps=10)  # the landing wakes the island through its relabelled id
    assert sim.positions[-1, 2] == pytest.approx(R + math.sqrt(2.0) * R, abs=0.05 * R)


def test_a_sleeping_pile_woken_by_a_projectile_ends_as_the_awake_pile_does():
    # the pile settles 1.5 s (asleep with sleep on), a grain falls on it from 0.4 m above its top and both runs
    # go on 1 s. Chaotic in detail; the rule: the centre of mass of all 37 grains agrees within 0.1 R on every
    # axis and the projectile's final height within R (the pile's surface is rough on the scale of R)
    ends = {}
    for sleep in (True, None):
        sim = settled_pile(sleep)
        assert sim.asleep.all() == bool(sleep)
        top = sim.positions[:, 2].max()
        sim.add_spheres([[0.165, 0.165, top + 0.4]], radii=R, density=RHO)
        awake_pile = []
        sim.run(1.0, dt=DT, chunk_steps=100, callback=lambda s: awake_pile.append(not s.asleep[:36].any()))
        assert any(awake_pile)  # woken by the impact (with sleep off, never asleep)
        ends[sleep] = sim.positions
    np.testing.assert_allclose(ends[True].mean(axis=0), ends[None].mean(axis=0), atol=0.1 * R)
    assert ends[True][-1, 2] == pytest.approx(ends[None][-1, 2], abs=R)
