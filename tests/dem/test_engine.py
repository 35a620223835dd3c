"""Engine tests: restart, threads, contact history, input validation, runtime safety, particle and wall removal,
rest of a heap, neighbour search and output.

Systems are small so that the whole module runs in well under a minute once numba's cache is warm. Tolerances
are stated with each assertion. Expected values come from mechanics (free fall, statics, ballistic motion),
from an independent computation (brute-force pair search, masses from density and radius) or from the
requirement that two runs which must agree do so bitwise; never from the engine's own output.
"""
import copy
import math
import re

import numba
import numpy as np
import pytest

import dem
from dem.kernels import build_half_list
from tests.dem.conftest import G, K_N, MASS, R, RHO, add_box_of_planes, incline_gravity


# ---------------------------------------------------------------------------------------------------- helpers
def pair_history(sim):
    """Tangential springs of the listed pairs keyed by the grains' ids: {(id_a, id_b): xi (3,)} with id_a < id_b
    (xi is the displacement of the first grain relative to the second, so it flips sign with the order)."""
    ids = sim.ids
    out = {}
    for i in range(sim.n_particles):
        for k in range(sim.state.row_start[i], sim.state.row_start[i + 1]):
            a, b = int(ids[i]), int(ids[sim.state.nbr[k]])
            xi = sim.state.xi[k].copy()
            out[(a, b) if a < b else (b, a)] = xi if a < b else -xi
    return out


def pair_index(sim, i, j):
    """Index k of the pair (i, j), i < j (grain indices), in the neighbour list, or None if it is not listed."""
    for k in range(sim.state.row_start[i], sim.state.row_start[i + 1]):
        if sim.state.nbr[k] == j:
            return k
    return None


def settling_box(threads=None, parallel_threshold=2000, skin=None, seed=7):
    """288 frictional spheres with rolling resistance, with random velocities, falling into a box of planes
    around a box obstacle on the floor."""
    rng = np.random.default_rng(seed)
    sim = dem.Simulation(gravity=(0.0, 0.0, -G), threads=threads, parallel_threshold=parallel_threshold, skin=skin)
    sim.set_contact(k_n=K_N, restitution=0.5, mu_s=0.5, mu_r=0.05)
    add_box_of_planes(sim, (0.0, 0.0, 0.0), (0.7, 0.7, 2.0))
    sim.add_box((0.25, 0.25, 0.0), (0.45, 0.45, 0.12))
    g = 0.06 + np.arange(6) * 0.115
    grid = np.stack(np.meshgrid(g, g, 0.2 + np.arange(8) * 0.115, indexing="ij"), -1).reshape(-1, 3)
    grid += rng.uniform(-0.004, 0.004, grid.shape)
    radii = R * (1.0 + rng.uniform(-0.05, 0.05, len(grid)))
    sim.add_spheres(grid, radii=radii, density=RHO, velocities=rng.normal(0.0, 0.3, grid.shape))
    return sim


def small_heap(seed=5):
    """64 frictional spheres settled for 1 s on a floor in a 0.5 m square of side planes (use the fixture)."""
    rng = np.random.default_rng(seed)
    sim = dem.Simulation(gravity=(0.0, 0.0, -G))
    sim.set_contact(k_n=K_N, restitution=0.5, mu_s=0.5, mu_r=0.1)
    add_box_of_planes(sim, (-0.25, -0.25, 0.0), (0.25, 0.25, 2.0))
    g = np.arange(4) * 0.11 - 0.165
    grid = np.stack(np.meshgrid(g, g, 0.06 + np.arange(4) * 0.11, indexing="ij"), -1).reshape(-1, 3)
    grid[:, :2] += rng.uniform(-0.004, 0.004, (len(grid), 2))
    sim.add_spheres(grid, radii=R, density=RHO)
    sim.run(1.0)
    return sim


def state(sim):
    return sim.positions, sim.velocities, sim.angular_velocities


def assert_same_state(a, b):
    for name, x, y in zip(("positions", "velocities", "angular velocities"), state(a), state(b)):
        assert np.array_equal(x, y), f"{name} differ by up to {np.abs(x - y).max():.3g} (bitwise equality expected)"


@pytest.fixture(scope="module")
def _settled_heap():
    return small_heap()


@pytest.fixture
def settled_heap(_settled_heap):
    """A fresh copy of the settled 64-grain heap."""
    return copy.deepcopy(_settled_heap)


# ---------------------------------------------------------------------------------------------------- 1. restart
def test_restart_from_a_checkpoint_is_bitwise(tmp_path):
    sim = settling_box()
    dt = sim.default_time_step()
    n_first, n_second = 3000, 2000
    sim.run(n_first * dt, dt=dt)
    rebuilds_first = sim.rebuilds
    assert rebuilds_first > 0  # the neighbour list was rebuilt before the checkpoint
    path = sim.save_checkpoint(tmp_path / "settling.npz")
    sim.run(n_second * dt, dt=dt)
    assert sim.rebuilds > rebuilds_first  # ... and after it
    assert sim.n_contacts > 0

    resumed = dem.Simulation.load_checkpoint(path)
    assert resumed.rebuilds == rebuilds_first
    resumed.run(n_second * dt, dt=dt)
    assert resumed.rebuilds == sim.rebuilds
    assert_same_state(resumed, sim)
    assert resumed.time == sim.time  # exact
    assert resumed.step_count == sim.step_count == n_first + n_second


