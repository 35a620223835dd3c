"""Numerical stability of the engine and of the slit-dam scene at the extremes of their parameters.

Every case must end with physically sensible output or a clear error (a ValueError naming the parameter, or
dem.SimulationError), never NaN or silent garbage. Systems are small (at most the 300 grains of the "tiny"
preset) and runs short, so that the module runs in well under a minute once numba's cache is warm. Expected
values come from mechanics (free sliding, momentum balance, energy bounds, the undamped impact overlap
v sqrt(m/k_n)) or from positions checked against the wall geometry, never from the engine's own output.

Cases and tolerances:

1. Slit dam (tiny preset) at theta = 0 and 60 deg: status "ok", every defined measurement finite, E_m in
   [-0.1, 1], K(t) >= 0 and below the potential energy the block can release upstream of the barrier.
2. Closed barrier (S/r = 0, tiny): E_m >= 0.99 (1 % = 3 grains of slack for grains thrown over the 1.35 m
   wall or still moving faster than the 0.05 m/s rest speed; 1.0 is measured), through ``run_slit_dam``
   (no mechanism: there is no slit) and through ``build`` + ``run``. S/r = 37.9 and 37.99 (wings 2.5 mm and 0.25 mm wide):
   |E_m| <= 0.02 and |E_K| <= 0.05, i.e. the same as without a barrier (E_m = 0, E_K = 0 by definition).
   S/r = W/r exactly builds no wings (within rounding), as without a barrier.
3. k_n = 1e9 with the automatic dt: no error, finite, total energy never above its start (+1e-6 relative),
   largest overlap < 1 % of r; the scene runs to the barrier with K(t) below the released potential energy.
4. dt = 1.01 x stability bound: ValueError naming dt and the range (upper end within 0.1 % of
   2 sqrt(m_eff/k_n)); dt = 0.999 x bound runs (a resting grain stays within 1e-4 m of its static position,
   free grains fly ballistically to 1e-12 m); the scene at 0.99 x bound ends "ok" and finite or "failed" with
   a named SimulationError. A binary impact at dt just under the bound, where the explicit scheme creates
   energy, is stopped by the energy check (a SimulationError) or returns at most the impact speed (+5 %).
5. c = 1, mu = 0 in a closed box: total energy within 0.5 % of its start over 1 s (0.14 % measured).
   c = 0.05 head-on: once apart, the relative normal velocity is >= 0 and the restitution 0.05 +- 0.01;
   with normal_clamp the normal force is never attractive. The clamped law with c = 0.05 (overdamped, no
   finite t_c) advances with the automatic dt (taken from the undamped half-period).
6. mu_s = 0 and/or mu_r = 0: the frictionless block slides with total momentum M g sin(theta) t (relative
   error 1e-9) and no rotation; without rolling resistance the run is finite and the energy never rises.
7. One and two grains in the scene (E_m = 1: they stop against a wing; t0 sampled only at observations:
   xfail), grains that never reach the barrier (E_m undefined, said in the warnings), a lattice in which every
   grain touches its neighbours and the floor, grains touching planes, a box face and a box edge at the start.
8. 20 m/s impact on the slit edge of a wing: no error, overlap <= 1.02 v sqrt(m/k_n) (undamped head-on
   maximum), and < 10 % of r for k_n = 1e8; the centre never enters a wing box, and a grain found behind the
   barrier went through the slit.
"""
import math
import re

import numpy as np
import pytest

import dem
from dem import measurements

from dem.scenes.slit_dam import SlitDamParameters, build, lattice, run_slit_dam
from tests.dem.conftest import G, K_N, MASS, R, RHO, add_box_of_planes, head_on_pair


# ---------------------------------------------------------------------------------------------------- helpers
def box_overlap(x, r, lower, upper):
    """Overlap [m] of a sphere (centre x, radius r) with the axis-aligned box [lower, upper], computed here from
    the closest point (a centre inside the box gives r + its depth below the nearest face)."""
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    q = np.clip(x, lower, upper)
    d = float(np.linalg.norm(x - q))
    if d > 0.0:
        return r - d
    return r + float(min(np.min(x - lower), np.min(upper - x)))


def potential_bound(params, geometry, m_tot):
    """Largest kinetic energy [J] the grains upstream of the barrier can hold: all the mass dropped from the
    top of the block to the floor and moved from x = 0 to the barrier face, along gravity."""
    th = math.radians(params.theta)
    pts, radii = lattice(params)
    z_top = float((pts[:, 2] + radii).max())
    return m_tot * G * (geometry["x_barrier"] * math.sin(th) + z_top * math.cos(th))


