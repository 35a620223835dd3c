"""The slit-dam barrier built of fixed spheres (``SlitDamParameters(barrier="spheres")``).

Expected values come from the geometry of the packing (spheres of diameter d inside each wing's volume, the
innermost column's surfaces on the slit edges), from the masses of the released grains (ρ 4/3 π r³ summed over
the lattice's radii) and from the rule that a closed barrier whose pores are narrower than the smallest grain
lets nothing through.
"""
import dataclasses
import json
import math

import numpy as np
import pytest

from dem.scenes import slit_dam
from dem.scenes.runner import Interrupted
from dem.scenes.slit_dam import SlitDamParameters, SlitDamScene, build, lattice, run_slit_dam
from tests.dem.conftest import interrupt_after

ROUNDING = 1e-12  # [m]


def spheres_of(sim, geometry):
    mask = slit_dam.barrier_sphere_mask(sim, geometry)
    return sim.positions[mask], sim.radii[mask]


@pytest.mark.parametrize("s_over_r", [0.0, 4.0, 5.0, 6.0, 10.0, 37.0, 38.0])
def test_sphere_barrier_geometry(s_over_r):
    p = SlitDamParameters(fidelity="tiny", s_over_r=s_over_r, barrier="spheres")
    sim, geo = build(p)
    x, a = spheres_of(sim, geo)
    d = p.barrier_sphere_diameter
    assert d == 2 * p.r  # the default: the grains' mean diameter
    np.testing.assert_array_equal(a, d / 2)
    assert geo["barrier_sphere_count"] == len(x) == int(sim.fixed.sum())
    assert geo["barrier_walls"] == [] and geo["barrier_packing"] == "simple cubic"
    lo, hi = geo["slit_y_min"], geo["slit_y_max"]
    # inside the wings' volume: x_barrier .. + thickness, 0 .. W across, 0 .. H high (whole spheres)
    xb = geo["x_barrier"]
    assert np.all(x[:, 0] - a >= xb - ROUNDING) and np.all(x[:, 0] + a <= xb + p.barrier_thickness + ROUNDING)
    assert np.all(x[:, 1] - a >= -ROUNDING) and np.all(x[:, 1] + a <= p.W + ROUNDING)
    assert np.all(x[:, 2] - a >= -ROUNDING) and np.all(x[:, 2] + a <= p.H + ROUNDING)
    # no sphere reaches into the slit
    assert not np.any((x[:, 1] + a > lo + ROUNDING) & (x[:, 1] - a < hi - ROUNDING)) or s_over_r == 0.0
    # no two spheres overlap beyond rounding
    gaps = np.linalg.norm(x[:, None, :] - x[None, :, :], axis=2) - d
    np.fill_diagonal(gaps, np.inf)
    assert len(x) < 2 or gaps.min() >= -ROUNDING
    # the slit between the innermost sphere surfaces is S; the wings (W − S)/2 = 0.8 .. 0.025 m wide hold
    # floor((W − S)/2 / d) columns each (none when narrower than one sphere: then the side walls bound it)
    wing = (p.W - p.slit_width) / 2
    columns = int(math.floor(wing / d + 1e-9)) if s_over_r > 0 else int(math.floor(p.W / d + 1e-9))
    layers = int(math.floor(p.H / d + 1e-9)) * int(math.floor(p.barrier_thickness / d + 1e-9))
    if s_over_r == 0.0:
        assert geo["effective_slit_width"] == 0.0 and len(x) == columns * layers
    elif columns == 0:
        assert len(x) == 0 and geo["effective_slit_width"] == p.W
    else:
        assert len(x) == 2 * columns * layers
        left, right = x[:, 1] < p.W / 2, x[:, 1] > p.W / 2
        assert x[left, 1].max() + d / 2 == pytest.approx(lo, abs=ROUNDING)
        assert x[right, 1].min() - d / 2 == pytest.approx(hi, abs=ROUNDING)
        assert geo["effective_slit_width"] == pytest.approx(p.slit_width, abs=ROUNDING)
    # no grain fits through a pore of the face: the passing radius stays below the smallest grain's
    assert geo["barrier_passing_radius"] < p.r * (1 - p.radius_dispersion)