def test_a_checkpoint_restores_every_state_field_and_setting(tmp_path):
    # the checkpoint saves the state object whole: every field of SimulationState must come back equal, and
    # the simulation must keep nothing outside its state, its settings and its contact law, so that a field
    # added anywhere else (where no checkpoint would see it) fails here
    from dataclasses import fields

    from dem.simulation import SETTINGS
    from dem.state import SimulationState
    sim = settling_box()
    sim.run(3000 * sim.default_time_step())
    sim.remove_particles(np.arange(sim.n_particles) == 3)
    sim.add_spheres([[0.35, 0.35, 1.8]], radii=R, density=RHO)  # a new energy reference, taken on loaded contacts
    sim.run(50 * sim.default_time_step())
    # not the defaults: the reference holds elastic energy, the wall overlaps are current, grains were removed
    assert sim.state.elastic_start > 0.0 and not sim.state.wall_overlaps_stale and sim.removed_count == 1
    assert set(vars(sim)) == set(SETTINGS) | {"gravity", "contact", "state"}
    path = sim.save_checkpoint(tmp_path / "state.npz")
    resumed = dem.Simulation.load_checkpoint(path)
    for f in fields(SimulationState):
        a, b = getattr(sim.state, f.name), getattr(resumed.state, f.name)
        if isinstance(a, np.ndarray):
            assert a.dtype == b.dtype and np.array_equal(a, b), f.name
        else:
            assert a == b and type(a) is type(b), f.name
    for name in SETTINGS:
        assert getattr(resumed, name) == getattr(sim, name), name
    assert resumed.contact == sim.contact and np.array_equal(resumed.gravity, sim.gravity)


def test_a_checkpoint_of_another_state_layout_is_refused(tmp_path):
    sim = settling_box()
    path = sim.save_checkpoint(tmp_path / "state.npz")
    with np.load(path) as data:
        arrays = {k: data[k] for k in data.files if k != "xi"}  # a field missing
    np.savez(tmp_path / "partial.npz", **arrays)
    with pytest.raises(ValueError, match="missing \\['xi'\\]"):
        dem.Simulation.load_checkpoint(tmp_path / "partial.npz")


# ---------------------------------------------------------------------------------------------------- 2. threads
def test_thread_counts_and_kernel_paths_give_bitwise_identical_runs(numba_threads):
    def run(threads, parallel_threshold):
        sim = settling_box(threads=threads, parallel_threshold=parallel_threshold)
        dt = sim.default_time_step()
        sim.run(400 * dt, dt=dt)
        return sim

    one = run(1, 0)
    assert not one._use_threads()
    two = run(2, 0)  # parallel_threshold=0: the threaded kernels even for 288 grains
    assert numba.get_num_threads() == 2 and two._use_threads()
    assert two.rebuilds > 0 and two.n_contacts > 0  # rebuilds (threaded list build) and contacts were exercised
    again = run(2, 0)
    serial = run(2, 10**9)  # two threads available, serial kernels
    assert not serial._use_threads()

    assert_same_state(one, two)      # 1 thread vs 2 threads
    assert_same_state(two, again)    # the same inputs twice with 2 threads
    assert_same_state(serial, two)   # serial kernels vs threaded kernels
    assert one.rebuilds == two.rebuilds == serial.rebuilds


def test_serial_and_threaded_kernels_are_distinct_compilations():
    # numba names cache files after a function's qualified name and first line, not its compile options: the
    # two variants of each kernel must carry different names, or the first compiled would serve for both
    from dem import kernels
    from dem.kernels import neighbours
    pairs = [kernels.drift, kernels.pair_contacts, kernels.gather_and_walls, kernels.rolling_shares, kernels.kick,
             neighbours._compact_rows, kernels.near_wall_list, kernels.pair_owner, neighbours._cell_ordered_copy,
             kernels.carry_history, neighbours._scan_cells, neighbours._assign_cells, neighbours._count_chunks,
             neighbours._fill_chunks, kernels.wake_islands]
    drivers = [kernels.advance, kernels.build_half_list, kernels.build_cells, kernels.transpose_list,
               neighbours.counting_sort]
    assert kernels.pair_contacts.serial_sleep is not None and kernels.advance.threads_sleep is not None
    assert kernels.build_half_list.serial_sleep is None  # no sleeping flavour where nothing reads SLEEP
    for parallel in (False, True):  # each flavour of the stepping loop calls the kernels of its own flavour
        for sleep in (False, True):
            scope = kernels.advance.pick(parallel, sleep).py_func.__globals__
            assert scope["pair_contacts"] is kernels.pair_contacts.pick(parallel, sleep)
            assert scope["kick"] is kernels.kick.pick(parallel, sleep)
            assert scope["SLEEP"] is sleep
    for kernel in pairs + drivers:  # every flavour its own compilation, named apart
        made = [v for v in kernel if v is not None]
        assert len({v.py_func.__qualname__ for v in made}) == len(made)
    drivers = [(k.serial, k.threads) for k in drivers] + [(k.serial_sleep, k.threads_sleep) for k in drivers
                                                          if k.serial_sleep is not None]
    pairs = [(k.serial, k.threads) for k in pairs] + [(k.serial_sleep, k.threads_sleep) for k in pairs
                                                      if k.serial_sleep is not None]
    for serial, threaded in drivers:  # serial code in both, each variant calling kernels of its own kind
        assert serial.py_func.__qualname__ != threaded.py_func.__qualname__
        assert not serial.targetoptions.get("parallel") and not threaded.targetoptions.get("parallel")
        called = {name: value for name, value in threaded.py_func.__globals__.items()
                  if name in threaded.py_func.__code__.co_names and hasattr(value, "targetoptions")}
        assert called and all(v.py_func.__qualname__.endswith("_threads") for v in called.values()
                              if v.py_func.__qualname__.endswith(("_serial", "_threads")))
    for serial, threaded in pairs:
        assert serial.py_func.__qualname__ != threaded.py_func.__qualname__
        assert not serial.targetoptions.get("parallel") and threaded.targetoptions.get("parallel")


# ---------------------------------------------------------------------------------------------------- 3. history
def test_sphere_on_an_incline_stays_put_while_far_grain_forces_list_rebuilds():
    # theta = 5 deg: rolling resistance holds it when mu_r,w >= tan(theta) = 0.087, friction when
    # tan(theta) <= mu_s; the wall's tangential spring takes up m g sin(theta) within the first steps
    gravity = incline_gravity(5.0)
    sim = dem.Simulation(gravity=gravity)
    sim.set_contact(k_n=K_N, restitution=0.5, mu_s=0.5, mu_r=0.1, wall_mu_r=0.2, alpha_t=0.5)
    sim.add_plane((0, 0, 0), (0, 0, 1))
    sim.add_spheres([[0.0, 0.0, R - MASS * -gravity[2] / K_N]], radii=R, density=RHO)
    # a grain far away (20 m up) flying at 5 m/s moves half the skin every ~25 steps; the rebuild criterion is
    # global, so the list is rebuilt although the resting grain does not move
    sim.add_spheres([[0.0, 2.0, 20.0]], radii=R, density=RHO, velocities=[[0.0, 5.0, 0.0]])
    dt = 1e-4  # t_c/36 of the wall contact
    sim.run(0.2, dt=dt)
    x0 = sim.positions[0]
    rebuilds0 = sim.rebuilds
    drift = []
    sim.run(0.5, dt=dt, chunk_steps=500, callback=lambda s: drift.append(np.abs(s.positions[0] - x0).max()))
    assert sim.rebuilds - rebuilds0 > 100  # 0.5 s at 5 m/s is 200 half-skins
    assert np.any(sim.state.wxi[0, 0] != 0.0)  # the tangential spring is loaded: it is what holds the grain
    assert max(drift) < 1e-8, f"the grain moved {max(drift):.3g} m in 0.5 s"  # [m]