def assert_defined_measurements_finite(result):
    """A scene result is "ok" and every measurement the tiny preset defines is a finite number."""
    assert result["status"] == "ok", result["error"]
    assert result["error"] is None
    for key in ("E_m", "E_K", "t0", "m_tot", "m_stop", "m_base"):
        assert math.isfinite(result[key]), f"{key} = {result[key]!r} (warnings: {result['warnings']})"
    # v_f, h_f and Fr are measured 1 m behind the front (article, Table 4): the tiny block is 0.2 m long, so
    # that section is empty and they are NaN by flow_front's documented rule; they must never be infinite
    for key in ("v_f", "h_f", "Fr"):
        assert not math.isinf(result[key]), key
    K = np.asarray(result["kinetic_energy"]["K"], dtype=float)
    assert K.size > 1 and np.all(np.isfinite(K)) and np.all(K >= 0.0)
    t_stop = np.asarray(result["t_stop"], dtype=float)
    assert t_stop.shape == (10,) and not np.any(np.isinf(t_stop))  # NaN: layer never clogged
    assert np.all(t_stop[np.isfinite(t_stop)] >= 0.0)
    assert result["mechanism"] in ("R", "P", "B", "I")
    assert 0.0 <= result["m_stop"] <= result["m_tot"] * (1 + 1e-9)


@pytest.fixture(scope="module")
def undisturbed_tiny(tmp_path_factory):
    """The no-barrier reference of the tiny preset at theta = 35 deg (shared by the barrier runs below)."""
    result = run_slit_dam(SlitDamParameters(fidelity="tiny", no_barrier=True), tmp_path_factory.mktemp("undisturbed"))
    assert result["status"] == "ok"
    return result


def watch_pair(sim, duration, dt=None):
    """Run stepping one step at a time; returns per step (gap [m], relative velocity v1x - v0x [m/s],
    force on grain 0 along x [N], force on grain 1 along x [N])."""
    rec = []

    def cb(s):
        x, v, f = s.positions, s.velocities, s.forces
        rec.append((x[1, 0] - x[0, 0] - 2 * R, v[1, 0] - v[0, 0], f[0, 0], f[1, 0]))

    sim.run(duration, dt=dt, chunk_steps=1, callback=cb)
    return np.array(rec)


# ---------------------------------------------------------------------------------------------------- 1. slope
@pytest.mark.parametrize("theta", [0.0, 60.0])
def test_slit_dam_at_extreme_slopes_gives_finite_measurements(theta, tmp_path):
    # phi = 30 deg (mu_s = 0.58, mu_r = 0.068) validates at both slopes; at 0 deg the 1.26 m high, 0.2 m long
    # block collapses onto the barrier 0.3 m away, at 60 deg it is thrown against it
    params = SlitDamParameters(fidelity="tiny", theta=theta, s_over_r=6)
    result = run_slit_dam(params, tmp_path)
    assert_defined_measurements_finite(result)
    assert -0.1 <= result["E_m"] <= 1.0  # E_m <= 1 by Eq. 9; slightly negative is documented scatter
    geometry = result["geometry"]
    K = np.asarray(result["kinetic_energy"]["K"])
    assert K.max() <= potential_bound(params, geometry, result["m_tot"])  # no energy from nowhere
    if theta == 0.0:
        # on a flat floor basal friction alone stops part of the collapse short of the barrier, and the
        # whole mass comes to rest
        assert 0.0 < result["m_base"] < result["m_tot"]
        assert result["ended_by"] == "rest"


# ---------------------------------------------------------------------------------------------------- 2. slit width
def test_closed_barrier_scene_gives_E_m_one(undisturbed_tiny, tmp_path):
    result = run_slit_dam(SlitDamParameters(fidelity="tiny", s_over_r=0), tmp_path, undisturbed=undisturbed_tiny)
    assert result["status"] == "ok"
    # tolerance: 1 % of the mass (3 grains) for grains thrown over the 1.35 m wall or not yet below the
    # 0.05 m/s rest speed when the run stops
    assert result["E_m"] >= 0.99


def test_closed_barrier_retains_everything_in_the_engine(undisturbed_tiny):
    # the same closed-barrier scene stepped directly, without the scene's bookkeeping
    params = SlitDamParameters(fidelity="tiny", s_over_r=0)
    sim, geometry = build(params)
    assert len(geometry["barrier_walls"]) == 1
    x_back = geometry["x_barrier"] + params.barrier_thickness
    passed = []
    sim.run(2.5, dt=params.dt, chunk_steps=500,
            callback=lambda s: passed.append(int(np.sum(s.positions[:, 0] > geometry["x_barrier"]))))
    assert max(passed) == 0  # no centre ever reached the barrier face, let alone its back face x_back
    assert np.all(sim.positions[:, 0] < x_back)
    m_tot = float(sim.masses.sum())
    m_stop = measurements.mass_at_rest_upstream(sim.positions, sim.velocities, sim.masses, geometry["x_barrier"])
    e_m = measurements.retention_efficiency(m_stop, undisturbed_tiny["m_base"], m_tot)
    assert e_m >= 0.99  # tolerance as in the test above; everything at rest by 2.4 s (measured E_m = 1)


def test_slit_as_wide_as_the_channel_builds_without_barrier():
    params = SlitDamParameters(fidelity="tiny", s_over_r=1.9 / 0.05)  # S = W: the documented upper limit
    sim, geometry = build(params)
    assert geometry["barrier_walls"] == []
    assert not any(w["kind"] == "box" for w in sim.walls)