def test_barrier_settings_are_validated_and_normalized():
    with pytest.raises(ValueError, match=r"barrier must be one of \['boxes', 'spheres'\]"):
        SlitDamParameters(fidelity="tiny", barrier="mesh")
    with pytest.raises(ValueError, match=r"barrier_sphere_diameter must lie in \[0.05, 0.15"):
        SlitDamParameters(fidelity="tiny", barrier="spheres", barrier_sphere_diameter=0.3)
    with pytest.raises(ValueError, match="barrier_sphere_diameter must lie in"):
        SlitDamParameters(fidelity="tiny", barrier="spheres", barrier_sphere_diameter=0.01)
    # boxes do not use the diameter: one identity with or without it
    assert SlitDamParameters(fidelity="tiny", barrier_sphere_diameter=0.12) == SlitDamParameters(fidelity="tiny")
    # the undisturbed run: the same settings whatever barrier it serves
    ref = [dataclasses.replace(SlitDamParameters(fidelity="tiny", barrier=b, s_over_r=s), no_barrier=True)
           for b in ("boxes", "spheres") for s in (4.0, 10.0)]
    assert all(dataclasses.asdict(r) == dataclasses.asdict(ref[0]) for r in ref)
    assert ref[0].barrier == "boxes" and ref[0].barrier_sphere_diameter is None
    # the two new keys sit right after barrier_thickness
    names = [f.name for f in dataclasses.fields(SlitDamParameters)]
    i = names.index("barrier_thickness")
    assert names[i + 1:i + 3] == ["barrier", "barrier_sphere_diameter"]


def test_a_wide_pored_packing_is_refused():
    # a wing of 1.5 d holds one column, 0.5 d = 0.075 m from the side wall at d = 0.15 m: a grain touching the
    # wall and two neighbouring spheres of the column ((L − a)² + s_z²/4 − a²)/(2 L) has radius ≥ 0.0475 m
    with pytest.raises(ValueError, match="pores"):
        SlitDamParameters(fidelity="tiny", barrier="spheres", barrier_sphere_diameter=0.15,
                          s_over_r=(1.9 - 2 * 0.225) / 0.05)


def test_grain_touching_is_read_from_the_positions():
    p = SlitDamParameters(fidelity="tiny", n_grains=1, barrier="spheres")
    sim, geo = build(p)
    mask = slit_dam.barrier_sphere_mask(sim, geo)
    x, a = spheres_of(sim, geo)
    target = x[np.argmin(x[:, 0] + x[:, 2])]  # a sphere of the upstream face, on the floor
    r_g = sim.radii[0]
    for gap, touching in ((1e-6, False), (-1e-6, True)):
        sim.state.x[0] = target - np.array([a[0] + r_g + gap, 0.0, 0.0])
        assert slit_dam.grain_touches_spheres(sim, mask) is touching


@pytest.mark.parametrize("t0_from", ["contact", "observation"])
def test_t0_of_a_lone_grain_is_its_first_impact_on_a_barrier_sphere(tmp_path, t0_from):
    # one grain rolls down the tiny channel into the face of the left wing (lattice site y = 0.06 m); its first
    # impact is the first step at which its centre comes within r_g + a of a barrier sphere's centre
    params = SlitDamParameters(fidelity="tiny", n_grains=1, barrier="spheres", t0_from=t0_from)
    sim, geometry = build(params)
    x, a = spheres_of(sim, geometry)
    first = []

    def until_contact(s):
        dist = np.linalg.norm(x - s.positions[0], axis=1)
        if np.any(dist < a + s.radii[0]):
            first.append(s.time)
        return bool(first)

    sim.run(params.max_time, dt=params.dt, chunk_steps=1, callback=until_contact)
    assert first, "the grain never reached the barrier"
    result = run_slit_dam(params, tmp_path)
    assert result["status"] == "ok", result["error"]
    if t0_from == "contact":
        assert abs(result["t0"] - first[0]) <= params.dt * (1 + 1e-9), (first[0], result["t0"], params.dt)
    else:  # the observation after the impact, if the grain still touches then, or a later touching one
        assert result["t0"] >= first[0] - params.dt * 1e-9
    assert result["m_tot"] == pytest.approx(sim.masses[0], rel=1e-15)