def test_pair_history_survives_rebuilds_bitwise():
    # forces are summed per grain in a canonical order, so a list that holds every pair from the start (skin
    # far larger than any displacement: never rebuilt) and a list rebuilt every few steps must give bitwise
    # the same run, provided the tangential history is carried over each rebuild
    rebuilt = settling_box()
    never_rebuilt = settling_box(skin=0.6)  # no grain moves 0.3 m in 0.18 s
    dt = rebuilt.default_time_step()
    for sim in (rebuilt, never_rebuilt):
        sim.run(1500 * dt, dt=dt)
    assert rebuilt.rebuilds > 10 and never_rebuilt.rebuilds == 0
    loaded = [k for k, xi in pair_history(rebuilt).items() if np.any(xi != 0.0)]
    assert len(loaded) >= 10  # pairs carry a tangential spring at the end
    assert_same_state(rebuilt, never_rebuilt)


def test_tangential_history_is_dropped_when_a_contact_opens():
    # oblique impact, no gravity: the contacts slide and stick, so their springs are loaded while they last
    sim = dem.Simulation(gravity=(0.0, 0.0, 0.0))
    sim.set_contact(k_n=K_N, restitution=0.5, mu_s=0.5, mu_r=0.05)
    sim.add_plane((0, 0, -0.5), (0, 0, 1))
    sim.add_spheres([[-R - 1e-3, 0, 0], [R + 1e-3, 0, 0], [0.0, 0.0, -0.5 + R + 1e-3]], radii=R, density=RHO,
                    velocities=[[0.5, 0.2, 0], [-0.5, -0.2, 0], [0.3, 0.0, -0.5]])
    record = []

    def watch(s):
        k = pair_index(s, 0, 1)
        gap = np.linalg.norm(s.state.x[0] - s.state.x[1]) - 2 * R
        xi = s.state.xi[k].copy() if k is not None else None
        record.append((gap, xi, s.state.x[2, 2] - (-0.5) - R, s.state.wxi[2, 0].copy()))

    sim.run(0.02, dt=sim.contact_duration / 100, chunk_steps=4, callback=watch)
    gaps = np.array([r[0] for r in record])
    touching = gaps < 0
    assert touching.any() and not touching[-1]  # the pair met and parted
    assert max(np.linalg.norm(r[1]) for r, t in zip(record, touching) if t) > 1e-7  # [m] loaded spring
    opened = np.flatnonzero(touching)[-1] + 1
    assert all(record[i][1] is not None for i in range(opened, len(record)))  # the pair is still listed
    assert all(np.array_equal(record[i][1], np.zeros(3)) for i in range(opened, len(record)))  # exactly zero
    # the same for the wall contact of the third grain
    wall_gaps = np.array([r[2] for r in record])
    wall_touch = wall_gaps < 0
    assert wall_touch.any() and not wall_touch[-1]
    assert max(np.linalg.norm(r[3]) for r, t in zip(record, wall_touch) if t) > 1e-7
    wall_opened = np.flatnonzero(wall_touch)[-1] + 1
    assert all(np.array_equal(record[i][3], np.zeros(3)) for i in range(wall_opened, len(record)))


def pair_on_an_incline(theta):
    """Two grains in a row on a plane inclined by theta [deg], placed at their static overlaps: the lower one on
    the plane (m g cos(theta) / k_n), the upper one leaning on it along the slope (m g sin(theta) / k_n)."""
    gravity = incline_gravity(theta)
    sim = dem.Simulation(gravity=gravity)
    sim.set_contact(k_n=K_N, restitution=0.5, mu_s=0.5, mu_r=0.1, wall_mu_r=0.5, alpha_t=0.5)
    sim.add_plane((0, 0, 0), (0, 0, 1))
    z = R - MASS * -gravity[2] / K_N
    pair_overlap = MASS * gravity[0] / K_N
    sim.add_spheres([[0.0, 0.0, z], [-2 * R + pair_overlap, 0.0, z]], radii=R, density=RHO)
    return sim


@pytest.mark.xfail(strict=True, reason=(
    "rolling-torque cap in dem/kernels/forces.py (rolling_shares: cap = |w*|^2/(dt Q_i/I_i) for the wall contacts; "
    "pair_rolling: cap = |w*_rel|^2/(dt (Q_i/I_i + Q_j/I_j))): each contact takes only its share of what would "
    "stop the predicted rotation, so when the two grains rotate slightly differently a step leaves part of it "
    "and the pair rolls down together at v ~ 0.5 dt m/s^2 (4.7e-6, 9.5e-6, 2.1e-5 m/s at dt = 1e-5, 2e-5, 4e-5 s, "
    "growing), the same for mu_r,w = 0.5 and 1.0 although statics needs 0.175; bounded by the two tests below"))
def test_two_spheres_in_a_row_on_an_incline_stay_at_rest():
    # the upper grain leans on the lower one, whose wall contact carries 2 m g sin(theta) tangentially and
    # needs mu_r,w >= 2 tan(theta) = 0.175 (taken 0.5) and mu_s >= 2 tan(theta); the pair force passes through
    # both centres. The two are at rest, as one grain alone is (previous tests).
    sim = pair_on_an_incline(5.0)
    dt = 1e-4
    sim.run(0.2, dt=dt)
    x0 = sim.positions
    drift = []
    sim.run(0.5, dt=dt, chunk_steps=500, callback=lambda s: drift.append((s.n_contacts,
                                                                          np.abs(s.positions - x0).max())))
    assert all(n == 1 for n, _ in drift)  # the pair stays in contact
    crept = max(d for _, d in drift)
    assert crept < 1e-8, f"the pair crept {crept:.3g} m in 0.5 s"  # [m]