@pytest.mark.parametrize("s_over_r", [37.9, 37.99])
def test_slit_just_under_the_channel_width_behaves_like_no_barrier(s_over_r, undisturbed_tiny, tmp_path):
    params = SlitDamParameters(fidelity="tiny", s_over_r=s_over_r)  # wings 2.5 mm and 0.25 mm wide
    sim, geometry = build(params)
    assert len(geometry["barrier_walls"]) == 2
    result = run_slit_dam(params, tmp_path, undisturbed=undisturbed_tiny)
    assert_defined_measurements_finite(result)
    # E_m = 0 and E_K = 0 are the no-barrier values by definition (Eq. 8, 9). Tolerance: the slivers deflect
    # the grains along the side walls, so the runs differ, but by at most 2 % of the mass that could be
    # retained and 5 % of the undisturbed upstream kinetic energy (measured 0.0 and < 0.004)
    assert abs(result["E_m"]) <= 0.02
    assert abs(result["E_K"]) <= 0.05
    assert result["m_stop"] <= undisturbed_tiny["m_base"] + 0.02 * result["m_tot"]


# ---------------------------------------------------------------------------------------------------- 3. stiffness
def test_stiff_contacts_with_the_automatic_time_step():
    rng = np.random.default_rng(4)
    sim = dem.Simulation(gravity=(0.0, 0.0, -G))
    sim.set_contact(k_n=1e9, restitution=0.5, mu_s=0.5, mu_r=0.05)
    add_box_of_planes(sim, (0.0, 0.0, 0.0), (0.4, 0.4, 0.6), top=True)
    box = ((0.15, 0.15, 0.0), (0.25, 0.25, 0.1))
    sim.add_box(*box)
    g = np.array([0.07, 0.2, 0.33])
    pts = np.stack(np.meshgrid(g, g, [0.2, 0.33, 0.46], indexing="ij"), -1).reshape(-1, 3)
    sim.add_spheres(pts, radii=R, density=RHO, velocities=rng.normal(0.0, 1.0, pts.shape))
    dt = sim.default_time_step()
    assert dt == pytest.approx(0.05 * sim.contact_duration, rel=1e-12) and dt < sim.time_step_bound
    e0 = sim.total_energy()
    energies, overlaps = [], []

    def watch(s):
        x = s.positions
        energies.append(s.total_energy())
        d = np.linalg.norm(x[:, None] - x[None], axis=-1) + np.eye(len(x))
        pair = (2 * R - d).max()
        walls = max(max(R - x[:, a].min() + 0.0, R - (hi - x[:, a]).min()) for a, hi in ((0, 0.4), (1, 0.4), (2, 0.6)))
        obstacle = max(box_overlap(xi, R, *box) for xi in x)
        overlaps.append(max(pair, walls, obstacle) / R)

    sim.run(0.1, chunk_steps=250, callback=watch)
    assert sim.step_count == round(0.1 / dt)
    assert np.all(np.isfinite(sim.positions)) and np.all(np.isfinite(sim.velocities))
    assert max(energies) <= e0 + 1e-6 * abs(e0)  # c = 0.5, friction: the energy can only go down
    assert energies[-1] < e0  # ... and it did (impacts happened)
    assert max(overlaps) < 0.01  # impacts at ~2 m/s: v sqrt(m/k_n) = 0.2 % of r


def test_stiff_contacts_in_the_slit_dam_scene(tmp_path):
    params = SlitDamParameters(fidelity="tiny", k_n=1e9, n_grains=30, max_time=0.6)
    assert params.dt == pytest.approx(params.contact_duration / 12, rel=1e-12)  # automatic: t_c / 12
    result = run_slit_dam(params, tmp_path)
    assert result["status"] == "ok", result["error"]
    assert math.isfinite(result["t0"]) and result["t0"] < 0.6  # it reached the barrier
    K = np.asarray(result["kinetic_energy"]["K"])
    assert np.all(np.isfinite(K)) and K.max() > 0.0
    assert K.max() <= potential_bound(params, result["geometry"], result["m_tot"])
    assert math.isfinite(result["E_m"])


# ---------------------------------------------------------------------------------------------------- 4. dt bound
def damped_bound(k_n, m_eff, restitution):
    """2 (sqrt(1 + 4ζ²) − 2ζ) sqrt(m_eff/k_n) [s], ζ = −ln c / sqrt(π² + ln² c): by hand, not from dem.contact."""
    ln_c = math.log(restitution)
    zeta = -ln_c / math.sqrt(math.pi**2 + ln_c**2)
    return 2.0 * (math.sqrt(1.0 + 4.0 * zeta**2) - 2.0 * zeta) * math.sqrt(m_eff / k_n)


