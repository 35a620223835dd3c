"""Tests of dem.measurements on synthetic particle data whose answers are known by hand.

Tolerances: results that are exact in floating point up to a few roundings are checked with
rel=1e-12 (or abs=1e-12 near zero); the noisy heap is checked against a bound derived from the
least-squares formula. Each assertion states its tolerance.
"""

import math

import numpy as np
import pytest

from dem.measurements import (
    angle_of_repose,
    classify_mechanism,
    clogging_layer_state,
    clogging_times,
    energy_breaking_efficiency,
    flow_front,
    friction_angle_from_stress_ratio,
    kinetic_energy,
    mass_at_rest_upstream,
    mechanism_features,
    peak_and_residual_friction,
    retention_efficiency,
    stress_invariants,
    upstream_kinetic_energy,
)

EXACT = 1e-12  # relative tolerance for results exact up to rounding


# ---------------------------------------------------------------------------------------------------
# kinetic energy
# ---------------------------------------------------------------------------------------------------

def _two_particles():
    # particle 0: 1/2 * 2 kg * |(3, 0, 4)|^2 = 25 J, plus 1/2 * 0.5 kg m^2 * 2^2 = 1 J  -> 26 J
    # particle 1: 1/2 * 1 kg * |(1, 1, 1)|^2 = 1.5 J, no spin                          -> 1.5 J
    v = np.array([[3.0, 0.0, 4.0], [1.0, 1.0, 1.0]])
    w = np.array([[0.0, 2.0, 0.0], [0.0, 0.0, 0.0]])
    m = np.array([2.0, 1.0])
    inertia = np.array([0.5, 0.1])
    return v, w, m, inertia


def test_kinetic_energy_sums_translation_and_rotation():
    v, w, m, inertia = _two_particles()
    assert kinetic_energy(v, w, m, inertia) == pytest.approx(27.5, rel=EXACT)


def test_kinetic_energy_mask_selects_particles():
    v, w, m, inertia = _two_particles()
    assert kinetic_energy(v, w, m, inertia, mask=np.array([False, True])) == pytest.approx(1.5, rel=EXACT)
    assert kinetic_energy(v, w, m, inertia, mask=np.array([False, False])) == 0.0  # exact: empty sum


def test_kinetic_energy_of_no_particles_is_zero():
    empty = np.zeros((0, 3))
    assert kinetic_energy(empty, empty, np.zeros(0), np.zeros(0)) == 0.0  # exact: empty sum


def test_upstream_kinetic_energy_counts_only_centres_before_the_barrier():
    v, w, m, inertia = _two_particles()
    x = np.array([[1.0, 0.5, 0.2], [5.0, 0.5, 0.2]])
    assert upstream_kinetic_energy(x, v, w, m, inertia, x_barrier=3.0) == pytest.approx(26.0, rel=EXACT)
    # A centre exactly on the face is not upstream (x < x_barrier is strict).
    x_on_face = np.array([[3.0, 0.5, 0.2], [5.0, 0.5, 0.2]])
    assert upstream_kinetic_energy(x_on_face, v, w, m, inertia, x_barrier=3.0) == 0.0


@pytest.mark.parametrize("field, bad, match", [
    ("m", np.array([-1.0, 1.0]), "masses"),
    ("inertia", np.array([0.1, -0.1]), "inertias"),
    ("v", np.array([[np.nan, 0, 0], [0, 0, 0]]), "velocities"),
    ("v", np.zeros((2, 2)), "velocities"),
    ("w", np.zeros((3, 3)), "angular_velocities"),
    ("m", np.ones(3), "masses"),
])
def test_kinetic_energy_rejects_bad_inputs(field, bad, match):
    v, w, m, inertia = _two_particles()
    args = {"v": v, "w": w, "m": m, "inertia": inertia}
    args[field] = bad
    with pytest.raises(ValueError, match=match):
        kinetic_energy(args["v"], args["w"], args["m"], args["inertia"])


def test_kinetic_energy_rejects_bad_mask():
    v, w, m, inertia = _two_particles()
    with pytest.raises(ValueError, match="mask"):
        kinetic_energy(v, w, m, inertia, mask=np.array([1, 0]))
    with pytest.raises(ValueError, match="mask"):
        kinetic_energy(v, w, m, inertia, mask=np.array([True]))


def test_upstream_kinetic_energy_rejects_row_mismatch():
    v, w, m, inertia = _two_particles()
    with pytest.raises(ValueError, match="positions"):
        upstream_kinetic_energy(np.zeros((3, 3)), v, w, m, inertia, x_barrier=1.0)


# ---------------------------------------------------------------------------------------------------
# flow front
# ---------------------------------------------------------------------------------------------------

def _front_scene():
    """Foremost centre at x = 10 m, so the default section is the slab 8.9 <= x < 9.1 m.

    In the slab: 21 grains of radius 0.05 m. Twenty have tops z + r = 0.30 m, one saltating grain has
    its top at 1.00 m. Their v_x are 3, 5 (ten each) and 4 m/s: mean 4 m/s. Outside the slab, grains
    move at 100 m/s so that any leak into the mean would show.
    """
    rng = np.random.default_rng(1)
    n_in = 21
    x_in = 9.0 + rng.uniform(-0.09, 0.09, n_in)
    z_in = np.full(n_in, 0.25)
    z_in[7] = 0.95
    vx_in = np.array([3.0] * 10 + [5.0] * 10 + [4.0])
    x_out = np.array([10.0, 9.15, 8.85, 5.0])
    pos = np.column_stack([np.concatenate([x_in, x_out]),
                           np.full(n_in + 4, 0.9),
                           np.concatenate([z_in, np.full(4, 0.05)])])
    vel = np.zeros_like(pos)
    vel[:, 0] = np.concatenate([vx_in, np.full(4, 100.0)])
    vel[:, 2] = 0.3  # a normal velocity must not enter v_f
    radii = np.full(n_in + 4, 0.05)
    return pos, vel, radii


def test_flow_front_slab_velocity_height_and_froude():
    pos, vel, radii = _front_scene()
    out = flow_front(pos, vel, radii)
    assert out["n_section"] == 21  # exact count
    assert out["x_front"] == 10.0  # exact: the largest centre x
    assert out["v_f"] == pytest.approx(4.0, rel=EXACT)
    # 0.95 quantile of 21 sorted tops (linear rule): position 0.95 * 20 = 19, i.e. the 20th smallest,
    # 0.30 m; the saltating top at 1.00 m is the 21st and does not count.
    assert out["h_f"] == pytest.approx(0.30, rel=EXACT)
    assert out["Fr"] == pytest.approx(4.0 / math.sqrt(9.81 * 0.30), rel=EXACT)


def test_flow_front_max_height_sees_the_saltating_grain():
    pos, vel, radii = _front_scene()
    out = flow_front(pos, vel, radii, height_quantile=1.0)
    assert out["h_f"] == pytest.approx(1.00, rel=EXACT)