def creep_speed_of_a_pair_on_an_incline(dt, theta=5.0):
    """Mean speed [m/s] down the incline of the pair of the test above over 0.3 s, after 0.1 s to settle."""
    sim = pair_on_an_incline(theta)
    sim.run(0.1, dt=dt)
    x0 = sim.positions[:, 0].mean()
    sim.run(0.3, dt=dt)
    assert sim.n_contacts == 1  # still a pair
    return (sim.positions[:, 0].mean() - x0) / 0.3


@pytest.mark.parametrize("dt", [1e-5, 2e-5, 4e-5])
def test_rolling_creep_of_a_pair_is_below_one_step_of_gravity(dt):
    # The known defect above, bounded: the pair's creep is an error of the explicit rolling pass (each contact
    # stops only its share of the predicted rotation), so it may not exceed the speed the incline's gravity
    # g sin(theta) adds in one step, and it may not run up the incline. Measured at 5 deg: 0.51-0.54 of the bound (4.4e-6, 8.9e-6, 1.8e-5 m/s).
    bound = G * math.sin(math.radians(5.0)) * dt  # [m/s]
    v = creep_speed_of_a_pair_on_an_incline(dt)
    assert 0.0 <= v <= bound, f"creep {v:.3g} m/s against one step of gravity {bound:.3g} m/s at dt = {dt:g} s"


def test_rolling_creep_of_a_pair_vanishes_with_the_time_step():
    # first order in dt: halving the step halves the creep (ratio 2 within ±20 %), so it is not a physical slope
    fine, coarse = creep_speed_of_a_pair_on_an_incline(1e-5), creep_speed_of_a_pair_on_an_incline(2e-5)
    assert fine > 0.0
    assert coarse / fine == pytest.approx(2.0, rel=0.2), (fine, coarse)


# ---------------------------------------------------------------------------------------------------- 4. input
def one_sphere_sim(**kwargs):
    sim = dem.Simulation(gravity=(0.0, 0.0, -G), **kwargs)
    sim.set_contact(k_n=K_N, restitution=0.5, mu_s=0.5, mu_r=0.05)
    return sim


@pytest.mark.parametrize("radii, match", [(0.0, "radii"), (-0.05, "radii"), (np.nan, "radii")])
def test_non_positive_radius_is_refused(radii, match):
    with pytest.raises(ValueError, match=match):
        one_sphere_sim().add_spheres([[0, 0, 1]], radii=radii, density=RHO)


@pytest.mark.parametrize("density", [0.0, -RHO, np.inf])
def test_non_positive_density_is_refused(density):
    with pytest.raises(ValueError, match="density"):
        one_sphere_sim().add_spheres([[0, 0, 1]], radii=R, density=density)


def test_nan_position_is_refused():
    with pytest.raises(ValueError, match="positions"):
        one_sphere_sim().add_spheres([[0, 0, 1], [0, np.nan, 1]], radii=R, density=RHO)


@pytest.mark.parametrize("positions", [np.zeros((2, 2)), np.zeros(4), np.zeros((2, 3, 1))])
def test_positions_of_the_wrong_shape_are_refused(positions):
    with pytest.raises(ValueError, match=r"positions must have shape \(n, 3\)"):
        one_sphere_sim().add_spheres(positions, radii=R, density=RHO)


@pytest.mark.parametrize("params, name", [
    (dict(restitution=0.0), "restitution"),
    (dict(restitution=1.1), "restitution"),
    (dict(mu_s=-0.1), "mu_s"),
    (dict(mu_r=-0.01), "mu_r"),
    (dict(wall_mu_r=-0.01), "wall_mu_r"),
    (dict(k_n=0.0), "k_n"),
    (dict(k_n=-1e6), "k_n"),
])
def test_invalid_contact_parameters_are_refused_by_name(params, name):
    with pytest.raises(ValueError, match=rf"^{name} must"):
        one_sphere_sim().set_contact(**params)


def test_unknown_contact_parameter_is_a_type_error():
    with pytest.raises(TypeError, match="friction"):
        one_sphere_sim().set_contact(friction=0.5)


@pytest.mark.parametrize("gravity", [(0.0, -G), (0.0, 0.0, -G, 0.0), (0.0, 0.0, np.nan)])
def test_gravity_must_be_three_finite_numbers(gravity):
    with pytest.raises(ValueError, match="gravity"):
        dem.Simulation(gravity=gravity)


@pytest.mark.parametrize("upper", [(1.0, 0.0, 1.0), (1.0, -1.0, 1.0), (1.0, 1.0, 0.0)])
def test_box_with_upper_not_above_lower_is_refused(upper):
    with pytest.raises(ValueError, match="upper"):
        one_sphere_sim().add_box((0.0, 0.0, 0.0), upper)


def test_initial_overlap_of_two_spheres_beyond_the_tolerance_is_refused():
    sim = one_sphere_sim(initial_overlap_tolerance=0.01)
    sim.add_spheres([[0, 0, 1], [2 * R - 0.04 * R, 0, 1]], radii=R, density=RHO)  # overlap 4 % of r
    with pytest.raises(ValueError, match="positions"):
        sim.run(1e-4, dt=1e-5)
    ok = one_sphere_sim(initial_overlap_tolerance=0.01)
    ok.add_spheres([[0, 0, 1], [2 * R - 0.005 * R, 0, 1]], radii=R, density=RHO)  # 0.5 %: within it
    ok.run(1e-4, dt=1e-5)
    assert ok.step_count == 10


def test_initial_overlap_with_a_wall_beyond_the_tolerance_is_refused():
    sim = one_sphere_sim(initial_overlap_tolerance=0.01)
    sim.add_plane((0, 0, 0), (0, 0, 1))
    sim.add_box((1.0, 1.0, 0.0), (1.2, 1.2, 0.2))
    sim.add_spheres([[0, 0, 0.5], [1.1, 1.1, 0.2 + R - 0.03 * R]], radii=R, density=RHO)  # 3 % into the box
    with pytest.raises(ValueError, match=r"positions: sphere 1 overlaps wall 1"):
        sim.run(1e-4, dt=1e-5)


