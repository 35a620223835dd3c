"""Closed-form verification of the contact law (SPEC §1, shared/reference/contact_benchmarks.md).

Tolerances are stated per test. Expected values come from the formulas in the reference file or from
rigid-body mechanics, never from the engine's own output.
"""
import math

import numpy as np
import pytest

import dem
from dem.contact import clamped_restitution, damping_ratio
from tests.dem.conftest import G, K_N, MASS, R, RHO, head_on_pair, incline_gravity


def contact_time_of_run(sim, duration, dt):
    """Run step by step; return the time spent with at least one contact [s]."""
    in_contact = []
    sim.run(duration, dt=dt, chunk_steps=1, callback=lambda s: in_contact.append(s.n_contacts > 0 or
                                                                                  np.any(s.state.wdelta > 0)))
    return sum(in_contact) * dt


def test_reference_values_of_the_damping_ratio():
    # contact_benchmarks.md: c = 0.2, 0.4, 0.6, 0.8 -> zeta = 0.456, 0.280, 0.161, 0.071 (3 decimals)
    for c, zeta in [(0.2, 0.456), (0.4, 0.280), (0.6, 0.161), (0.8, 0.071)]:
        assert damping_ratio(c) == pytest.approx(zeta, abs=6e-4)
    # the plain zeta under a no-attraction clamp returns 0.325, 0.550, 0.808 (contact_benchmarks.md)
    for c, clamped in [(0.2, 0.325), (0.5, 0.550), (0.8, 0.808)]:
        assert clamped_restitution(damping_ratio(c)) == pytest.approx(clamped, abs=6e-4)


def test_slit_dam_grain_time_scales():
    # contact_benchmarks.md: m = 1.309 kg, omega0 = 1236 rad/s, t_c pp = 2.54 ms, pw = 3.59 ms (the undamped
    # pi/omega0, to 3 figures), stability bound 1.62 ms (undamped, 2/omega0). The engine's t_c is the damped one
    # (c = 0.8 here): pi / (omega0 sqrt(1 - zeta^2)); its bound the damped 2 (sqrt(1 + 4 zeta^2) - 2 zeta)/omega0.
    sim = dem.Simulation(gravity=(0, 0, 0))
    sim.set_contact(k_n=1e6, restitution=0.8)
    sim.add_spheres([[0, 0, 0]], radii=0.05, density=2500.0)
    assert sim.masses[0] == pytest.approx(1.309, abs=1e-3)
    damping_factor = math.sqrt(1 - damping_ratio(0.8) ** 2)
    assert sim.contact_duration * damping_factor == pytest.approx(2.54e-3, rel=3e-3)
    zeta = -math.log(0.8) / math.sqrt(math.pi**2 + math.log(0.8) ** 2)  # the textbook relation, by hand
    assert sim.time_step_bound == pytest.approx(1.62e-3 * (math.sqrt(1 + 4 * zeta**2) - 2 * zeta), rel=3e-3)


@pytest.mark.parametrize("clamp", [False, True])
@pytest.mark.parametrize("c", [0.2, 0.5, 0.8, 1.0])
def test_head_on_particle_particle_impact_returns_c(c, clamp):
    sim = head_on_pair(c, normal_clamp=clamp)
    t_c = sim.contact_duration
    dt = t_c / 100.0
    sim.run(3 * t_c + 2e-3 / 0.5, dt=dt)
    v = sim.velocities
    returned = -(v[0, 0] - v[1, 0]) / 1.0
    assert returned == pytest.approx(c, rel=0.01)  # SPEC: within 1 %


@pytest.mark.parametrize("c, fraction", [(0.2, 1 / 50), (0.5, 1 / 20), (0.8, 1 / 20), (1.0, 1 / 20)])
def test_head_on_impact_at_coarse_time_steps_returns_c(c, fraction):
    # the coarsest step fraction of t_c that keeps c within 1 %: strong damping needs finer steps
    # (measured: c = 0.2 returns -11 % at t_c/20, -7 % at t_c/30, -0.4 % at t_c/50)
    sim = head_on_pair(c)
    sim.time_step_fraction = fraction
    sim.run(3 * sim.contact_duration + 4e-3)
    v = sim.velocities
    assert -(v[0, 0] - v[1, 0]) == pytest.approx(c, rel=0.01)