def test_flow_front_offset_moves_the_section():
    pos, vel, radii = _front_scene()
    # Section centred at 10 - 0.85 = 9.15 m, slab [9.05, 9.25): the grain at 9.15 m (100 m/s) and any
    # slab grain with x >= 9.05 m. Use a thin slab so that only the grain at 9.15 m is inside.
    out = flow_front(pos, vel, radii, offset=0.85, section_thickness=0.02)
    assert out["n_section"] == 1  # exact count
    assert out["v_f"] == pytest.approx(100.0, rel=EXACT)
    assert out["h_f"] == pytest.approx(0.10, rel=EXACT)


def test_flow_front_fastest_grain_of_the_slab():
    pos, vel, radii = _front_scene()
    # the slab's grains move at 3, 4 and 5 m/s; the 100 m/s grains outside it must not count
    assert flow_front(pos, vel, radii, velocity="max")["v_f"] == 5.0


def test_flow_front_upper_half_of_the_slab():
    # four grains in the slab of the default section (foremost centre at 10 m): centres 0.05, 0.15, 0.25
    # and 0.35 m high moving at 1, 2, 3 and 4 m/s; the median centre height is 0.20 m, so the upper half
    # is the grains at 0.25 and 0.35 m: v_f = (3 + 4) / 2 = 3.5 m/s; the slab mean is 2.5 m/s
    pos = np.array([[9.0, 0.5, z] for z in (0.05, 0.15, 0.25, 0.35)] + [[10.0, 0.5, 0.05]])
    vel = np.zeros_like(pos)
    vel[:, 0] = [1.0, 2.0, 3.0, 4.0, 100.0]
    radii = np.full(5, 0.05)
    assert flow_front(pos, vel, radii, velocity="upper")["v_f"] == pytest.approx(3.5, rel=EXACT)
    assert flow_front(pos, vel, radii, velocity="mean")["v_f"] == pytest.approx(2.5, rel=EXACT)


def test_flow_front_empty_slab_gives_nan():
    pos = np.array([[10.0, 0.5, 0.1], [5.0, 0.5, 0.1]])
    out = flow_front(pos, np.ones((2, 3)), np.full(2, 0.05))
    assert out["n_section"] == 0
    assert out["x_front"] == 10.0
    assert math.isnan(out["v_f"]) and math.isnan(out["h_f"]) and math.isnan(out["Fr"])


@pytest.mark.parametrize("kwargs, match", [
    ({"height_quantile": 1.5}, "height_quantile"),
    ({"section_thickness": 0.0}, "section_thickness"),
    ({"offset": -1.0}, "offset"),
    ({"g": 0.0}, "g"),
    ({"velocity": "median"}, "velocity must be one of mean, upper, max"),
])
def test_flow_front_rejects_bad_parameters(kwargs, match):
    pos, vel, radii = _front_scene()
    with pytest.raises(ValueError, match=match):
        flow_front(pos, vel, radii, **kwargs)


def test_flow_front_rejects_bad_radii():
    pos, vel, radii = _front_scene()
    radii[0] = 0.0
    with pytest.raises(ValueError, match="radii"):
        flow_front(pos, vel, radii)
    with pytest.raises(ValueError, match="radii"):
        flow_front(pos, vel, radii[:-1])


# ---------------------------------------------------------------------------------------------------
# energy-breaking efficiency
# ---------------------------------------------------------------------------------------------------

def test_energy_breaking_efficiency_two_step_series():
    # K_barrier: 8 J until 2 s, a ramp to 2 J at 3 s, then 2 J; K_undisturbed: 10 J throughout.
    # Over [0, 10] s: int K_b = 8*2 + (8+2)/2*1 + 2*7 = 35 J s, int K_u = 100 J s,
    # E_K = (100 - 35) / 100 = 0.65.
    e = energy_breaking_efficiency([0.0, 2.0, 3.0, 10.0], [8.0, 8.0, 2.0, 2.0],
                                   [0.0, 10.0], [10.0, 10.0], t0=0.0, window=10.0)
    assert e == pytest.approx(0.65, rel=EXACT)


def test_energy_breaking_efficiency_window_inside_longer_records():
    # K_u = 2 t, sampled only at 0 and 20 s; K_b = 5 J sampled every second.
    # Over [2, 6] s: int K_u = 6^2 - 2^2 = 32 J s, int K_b = 20 J s, E_K = 12 / 32 = 0.375.
    t_b = np.arange(0.0, 21.0)
    e = energy_breaking_efficiency(t_b, np.full(t_b.size, 5.0), [0.0, 20.0], [0.0, 40.0],
                                   t0=2.0, window=4.0)
    assert e == pytest.approx(0.375, rel=EXACT)


def test_energy_breaking_efficiency_does_not_depend_on_grid():
    # The barrier's breakpoints at 2 s and 3 s fall between the nodes of a 2- or 7-point uniform grid;
    # they must still be integrated exactly: E_K = 0.65 for both grid sizes.
    for n_grid in (2, 7):
        e = energy_breaking_efficiency([0.0, 2.0, 3.0, 10.0], [8.0, 8.0, 2.0, 2.0],
                                       [0.0, 10.0], [10.0, 10.0], t0=0.0, window=10.0, n_grid=n_grid)
        assert e == pytest.approx(0.65, rel=EXACT)


def test_energy_breaking_efficiency_is_zero_without_effect_and_one_without_barrier_energy():
    t = [0.0, 1.0, 4.0]
    k = [3.0, 9.0, 1.0]
    assert energy_breaking_efficiency(t, k, t, k, t0=0.0, window=4.0) == pytest.approx(0.0, abs=EXACT)
    assert energy_breaking_efficiency(t, [0.0] * 3, t, k, t0=0.0, window=4.0) == pytest.approx(1.0, rel=EXACT)


def test_energy_breaking_efficiency_reports_short_record():
    with pytest.raises(ValueError, match=r"t_barrier ends at 9.0 s, 1.0 s before"):
        energy_breaking_efficiency([0.0, 9.0], [1.0, 1.0], [0.0, 10.0], [1.0, 1.0], t0=0.0, window=10.0)
    with pytest.raises(ValueError, match=r"t_undisturbed starts at 0.5 s, 0.5 s after"):
        energy_breaking_efficiency([0.0, 10.0], [1.0, 1.0], [0.5, 10.0], [1.0, 1.0], t0=0.0, window=10.0)


def test_energy_breaking_efficiency_rejects_zero_undisturbed_energy():
    with pytest.raises(ValueError, match="K_undisturbed"):
        energy_breaking_efficiency([0.0, 10.0], [1.0, 1.0], [0.0, 10.0], [0.0, 0.0], t0=0.0, window=10.0)


@pytest.mark.parametrize("args, match", [
    (([0.0, 0.0, 10.0], [1.0, 1.0, 1.0], [0.0, 10.0], [1.0, 1.0]), "t_barrier"),
    (([0.0, 10.0], [1.0, -1.0], [0.0, 10.0], [1.0, 1.0]), "K_barrier"),
    (([0.0, 10.0], [1.0, 1.0], [0.0, 10.0], [1.0, np.nan]), "K_undisturbed"),
    (([0.0, 10.0], [1.0, 1.0, 1.0], [0.0, 10.0], [1.0, 1.0]), "K_barrier"),
])
def test_energy_breaking_efficiency_rejects_bad_series(args, match):
    with pytest.raises(ValueError, match=match):
        energy_breaking_efficiency(*args, t0=0.0, window=10.0)