def test_m_tot_k_m_stop_and_clogging_leave_the_fixed_spheres_out():
    params = SlitDamParameters(fidelity="tiny", barrier="spheres", s_over_r=6.0)
    sim, geometry = build(params)
    _, radii = lattice(params)
    grains_mass = float(np.sum(params.density * 4.0 / 3.0 * math.pi * radii ** 3))
    # two more fixed spheres, at rest, where the measurements look: one upstream above the block, one in layer 5
    # of the control volume at the slit (x_b − 4 r .. x_b, across the slit); counted, they would add their
    # mass to m_tot and m_stop, a grain to n_upstream and a clogged layer
    xb = geometry["x_barrier"]
    y_mid = 0.5 * (geometry["slit_y_min"] + geometry["slit_y_max"])
    extra = [[0.3, y_mid, 1.3], [xb - 2 * params.r, y_mid, 5.5 * params.H / 10]]
    sim.add_spheres(extra, params.r, params.density, fixed=True)
    scene = SlitDamScene()
    state = scene.fresh_state(params, sim, geometry)
    assert state["m_tot"] == pytest.approx(grains_mass, rel=1e-12)
    observer = scene.observer(params, sim, state)
    state["t0"] = 0.0  # as if the front had arrived: the clogging layers are recorded
    sim.state.v[~sim.state.fixed] = [1.0, 0.0, 0.0]  # the grains move at 1 m/s; the fixed spheres cannot
    observer.record(sim)
    assert state["n_upstream"][-1] == params.n_grains
    assert state["K"][-1] == pytest.approx(0.5 * grains_mass * 1.0 ** 2, rel=1e-12)
    assert state["clogged"][-1] == [False] * 10  # no grain in the control volume yet
    sim.state.v[:] = 0.0
    result = scene.result(params, sim, state, "rest", None)
    assert result["m_stop"] == pytest.approx(grains_mass, rel=1e-12)  # every grain at rest upstream


def test_a_closed_sphere_barrier_retains_the_mass(tmp_path):
    # S/r = 0 with pores narrower than the smallest grain: nothing passes, every grain ends upstream
    params = SlitDamParameters(fidelity="tiny", barrier="spheres", s_over_r=0.0)
    result = run_slit_dam(params, tmp_path)
    assert result["status"] == "ok", result["error"]
    assert math.isfinite(result["t0"]) and result["removed_mass"] == 0.0
    assert math.isfinite(result["E_m"]) and result["E_m"] > 0.0
    assert result["m_stop"] <= result["m_tot"] * (1 + 1e-12)
    sim_positions = np.loadtxt(tmp_path / "kinetic_energy.csv", delimiter=",", skiprows=1)
    assert sim_positions[-1, 2] == params.n_grains  # all grains still upstream of the barrier face


def test_a_sphere_barrier_run_interrupted_after_the_impact_resumes_to_the_same_outcome(tmp_path, monkeypatch):
    params = SlitDamParameters(fidelity="tiny", theta=35.0, s_over_r=4.0, barrier="spheres", t0_from="contact")
    reference = run_slit_dam(SlitDamParameters(fidelity="tiny", theta=35.0, no_barrier=True), tmp_path / "ref")
    straight = run_slit_dam(params, tmp_path / "straight", undisturbed=reference)
    assert math.isfinite(straight["t0"]) and straight["t0"] < 1.0 and straight["t_end"] > 1.5
    restore = interrupt_after(monkeypatch, 60)  # 60 observations of 0.02 s, after the start's
    with pytest.raises(Interrupted):
        run_slit_dam(params, tmp_path / "resumed", undisturbed=reference)
    saved = json.loads((tmp_path / "resumed" / "scene_state.json").read_text())
    assert saved["t0"] is not None and saved["clog_t"]  # interrupted after the impact
    restore()
    resumed = run_slit_dam(params, tmp_path / "resumed", undisturbed=reference, resume=True)
    for key in ("status", "ended_by", "t0", "E_m", "E_K", "mechanism", "mechanism_features", "t_stop", "m_stop",
                "m_base", "t_end", "kinetic_energy", "removed_mass", "overlap_max", "overlap_mean_max",
                "particle_steps", "warnings", "geometry"):
        assert json.dumps(straight[key]) == json.dumps(resumed[key]), key


def test_the_default_boxes_run_gains_only_the_new_settings(tmp_path):
    # the settings of a boxes run: those of before plus barrier = "boxes" and an unused diameter (None); its
    # geometry has no sphere keys and its two wings are boxes
    params = SlitDamParameters(fidelity="tiny", s_over_r=4.0)
    settings = dataclasses.asdict(params)
    assert settings["barrier"] == "boxes" and settings["barrier_sphere_diameter"] is None
    sim, geometry = build(params)
    assert set(geometry) == {"x_barrier", "slit_y_min", "slit_y_max", "x_remove", "barrier_walls"}
    assert len(geometry["barrier_walls"]) == 2 and not sim.fixed.any()
    assert [w["kind"] for w in sim.walls[-2:]] == ["box", "box"]