def test_spheres_added_after_a_run_are_checked_for_overlap():
    sim = one_sphere_sim(initial_overlap_tolerance=0.01)
    sim.add_plane((0, 0, 0), (0, 0, 1))
    sim.add_spheres([[0, 0, R]], radii=R, density=RHO)
    sim.run(0.01)
    sim.add_spheres([[2 * R - 0.2 * R, 0, R]], radii=R, density=RHO)  # 20 % of r into the first grain
    with pytest.raises(ValueError, match="positions"):
        sim.run(0.01)


def test_time_step_above_the_stability_bound_is_refused_and_just_below_is_accepted():
    sim = one_sphere_sim()
    sim.add_spheres([[0, 0, 1], [1, 0, 1]], radii=R, density=RHO)
    # the damped bound 2 (sqrt(1 + 4ζ²) − 2ζ) sqrt(m_eff / k_n), m_eff = m/2 of two equal grains, ζ of c = 0.5
    zeta = -math.log(0.5) / math.sqrt(math.pi**2 + math.log(0.5) ** 2)
    bound = 2.0 * (math.sqrt(1.0 + 4.0 * zeta**2) - 2.0 * zeta) * math.sqrt((MASS / 2.0) / K_N)
    with pytest.raises(ValueError, match="dt must lie in") as info:
        sim.run(10 * 1.01 * bound, dt=1.01 * bound)
    shown = re.search(r"\(0, ([0-9.eE+-]+)\]", str(info.value))
    assert shown is not None, f"the message gives no range: {info.value}"
    assert float(shown.group(1)) == pytest.approx(bound, rel=1e-3)  # printed to 4 significant figures
    assert sim.run(10 * 0.999 * bound, dt=0.999 * bound) == 10


# ---------------------------------------------------------------------------------------------------- 5. safety
def test_fast_impact_raises_an_overlap_error_naming_step_and_grain():
    sim = dem.Simulation(gravity=(0.0, 0.0, 0.0))
    # c = 1: no dashpot, whose force (~1e4 N at 200 m/s) would slow the grain by ~1 m/s per step
    sim.set_contact(k_n=1e4, restitution=1.0, mu_s=0.5, mu_r=0.05, max_overlap_fraction=0.5)
    sim.add_plane((0, 0, 0), (0, 0, 1))
    z0, speed, dt = R + 1e-3, 200.0, 1e-4
    sim.add_spheres([[1, 0, 1], [0, 0, z0], [2, 0, 1]], radii=R, density=RHO,
                    velocities=[[0, 0, 0], [0, 0, -speed], [0, 0, 0]])
    sim.remove_particles(np.array([True, False, False]))  # the fired grain, id 1, is now at index 0
    # ballistic (the spring changes the speed by ~1e-2 m/s per step): the centre is at
    # z0 - speed dt (s+1) after step s (counted from 0); the first step with overlap > r/2 is the error's step
    ratios = [(R - (z0 - speed * dt * (s + 1))) / R for s in range(10)]
    expected_step = next(s for s, q in enumerate(ratios) if q > 0.5)
    with pytest.raises(dem.SimulationError) as info:
        sim.run(0.01, dt=dt)
    err = info.value
    assert err.kind == "overlap"
    assert err.step == expected_step
    assert err.particle == 1
    assert err.value == pytest.approx(ratios[expected_step], rel=1e-3)
    assert f"step {expected_step}" in str(err) and "sphere 1" in str(err)
    assert sim.step_count == expected_step + 1  # stopped at the failing step
    assert all(np.all(np.isfinite(a)) for a in state(sim))


def quiet_floor(**contact):
    """Three grains resting apart on a floor (no list rebuilds), the first one removed so that ids != indices."""
    sim = dem.Simulation(gravity=(0.0, 0.0, -G))
    sim.set_contact(k_n=K_N, **contact)
    sim.add_plane((0, 0, 0), (0, 0, 1))
    z = R - MASS * G / K_N
    sim.add_spheres([[0, 0, z], [0.3, 0, z], [0.6, 0, z]], radii=R, density=RHO)
    sim.remove_particles(np.array([True, False, False]))
    return sim


def test_nan_injected_between_chunks_raises_a_nan_error():
    sim = quiet_floor(restitution=0.5, mu_s=0.5, mu_r=0.05)
    chunk = 100

    def inject(s):
        if s.step_count == chunk:
            s.state.v[0, 0] = np.nan

    with pytest.raises(dem.SimulationError) as info:
        sim.run(1000 * 1e-5, dt=1e-5, chunk_steps=chunk, callback=inject)
    err = info.value
    assert err.kind == "nan"
    assert err.particle == 1  # id of the grain at index 0
    assert err.step == chunk  # the first step of the chunk after the injection
    assert str(chunk) in str(err)


def moving_grains(**contact):
    """27 grains with random velocities of ~0.5 m/s in a closed box, under gravity."""
    rng = np.random.default_rng(11)
    sim = dem.Simulation(gravity=(0.0, 0.0, -G))
    sim.set_contact(k_n=K_N, **contact)
    add_box_of_planes(sim, (0.0, 0.0, 0.0), (0.6, 0.6, 0.6), top=True)
    g = np.arange(3) * 0.2 + 0.1
    grid = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    sim.add_spheres(grid, radii=R, density=RHO, velocities=rng.normal(0.0, 0.5, grid.shape))
    return sim


def boost_once(factor, at_step, energies):
    def callback(s):
        if s.step_count == at_step:
            energies.append(s.total_energy())
            s.state.v *= factor
            energies.append(s.total_energy())
    return callback


def test_energy_injected_into_a_dissipative_system_raises_an_energy_error():
    sim = moving_grains(restitution=0.5, mu_s=0.5, mu_r=0.05)
    chunk = 200
    energies = []
    with pytest.raises(dem.SimulationError) as info:
        sim.run(2000 * 1e-4, dt=1e-4, chunk_steps=chunk, callback=boost_once(10.0, chunk, energies))
    err = info.value
    assert err.kind == "energy"
    # kinetic x100: the total (with the potential energy above the origin) rises far beyond the 5 % tolerance
    assert energies[1] > 5 * energies[0] > 0
    assert chunk < err.step == sim.step_count < 2000  # caught after the injection, before the run's end