def test_energy_breaking_efficiency_rejects_bad_window():
    with pytest.raises(ValueError, match="window"):
        energy_breaking_efficiency([0.0, 10.0], [1.0, 1.0], [0.0, 10.0], [1.0, 1.0], t0=0.0, window=0.0)


# ---------------------------------------------------------------------------------------------------
# retention efficiency and mass at rest
# ---------------------------------------------------------------------------------------------------

def test_retention_efficiency_eq9():
    # (600 - 200) / (1000 - 200) = 0.5; full stop gives 1; less than the basal deposit is negative:
    # (100 - 200) / 800 = -0.125.
    assert retention_efficiency(600.0, 200.0, 1000.0) == pytest.approx(0.5, rel=EXACT)
    assert retention_efficiency(1000.0, 200.0, 1000.0) == pytest.approx(1.0, rel=EXACT)
    assert retention_efficiency(100.0, 200.0, 1000.0) == pytest.approx(-0.125, rel=EXACT)


def test_retention_efficiency_accepts_rounding_above_m_tot():
    assert retention_efficiency(1000.0 * (1 + 1e-12), 0.0, 1000.0) == 1.0  # exact: clipped to m_tot


@pytest.mark.parametrize("args, match", [
    ((500.0, 1000.0, 1000.0), "m_tot must be > m_base"),
    ((500.0, 1200.0, 1000.0), "m_tot must be > m_base"),
    ((-1.0, 0.0, 1000.0), "m_stop"),
    ((1.0, -1.0, 1000.0), "m_base"),
    ((1.0, 0.0, -5.0), "m_tot"),
    ((1001.0, 0.0, 1000.0), "m_stop must be <= m_tot"),
    ((np.nan, 0.0, 1000.0), "m_stop"),
])
def test_retention_efficiency_rejects_bad_masses(args, match):
    with pytest.raises(ValueError, match=match):
        retention_efficiency(*args)


def test_mass_at_rest_upstream():
    # Upstream and slow: 1 + 2 kg. Upstream but fast (0.06 m/s): 4 kg, excluded. Slow but downstream
    # of the barrier (x = 6 m): 8 kg, excluded. Expected 3 kg.
    pos = np.array([[1.0, 0, 0], [2.0, 0, 0], [3.0, 0, 0], [6.0, 0, 0]])
    vel = np.array([[0.01, 0, 0], [0.0, 0.03, 0.03], [0.0, 0.0, 0.06], [0.0, 0, 0]])
    m = np.array([1.0, 2.0, 4.0, 8.0])
    assert mass_at_rest_upstream(pos, vel, m, x_barrier=5.0) == pytest.approx(3.0, rel=EXACT)
    # A looser rest speed takes in the 0.06 m/s grain: 7 kg.
    assert mass_at_rest_upstream(pos, vel, m, x_barrier=5.0, rest_speed=0.1) == pytest.approx(7.0, rel=EXACT)


def test_mass_at_rest_upstream_rejects_bad_inputs():
    pos = np.zeros((2, 3))
    with pytest.raises(ValueError, match="rest_speed"):
        mass_at_rest_upstream(pos, pos, np.ones(2), x_barrier=1.0, rest_speed=0.0)
    with pytest.raises(ValueError, match="masses"):
        mass_at_rest_upstream(pos, pos, np.array([1.0, -1.0]), x_barrier=1.0)


# ---------------------------------------------------------------------------------------------------
# clogging layers and times
# ---------------------------------------------------------------------------------------------------

# Control volume for these tests: r = 0.125 m, so 4 r = 0.5 m and 3.5 <= x < 4.0 m (exact in binary);
# slit 0.8 <= y < 1.1 m; H = 1 m in ten layers of 0.1 m.
CV = dict(x_barrier=4.0, slit_y_min=0.8, slit_y_max=1.1, H=1.0)
R_MEAN = 0.125


def _layer_state(pos, vel, spin=None, inertia=None, mass=None):
    n = len(pos)
    spin = np.zeros((n, 3)) if spin is None else np.asarray(spin, float)
    inertia = np.zeros(n) if inertia is None else np.asarray(inertia, float)
    mass = np.ones(n) if mass is None else np.asarray(mass, float)
    return clogging_layer_state(np.asarray(pos, float), np.asarray(vel, float), spin, mass, inertia,
                                R_MEAN, **CV)


def test_one_slow_particle_clogs_its_layer():
    # 1 kg at 0.004 m/s: K = 0.5 * 0.004^2 = 8e-6 J < 1e-5 J -> layer 3 (z = 0.35 m) clogged.
    clogged, counts, K = _layer_state([[3.75, 0.95, 0.35]], [[0.004, 0, 0]])
    assert clogged.tolist() == [False, False, False, True] + [False] * 6
    assert counts.tolist() == [0, 0, 0, 1] + [0] * 6
    assert K[3] == pytest.approx(8e-6, rel=EXACT)


def test_one_fast_particle_does_not_clog():
    # 0.005 m/s: K = 1.25e-5 J > 1e-5 J.
    clogged, counts, K = _layer_state([[3.75, 0.95, 0.35]], [[0.005, 0, 0]])
    assert not clogged.any()
    assert counts[3] == 1
    assert K[3] == pytest.approx(1.25e-5, rel=EXACT)


def test_spin_counts_in_layer_energy():
    # At rest but spinning: 0.5 * 0.004 kg m^2 * (0.1 rad/s)^2 = 2e-5 J > 1e-5 J.
    clogged, _, K = _layer_state([[3.75, 0.95, 0.35]], [[0, 0, 0]], spin=[[0, 0.1, 0]], inertia=[0.004])
    assert not clogged[3]
    assert K[3] == pytest.approx(2e-5, rel=EXACT)


def test_layer_energy_is_summed_over_its_particles():
    # Two grains at 6e-6 J each (0.5 * 3 kg * 0.002^2): each alone would be below the threshold, the
    # layer's 1.2e-5 J is not.
    clogged, counts, K = _layer_state([[3.6, 0.9, 0.05], [3.9, 1.0, 0.08]], [[0.002, 0, 0], [0, 0.002, 0]],
                                      mass=[3.0, 3.0])
    assert counts[0] == 2
    assert K[0] == pytest.approx(1.2e-5, rel=EXACT)
    assert not clogged[0]


