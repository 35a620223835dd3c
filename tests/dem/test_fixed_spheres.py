"""Fixed spheres: grains that never move (a barrier built of spheres), against closed forms.

Expected values come from mechanics: a head-on impact on an immovable body returns the wall restitution; a
point mass sliding without friction from the top of a fixed sphere leaves it where cos θ = 2/3 cos θ0 (θ
from the vertical through the centres, R the distance of the centres); a sphere rolling without slip over it
gains v² = 10/7 g R (cos θ0 − cos θ); a sphere at rest in the pocket of three touching fixed spheres sits at the
height the three contacts' statics give. Tolerances are stated with each assertion.
"""
import math

import numpy as np
import pytest

import dem
from tests.dem.conftest import G, K_N, MASS, R, RHO


def sim_with(gravity=(0.0, 0.0, -G), **contact):
    sim = dem.Simulation(gravity=gravity)
    contact.setdefault("k_n", K_N)
    sim.set_contact(**contact)
    return sim


def test_rebound_on_a_fixed_sphere_returns_the_wall_restitution():
    # no gravity, frictionless: the grain meets the fixed sphere head-on at 1 m/s
    sim = sim_with(gravity=(0.0, 0.0, 0.0), restitution=0.9, wall_restitution=0.5, mu_s=0.0, mu_r=0.0)
    sim.add_spheres([[0.0, 0.0, 0.0]], radii=R, density=RHO, fixed=True)
    sim.add_spheres([[2 * R + 1e-3, 0.0, 0.0]], radii=R, density=RHO, velocities=[[-1.0, 0.0, 0.0]])
    x_fixed = sim.positions[0].copy()
    sim.run(0.05, dt=1e-6)
    assert sim.n_contacts == 0
    v = sim.velocities
    assert v[1, 0] == pytest.approx(0.5, rel=0.01)  # the wall restitution within 1 % (SPEC §1)
    np.testing.assert_array_equal(sim.positions[0], x_fixed)  # exactly immobile
    np.testing.assert_array_equal(v[0], 0.0)
    np.testing.assert_array_equal(sim.angular_velocities[0], 0.0)


def detach_angle(mu_s, theta0=0.02, dt=1e-5):
    """Angle [rad] from the vertical at which a grain released at theta0 on top of a fixed sphere of the same
    radius leaves it, and the grain's speed at 30° [m/s] (NaN if it left before)."""
    sim = sim_with(restitution=0.9, mu_s=0.5, wall_mu_s=mu_s, mu_r=0.0, wall_mu_r=0.0)
    sim.add_spheres([[0.0, 0.0, 0.0]], radii=R, density=RHO, fixed=True)
    # the grain rests on the fixed sphere with the static overlap m g / k_n along the line of centres
    d = 2 * R - MASS * G * math.cos(theta0) / K_N
    sim.add_spheres([[d * math.sin(theta0), 0.0, d * math.cos(theta0)]], radii=R, density=RHO)
    out = {"detach": math.nan, "v30": math.nan}

    def watch(s):
        x = s.positions[1]
        theta = math.atan2(x[0], x[2])
        if math.isnan(out["v30"]) and theta >= math.radians(30.0):
            out["v30"] = float(np.linalg.norm(s.velocities[1]))
        if s.n_contacts == 0:
            out["detach"] = theta
            return True
        return False

    sim.run(2.0, dt=dt, chunk_steps=5, callback=watch)
    return out


def test_a_frictionless_grain_leaves_a_fixed_sphere_at_cos_two_thirds():
    theta0 = 0.02
    got = detach_angle(mu_s=0.0, theta0=theta0)
    expected = math.acos(2.0 / 3.0 * math.cos(theta0))  # 48.19° for theta0 -> 0
    # 0.3°: the contact is found open within 5 steps (about 0.01°) and the spring's compliance moves the path
    assert math.degrees(got["detach"]) == pytest.approx(math.degrees(expected), abs=0.3)


def test_a_grain_rolls_over_a_rough_fixed_sphere_without_slip():
    theta0 = 0.02
    got = detach_angle(mu_s=1.0, theta0=theta0)
    # rolling without slip needs mu >= 2 tan(θ) / (17 cos θ − 10) = 0.21 at 30°: below the given 1.0
    big_r = 2 * R
    expected = math.sqrt(10.0 / 7.0 * G * big_r * (math.cos(theta0) - math.cos(math.radians(30.0))))
    # 1 %: the tangential spring's compliance and the dashpots take a little of the energy
    assert got["v30"] == pytest.approx(expected, rel=0.01)
    # it stays on longer than the frictionless grain (48.2°), up to at most the no-slip limit 54.0°
    assert math.radians(48.2) < got["detach"] <= math.acos(10.0 / 17.0 * math.cos(theta0)) + math.radians(0.3)