def test_energy_injected_into_a_conservative_system_raises_an_energy_error_too():
    # no physical process can add energy with c = 1 and mu = 0 either, so the check holds there as well
    sim = moving_grains(restitution=1.0, mu_s=0.0, mu_r=0.0)
    assert not sim.dissipative
    chunk = 200
    energies = []
    with pytest.raises(dem.SimulationError) as info:
        sim.run(2000 * 1e-4, dt=1e-4, chunk_steps=chunk, callback=boost_once(10.0, chunk, energies))
    assert info.value.kind == "energy" and energies[1] > 5 * energies[0] > 0
    assert chunk < info.value.step < 2000


def test_conservative_system_runs_without_a_false_energy_alarm():
    sim = moving_grains(restitution=1.0, mu_s=0.0, mu_r=0.0)
    e0 = sim.total_energy()
    assert sim.run(4000 * 1e-4, dt=1e-4) == 4000
    assert sim.total_energy() == pytest.approx(e0, rel=2e-3)


# ---------------------------------------------------------------------------------------------------- 6. removal
def test_remove_particles_keeps_ids_mass_account_and_history(settled_heap):
    sim = settled_heap
    before = pair_history(sim)
    ids_before = sim.ids
    removed_ids = {0, 5, 37}
    mask = np.isin(ids_before, list(removed_ids))
    assert sim.remove_particles(mask) == 3
    assert sim.removed_count == 3
    assert sim.removed_mass == pytest.approx(3 * MASS, rel=1e-12)
    assert np.array_equal(sim.ids, ids_before[~mask])
    after = pair_history(sim)
    surviving = {p: xi for p, xi in before.items() if not (set(p) & removed_ids)}
    in_contact = [p for p, xi in surviving.items() if np.any(xi != 0.0)]
    assert len(in_contact) > 40  # resting contacts with loaded springs among the survivors
    for p in in_contact:
        assert p in after and np.array_equal(after[p], surviving[p]), f"history of pair {p} changed"
    assert not any(set(p) & removed_ids for p in after)
    assert sim.run(0.1) > 0
    assert sim.n_particles == 61 and np.all(np.isfinite(sim.positions))


def test_remove_particles_after_adding_keeps_history(settled_heap):
    sim = settled_heap
    before = pair_history(sim)
    sim.add_spheres([[0.0, 0.0, 1.5]], radii=R, density=RHO)  # e.g. an inflow grain
    removed_ids = {0, 5}
    sim.remove_particles(np.isin(sim.ids, list(removed_ids)))
    assert sim.n_contacts > 0  # rebuilds the list
    after = pair_history(sim)
    changed = [p for p, xi in before.items()
               if not (set(p) & removed_ids) and np.any(xi != 0) and not np.array_equal(after.get(p), xi)]
    assert not changed, f"{len(changed)} surviving pairs lost or changed their history"


# ---------------------------------------------------------------------------------------------------- 7. gates
def test_plane_removed_at_a_given_time_lets_the_sphere_fall_freely():
    t_remove, t_fall, dt = 0.1, 0.03, 2e-6
    sim = dem.Simulation(gravity=(0.0, 0.0, -G))
    sim.set_contact(k_n=K_N, restitution=0.5, mu_s=0.5, mu_r=0.05)
    sim.add_plane((0, 0, 0), (0, 0, 1), remove_at=t_remove)
    z_rest = R - MASS * G / K_N  # static equilibrium on the plane
    sim.add_spheres([[0.0, 0.0, z_rest]], radii=R, density=RHO)
    record = []
    sim.run(t_remove + t_fall, dt=dt, chunk_steps=1000, callback=lambda s: record.append((s.time, s.positions[0, 2])))
    t, z = np.array(record).T
    before = t <= t_remove - 1e-9
    # supported; the first half kick has gravity alone, which starts a ringing of a few nm that decays
    assert np.abs(z[before] - z_rest).max() < 1e-8  # [m]
    after = t > t_remove + 1e-9
    free_fall = z_rest - 0.5 * G * (t[after] - t_remove) ** 2
    # the last force evaluation with the wall acts for dt/2 past t_remove: the error grows as g dt (t - t_r)/2,
    # 3e-7 m at the end
    assert np.abs(z[after] - free_fall).max() < 1e-6  # [m]
    assert z[-1] < z_rest - 0.004  # it did fall (4.4 mm)


# ---------------------------------------------------------------------------------------------------- 8. rest
def test_heap_reaches_rest_without_chattering():
    rng = np.random.default_rng(1)
    sim = dem.Simulation(gravity=(0.0, 0.0, -G))
    sim.set_contact(k_n=K_N, restitution=0.5, mu_s=0.5, mu_r=0.1)
    add_box_of_planes(sim, (-1.0, -1.0, 0.0), (1.0, 1.0, 3.0))  # side planes far from the 0.6 m column
    g = np.arange(5) * 0.12 - 0.24
    column = np.stack(np.meshgrid(g, g, 0.06 + np.arange(12) * 0.12, indexing="ij"), -1).reshape(-1, 3)
    column[:, :2] += rng.uniform(-0.005, 0.005, (len(column), 2))
    sim.add_spheres(column, radii=R, density=RHO)
    peak = [0.0]
    fraction = 1e-6

    def until_rest(s):
        peak[0] = max(peak[0], s.kinetic_energy)
        return s.kinetic_energy < fraction * peak[0]

    t_max = 5.0
    sim.run(t_max, chunk_steps=200, callback=until_rest)
    ke = sim.kinetic_energy
    assert ke < fraction * peak[0], (
        f"the heap did not reach rest within {t_max} s simulated: kinetic energy {ke:.3g} J = {ke / peak[0]:.3g} "
        f"of its peak {peak[0]:.3g} J (rotational {sim.kinetic_energy_rotational:.3g} J, largest spin about z "
        f"{np.abs(sim.angular_velocities[:, 2]).max():.3g} rad/s)")
    # A second later the heap must be at rest again. In between, a grain at the edge of this marginal heap may
    # still tip over and settle (a transient of up to ~5e-4 of the peak, which depends on rounding: seeds 1-5
    # give 1e-6 to 5e-4); chattering would keep the energy up instead, and a collapse would raise it further.
    later = []
    sim.run(1.0, chunk_steps=200, callback=lambda s: later.append(s.kinetic_energy))
    assert later[-1] < fraction * peak[0], f"chattering: kinetic energy still {later[-1] / peak[0]:.3g} of peak"
    assert max(later) < 1e-3 * peak[0], f"the heap moved again: kinetic energy up to {max(later) / peak[0]:.3g} of peak"