def test_empty_layer_is_not_clogged_and_membership_follows_the_box():
    # All at rest (K = 0). Inside: x = 3.5 (upstream end, included) layer 0; z = 0.95 layer 9.
    # Outside: x = 4.0 (on the face), x = 3.49, y = 0.5 and y = 1.1 (beside/at the slit edge),
    # z = 1.0 (top of the volume, excluded), z = -0.01 (below the floor).
    pos = [[3.5, 0.9, 0.05], [3.7, 0.9, 0.95],
           [4.0, 0.9, 0.25], [3.49, 0.9, 0.25], [3.7, 0.5, 0.25], [3.7, 1.1, 0.25],
           [3.7, 0.9, 1.0], [3.7, 0.9, -0.01]]
    clogged, counts, K = _layer_state(pos, np.zeros((8, 3)))
    assert counts.tolist() == [1] + [0] * 8 + [1]
    assert clogged.tolist() == [True] + [False] * 8 + [True]
    assert K.tolist() == [0.0] * 10  # exact: all at rest


@pytest.mark.parametrize("kwargs, match", [
    ({"slit_y_min": 1.1, "slit_y_max": 0.8}, "slit_y_max"),
    ({"H": 0.0}, "H"),
    ({"n_layers": 0}, "n_layers"),
    ({"n_layers": 2.5}, "n_layers"),
    ({"K_threshold": -1.0}, "K_threshold"),
])
def test_clogging_layer_state_rejects_bad_parameters(kwargs, match):
    args = {**CV, **kwargs}
    with pytest.raises(ValueError, match=match):
        clogging_layer_state(np.zeros((1, 3)), np.zeros((1, 3)), np.zeros((1, 3)), np.ones(1),
                             np.zeros(1), R_MEAN, **args)


def test_clogging_layer_state_rejects_bad_radius():
    with pytest.raises(ValueError, match="radii_mean"):
        clogging_layer_state(np.zeros((1, 3)), np.zeros((1, 3)), np.zeros((1, 3)), np.ones(1),
                             np.zeros(1), 0.0, **CV)


def test_clogging_times_takes_the_last_uninterrupted_period():
    times = np.arange(0.0, 11.0)  # 0, 1, ..., 10 s
    t0 = 2.0
    h = np.zeros((11, 5), dtype=bool)
    h[1:, 0] = True     # clogged from 1 s (before t0) to the end          -> 0 (clipped)
    h[3:5, 1] = True    # locks at 3 s, unlocks at 5 s, relocks at 6 s   -> 6 - 2 = 4 s
    h[6:, 1] = True
    h[4:9, 2] = True    # clogged 4-8 s, open at the end                   -> NaN
    #                     layer 3 never clogged                             -> NaN
    h[:, 4] = True      # clogged throughout, from 0 s                     -> 0 (clipped)
    t_stop = clogging_times(times, h, t0)
    assert t_stop[0] == 0.0 and t_stop[4] == 0.0  # exact: clipped
    assert t_stop[1] == pytest.approx(4.0, rel=EXACT)
    assert math.isnan(t_stop[2]) and math.isnan(t_stop[3])


def test_clogging_times_with_several_relocks():
    # Clogged at 0.5, 1.0; open 1.5; clogged 2.0; open 2.5; clogged 3.0 ... 4.0; t0 = 0.25 -> 2.75 s.
    times = np.arange(0.5, 4.01, 0.5)
    h = np.array([[True], [True], [False], [True], [False], [True], [True], [True]])
    assert clogging_times(times, h, 0.25)[0] == pytest.approx(2.75, rel=EXACT)


@pytest.mark.parametrize("times, history, match", [
    (np.arange(3.0), np.zeros((3, 2), dtype=int), "clogged_history"),
    (np.arange(3.0), np.zeros((4, 2), dtype=bool), "clogged_history"),
    (np.array([0.0, 2.0, 1.0]), np.zeros((3, 2), dtype=bool), "times"),
    (np.array([0.0, np.nan, 1.0]), np.zeros((3, 2), dtype=bool), "times"),
])
def test_clogging_times_rejects_bad_inputs(times, history, match):
    with pytest.raises(ValueError, match=match):
        clogging_times(times, history, 0.0)


# ---------------------------------------------------------------------------------------------------
# clogging mechanism
# ---------------------------------------------------------------------------------------------------

H_DAM = 1.35
T_UNIT = math.sqrt(H_DAM / 9.81)  # the article's time unit sqrt(H/g) [s]
NAN = math.nan


def _t(scaled):
    return np.array(scaled, dtype=float) * T_UNIT


def test_rapid_full_height_clogs_within_a_few_time_units():
    # Fig. 15 R: "clogging occurs rapidly, and concerns the full outlet height"; retention near 1.
    t_stop = _t([1, 1, 2, 2, 3, 3, 4, 5, 6, 8])
    assert classify_mechanism(t_stop, 0.95, H=H_DAM) == "R"


def test_rapid_allows_an_empty_top_layer():
    t_stop = _t([1, 1, 2, 2, 3, 3, 4, 5, 6, NAN])
    assert classify_mechanism(t_stop, 0.9, H=H_DAM) == "R"


def test_progressive_significant_height_upper_layers_late():
    # Fig. 15 P: a significant height (8 of 10 layers) clogs, upper layers much later, intermediate E_m.
    t_stop = _t([20, 25, 40, 60, 120, 200, 300, 400, NAN, NAN])
    assert classify_mechanism(t_stop, 0.5, H=H_DAM) == "P"


def test_progressive_full_height_but_late():
    # Full height, but the last layer only after 400 units (148 s > the article's "rapid" 50 s).
    t_stop = _t([10, 20, 30, 50, 80, 120, 200, 300, 350, 400])
    assert classify_mechanism(t_stop, 0.7, H=H_DAM) == "P"


def test_bidimensional_late_arch_with_low_retention():
    # Fig. 15 B: late clogging, very low E_m, a low arch at the slit.
    t_stop = _t([300, 400, 500, NAN, NAN, NAN, NAN, NAN, NAN, NAN])
    assert classify_mechanism(t_stop, 0.05, H=H_DAM) == "B"


def test_bidimensional_even_when_tall_if_retention_is_very_low():
    t_stop = _t([200, 250, 300, 350, 400, 450, 500, NAN, NAN, NAN])
    assert classify_mechanism(t_stop, 0.1, H=H_DAM) == "B"


def test_bidimensional_few_layers_on_a_gentle_slope():
    # Gentle slopes: "clogging occurs rapidly ... but concerns a small number of layers", filed as B.
    t_stop = _t([2, 3, NAN, NAN, NAN, NAN, NAN, NAN, NAN, NAN])
    assert classify_mechanism(t_stop, 0.4, H=H_DAM) == "B"


def test_ineffective_no_layer_clogged():
    # Fig. 15 I: "clogging does not occur at all".
    assert classify_mechanism(np.full(10, NAN), 0.02, H=H_DAM) == "I"


def test_mechanism_thresholds_are_keywords():
    t_stop = _t([1, 1, 2, 2, 3, 3, 4, 5, 6, 8])
    # With "rapid" cut at 5 units the last layer (8 units) is late: full height with E_m 0.95 -> P.
    assert classify_mechanism(t_stop, 0.95, H=H_DAM, rapid_time=5.0) == "P"
    # Requiring 60 % of the layers before calling the slit clogged makes a 3-layer arch ineffective.
    arch = _t([300, 400, 500] + [NAN] * 7)
    assert classify_mechanism(arch, 0.05, H=H_DAM, min_clogged_fraction=0.6) == "I"


