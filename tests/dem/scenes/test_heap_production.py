"""The heap scene built with the production grains (the slit-dam scene's), and the radius dispersion it needs.

Checked here without running a production heap: the settings (D = 0.1 m ± 5 %, ρ, k_n, c, the wall values
1.5 μ_s and 2 μ_r, Table 2's 7,640 grains), the geometry in grain diameters, grains that never overlap each other
or a wall whatever their radii, and that a heap without dispersion starts exactly where it did before the
dispersion existed (the centres of the earlier lattice code, bit for bit).
"""
import json
import math

import numpy as np
import pytest

from dem.scenes.heap import HeapParameters, build, grains, lattice, production_heap_parameters
from dem.scenes.presets import HEAP_PRODUCTION_GRAINS


def test_production_grains_are_the_slit_dam_grains_with_the_heap_test_walls():
    p = production_heap_parameters(0.58, 0.068, seed=2)
    assert (p.D, p.radius_dispersion, p.density, p.k_n, p.restitution, p.alpha_t) == (0.1, 0.05, 2500.0, 1e6,
                                                                                       0.8, 0.0)
    assert p.mu_s == 0.58 and p.mu_r == 0.068 and p.seed == 2
    assert p.mu_s_w == pytest.approx(1.5 * 0.58, rel=1e-12) and p.mu_r_w == pytest.approx(2 * 0.068, rel=1e-12)
    assert p.k_t == pytest.approx(2 / 7 * 1e6, rel=1e-12)
    assert p.n_grains == 7640 == HEAP_PRODUCTION_GRAINS["n_grains"]
    # the time step is t_c/50 of the two lightest grains (r = 0.95 · 0.05 m)
    m_min = 2500.0 * 4 / 3 * math.pi * 0.0475**3
    assert p.lightest_mass == pytest.approx(m_min, rel=1e-12)
    zeta = -math.log(0.8) / math.sqrt(math.pi**2 + math.log(0.8) ** 2)
    omega = math.sqrt(1e6 / (m_min / 2))
    assert p.dt == pytest.approx(math.pi / (omega * math.sqrt(1 - zeta**2)) / 50, rel=1e-9)
    # overrides reach the fields (the stiffness and container checks)
    q = production_heap_parameters(0.58, 0.068, k_n=1e5, thickness_in_D=6.0)
    assert q.k_n == 1e5 and q.thickness_in_D == 6.0 and q.D == 0.1


def test_production_geometry_is_the_heap_test_in_grain_diameters():
    p = production_heap_parameters(0.4, 0.05, fidelity="smoke")  # 300 grains: the walls are those of 7,640
    sim, geo = build(p)
    assert 2 * geo["half_width"] == pytest.approx(2.0) and 2 * geo["half_thickness"] == pytest.approx(1.2)
    assert geo["gate_height"] == pytest.approx(0.5) and geo["collector_z"] == pytest.approx(-2.0)
    full = production_heap_parameters(0.4, 0.05)
    assert full.lattice_shape == (16, 10, 48)
    assert full.lattice_height == pytest.approx(5.76)


@pytest.mark.parametrize("seed", [1, 2])
def test_dispersed_grains_never_overlap_each_other_or_the_walls(seed):
    p = production_heap_parameters(0.58, 0.068, seed=seed, n_grains=1200)
    x, r = grains(p)
    assert x.shape == (1200, 3) and r.shape == (1200,)
    assert r.min() >= 0.0475 and r.max() <= 0.0525 and r.std() > 0.01 * 0.05  # dispersed, inside ±5 %
    gaps = np.linalg.norm(x[:, None] - x[None], axis=2) - (r[:, None] + r[None]) + np.eye(len(r))
    assert gaps.min() > 0.0
    half_w, half_t = 0.5 * p.width_in_D * p.D, 0.5 * p.thickness_in_D * p.D
    assert np.all(np.abs(x[:, 0]) + r < half_w) and np.all(np.abs(x[:, 1]) + r < half_t)
    assert np.all(x[:, 2] - r > 0.0)
    sim, _ = build(p)
    np.testing.assert_array_equal(sim.radii, r)


def _lattice_before_dispersion(params):
    """The lattice code as it was before the radius dispersion (monodisperse grains)."""
    D = params.D
    s = params.lattice_spacing * D
    jitter = 0.5 * (params.lattice_spacing - 1.0) * D
    nx, ny, nz = params.lattice_shape
    k, j, i = np.meshgrid(np.arange(nz), np.arange(ny), np.arange(nx), indexing="ij")
    pts = np.stack([(i.ravel() - 0.5 * (nx - 1)) * s, (j.ravel() - 0.5 * (ny - 1)) * s,
                    0.5 * D + jitter + k.ravel() * s], axis=1)[:params.n_grains]
    rng = np.random.default_rng(params.seed)
    return pts + rng.uniform(-0.999 * jitter, 0.999 * jitter, pts.shape)


@pytest.mark.parametrize("kwargs", [{"fidelity": "smoke"}, {"D": 0.01, "seed": 7},
                                    {"D": 0.002, "n_grains": 2000, "lattice_spacing": 1.1}])
def test_without_dispersion_the_lattice_is_bitwise_the_earlier_one(kwargs):
    p = HeapParameters(**kwargs)
    x, r = grains(p)
    np.testing.assert_array_equal(x, _lattice_before_dispersion(p))
    np.testing.assert_array_equal(lattice(p), x)
    assert np.all(r == p.radius)


def test_lattice_spacing_must_leave_room_for_the_largest_grain():
    with pytest.raises(ValueError, match="^lattice_spacing must"):
        HeapParameters(radius_dispersion=0.25, lattice_spacing=1.2)
    assert HeapParameters(radius_dispersion=0.15, lattice_spacing=1.2).radius_dispersion == 0.15


def test_command_line_production_heap_takes_the_production_grains(tmp_path, capsys):
    from dem.scenes.cli import main

    out = tmp_path / "heap"
    code = main(["run", "heap", "--production", "--mu-s", "0.58", "--mu-r", "0.068", "--k-n", "1e5", "--max-steps",
                 "1", "--no-progress", "--out", str(out)])
    assert code == 0
    settings = json.loads((out / "result.json").read_text())["settings"]
    expected = production_heap_parameters(0.58, 0.068, k_n=1e5)
    for name in ("D", "n_grains", "radius_dispersion", "restitution", "mu_s_w", "mu_r_w", "density"):
        assert settings[name] == getattr(expected, name), name
    assert settings["k_n"] == 1e5  # a flag given on the command line overrides the production value


@pytest.mark.parametrize("argv, message", [
    (["--production", "--mu-s", "0.58"], "--production needs --mu-s and --mu-r"),
    (["--production", "--mu-s", "0.58", "--mu-r", "0.068", "--D", "0.01"], "--production sets D = 0.1 m"),
])
def test_command_line_production_heap_refuses_what_contradicts_it(tmp_path, capsys, argv, message):
    from dem.scenes.cli import main

    code = main(["run", "heap", *argv, "--no-progress", "--out", str(tmp_path / "heap")])
    assert code == 2 and message in capsys.readouterr().err
    assert not (tmp_path / "heap").exists()