def test_dt_just_over_the_bound_is_refused_naming_dt_and_range():
    sim = head_on_pair(0.8)
    bound = damped_bound(K_N, MASS / 2.0, 0.8)
    with pytest.raises(ValueError, match=r"^dt must lie in \(0, ") as info:
        sim.run(0.01, dt=1.01 * bound)
    shown = re.search(r"\(0, ([0-9.eE+-]+)\]", str(info.value))
    assert shown and float(shown.group(1)) == pytest.approx(bound, rel=1e-3)
    assert sim.step_count == 0 and sim.time == 0.0

    params = SlitDamParameters(fidelity="smoke")
    scene_bound = damped_bound(params.k_n, params.lightest_mass / 2.0, params.restitution)
    with pytest.raises(ValueError, match=r"^dt must lie in \(0") as info:
        SlitDamParameters(fidelity="smoke", dt=1.01 * scene_bound)
    shown = re.search(r", ([0-9.eE+-]+)\]", str(info.value))
    assert shown and float(shown.group(1)) == pytest.approx(scene_bound, rel=1e-9)


def test_dt_just_under_the_bound_runs():
    sim = dem.Simulation(gravity=(0.0, 0.0, -G))
    sim.set_contact(k_n=K_N, restitution=0.5, mu_s=0.5, mu_r=0.05)
    sim.add_plane((0, 0, 0), (0, 0, 1))
    z_rest = R - MASS * G / K_N
    x_free = np.array([[1.0, 0.0, 1.0], [2.0, 0.0, 1.0]])
    v_free = np.array([[-1.0, 0.0, 0.5], [1.0, 0.0, 0.5]])
    sim.add_spheres(np.vstack([[[0.0, 0.0, z_rest]], x_free]), radii=R, density=RHO,
                    velocities=np.vstack([[[0.0, 0.0, 0.0]], v_free]))
    dt = 0.999 * damped_bound(K_N, MASS / 2.0, 0.5)
    n = 200
    assert sim.run(n * dt, dt=dt) == n
    assert np.all(np.isfinite(sim.positions)) and np.all(np.isfinite(sim.velocities))
    # the wall contact (m_eff = m) is at 0.7 of its own bound: the resting grain stays put
    assert np.abs(sim.positions[0] - [0.0, 0.0, z_rest]).max() < 1e-4  # [m]
    t = n * dt
    ballistic = x_free + v_free * t + 0.5 * np.array([0.0, 0.0, -G]) * t**2
    assert np.abs(sim.positions[1:] - ballistic).max() < 1e-12  # [m] velocity Verlet is exact here


def test_a_dense_block_at_a_single_pairs_bound_fails_clearly_and_runs_well_under_it(tmp_path):
    # the bound is that of one pair; in the block each grain has several springs, which stiffen it: at 0.99 of
    # the pair's bound the run must stop with a named overlap error, never write garbage; at 0.7 it is physical
    p = SlitDamParameters(fidelity="smoke")
    bound = damped_bound(p.k_n, p.lightest_mass / 2.0, p.restitution)
    near = run_slit_dam(SlitDamParameters(fidelity="smoke", dt=0.99 * bound), tmp_path / "near")
    assert near["status"] == "failed" and math.isnan(near["E_m"])  # no measurement from a failed run
    # the barrier run's undisturbed reference is the run that failed: it says why
    assert near["error"].startswith("reference:") and "overlap:" in near["error"], near["error"]
    well = SlitDamParameters(fidelity="smoke", dt=0.7 * bound)
    result = run_slit_dam(well, tmp_path / "well")
    assert result["status"] == "ok", result["error"]
    assert np.all(np.isfinite(result["kinetic_energy"]["K"]))
    assert max(result["kinetic_energy"]["K"]) <= potential_bound(well, result["geometry"], result["m_tot"])
    assert result["overlap_max"] < 0.05


@pytest.mark.parametrize("restitution", [0.8, 0.5, 0.2, 0.05])
def test_a_damped_impact_at_dt_just_under_the_damped_bound_creates_no_energy(restitution):
    sim = head_on_pair(restitution)
    steps = sim.run(1.0, dt=0.99 * sim.time_step_bound)  # > 600 steps: the energy check gets its chance
    assert steps > 600
    x, v = sim.positions, sim.velocities
    assert x[1, 0] - x[0, 0] > 2 * R and v[1, 0] - v[0, 0] > 0.0  # they met (2 mm gap at 1 m/s) and parted
    rebound = (v[1, 0] - v[0, 0]) / 1.0  # closing speed 2 v0 = 1 m/s
    # no energy may be created: rebound <= 1 for any c <= 1 (5 % for the time discretisation); with three
    # steps per contact the restitution itself is not resolved, so only this bound is asserted
    assert 0.0 < rebound <= 1.05, f"rebound {rebound:.3f} x the impact speed"


def test_an_undamped_impact_near_the_bound_is_stopped_by_the_energy_check():
    # c = 1: at 0.99 of the bound velocity Verlet's energy error (of order (ω dt)²) exceeds the check's 5 %, and
    # nothing dissipates it: the run must stop with the named energy error rather than go on
    sim = head_on_pair(1.0)
    with pytest.raises(dem.SimulationError) as info:
        sim.run(1.0, dt=0.99 * sim.time_step_bound)
    assert info.value.kind == "energy"
    fresh = head_on_pair(1.0)
    assert fresh.run(1.0, dt=0.5 * fresh.time_step_bound) > 0  # well under the bound the same impact runs