def test_mechanism_features_by_hand():
    t_stop = _t([20, 25, 40, 60, 120, 200, 300, 400, NAN, NAN])
    f = mechanism_features(t_stop, 0.5, H=H_DAM)
    assert f["n_layers"] == 10 and f["n_clogged"] == 8
    assert f["clogged_fraction"] == pytest.approx(0.8, rel=EXACT)
    assert f["tau_first"] == pytest.approx(20.0, rel=EXACT)
    assert f["tau_last"] == pytest.approx(400.0, rel=EXACT)
    assert f["E_m"] == 0.5
    none = mechanism_features(np.full(4, NAN), 0.0, H=H_DAM)
    assert none["n_clogged"] == 0 and none["clogged_fraction"] == 0.0
    assert math.isnan(none["tau_first"]) and math.isnan(none["tau_last"])


@pytest.mark.parametrize("t_stop, E_m, kwargs, match", [
    ([1.0, -1.0], 0.5, {}, "t_stop"),
    ([1.0, np.inf], 0.5, {}, "t_stop"),
    ([[1.0, 2.0]], 0.5, {}, "t_stop"),
    ([1.0, 2.0], 1.5, {}, "E_m"),
    ([1.0, 2.0], np.nan, {}, "E_m"),
    ([1.0, 2.0], 0.5, {"H": 0.0}, "H"),
    ([1.0, 2.0], 0.5, {"H": 1.35, "full_height_fraction": 1.2}, "full_height_fraction"),
    ([1.0, 2.0], 0.5, {"H": 1.35, "rapid_time": 0.0}, "rapid_time"),
])
def test_classify_mechanism_rejects_bad_inputs(t_stop, E_m, kwargs, match):
    kwargs = {"H": H_DAM, **kwargs}
    with pytest.raises(ValueError, match=match):
        classify_mechanism(np.array(t_stop), E_m, **kwargs)


# ---------------------------------------------------------------------------------------------------
# clogging mechanism: the rule just either side of each threshold, and its order
# ---------------------------------------------------------------------------------------------------
#
# The rule as classify_mechanism's docstring states it, with its default thresholds (f = clogged layers /
# layers at the end, tau_last = the latest t_stop / sqrt(H/g) among the clogged layers):
#
#   1. f < 0.1                          -> I
#   2. f >= 0.9 and tau_last <= 135     -> R
#   3. E_m < 0.2                        -> B
#   4. f >= 0.5                         -> P
#   5. otherwise                        -> B
#
# Each expected letter below is read off this list by hand, first rule that holds. Two devices put a
# history exactly where it should be:
# - H = g makes the time unit sqrt(H/g) exactly 1 s, so a t_stop of 135.0 s is tau = 135 to the last bit
#   and np.nextafter steps one representable number past it;
# - a history of 10^7 layers lets f take the values threshold * (1 +- 1e-6) exactly (k / 10^7, e.g.
#   0.9 * (1 - 1e-6) = 8,999,991 / 10^7); ten layers (the article's) reach the thresholds themselves
#   (1/10, 5/10 and 9/10 are the same doubles as 0.1, 0.5 and 0.9) and the fractions next to them.

UNIT_H = 9.81             # H = g [m]: sqrt(H/g) = 1 s exactly
FINE = 10_000_000         # layers of a fine history: f steps by 1e-7
REL = 1e-6                # how far either side of a threshold


def _history(n_layers, n_clogged, tau_last, tau_first=1.0):
    """t_stop [s, = tau at H = g] of n_layers layers: the lowest n_clogged clogged, the lowest at tau_first and
    every other at tau_last; the rest NaN (not clogged at the end)."""
    t = np.full(n_layers, NAN)
    t[:n_clogged] = tau_last
    if n_clogged > 1:
        t[0] = tau_first
    return t


def _fine(fraction_times_1e7, tau_last):
    return _history(FINE, fraction_times_1e7, tau_last)


def _rule(t_stop, E_m, **kwargs):
    return classify_mechanism(t_stop, E_m, H=UNIT_H, **kwargs)


@pytest.mark.parametrize("n_clogged, expected", [
    # f = 0.1 (1 - 1e-6) < 0.1: rule 1                                      -> I
    (999_999, "I"),
    # f = 0.1 exactly: not < 0.1; f < 0.9; E_m 0.5 >= 0.2; f < 0.5: rule 5  -> B
    (1_000_000, "B"),
    # f = 0.1 (1 + 1e-6): as at 0.1                                         -> B
    (1_000_001, "B"),
])
def test_min_clogged_fraction_border(n_clogged, expected):
    assert _rule(_fine(n_clogged, 10.0), 0.5) == expected


def test_min_clogged_fraction_border_with_ten_layers():
    # 0 of 10 clogged: f = 0 < 0.1 -> I; 1 of 10: f = 0.1, not below it, then as above -> B.
    assert _rule(_history(10, 0, 10.0), 0.5) == "I"
    assert _rule(_history(10, 1, 10.0), 0.5) == "B"


@pytest.mark.parametrize("n_clogged, expected", [
    # f = 0.9 (1 - 1e-6) < 0.9: not rule 2; E_m 0.95 >= 0.2; f >= 0.5: rule 4 -> P
    (8_999_991, "P"),
    # f = 0.9 exactly, tau_last = 10 <= 135: rule 2                           -> R
    (9_000_000, "R"),
    # f = 0.9 (1 + 1e-6): rule 2                                              -> R
    (9_000_009, "R"),
])
def test_full_height_fraction_border(n_clogged, expected):
    assert _rule(_fine(n_clogged, 10.0), 0.95) == expected


def test_full_height_fraction_border_with_ten_layers():
    # 9 of 10 (f = 0.9, the top layer left empty, as the docstring allows) -> R; 8 of 10 -> rule 4, P.
    assert _rule(_history(10, 9, 10.0), 0.95) == "R"
    assert _rule(_history(10, 8, 10.0), 0.95) == "P"


@pytest.mark.parametrize("tau_last, expected", [
    # f = 1 and tau_last = 135 (1 - 1e-6) <= 135: rule 2                   -> R
    (135.0 * (1 - REL), "R"),
    # tau_last = 135 exactly: "<=" holds                                   -> R
    (135.0, "R"),
    # one representable number above 135: not rule 2; E_m 0.95; f >= 0.5  -> P
    (np.nextafter(135.0, np.inf), "P"),
    # 135 (1 + 1e-6): as above                                             -> P
    (135.0 * (1 + REL), "P"),
])
def test_rapid_time_border(tau_last, expected):
    assert _rule(_history(10, 10, tau_last), 0.95) == expected