# ---------------------------------------------------------------------------------------------------- 9. list
def random_packing(n, rng, side=0.95):
    """n non-overlapping spheres, radii 0.04-0.06 m, by random sequential addition in a cube of ``side`` [m]."""
    radii = rng.uniform(0.04, 0.06, n)
    x = np.empty((n, 3))
    placed = 0
    while placed < n:
        for c in rng.uniform(0.0, side, (4 * n, 3)):
            if placed == n:
                break
            if np.all(np.sum((x[:placed] - c) ** 2, axis=1) >= (radii[:placed] + radii[placed]) ** 2):
                x[placed] = c
                placed += 1
    return x, radii


def brute_force_pairs(x, radii, skin):
    """All pairs i < j with |x_i - x_j| < r_i + r_j + skin, in O(n^2) with numpy, in the same arithmetic."""
    d = x[:, None, :] - x[None, :, :]
    d2 = d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1] + d[..., 2] * d[..., 2]
    cut = radii[:, None] + radii[None, :] + skin
    i, j = np.nonzero(np.triu(d2 < cut * cut, k=1))
    iu = np.triu_indices(len(x), k=1)
    margin = np.abs(d2[iu] - (cut * cut)[iu]) / (cut * cut)[iu]
    return set(zip(i.tolist(), j.tolist())), margin.min()


@pytest.mark.parametrize("stray", [False, True], ids=["packing", "packing+stray grain"])
@pytest.mark.parametrize("parallel", [False, True])
def test_neighbour_list_matches_brute_force(parallel, stray):
    rng = np.random.default_rng(2)
    x, radii = random_packing(500, rng)
    if stray:  # a grain 1 km away: the cells are widened to keep the grid small
        x = np.vstack([x, [1000.0, -500.0, 20.0]])
        radii = np.append(radii, 0.05)
    skin = 0.025
    expected, margin = brute_force_pairs(x, radii, skin)
    assert margin > 1e-9  # no pair sits on the cut-off, where rounding could decide
    d = np.linalg.norm(x[:, None] - x[None], axis=-1) + 10.0 * np.eye(len(x))
    assert np.all(d >= radii[:, None] + radii[None, :] - 1e-12)  # non-overlapping
    row_start, nbr = build_half_list(x, radii, np.zeros(len(radii), dtype=bool), skin, 3 if parallel else 1, parallel=parallel)
    n = len(x)
    assert row_start[0] == 0 and row_start[n] == len(nbr) and np.all(np.diff(row_start) >= 0)
    found = set()
    for i in range(n):
        row = nbr[row_start[i]:row_start[i + 1]]
        assert np.all(row > i) and np.all(np.diff(row) > 0)  # j > i, ascending, no duplicates
        found.update((i, int(j)) for j in row)
    assert len(expected) > 500  # a dense enough packing to matter
    assert found == expected


@pytest.mark.parametrize("n_chunks", [1, 2, 3, 8])
def test_cell_sort_and_transposed_list_do_not_depend_on_the_chunk_count(n_chunks):
    # the threaded counting sorts split the grains (cells) and the pairs (transposed list) into chunks; both
    # must be stable sorts, equal to the serial result for any number of chunks
    from dem.kernels import build_cells, transpose_list

    rng = np.random.default_rng(4)
    x, radii = random_packing(500, rng)
    serial = build_cells(x, 0.13, 1)
    threaded = build_cells(x, 0.13, n_chunks, parallel=True)
    for a, b in zip(serial, threaded):
        assert np.array_equal(a, b)
    cell_start, cell_list, cell_of = serial[3], serial[4], serial[5]
    assert np.array_equal(cell_list, np.argsort(cell_of, kind="stable"))
    assert np.array_equal(np.diff(cell_start), np.bincount(cell_of, minlength=len(cell_start) - 1))
    row_start, nbr = build_half_list(x, radii, np.zeros(len(radii), dtype=bool), 0.025)
    n = len(x)
    trow_start, tpair = transpose_list(n, row_start, nbr, n_chunks, parallel=True)
    assert np.array_equal(tpair, np.argsort(nbr, kind="stable"))
    assert np.array_equal(np.diff(trow_start), np.bincount(nbr, minlength=n))
    serial_t = transpose_list(n, row_start, nbr, 1)
    assert np.array_equal(serial_t[0], trow_start) and np.array_equal(serial_t[1], tpair)


@pytest.mark.parametrize("parallel", [False, True])
def test_neighbour_rows_longer_than_the_first_buffer_are_rescanned(parallel):
    # one grain of radius 0.3 m among small ones of 0.02 m: its row holds far more neighbours than the scan's
    # first buffer (ROW_CAPACITY), which must trigger the wider rescan and lose none
    from dem.kernels import ROW_CAPACITY

    rng = np.random.default_rng(5)
    shell = rng.normal(size=(400, 3))
    shell = 0.34 * shell / np.linalg.norm(shell, axis=1)[:, None]  # small grains just outside the big one
    keep = [0]
    for k in range(1, len(shell)):
        if np.all(np.linalg.norm(shell[keep] - shell[k], axis=1) >= 0.04):
            keep.append(k)
    x = np.vstack([[0.0, 0.0, 0.0], shell[keep]])
    radii = np.append(0.3, np.full(len(keep), 0.02))
    skin = 0.03
    expected, margin = brute_force_pairs(x, radii, skin)
    assert margin > 1e-9
    row_start, nbr = build_half_list(x, radii, np.zeros(len(radii), dtype=bool), skin, parallel=parallel)
    assert row_start[1] - row_start[0] > 2 * ROW_CAPACITY  # the big grain's row outgrew the first buffer
    found = {(i, int(j)) for i in range(len(x)) for j in nbr[row_start[i]:row_start[i + 1]]}
    assert found == expected


