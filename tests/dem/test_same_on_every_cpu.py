"""Numerics that must not depend on the CPU: a grain's mass is the same bit for bit whichever vector paths numpy
picks at run time (on a CPU with AVX-512 numpy's vectorised pow can differ from the C library's in the last bit,
and one bit of mass makes a chaotic run another realization). On a CPU without AVX-512 both subprocesses take the
same path and the comparison holds trivially; the closed form below holds everywhere."""
import hashlib
import math
import os
import subprocess
import sys

import numpy as np
import pytest

import dem

SCRIPT = """
import hashlib, numpy as np, dem
r = np.random.default_rng(3).uniform(0.01, 0.2, 20000)
sim = dem.Simulation()
sim.add_spheres(np.zeros((r.size, 3)) + np.arange(r.size)[:, None], radii=r, density=2650.0)
print(hashlib.sha256(sim.masses.tobytes()).hexdigest())
"""


def masses_digest(**env) -> str:
    out = subprocess.run([sys.executable, "-c", SCRIPT], env={**os.environ, **env}, capture_output=True, text=True,
                         check=True)
    return out.stdout.strip()


def test_masses_do_not_depend_on_numpy_s_vector_paths():
    assert masses_digest() == masses_digest(NPY_DISABLE_CPU_FEATURES="X86_V4 AVX512_ICL AVX512_SPR")


def test_mass_is_the_sphere_of_the_c_library_s_cube():
    r = np.random.default_rng(3).uniform(0.01, 0.2, 2000)
    sim = dem.Simulation()
    sim.add_spheres(np.zeros((r.size, 3)) + np.arange(r.size)[:, None], radii=r, density=2650.0)
    expected = np.array([2650.0 * 4.0 / 3.0 * math.pi * radius**3 for radius in r.tolist()])
    np.testing.assert_array_equal(sim.masses, expected)
    assert hashlib.sha256(sim.masses.tobytes()).hexdigest() == hashlib.sha256(expected.tobytes()).hexdigest()


def test_a_radius_whose_cube_overflows_is_refused_by_name():
    # the C library's cube of 1e103 m overflows (Python raises where numpy gave inf): refused as before, by name
    sim = dem.Simulation()
    with pytest.raises(ValueError, match="radii and density must give a finite mass"):
        sim.add_spheres([[0.0, 0.0, 0.0]], radii=1e103, density=2500.0)
    assert sim.n_particles == 0