def pocket_of_three(mu_s=0.5):
    """Three touching fixed spheres of radius R, centres at z = 0; a grain dropped into the pocket on top."""
    sim = sim_with(restitution=0.5, mu_s=mu_s, mu_r=0.05)
    c = 2 * R / math.sqrt(3.0)  # circumradius of the triangle of side 2R
    base = [[c * math.cos(a), c * math.sin(a), 0.0] for a in (0.0, 2 * math.pi / 3, 4 * math.pi / 3)]
    sim.add_spheres(base, radii=R, density=RHO, fixed=True)
    sim.add_spheres([[0.0, 0.0, 2 * R * math.sqrt(2.0 / 3.0) + 0.01]], radii=R, density=RHO)
    return sim, c


@pytest.mark.parametrize("mu_s", [0.0, 0.5])
def test_a_grain_comes_to_rest_in_the_pocket_of_three_fixed_spheres(mu_s):
    sim, c = pocket_of_three(mu_s)
    base = sim.positions[:3].copy()
    sim.run(1.0, dt=2e-5)
    # frictionless statics: each contact carries N = m g / (3 cos α), cos α = z / (2R − δ), δ = N / k_n
    rigid = z = 2 * R * math.sqrt(2.0 / 3.0)
    for _ in range(50):
        delta = MASS * G * (2 * R) / (3.0 * K_N * z)
        z = math.sqrt((2 * R - delta) ** 2 - c * c)
    x = sim.positions[3]
    if mu_s == 0.0:
        assert abs(x[2] - z) < 1e-8, (x[2], z)  # [m]; δ itself is 5e-6 m
    else:
        # friction takes part of the weight on the tangential springs (statically indeterminate): the grain
        # sits between the frictionless height and the rigid one
        assert z < x[2] < rigid, (z, x[2], rigid)
    assert np.hypot(x[0], x[1]) < 1e-9  # on the axis, by symmetry [m]
    assert np.linalg.norm(sim.velocities[3]) < 1e-6  # at rest [m/s]
    np.testing.assert_array_equal(sim.positions[:3], base)
    # the three fixed spheres carry the grain's weight (their own weight is in their force too)
    carried = sim.forces[:3].sum(axis=0) - 3 * MASS * np.array([0.0, 0.0, -G])
    np.testing.assert_allclose(carried, [0.0, 0.0, -MASS * G], rtol=0, atol=1e-6 * MASS * G)


def test_fixed_spheres_meet_neither_each_other_nor_walls():
    # a touching, overlapping row of fixed spheres sunk into the floor, and one grain over it
    sim = sim_with(restitution=0.5, mu_s=0.5, mu_r=0.05)
    sim.add_plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0))
    row = [[1.8 * R * k, 0.0, 0.5 * R] for k in range(10)]
    sim.add_spheres(row, radii=R, density=RHO, fixed=True)  # 10 % pair overlaps, half a radius in the floor
    sim.add_spheres([[0.0, 0.0, 2.5 * R]], radii=R, density=RHO)
    sim.run(0.2, dt=2e-5)
    owner = np.repeat(np.arange(sim.n_particles), np.diff(sim.state.row_start))
    listed = np.stack([owner, sim.state.nbr], axis=1)
    assert len(listed) and np.all(np.any(listed == 10, axis=1))  # every listed pair has the grain in it
    assert np.all(sim.wall_overlaps[:10] == 0.0)
    np.testing.assert_array_equal(sim.positions[:10], np.array(row))


def test_fixed_spheres_serial_and_threaded_agree_bitwise(numba_threads):
    def poured(threads):
        rng = np.random.default_rng(4)
        sim = dem.Simulation(gravity=(0.0, 0.0, -G), threads=threads, parallel_threshold=1)
        sim.set_contact(k_n=K_N, restitution=0.5, mu_s=0.5, mu_r=0.05)
        g = np.arange(6) * 2.05 * R
        bed = np.stack(np.meshgrid(g, g, [0.0], indexing="ij"), -1).reshape(-1, 3)
        sim.add_spheres(bed, radii=R, density=RHO, fixed=True)
        top = bed[:20] + [0.5 * R, 0.5 * R, 3 * R]
        sim.add_spheres(top, radii=R, density=RHO, velocities=rng.normal(0.0, 0.5, top.shape))
        sim.run(0.2, dt=2e-5)
        return sim.positions, sim.velocities, sim.forces

    for a, b in zip(poured(1), poured(2)):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("kwargs, match", [
    (dict(velocities=[[1.0, 0.0, 0.0]], fixed=True), "velocities of a fixed sphere"),
    (dict(angular_velocities=[[0.0, 1.0, 0.0]], fixed=True), "angular_velocities of a fixed sphere"),
    (dict(fixed=[True, False]), "fixed must be"),
    (dict(fixed="yes"), "fixed must be"),
])
def test_bad_fixed_input_is_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        sim_with().add_spheres([[0.0, 0.0, 1.0]], radii=R, density=RHO, **kwargs)