@pytest.mark.parametrize("clamp", [False, True])
@pytest.mark.parametrize("c", [0.2, 0.5, 0.8, 1.0])
def test_particle_wall_impact_returns_c(c, clamp):
    sim = dem.Simulation(gravity=(0.0, 0.0, 0.0))
    sim.set_contact(k_n=K_N, restitution=0.5, wall_restitution=c, mu_s=0.0, mu_r=0.0, normal_clamp=clamp)
    sim.add_plane((0, 0, 0), (0, 0, 1))
    sim.add_spheres([[0, 0, R + 1e-3]], radii=R, density=RHO, velocities=[[0, 0, -1.0]])
    t_c = math.pi / math.sqrt(K_N / MASS)
    sim.run(4 * t_c + 2e-3, dt=t_c / 100.0)
    assert sim.velocities[0, 2] == pytest.approx(c, rel=0.01)  # SPEC: within 1 %


@pytest.mark.parametrize("c", [0.2, 0.8])
def test_contact_duration(c):
    # t_c = pi / (omega0 sqrt(1 - zeta^2)), omega0 = sqrt(k_n / m_eff); step resolution t_c/200
    zeta = damping_ratio(c)
    expected_pp = math.pi / (math.sqrt(K_N / (MASS / 2)) * math.sqrt(1 - zeta**2))
    sim = head_on_pair(c)
    measured = contact_time_of_run(sim, 2 * expected_pp + 4e-3, expected_pp / 200)
    assert measured == pytest.approx(expected_pp, rel=0.01)

    expected_pw = math.pi / (math.sqrt(K_N / MASS) * math.sqrt(1 - zeta**2))
    sim = dem.Simulation(gravity=(0.0, 0.0, 0.0))
    sim.set_contact(k_n=K_N, restitution=c, mu_s=0.0, mu_r=0.0)
    sim.add_plane((0, 0, 0), (0, 0, 1))
    sim.add_spheres([[0, 0, R + 1e-4]], radii=R, density=RHO, velocities=[[0, 0, -0.5]])
    measured = contact_time_of_run(sim, 1.5 * expected_pw, expected_pw / 200)
    assert measured == pytest.approx(expected_pw, rel=0.01)


def resting_sphere(gravity=(0.0, 0.0, -G), **contact):
    sim = dem.Simulation(gravity=gravity)
    sim.set_contact(k_n=K_N, restitution=0.5, **contact)
    sim.add_plane((0, 0, 0), (0, 0, 1))
    g_n = -gravity[2]
    return sim, R - MASS * g_n / K_N  # centre height at static equilibrium on the floor


def test_sliding_sphere_ends_rolling_at_five_sevenths():
    # u = 5/7 u0 at t* = 2 u0 / (7 mu g)
    mu, u0 = 0.3, 2.0
    sim, z0 = resting_sphere(mu_s=mu, mu_r=0.0)
    sim.add_spheres([[0, 0, z0]], radii=R, density=RHO, velocities=[[u0, 0, 0]])
    t_star = 2 * u0 / (7 * mu * G)
    speeds = []
    sim.run(1.5 * t_star, dt=1e-5, chunk_steps=10,
            callback=lambda s: speeds.append((s.time, s.velocities[0, 0], s.angular_velocities[0, 1] * R)))
    t, u, wr = np.array(speeds).T
    # rolling without slipping when v = omega r; first time the slip falls under 0.5 % of u0
    rolling = np.flatnonzero(np.abs(u - wr) < 5e-3 * u0)
    assert t[rolling[0]] == pytest.approx(t_star, rel=0.01)
    assert u[-1] == pytest.approx(5 / 7 * u0, rel=0.005)


def test_rolling_deceleration_and_rest_without_chattering():
    # a = 5/7 mu_r g, stop at u0 / a, then at rest
    mu_r, u0 = 0.05, 0.5
    # tangential damping only damps the elastic ringing of the tangential spring once the sphere is at rest;
    # while it rolls, the contact point does not slip and the dashpot does no work
    sim, z0 = resting_sphere(mu_s=0.5, mu_r=0.0, wall_mu_r=mu_r, alpha_t=0.5)
    sim.add_spheres([[0, 0, z0]], radii=R, density=RHO, velocities=[[u0, 0, 0]],
                    angular_velocities=[[0, u0 / R, 0]])
    a = 5 / 7 * mu_r * G
    t_stop = u0 / a
    record = []
    sim.run(t_stop + 1.0, dt=2e-5, chunk_steps=50,
            callback=lambda s: record.append((s.time, s.velocities[0, 0], s.angular_velocities[0, 1])))
    t, u, w = np.array(record).T
    early = t < 0.5 * t_stop
    slope = np.polyfit(t[early], u[early], 1)[0]
    assert -slope == pytest.approx(a, rel=0.01)
    stopped = np.flatnonzero(np.abs(u) < 1e-4 * u0)
    assert t[stopped[0]] == pytest.approx(t_stop, rel=0.01)
    after = t > t_stop + 0.05
    # once stopped, only the elastic ringing of the tangential spring is left (amplitude ~ 1e-5 of u0,
    # decaying under alpha_t); the sphere neither creeps nor chatters back into rolling
    assert np.abs(u[after]).max() < 1e-4 * u0
    assert np.abs(w[after]).max() * R < 1e-4 * u0
    last = t > t[-1] - 0.3
    assert np.abs(u[last]).max() < 1e-12 and np.abs(w[last]).max() * R < 1e-12