@pytest.mark.parametrize("scaled, expected", [(135.0 * (1 - REL), "R"), (135.0 * (1 + REL), "P")])
def test_rapid_time_border_in_the_articles_units(scaled, expected):
    # H = 1.35 m, g = 9.81 m/s²: t_stop = tau sqrt(H/g) in seconds; 1e-6 is far beyond one rounding.
    assert classify_mechanism(_t([1.0] + [scaled] * 9), 0.95, H=H_DAM) == expected


def test_rapid_time_is_the_articles_fifty_seconds():
    # "rapid ... usually within the first 50 s": 50 s / sqrt(1.35 / 9.81) s = 50 / 0.370965 = 134.78 <= 135
    # -> R; 51 s is 137.48 > 135 -> P (full height, E_m 0.95, rule 4).
    assert classify_mechanism(np.array([1.0] * 9 + [50.0]), 0.95, H=H_DAM) == "R"
    assert classify_mechanism(np.array([1.0] * 9 + [51.0]), 0.95, H=H_DAM) == "P"


def test_rapid_time_is_judged_on_the_latest_layer():
    # tau_first = 1 is rapid, tau_last = 135 (1 + 1e-6) is not: rule 2 reads tau_last -> P.
    t_stop = _history(10, 10, 135.0 * (1 + REL), tau_first=1.0)
    assert mechanism_features(t_stop, 0.95, H=UNIT_H)["tau_first"] == 1.0
    assert _rule(t_stop, 0.95) == "P"
    # the layer left unclogged (NaN) does not count as late: 9 of 10 at 1 s and 135 s -> R.
    assert _rule(_history(10, 9, 135.0), 0.95) == "R"


@pytest.mark.parametrize("E_m, expected", [
    # f = 1 but tau_last = 400 > 135: not rule 2; E_m = 0.2 (1 - 1e-6) < 0.2: rule 3 -> B
    (0.2 * (1 - REL), "B"),
    # the largest double below 0.2: rule 3                                           -> B
    (np.nextafter(0.2, 0.0), "B"),
    # E_m = 0.2 exactly: not "<"; f >= 0.5: rule 4                                    -> P
    (0.2, "P"),
    # 0.2 (1 + 1e-6): rule 4                                                          -> P
    (0.2 * (1 + REL), "P"),
])
def test_low_retention_border(E_m, expected):
    assert _rule(_history(10, 10, 400.0), E_m) == expected


@pytest.mark.parametrize("n_clogged, expected", [
    # f = 0.5 (1 - 1e-6), tau_last 400, E_m 0.5: rules 1-4 fail: rule 5 -> B
    (4_999_995, "B"),
    # f = 0.5 exactly: rule 4                                            -> P
    (5_000_000, "P"),
    # f = 0.5 (1 + 1e-6): rule 4                                         -> P
    (5_000_005, "P"),
])
def test_significant_fraction_border(n_clogged, expected):
    assert _rule(_fine(n_clogged, 400.0), 0.5) == expected


def test_significant_fraction_border_with_ten_layers():
    assert _rule(_history(10, 5, 400.0), 0.5) == "P"   # f = 0.5: rule 4
    assert _rule(_history(10, 4, 400.0), 0.5) == "B"   # f = 0.4: rule 5


def test_both_lower_borders_at_once():
    # f = 0.5 and E_m = 0.2, both exactly at their thresholds: rule 3 fails ("<"), rule 4 holds -> P;
    # E_m one double below 0.2 -> rule 3, B; f = 0.4 with E_m = 0.2 -> rule 5, B.
    assert _rule(_history(10, 5, 400.0), 0.2) == "P"
    assert _rule(_history(10, 5, 400.0), np.nextafter(0.2, 0.0)) == "B"
    assert _rule(_history(10, 4, 400.0), 0.2) == "B"


@pytest.mark.parametrize("keyword, threshold, history, E_m, below, at_or_above", [
    # each threshold given as a keyword and moved one double either side of the history's own value
    ("min_clogged_fraction", 0.1, _history(10, 1, 10.0), 0.5, "B", "I"),     # f = 0.1: f < thr -> I
    ("full_height_fraction", 0.9, _history(10, 9, 10.0), 0.95, "R", "P"),    # f = 0.9: f >= thr -> R
    ("significant_fraction", 0.5, _history(10, 5, 400.0), 0.5, "P", "B"),    # f = 0.5: f >= thr -> P
    ("rapid_time", 135.0, _history(10, 10, 135.0), 0.95, "P", "R"),          # tau = 135: tau <= thr -> R
    ("low_retention", 0.2, _history(10, 10, 400.0), 0.2, "P", "B"),          # E_m = 0.2: E_m < thr -> B
])
def test_threshold_keywords_one_double_either_side(keyword, threshold, history, E_m, below, at_or_above):
    # thr one double below the history's value vs one double above it; the letter follows the comparison:
    # min_clogged_fraction: f = 0.1 < thr only when thr is above -> I above, B below (rule 5);
    # full_height_fraction: f >= thr only when thr is below -> R below, P above (rule 4);
    # significant_fraction: f >= thr only when thr is below -> P below, B above (rule 5);
    # rapid_time: tau <= thr only when thr is above -> R above, P below (rule 4);
    # low_retention: E_m < thr only when thr is above -> B above, P below (rule 4).
    low = np.nextafter(threshold, -np.inf)
    high = np.nextafter(threshold, np.inf)
    assert _rule(history, E_m, **{keyword: low}) == below
    assert _rule(history, E_m, **{keyword: high}) == at_or_above


# rule-order cases: a history that satisfies two rules; the first in the docstring's list wins

def test_order_ineffective_before_bidimensional():
    # f = 0.1 (1 - 1e-6) < 0.1 (rule 1) and E_m = 0.05 < 0.2 (rule 3) -> I
    assert _rule(_fine(999_999, 10.0), 0.05) == "I"


def test_order_ineffective_before_rapid():
    # min_clogged_fraction 1.0: f = 0.9 < 1 (rule 1) and f >= 0.9 with tau 10 <= 135 (rule 2) -> I
    assert _rule(_history(10, 9, 10.0), 0.95, min_clogged_fraction=1.0) == "I"


def test_order_ineffective_before_progressive():
    # min_clogged_fraction 0.6: f = 0.5 < 0.6 (rule 1), f >= 0.5 and E_m 0.5 (rule 4) -> I
    assert _rule(_history(10, 5, 400.0), 0.5, min_clogged_fraction=0.6) == "I"


def test_order_rapid_before_bidimensional():
    # f = 1, tau 10 (rule 2) and E_m 0.05 < 0.2 (rule 3) -> R
    assert _rule(_history(10, 10, 10.0), 0.05) == "R"


def test_order_rapid_before_progressive():
    # f = 1, tau 10 (rule 2) and f >= 0.5, E_m 0.95 (rule 4) -> R
    assert _rule(_history(10, 10, 10.0), 0.95) == "R"


def test_order_bidimensional_before_progressive():
    # f = 1 but tau 400 > 135 (not rule 2); E_m 0.1 < 0.2 (rule 3) and f >= 0.5 (rule 4) -> B
    assert _rule(_history(10, 10, 400.0), 0.1) == "B"