# ---------------------------------------------------------------------------------------------------- 5. restitution
def test_elastic_frictionless_box_conserves_energy():
    rng = np.random.default_rng(3)
    sim = dem.Simulation(gravity=(0.0, 0.0, -G))
    sim.set_contact(k_n=K_N, restitution=1.0, mu_s=0.0, mu_r=0.0)
    assert not sim.dissipative
    add_box_of_planes(sim, (0.0, 0.0, 0.0), (0.4, 0.4, 0.4), top=True)
    sim.add_box((0.15, 0.15, 0.0), (0.25, 0.25, 0.08))  # faces, edges and corners take part too
    g = np.array([0.08, 0.2, 0.32])
    pts = np.stack(np.meshgrid(g, g, [0.2, 0.32], indexing="ij"), -1).reshape(-1, 3)
    sim.add_spheres(pts, radii=R, density=RHO, velocities=rng.normal(0.0, 1.0, pts.shape))
    e0 = sim.total_energy()  # kinetic + m g z (floor at z = 0) + elastic
    energies, kinetic = [], []

    def watch(s):
        energies.append(s.total_energy())
        kinetic.append(s.kinetic_energy)

    sim.run(1.0, chunk_steps=50, callback=watch)
    assert np.all(np.isfinite(sim.positions))
    assert max(kinetic) - min(kinetic) > 0.1 * max(kinetic)  # energy did change form (falls, impacts)
    drift = np.abs(np.array(energies) - e0).max() / e0
    # tolerance 0.5 %: velocity Verlet at dt = t_c/20 errs by O((w dt)^2) per contact; measured 0.14 %
    assert drift < 5e-3, f"energy drifted by {drift:.3g} of its start"
    assert sim.kinetic_energy_rotational == 0.0  # mu = 0: nothing can spin the grains


def test_strongly_damped_impact_separates_and_never_pulls_back():
    # the default (unclamped) law: the contact force turns attractive near its end, as documented in
    # dem/contact.py (75 N against a 1350 N peak here); the grains must still part and stay apart
    sim = head_on_pair(0.05, mu_s=0.5, mu_r=0.05)
    rec = watch_pair(sim, 0.03)
    gap, rel_v = rec[:, 0], rec[:, 1]
    touching = np.flatnonzero(gap < 0.0)
    assert touching.size > 5  # the contact was resolved over several steps
    after = slice(touching[-1] + 1, None)
    assert np.all(gap[after] > 0.0) and np.all(rel_v[after] >= 0.0)  # separating, never drawn back together
    assert rel_v[-1] / 1.0 == pytest.approx(0.05, abs=0.01)  # c = 0.05 (measured 0.047 at dt = t_c/20)


def test_strongly_damped_clamped_impact_never_attracts():
    sim = head_on_pair(0.05, mu_s=0.5, mu_r=0.05, normal_clamp=True)
    rec = watch_pair(sim, 0.03, dt=sim.time_step_bound / 40)  # explicit dt, finer than the automatic one
    gap, rel_v, f0, f1 = rec.T
    assert np.any(gap < 0.0) and np.any(f0 < 0.0)
    # grain 0 is on the left: a repulsive force pushes it to -x and grain 1 to +x, at every step
    assert np.all(f0 <= 0.0) and np.all(f1 >= 0.0)
    after = slice(np.flatnonzero(gap < 0.0)[-1] + 1, None)
    assert np.all(rel_v[after] >= 0.0)
    assert rel_v[-1] == pytest.approx(0.05, abs=0.01)  # the clamped law is recalibrated to return c


def test_clamped_strong_damping_with_the_automatic_time_step_advances():
    sim = head_on_pair(0.05, normal_clamp=True)
    done = sim.run(0.01)
    assert done > 0 and sim.time == pytest.approx(0.01, abs=0.5 * sim.dt)  # a whole number of steps


# ---------------------------------------------------------------------------------------------------- 6. friction
def test_frictionless_block_slides_at_g_sin_theta():
    for mu_r in (0.068, 0.0):
        params = SlitDamParameters(fidelity="smoke", mu_s=0.0, mu_r=mu_r)
        sim, _ = build(params)
        e0 = sim.total_energy()
        energies = []
        sim.run(0.2, dt=params.dt, chunk_steps=100, callback=lambda s: energies.append(s.total_energy()))
        assert np.all(np.isfinite(sim.positions)) and np.all(np.isfinite(sim.velocities))
        # no tangential force anywhere: the floor and side walls push along z and y, grains on each other in
        # pairs, so the total downslope momentum is M g sin(theta) t (the back wall is not touched)
        p_x = float(np.sum(sim.masses * sim.velocities[:, 0]))
        expected = float(sim.masses.sum()) * G * math.sin(math.radians(params.theta)) * sim.time
        assert p_x == pytest.approx(expected, rel=1e-9)
        assert np.all(sim.angular_velocities == 0.0)  # nothing to spin the grains, rolling resistance or not
        assert max(energies) <= e0 + 1e-9 * abs(e0)  # c = 0.8: the energy never rises