@pytest.mark.parametrize("theta, mu_r, expected", [(10, 0.0, 1.217), (10, 0.1, 0.527), (20, 0.1, 1.738)])
def test_rolling_down_an_incline(theta, mu_r, expected):
    # a = 5/7 g (sin theta - mu_r cos theta); reference values to 3 decimals
    th = math.radians(theta)
    assert 5 / 7 * G * (math.sin(th) - mu_r * math.cos(th)) == pytest.approx(expected, abs=1e-3)
    gravity = incline_gravity(theta)
    sim, z0 = resting_sphere(gravity=gravity, mu_s=0.5, mu_r=0.0, wall_mu_r=mu_r)
    sim.add_spheres([[0, 0, z0]], radii=R, density=RHO)
    record = []
    sim.run(1.0, dt=2e-5, chunk_steps=100, callback=lambda s: record.append((s.time, s.velocities[0, 0])))
    t, u = np.array(record).T
    late = t > 0.2
    slope = np.polyfit(t[late], u[late], 1)[0]
    assert slope == pytest.approx(expected, rel=0.01)


def test_at_rest_on_an_incline_when_rolling_resistance_suffices():
    gravity = incline_gravity(5.0)  # mu_r = 0.1 >= tan(5 deg) = 0.087
    # alpha_t damps the elastic ringing of the tangential spring, so that a creep would show as a drift
    sim, z0 = resting_sphere(gravity=gravity, mu_s=0.5, mu_r=0.0, wall_mu_r=0.1, alpha_t=0.5)
    sim.add_spheres([[0, 0, z0]], radii=R, density=RHO)
    sim.run(0.2, dt=2e-5)
    x0 = sim.positions[0, 0]
    sim.run(1.0, dt=2e-5)
    # the tangential spring takes up gravity within the first steps; afterwards the sphere does not move
    assert abs(sim.positions[0, 0] - x0) < 1e-9
    assert np.abs(sim.velocities).max() < 1e-7


def test_energy_conserved_without_damping_or_friction():
    rng = np.random.default_rng(3)
    sim = dem.Simulation(gravity=(0.0, 0.0, -G))
    sim.set_contact(k_n=K_N, restitution=1.0, mu_s=0.0, mu_r=0.0)
    L = 0.6
    for axis in range(3):
        for side in (0, 1):
            point = np.zeros(3)
            normal = np.zeros(3)
            point[axis] = side * L
            normal[axis] = 1.0 if side == 0 else -1.0
            sim.add_plane(point, normal)
    grid = np.stack(np.meshgrid(*[np.arange(0.1, 0.55, 0.13)] * 3, indexing="ij"), -1).reshape(-1, 3)
    sim.add_spheres(grid, radii=R, density=RHO, velocities=rng.normal(0, 1.0, grid.shape))
    e0 = sim.total_energy()
    sim.run(1.0, dt=sim.contact_duration / 50)
    assert sim.total_energy() == pytest.approx(e0, rel=2e-3)  # 0.2 % over ~hundreds of collisions