def test_order_progressive_before_the_fallback():
    # f = 0.6, tau 400, E_m 0.5: rule 4 and rule 5 (which holds for everything) -> P
    assert _rule(_history(10, 6, 400.0), 0.5) == "P"


def test_no_layer_clogged_is_ineffective_even_at_a_zero_fraction_threshold():
    # min_clogged_fraction = 0: rule 1 as listed (f < 0) fails for f = 0, and rules 2-5 would then give B
    # (E_m 0.05 < 0.2). The docstring's reading of I, "clogging does not occur at all", and of B, "a stable
    # structure forms", say I: a run with no clogged layer has no structure. The code adds the condition
    # n_clogged == 0 to rule 1, which the list does not state.
    assert _rule(np.full(10, NAN), 0.05, min_clogged_fraction=0.0) == "I"
    assert _rule(np.full(10, NAN), 0.95, min_clogged_fraction=0.0, full_height_fraction=0.0) == "I"


def test_relocking_history_is_judged_on_its_final_clogged_period():
    # t0 = 0 and samples every 1 s at H = g, so t_stop is exact: the lower nine layers clog at 5 s for good;
    # the top layer locks at 20 s, unlocks at 60 s and locks again at 135 s (or 136 s) to the end.
    # clogging_times takes the final period: t_stop = 135 s -> tau_last = 135 <= 135 -> R; 136 -> P.
    times = np.arange(0.0, 201.0)
    for relock, expected in ((135, "R"), (136, "P")):
        h = np.zeros((times.size, 10), dtype=bool)
        h[5:, :9] = True
        h[20:60, 9] = True
        h[relock:, 9] = True
        t_stop = clogging_times(times, h, 0.0)
        assert t_stop[9] == float(relock)
        assert _rule(t_stop, 0.95) == expected
    # unlocked at the end instead: the top layer is not clogged (NaN), f = 0.9, tau_last = 5 -> R
    h = np.zeros((times.size, 10), dtype=bool)
    h[5:, :9] = True
    h[20:60, 9] = True
    assert _rule(clogging_times(times, h, 0.0), 0.95) == "R"


def test_mechanism_features_at_the_borders():
    # f is k / n exactly, and tau is t_stop itself at H = g
    f = mechanism_features(_history(10, 9, 135.0), 0.2, H=UNIT_H)
    assert f["clogged_fraction"] == 0.9 and f["n_clogged"] == 9 and f["n_layers"] == 10
    assert f["tau_first"] == 1.0 and f["tau_last"] == 135.0 and f["E_m"] == 0.2
    fine = mechanism_features(_fine(8_999_991, 10.0), 0.5, H=UNIT_H)
    assert fine["clogged_fraction"] == 8_999_991 / FINE
    assert fine["clogged_fraction"] == pytest.approx(0.9 * (1 - REL), rel=EXACT)


@pytest.mark.parametrize("kwargs, E_m, t_stop, accepted", [
    # fractions are accepted on [0, 1], both ends included
    ({"min_clogged_fraction": 0.0}, 0.5, [1.0, 2.0], True),
    ({"full_height_fraction": 1.0}, 0.5, [1.0, 2.0], True),
    ({"significant_fraction": np.nextafter(0.0, -1.0)}, 0.5, [1.0, 2.0], False),
    ({"significant_fraction": np.nextafter(1.0, 2.0)}, 0.5, [1.0, 2.0], False),
    # rapid_time > 0: the smallest positive double is accepted, 0 is not
    ({"rapid_time": np.nextafter(0.0, 1.0)}, 0.5, [1.0, 2.0], True),
    ({"rapid_time": 0.0}, 0.5, [1.0, 2.0], False),
    # E_m <= 1 + 1e-9 (rounding above 1 allowed), one double beyond refused
    ({}, 1.0 + 1e-9, [1.0, 2.0], True),
    ({}, np.nextafter(1.0 + 1e-9, 2.0), [1.0, 2.0], False),
    # t_stop >= 0 where finite: 0 accepted (clipped at t0), the negative neighbour of 0 refused
    ({}, 0.5, [0.0, 2.0], True),
    ({}, 0.5, [np.nextafter(0.0, -1.0), 2.0], False),
])
def test_classify_mechanism_input_borders(kwargs, E_m, t_stop, accepted):
    call = lambda: classify_mechanism(np.array(t_stop), E_m, H=H_DAM, **kwargs)  # noqa: E731
    if accepted:
        assert call() in ("R", "P", "B", "I")
    else:
        with pytest.raises(ValueError):
            call()

# ---------------------------------------------------------------------------------------------------
# angle of repose
# ---------------------------------------------------------------------------------------------------

def _heap_flank(phi_deg, noise=0.0, seed=0):
    """Flank along d in [0, 0.8] m with its surface grains (r = 0.01 m) on z = 0.5 - tan(phi) d.

    Interior grains sit at least 0.05 m below the surface line at their own d. A segment is 0.08 m
    long, over which the line drops at most 0.08 tan(phi) < 0.05 m for phi < 32 deg, so the highest
    grain of every segment is a surface grain.
    """
    rng = np.random.default_rng(seed)
    slope = math.tan(math.radians(phi_deg))
    d_surf = np.linspace(0.0, 0.8, 41)
    z_surf = 0.5 - slope * d_surf + rng.uniform(-noise, noise, d_surf.size)
    d_in = rng.uniform(0.0, 0.8, 400)
    z_in = 0.5 - slope * d_in - 0.05 - rng.uniform(0.0, 0.3, d_in.size)
    d = np.concatenate([d_surf, d_in])
    z = np.concatenate([z_surf, z_in])
    return d, z, np.full(d.size, 0.01)


def test_angle_of_repose_on_an_exact_line():
    d, z, r = _heap_flank(30.0)
    out = angle_of_repose(d, z, r)
    assert out["phi_deg"] == pytest.approx(30.0, abs=1e-9)  # points on the line: exact up to rounding
    assert out["slope"] == pytest.approx(-math.tan(math.radians(30.0)), rel=1e-9)
    assert out["intercept"] == pytest.approx(0.5, rel=1e-9)
    assert out["points"].shape == (10, 2)


def test_angle_of_repose_is_the_same_on_the_rising_flank():
    d, z, r = _heap_flank(25.0)
    out = angle_of_repose(-d, z, r)  # mirror image: slope +tan(25 deg)
    assert out["phi_deg"] == pytest.approx(25.0, abs=1e-9)
    assert out["slope"] > 0


def test_angle_of_repose_with_surface_noise_within_least_squares_bound():
    delta = 0.002  # surface heights scattered by +-0.2 r
    d, z, r = _heap_flank(25.0, noise=delta, seed=3)
    out = angle_of_repose(d, z, r)
    x = out["points"][:, 0]
    dev = x - x.mean()
    # Least squares: slope = sum(dev * z) / sum(dev^2), so height errors bounded by delta change it by
    # at most delta * sum|dev| / sum(dev^2).
    bound = delta * np.abs(dev).sum() / (dev ** 2).sum()
    assert abs(out["slope"] + math.tan(math.radians(25.0))) <= bound
    assert np.all(np.abs(out["points"][:, 1] - (0.5 - math.tan(math.radians(25.0)) * x)) <= delta)