def test_no_rolling_resistance_runs_and_dissipates():
    params = SlitDamParameters(fidelity="smoke", mu_s=0.58, mu_r=0.0)
    assert params.wall_mu_r == 0.0
    sim, _ = build(params)
    e0 = sim.total_energy()
    energies = []
    sim.run(0.2, dt=params.dt, chunk_steps=100, callback=lambda s: energies.append(s.total_energy()))
    assert np.all(np.isfinite(sim.positions)) and np.all(np.isfinite(sim.angular_velocities))
    assert sim.kinetic_energy_rotational > 0.0  # friction spins the grains and nothing brakes the rolling
    assert max(energies) <= e0 + 1e-9 * abs(e0)
    # friction slows the block: its momentum stays below the frictionless M g sin(theta) t
    p_x = float(np.sum(sim.masses * sim.velocities[:, 0]))
    assert 0.0 < p_x < float(sim.masses.sum()) * G * math.sin(math.radians(params.theta)) * sim.time


@pytest.mark.parametrize("mu_s, mu_r", [(0.0, 0.068), (0.58, 0.0), (0.0, 0.0)])
def test_zero_friction_through_the_scene_pipeline(mu_s, mu_r, tmp_path):
    # tiny: the block starts 0.3 m from the barrier and reaches it, so E_m is measured
    result = run_slit_dam(SlitDamParameters(fidelity="tiny", mu_s=mu_s, mu_r=mu_r), tmp_path)
    assert result["status"] == "ok", result["error"]
    assert math.isfinite(result["t0"])
    K = np.asarray(result["kinetic_energy"]["K"])
    assert np.all(np.isfinite(K)) and K[-1] > 0.0
    assert math.isfinite(result["E_m"]) and math.isfinite(result["m_stop"])


# ---------------------------------------------------------------------------------------------------- 7. few grains
@pytest.mark.parametrize("n_grains", [1, 2])
def test_one_or_two_grains_in_the_slit_dam_scene(n_grains, tmp_path):
    params = SlitDamParameters(fidelity="tiny", n_grains=n_grains)
    result = run_slit_dam(params, tmp_path)
    assert result["status"] == "ok", result["error"]
    # the first lattice sites lie at y = 0.06 and 0.16 m, in front of the wing (slit from 0.8 to 1.1 m):
    # the grains roll into it and stop there; without the barrier they leave the channel
    assert result["m_base"] == 0.0
    assert result["m_stop"] == pytest.approx(result["m_tot"], rel=1e-12)
    assert result["E_m"] == pytest.approx(1.0, abs=1e-12)
    assert math.isfinite(result["t0"])
    for key in ("E_K", "v_f", "h_f", "Fr"):  # undefined is allowed, infinite never
        assert not math.isinf(result[key])
    if math.isnan(result["E_K"]):
        assert any(w.startswith("E_K undefined") for w in result["warnings"])
    assert np.all(np.isfinite(result["kinetic_energy"]["K"]))


def first_crossing_of_the_barrier_face(params):
    """Time [s] of the first step after which the lone grain of ``params`` reaches past the barrier face
    (x + r > x_barrier), from its own trajectory stepped one step at a time."""
    sim, geometry = build(params)
    first = []

    def until_contact(s):
        if s.positions[0, 0] + s.radii[0] > geometry["x_barrier"]:
            first.append(s.time)
        return bool(first)

    sim.run(params.max_time, dt=params.dt, chunk_steps=1, callback=until_contact)
    assert first, "the grain never reached the barrier"
    return first[0]


@pytest.mark.xfail(strict=True, raises=AssertionError, reason=(
    "physics 2's reading, t0_from='observation': t0 is set only when a grain touches the barrier at an "
    "observation instant (every observe_interval = 0.02 s), but a rebounding grain touches it for "
    "t_c ~ 3.6 ms, so isolated impacts are missed: a lone grain first hits the wing at 0.43 s and "
    "t0 = 1.48 s is reported; the E_K window then runs past max_time and E_K is undefined. Physics 3 reads "
    "t0 from the engine's contacts (next test)"))
def test_t0_of_a_lone_grain_is_its_first_impact_with_physics_2_reading(tmp_path):
    params = SlitDamParameters(fidelity="tiny", n_grains=1, t0_from="observation")
    first = [first_crossing_of_the_barrier_face(params)]
    result = run_slit_dam(params, tmp_path)
    # t0 may lag the first impact by one observation interval
    assert first[0] <= result["t0"] <= first[0] + params.observe_interval + 1e-9, (first[0], result["t0"])


def test_t0_of_a_lone_grain_is_its_first_impact(tmp_path):
    # the same grain as above, t0 taken from the engine's first barrier contact: the step at which the
    # grain's front first passes the wing's face (x + r > x_barrier; it meets the face, not the slit edge,
    # from lattice site y = 0.06 m), to within one time step
    params = SlitDamParameters(fidelity="tiny", n_grains=1)  # t0_from="contact", the default
    first = [first_crossing_of_the_barrier_face(params)]
    result = run_slit_dam(params, tmp_path)
    assert abs(result["t0"] - first[0]) <= params.dt * (1 + 1e-9), (first[0], result["t0"], params.dt)
    assert math.isfinite(result["E_K"]) or any(w.startswith("E_K undefined") for w in result["warnings"])