def test_momentum_conserved_in_free_collisions():
    rng = np.random.default_rng(4)
    sim = dem.Simulation(gravity=(0.0, 0.0, 0.0))
    sim.set_contact(k_n=K_N, restitution=0.5, mu_s=0.5, mu_r=0.1, alpha_t=0.3)
    grid = np.stack(np.meshgrid(*[np.arange(0, 0.5, 0.11)] * 3, indexing="ij"), -1).reshape(-1, 3)
    radii = R * (1 + rng.uniform(-0.05, 0.05, len(grid)))
    sim.add_spheres(grid, radii=radii, density=RHO, velocities=rng.normal(0, 1.0, grid.shape),
                    angular_velocities=rng.normal(0, 10.0, grid.shape))

    def momenta(s):
        m = s.masses[:, None]
        p = (m * s.velocities).sum(0)
        L = (m * np.cross(s.positions, s.velocities)).sum(0) + (s.inertia[:, None] * s.angular_velocities).sum(0)
        return p, L

    p0, L0 = momenta(sim)
    contacts = []
    sim.run(0.3, chunk_steps=100, callback=lambda s: contacts.append(s.n_contacts))
    p1, L1 = momenta(sim)
    assert max(contacts) > 5  # the grains did collide
    scale_p = np.sum(sim.masses) * 1.0
    assert np.abs(p1 - p0).max() < 1e-12 * scale_p
    assert np.abs(L1 - L0).max() < 1e-10 * scale_p


@pytest.mark.parametrize("ratio", [1.0, 2.0])
def test_oblique_impact_in_gross_sliding(ratio):
    # Chung & Ooi (2011) test 6 regime: for v_t/v_n > 7/2 mu (1 + e) (0.638 for mu = 0.092, e = 0.98) the sphere
    # slides throughout the impact, so its tangential speed drops by mu (1 + e) v_n and it leaves spinning at
    # omega = 5/2 mu (1 + e) v_n / r (rigid-body impulse).  The Hertz-specific numbers of their tests 1-4 do
    # not apply to the linear law; tests 1-3 are covered above by the restitution and duration checks.
    # v_n = 0.2 m/s keeps the peak overlap at 0.5 % of r: the lever arm of the wall force is r - delta, the
    # rigid-body formula takes r.
    mu, e, vn = 0.092, 0.98, 0.2
    assert 3.5 * mu * (1 + e) == pytest.approx(0.638, abs=1e-3)
    sim = dem.Simulation(gravity=(0.0, 0.0, 0.0))
    sim.set_contact(k_n=K_N, restitution=e, mu_s=mu, mu_r=0.0)
    sim.add_plane((0, 0, 0), (0, 0, 1))
    sim.add_spheres([[0, 0, R + 1e-4]], radii=R, density=RHO, velocities=[[ratio * vn, 0, -vn]])
    t_c = math.pi / math.sqrt(K_N / MASS)
    sim.run(3 * t_c, dt=t_c / 200)
    v, w = sim.velocities[0], sim.angular_velocities[0]
    assert v[2] == pytest.approx(e * vn, rel=0.01)
    assert v[0] == pytest.approx(ratio * vn - mu * (1 + e) * vn, rel=0.01)
    assert w[1] * R == pytest.approx(2.5 * mu * (1 + e) * vn, rel=0.01)


@pytest.mark.parametrize("offset, expected", [
    ((1.0, 0.0, 0.0), (1.0, 0.0, 0.0)),                      # face
    ((1.0, 1.0, 0.0), (1.0, 1.0, 0.0)),                      # edge
    ((1.0, 1.0, 1.0), (1.0, 1.0, 1.0)),                      # corner
    ((-1.0, 0.0, -1.0), (-1.0, 0.0, -1.0)),                  # another edge
])
def test_box_faces_edges_and_corners_push_along_the_closest_point_normal(offset, expected):
    lower, upper = np.array([0.0, 0.0, 0.0]), np.array([0.4, 0.3, 0.2])
    direction = np.asarray(offset) / np.linalg.norm(offset)
    corner = np.where(np.asarray(offset) > 0, upper, np.where(np.asarray(offset) < 0, lower, (lower + upper) / 2))
    centre = corner + (R - 1e-4) * direction  # overlap 0.1 mm with the feature, normal along `direction`
    sim = dem.Simulation(gravity=(0.0, 0.0, 0.0), initial_overlap_tolerance=0.01)
    sim.set_contact(k_n=K_N, restitution=0.5, mu_s=0.5, mu_r=0.0)
    sim.add_box(lower, upper)
    sim.add_spheres([centre], radii=R, density=RHO)
    sim.run(1e-6, dt=1e-6)
    f = sim.forces[0]
    unit = np.asarray(expected) / np.linalg.norm(expected)
    assert np.linalg.norm(f) == pytest.approx(K_N * 1e-4, rel=0.01)
    assert np.abs(f / np.linalg.norm(f) - unit).max() < 1e-6