# ---------------------------------------------------------------------------------------------------- 10. VTK
def header_attribute(path, name):
    head = path.read_bytes().split(b"<AppendedData")[0].decode()
    return [int(v) for v in re.findall(rf'{name}="(\d+)"', head)]


def test_vtk_output_of_grains_and_walls(tmp_path):
    sim = dem.Simulation(gravity=(0.0, 0.0, -G))
    sim.set_contact(k_n=K_N, restitution=0.5, mu_s=0.5, mu_r=0.05)
    add_box_of_planes(sim, (0.0, 0.0, 0.0), (1.0, 1.0, 1.0))  # 5 planes
    sim.add_box((0.4, 0.4, 0.0), (0.6, 0.6, 0.2))
    grid = np.stack(np.meshgrid(*[np.arange(0.1, 0.95, 0.2)] * 2, [0.5, 0.7], indexing="ij"), -1).reshape(-1, 3)
    sim.add_spheres(grid, radii=R, density=RHO)
    sim.run(0.01)
    files = sim.write_vtk(tmp_path / "state")
    grains, walls = tmp_path / "state.vtu", tmp_path / "state_walls.vtu"
    assert sorted(map(str, files)) == sorted(map(str, [grains, walls]))
    assert grains.stat().st_size > 0 and walls.stat().st_size > 0
    assert header_attribute(grains, "NumberOfPoints") == [len(grid)]
    assert header_attribute(walls, "NumberOfPoints") == [5 * 4 + 8]  # a square per plane, a hexahedron per box
    assert header_attribute(walls, "NumberOfCells") == [6]


def test_kernel_cache_folder_follows_the_engine_sources(tmp_path, monkeypatch):
    # numba validates a cached kernel against its own file only; the cache folder is named after a hash of
    # every engine source, so that changing any of them (e.g. neighbours.py alone) compiles afresh
    import os

    import numba

    import dem
    stamp = dem._source_stamp()
    assert stamp == dem._source_stamp() and len(stamp) == 16
    if "NUMBA_CACHE_DIR" not in os.environ:
        assert numba.config.CACHE_DIR.endswith(os.path.join("slitdam", "numba", stamp))
    root = tmp_path / "dem"
    root.mkdir()
    (root / "kernels").mkdir()
    (root / "kernels" / "integration.py").write_text("x = 1\n")
    (root / "kernels" / "neighbours.py").write_text("y = 1\n")
    monkeypatch.setattr(dem, "__file__", str(root / "__init__.py"))
    before = dem._source_stamp()
    (root / "kernels" / "neighbours.py").write_text("y = 2\n")
    assert dem._source_stamp() != before


def test_overlap_ratios_of_a_pair_and_a_wall_contact():
    sim = dem.Simulation(gravity=(0.0, 0.0, 0.0))
    sim.set_contact(k_n=1e6, restitution=0.5, mu_s=0.5, mu_r=0.0)
    sim.add_plane((0, 0, 0), (0, 0, 1))
    # a pair overlapping by 2 mm (r = 0.05 and 0.04: ratio to the smaller), one grain 1 mm into the floor
    sim.add_spheres([[0.0, 0.0, 0.5], [0.088, 0.0, 0.5], [1.0, 0.0, 0.049]], radii=[0.05, 0.04, 0.05],
                    density=2500.0)
    worst, mean = sim.overlap_ratios()
    assert worst == pytest.approx(0.002 / 0.04)
    assert mean == pytest.approx((0.002 / 0.04 + 0.001 / 0.05) / 2)


# ---------------------------------------------------------------------------------------------------- walls moved
def test_a_plane_moved_between_runs_pushes_the_grains_and_bad_moves_are_refused():
    sim = dem.Simulation(gravity=(0.0, 0.0, 0.0), energy_tolerance=math.inf)
    sim.set_contact(k_n=K_N, restitution=0.5, mu_s=0.0, mu_r=0.0)
    floor = sim.add_plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0))
    box = sim.add_box((1.0, 1.0, 1.0), (2.0, 2.0, 2.0))
    sim.add_spheres([[0.0, 0.0, R]], radii=R, density=RHO)
    sim.run(0.01)
    assert np.all(sim.wall_overlaps == 0.0)
    sim.move_plane(floor, (0.0, 0.0, 0.2 * R))  # the floor rises into the grain by a fifth of its radius
    assert sim.walls[floor]["point"] == [0.0, 0.0, 0.2 * R] and sim.walls[floor]["normal"] == [0.0, 0.0, 1.0]
    sim.run(0.01)
    assert sim.velocities[0, 2] > 0.0  # pushed up and off
    sim.move_box(box, (3.0, 3.0, 3.0), (4.0, 4.0, 4.0))
    assert sim.walls[box]["lower"] == [3.0, 3.0, 3.0]
    with pytest.raises(ValueError, match="index must be a wall index in \\[0, 1\\]"):
        sim.move_plane(2, (0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="move_plane: wall 1 is a box"):
        sim.move_plane(box, (0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="point must be three finite numbers"):
        sim.move_plane(floor, (0.0, np.nan, 0.0))
    with pytest.raises(ValueError, match="upper must exceed lower"):
        sim.move_box(box, (1.0, 1.0, 1.0), (0.0, 2.0, 2.0))


def test_profiled_steps_reach_bitwise_the_state_of_a_run():
    # Simulation.profile runs the stepping loop as Python over the compiled kernels, timing each
    one, two = settling_box(), settling_box()
    dt = one.default_time_step()
    one.run(400 * dt, dt=dt, chunk_steps=400)
    seconds = two.profile(400 * dt, dt=dt)
    assert_same_state(one, two)
    assert one.rebuilds == two.rebuilds > 0 and one.step_count == two.step_count == 400
    assert {"drift", "pair_contacts", "gather_and_walls", "kick", "build_half_list"} <= set(seconds)
    assert all(s > 0.0 for s in seconds.values())