def test_grains_that_never_reach_the_barrier_report_E_m_undefined(tmp_path):
    result = run_slit_dam(SlitDamParameters(fidelity="tiny", n_grains=2, theta=0.0), tmp_path)
    assert result["status"] == "ok" and result["ended_by"] == "rest"
    assert result["m_stop"] == result["m_base"] == pytest.approx(result["m_tot"], rel=1e-12)
    # Eq. 9 is 0/0: NaN, and the result says why
    assert math.isnan(result["E_m"]) and any(w.startswith("E_m undefined") for w in result["warnings"])
    assert math.isnan(result["t0"])  # nothing touched the barrier


def test_touching_lattice_in_the_scene_stays_stacked():
    # equal radii at spacing D and no jitter: every grain touches its neighbours, the first layer the floor
    # and the first column the back wall, all exactly (overlap 0 up to rounding)
    params = SlitDamParameters(fidelity="smoke", theta=0.0, radius_dispersion=0.0, lattice_spacing=1.0,
                               lattice_jitter=0.0)
    sim, _ = build(params)
    x0 = sim.positions
    sim.run(0.2, dt=params.dt)
    assert np.all(np.isfinite(sim.positions)) and np.all(np.isfinite(sim.velocities))
    # a column of 12 grains settles by sum_k k m g / k_n = 1.0 mm; nothing may move more than 2 mm
    assert np.abs(sim.positions - x0).max() < 2e-3
    assert sim.kinetic_energy < 1e-3 * float(sim.masses.sum()) * G * R  # [J] close to rest


def test_grains_touching_walls_at_the_start():
    sim = dem.Simulation(gravity=(0.0, 0.0, -G))
    sim.set_contact(k_n=K_N, restitution=0.5, mu_s=0.5, mu_r=0.05)
    add_box_of_planes(sim, (0.0, 0.0, 0.0), (1.0, 1.0, 1.0))
    box = ((0.5, 0.5, 0.0), (0.7, 0.7, 0.2))
    sim.add_box(*box)
    delta = 1e-3 * R  # within initial_overlap_tolerance = 1 % of r
    positions = [
        [0.3, 0.2, R],                         # exactly on the floor
        [R - delta, R - delta, R - delta],     # in the corner of the floor and two side planes, overlapping all
        [0.6, 0.6, 0.2 + R],                   # exactly on the box's top face
        [0.5 - R / math.sqrt(2), 0.5 - R / math.sqrt(2), 0.1],  # at r from the box's vertical edge x = y = 0.5
    ]
    sim.add_spheres(positions, radii=R, density=RHO)
    assert box_overlap(np.array(positions[3]), R, *box) == pytest.approx(0.0, abs=1e-15)
    e0 = sim.total_energy()
    elastic0 = 3 * 0.5 * K_N * delta**2  # the corner grain's three overlaps [J]
    kinetic = []
    sim.run(0.5, chunk_steps=100, callback=lambda s: kinetic.append(s.kinetic_energy))
    x, v = sim.positions, sim.velocities
    assert np.all(np.isfinite(x)) and np.all(np.isfinite(v))
    # the grains can only gain what the stored springs and the fall along the edge (0.05 m) release
    assert max(kinetic) <= elastic0 + MASS * G * 0.1 + 1e-9
    assert sim.total_energy() <= e0 + 1e-9
    z_rest = R - MASS * G / K_N
    assert x[0, 2] == pytest.approx(z_rest, abs=1e-6) and np.abs(x[0, :2] - [0.3, 0.2]).max() < 1e-6
    assert x[2, 2] == pytest.approx(0.2 + z_rest, abs=1e-6) and np.abs(x[2, :2] - [0.6, 0.6]).max() < 1e-6
    assert x[1, 2] == pytest.approx(z_rest, abs=1e-5) and x[1, 0] >= R - delta and x[1, 1] >= R - delta
    assert x[3, 2] == pytest.approx(z_rest, abs=1e-5)  # slid down the edge to the floor
    assert box_overlap(x[3], R, *box) < 0.01 * R
    assert np.abs(v).max() < 0.05  # [m/s]


# ---------------------------------------------------------------------------------------------------- 8. edge impact
@pytest.mark.parametrize("k_n", [1e6, 1e8])
@pytest.mark.parametrize("dy, dz", [(-0.5, 0.5), (0.0, 0.5), (0.5, 0.5), (0.9, 0.5), (0.5, 1.0)],
                         ids=["face", "edge-on", "edge", "graze", "top-corner"])
