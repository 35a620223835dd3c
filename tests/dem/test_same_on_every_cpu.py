"""Numerics that must not depend on the CPU: a grain's mass is the same bit for bit whichever vector paths numpy
picks at run time (on a CPU with AVX-512 numpy's vectorised pow can differ from the C library's in the last bit,
and one bit of mass makes a chaotic run another realization). Skipped on a CPU without numpy's AVX-512 paths,
where both subprocesses would take the same path. The C library's own pow has CPU variants too (glibc takes
another on CPUs without FMA and AVX2), which this does not remove: the masses are the same on CPUs with FMA and
AVX2 and one glibc."""
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import dem

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = """
import hashlib, json, numpy as np, dem
from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__
r = np.random.default_rng(3).uniform(0.01, 0.2, 20000)
sim = dem.Simulation()
sim.add_spheres(np.zeros((r.size, 3)) + np.arange(r.size)[:, None], radii=r, density=2650.0)
on = sorted(k for k in __cpu_dispatch__ if (k == "X86_V4" or k.startswith("AVX512")) and __cpu_features__.get(k))
print(json.dumps({"digest": hashlib.sha256(sim.masses.tobytes()).hexdigest(), "avx512_on": on}))
"""


def avx512_dispatch() -> list[str]:
    """numpy's run-time vector targets of AVX-512 (named X86_V4 and AVX512_* in numpy 2.4, AVX512_* before)."""
    from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__
    names = [n for n in __cpu_dispatch__ if n == "X86_V4" or n.startswith("AVX512")]
    return [n for n in names if __cpu_features__.get(n)]


def masses_in_subprocess(disable: str | None) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("NPY_DISABLE_CPU_FEATURES", "NPY_ENABLE_CPU_FEATURES")}
    if disable:
        env["NPY_DISABLE_CPU_FEATURES"] = disable
    out = subprocess.run([sys.executable, "-c", SCRIPT], env=env, cwd=ROOT, capture_output=True, text=True,
                         check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_masses_do_not_depend_on_numpy_s_vector_paths():
    targets = avx512_dispatch()
    if not targets:
        pytest.skip("this CPU has none of numpy's AVX-512 paths: both would take the same one")
    default, without = masses_in_subprocess(None), masses_in_subprocess(" ".join(targets))
    assert default["avx512_on"] == sorted(targets) and not without["avx512_on"]  # the second ran without them
    assert default["digest"] == without["digest"]


def test_mass_is_the_sphere_of_the_c_library_s_cube():
    r = np.random.default_rng(3).uniform(0.01, 0.2, 2000)
    sim = dem.Simulation()
    sim.add_spheres(np.zeros((r.size, 3)) + np.arange(r.size)[:, None], radii=r, density=2650.0)
    expected = np.array([2650.0 * 4.0 / 3.0 * math.pi * radius**3 for radius in r.tolist()])
    np.testing.assert_array_equal(sim.masses, expected)


def test_a_radius_whose_cube_overflows_is_refused_by_name():
    # the C library's cube of 1e103 m overflows (Python raises where numpy gave inf): refused as before, by name
    sim = dem.Simulation()
    with pytest.raises(ValueError, match="radii and density must give a finite mass"):
        sim.add_spheres([[0.0, 0.0, 0.0]], radii=1e103, density=2500.0)
    assert sim.n_particles == 0