def test_angle_of_repose_picks_the_highest_top_not_the_highest_centre():
    # Two segments, [0, 0.5) and [0.5, 1]. In the first, grain B (centre 0.495 m, r = 0.03 m, top
    # 0.525 m) stands higher than grain A (centre 0.50 m, r = 0.01 m, top 0.51 m): points (0.1, 0.495)
    # and (1.0, 0.0), slope -0.495 / 0.9 = -0.55.
    out = angle_of_repose([0.0, 0.1, 1.0], [0.50, 0.495, 0.0], [0.01, 0.03, 0.01], n_segments=2)
    assert out["slope"] == pytest.approx(-0.55, rel=EXACT)
    assert out["phi_deg"] == pytest.approx(math.degrees(math.atan(0.55)), rel=EXACT)


def test_angle_of_repose_skips_empty_segments():
    # Grains only at the two ends of [0, 1]: 8 of 10 segments are empty, 2 points remain:
    # slope (0.2 - 0.7) / 1 = -0.5.
    out = angle_of_repose([0.0, 0.05, 0.95, 1.0], [0.7, 0.6, 0.1, 0.2], np.full(4, 0.01))
    assert out["points"].shape == (2, 2)
    assert out["slope"] == pytest.approx(-0.5, rel=EXACT)


@pytest.mark.parametrize("args, kwargs, match", [
    (([0.0, 1.0], [0.0, 1.0], [0.01, 0.01]), {"n_segments": 1}, "n_segments"),
    (([0.5, 0.5], [0.0, 1.0], [0.01, 0.01]), {}, "horizontal"),
    (([0.0, 1.0], [0.0, 1.0], [0.01, -0.01]), {}, "radii"),
    (([0.0, 1.0], [0.0, np.nan], [0.01, 0.01]), {}, "height"),
    (([0.0, 1.0], [0.0, 1.0, 2.0], [0.01, 0.01]), {}, "height"),
])
def test_angle_of_repose_rejects_bad_inputs(args, kwargs, match):
    with pytest.raises(ValueError, match=match):
        angle_of_repose(*args, **kwargs)


# ---------------------------------------------------------------------------------------------------
# triaxial invariants and friction angles
# ---------------------------------------------------------------------------------------------------

def _mohr_coulomb_stresses(psi_deg, sigma_3=100e3):
    """Axial stress at failure for cell pressure sigma_3: sigma_1 / sigma_3 = (1 + sin psi)/(1 - sin psi)."""
    s = math.sin(math.radians(psi_deg))
    return sigma_3 * (1 + s) / (1 - s), sigma_3


def test_stress_invariants_eq2():
    # sigma = (100, 100, 300) kPa: p = 500/3 kPa, q = 200 kPa.
    p, q = stress_invariants(100e3, 100e3, 300e3)
    assert p == pytest.approx(500e3 / 3, rel=EXACT)
    assert q == pytest.approx(200e3, rel=EXACT)


def test_stress_invariants_broadcast_arrays():
    p, q = stress_invariants(np.array([1.0, 2.0]), 2.0, np.array([4.0, 8.0]))
    np.testing.assert_allclose(p, [7 / 3, 4.0], rtol=EXACT)
    np.testing.assert_allclose(q, [3.0, 6.0], rtol=EXACT)


@pytest.mark.parametrize("psi", [20.0, 30.0, 40.0])
def test_friction_angle_recovers_mohr_coulomb_angle(psi):
    sigma_1, sigma_3 = _mohr_coulomb_stresses(psi)
    p, q = stress_invariants(sigma_3, sigma_3, sigma_1)
    assert friction_angle_from_stress_ratio(q / p) == pytest.approx(psi, rel=1e-12)


def test_friction_angle_known_values():
    # eta = 1.2: sin psi = 3.6 / 7.2 = 0.5 -> 30 deg; eta = 0 -> 0; eta = 3 -> sin psi = 1 -> 90 deg.
    np.testing.assert_allclose(friction_angle_from_stress_ratio([1.2, 0.0, 3.0]), [30.0, 0.0, 90.0],
                               rtol=EXACT, atol=EXACT)


@pytest.mark.parametrize("bad", [-0.1, 3.1, np.nan])
def test_friction_angle_rejects_out_of_range(bad):
    with pytest.raises(ValueError, match="q_over_p"):
        friction_angle_from_stress_ratio(bad)


def test_stress_invariants_rejects_nan():
    with pytest.raises(ValueError, match="sigma_y"):
        stress_invariants(1.0, np.nan, 1.0)


def test_peak_and_residual_friction():
    # Peak eta 1.2 (30 deg) at 0.2 strain; tail strain >= 0.8 holds 0.7, 0.9, 0.7, 0.9: mean 0.8,
    # sin psi_res = 2.4 / 6.8.
    strain = [0.0, 0.1, 0.2, 0.3, 0.5, 0.85, 0.9, 0.95, 1.0]
    eta = [0.0, 0.8, 1.2, 1.0, 0.9, 0.7, 0.9, 0.7, 0.9]
    out = peak_and_residual_friction(strain, eta)
    assert out["eta_peak"] == pytest.approx(1.2, rel=EXACT)
    assert out["psi_peak"] == pytest.approx(30.0, rel=EXACT)
    assert out["eta_res"] == pytest.approx(0.8, rel=EXACT)
    assert out["psi_res"] == pytest.approx(math.degrees(math.asin(2.4 / 6.8)), rel=EXACT)


def test_residual_window_follows_residual_from():
    # With residual_from = 0.4 the tail is strain >= 0.4: 0.9, 0.7, 0.9, 0.7, 0.9, mean 4.1/5 = 0.82.
    strain = [0.0, 0.1, 0.2, 0.3, 0.5, 0.85, 0.9, 0.95, 1.0]
    eta = [0.0, 0.8, 1.2, 1.0, 0.9, 0.7, 0.9, 0.7, 0.9]
    out = peak_and_residual_friction(strain, eta, residual_from=0.4)
    assert out["eta_res"] == pytest.approx(0.82, rel=EXACT)


@pytest.mark.parametrize("strain, eta, kwargs, match", [
    ([0.0, 1.0], [0.5, 0.6], {"residual_from": 1.0}, "residual_from"),
    ([0.0, 1.0], [0.5, 0.6], {"residual_from": 0.0}, "residual_from"),
    ([0.0, 1.0], [0.5, 0.6, 0.7], {}, "q_over_p"),
    ([0.0, 0.0], [0.5, 0.6], {}, "axial_strain"),
    ([0.0, 1.0], [0.5, 3.5], {}, "q_over_p"),
])
def test_peak_and_residual_friction_rejects_bad_inputs(strain, eta, kwargs, match):
    with pytest.raises(ValueError, match=match):
        peak_and_residual_friction(strain, eta, **kwargs)