def test_fast_impact_on_the_slit_edge_is_bounded_and_does_not_tunnel(k_n, dy, dz):
    # the scene's barrier (S/r = 6, wings 0.2 m thick); its one grain is replaced by a grain of radius r
    # fired at 20 m/s along x at the vertical edge x = x_barrier, y = slit_y_min of the first wing, dy radii
    # across it (positive: into the slit) and at dz H (1: on the wing's top corner)
    params = SlitDamParameters(fidelity="tiny", n_grains=1, s_over_r=6, k_n=k_n)
    sim, geometry = build(params)
    sim.remove_particles(np.array([True]))
    xb, y_lo, y_hi = geometry["x_barrier"], geometry["slit_y_min"], geometry["slit_y_max"]
    x1 = xb + params.barrier_thickness
    wings = [(w["lower"], w["upper"]) for w in sim.walls if w["kind"] == "box"]
    assert len(wings) == 2
    speed = 20.0
    sim.add_spheres([[xb - R - 0.01, y_lo + dy * R, dz * params.H]], radii=R, density=params.density,
                    velocities=[[speed, 0.0, 0.0]])
    m = sim.masses[0]
    track = []

    def watch(s):
        x = s.positions[0]
        track.append((x.copy(), max(box_overlap(x, R, lo, hi) for lo, hi in wings)))

    sim.run(0.015, dt=params.dt, chunk_steps=1, callback=watch)  # ~5 ms of contact, then 10 ms of flight
    xs = np.array([t[0] for t in track])
    overlap = np.array([t[1] for t in track]) / R
    assert np.all(np.isfinite(xs)) and np.all(np.isfinite(sim.velocities))
    assert overlap.max() > 0.0  # it did hit
    undamped = speed * math.sqrt(m / k_n) / R  # largest overlap of a head-on impact without the dashpot
    assert overlap.max() <= 1.02 * undamped, (overlap.max(), undamped)
    if k_n >= 1e8:
        assert overlap.max() < 0.10
    assert np.all(overlap < 1.0)  # the centre never entered a wing
    in_barrier = (xs[:, 0] >= xb) & (xs[:, 0] <= x1)
    assert np.all((xs[in_barrier, 1] > y_lo) & (xs[in_barrier, 1] < y_hi))  # only through the slit
    if xs[-1, 0] > x1:
        assert np.any(in_barrier)  # behind the barrier only by way of the slit
    v_end = float(np.linalg.norm(sim.velocities[0]))
    assert v_end <= speed + G * sim.time  # no energy gained beyond the fall along the slope
    if dy <= 0.0:
        # a face (or edge-on) hit sends it back with the wall restitution 0.8 (5 % for dt = t_c/12)
        assert -sim.velocities[0, 0] / speed == pytest.approx(0.8, abs=0.05)


def scheme_spectral_radius(omega_dt, zeta):
    """Largest |eigenvalue| of one step of the engine's scheme for a damped linear spring, derived by hand.

    m = 1, k = ω² (ω = 1 after scaling), c = 2ζ. State (x, v, F), F the force of the last evaluation:
    drift v_h = v + dt F/2, x' = x + dt v_h; force on the predicted end velocity u = v_h + dt F/2,
    F' = −k x' − c u; kick v' = v_h + dt F'/2.
    """
    h, k, c, a = omega_dt, 1.0, 2.0 * zeta, omega_dt / 2.0
    step = np.array([[1.0, h, h * a],
                     [-a * k, 1.0 - a * (k * h + c), a - a * (k * h * a + 2.0 * a * c)],
                     [-k, -(k * h + c), -(k * h * a + 2.0 * a * c)]])
    return float(np.max(np.abs(np.linalg.eigvals(step))))


@pytest.mark.parametrize("zeta", [0.0, 0.071, 0.2, 0.456, 0.69, 1.0, 2.0])
def test_the_damped_stability_bound_is_where_the_scheme_turns_unstable(zeta):
    # ω dt_max = 2 (sqrt(1 + 4ζ²) − 2ζ): the step's amplification stays within 1 just under it and grows just over
    from dem.contact import stability_bound
    
    bound = stability_bound(1.0, 1.0, zeta)  # k = m = 1: ω = 1
    assert bound == pytest.approx(2.0 * (math.sqrt(1.0 + 4.0 * zeta**2) - 2.0 * zeta), rel=1e-12)
    assert scheme_spectral_radius(0.99 * bound, zeta) <= 1.0 + 1e-9
    assert scheme_spectral_radius(1.01 * bound, zeta) > 1.0 + 1e-4


def test_the_engine_refuses_steps_over_the_damped_bound_of_its_lightest_pair():
    # c = 0.2 (ζ = 0.456 by the textbook relation): the damped bound is 0.44 of the undamped one
    sim = head_on_pair(0.2)
    ln_c = math.log(0.2)
    zeta = -ln_c / math.sqrt(math.pi**2 + ln_c**2)
    omega = math.sqrt(K_N / (MASS / 2.0))  # the pair: m_eff = m/2
    bound = 2.0 * (math.sqrt(1.0 + 4.0 * zeta**2) - 2.0 * zeta) / omega
    assert sim.time_step_bound == pytest.approx(bound, rel=1e-9)
    assert bound < 0.45 * 2.0 * math.sqrt(MASS / 2.0 / K_N)
    with pytest.raises(ValueError, match="dt must lie in"):
        sim.run(0.01, dt=1.01 * bound)
