"""dem: a discrete element engine for frictional spheres with rolling resistance (numba).

The contact law and scenes follow Marchelli et al. (2020), "On the efficiency of slit-check dams in retaining
granular flows", Géotechnique 70(3); see ``SPEC`` notes in each module's docstring for where the engine makes
an engineering decision the article leaves open.

>>> import dem
>>> sim = dem.Simulation(gravity=(0.0, 0.0, -9.81))
"""
import hashlib as _hashlib
import numbers as _numbers
import os as _os
from pathlib import Path as _Path

import numba as _numba

# OpenMP starts and stops its thread team in microseconds; TBB's idle workers were measured here to slow the
# serial kernels that small systems use by 10-40x. A user's NUMBA_THREADING_LAYER still wins.
if "NUMBA_THREADING_LAYER" not in _os.environ and "NUMBA_THREADING_LAYER_PRIORITY" not in _os.environ:
    _numba.config.THREADING_LAYER_PRIORITY = ["omp", "tbb", "workqueue"]



# Kernels are compiled for the baseline x86-64 ("generic", no optional instruction-set features) rather than for
# this machine's CPU, so that every x86-64 machine runs the same machine code: on the project's machine (znver3)
# it costs 3 % of the stepping rate and gives bitwise the same states as host code (benchmarks/cpu_target_cost.py,
# decided by its rule: at most 10 %). A user's NUMBA_CPU_NAME or NUMBA_CPU_FEATURES still wins (e.g.
# NUMBA_CPU_NAME=znver3 for code of that CPU). It takes effect if numba compiles nothing before dem is imported.
if "NUMBA_CPU_NAME" not in _os.environ and "NUMBA_CPU_FEATURES" not in _os.environ:
    _numba.config.CPU_NAME = "generic"
    _numba.config.CPU_FEATURES = ""


def _source_stamp() -> str:
    """Hash of the engine's source files: names the folder of numba's compiled-kernel cache."""
    digest = _hashlib.sha256()
    root = _Path(__file__).resolve().parent
    for path in sorted(root.rglob("*.py")):
        digest.update(path.relative_to(root).as_posix().encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


# numba checks a cached kernel against its own source file only, not against the kernels it calls and has
# compiled in: after an update that changes kernels/neighbours.py but not kernels/integration.py, the cached
# stepping loop would run the old neighbour code (or crash on a changed signature). One cache folder per version
# of the whole engine's source avoids that. A user's NUMBA_CACHE_DIR still wins.
if "NUMBA_CACHE_DIR" not in _os.environ:
    _cache = _Path(_os.environ.get("XDG_CACHE_HOME") or _Path.home() / ".cache") / "slitdam" / "numba" / _source_stamp()
    try:
        _cache.mkdir(parents=True, exist_ok=True)
        _numba.config.CACHE_DIR = str(_cache)
    except OSError:  # no writable home: numba's default (beside the sources) is used
        pass


def kernel_cache_warm() -> bool:
    """Whether numba's cache folder (this engine version's, the user's NUMBA_CACHE_DIR, or numba's default
    beside the sources) holds any compiled kernel (index files ``*.nbi``), the hint a progress bar gives: a first
    run then loads its kernels in seconds instead of compiling them (30 to 60 s,
    ``dem.scenes.runner.COMPILE_SECONDS``), unless the cache is shared with other code or holds only some of the
    kernels (a first threaded run after serial ones, say)."""
    folder = _numba.config.CACHE_DIR or _Path(__file__).resolve().parent
    try:
        return any(_Path(folder).rglob("*.nbi"))
    except OSError:
        return False


from .errors import SimulationError  # noqa: E402
from .contact import ContactParameters  # noqa: E402
from .simulation import Simulation  # noqa: E402
from .state import SimulationState  # noqa: E402

__version__ = "0.1.0"
# Changes whenever the contact law, the integration, a scene's default set-up or a measurement changes in a
# way that can change results. 2: the slit-dam lattice is jittered by default (dem.scenes.slit_dam). 3: the
# slit-dam measurements (dem.scenes.slit_dam.PHYSICS2_MEASUREMENTS gives back version 2's): t0 is the engine's
# first barrier contact, not the first observation that sees one; v_f is the fastest grain of the section and
# h_f the 90 % quantile of its grain tops (benchmarks/flow_front_study.py), not the slab mean and 95 %; the
# mechanism is rule v2's (dem.measurements.classify_mechanism_v2), rule v1's recorded beside it. The engine
# and the flow are those of version 2: only what is read off them changed. 4: an angle of repose φ becomes
# (μ_s, μ_r) by this engine's map of heaps (dem.constitutive.DEFAULT_MATERIAL_MAP "heaps"), not the article's
# Eq. 6: a slit-dam run of a given φ has other friction (φ = 30°: 0.590 and 0.0691, not 0.584 and 0.0685). The
# contact law, the integration, every scene given its friction and every measurement are those of version 3.
PHYSICS_VERSION = 4
#: the parts of the model each physics version changed (the notes above): "engine", the contact law or the
#: integration (none since version 1); "slit_dam", the slit-dam scene's set-up or readings; "material_map", how φ
#: becomes friction; "heap", the heap scene's set-up or readings. A record of a scene none of whose parts
#: changed after the version it was made at is a record of the current physics (:func:`unchanged_since`).
PHYSICS_CHANGES = {2: frozenset({"slit_dam"}), 3: frozenset({"slit_dam"}), 4: frozenset({"material_map"})}
PHYSICS_PARTS = frozenset({"engine", "slit_dam", "material_map", "heap"})


def unchanged_since(version, parts) -> bool:
    """True when no physics version after ``version`` (an integer from 1 to :data:`PHYSICS_VERSION`) changed any
    of ``parts`` (a collection of names from :data:`PHYSICS_PARTS`); False for any other ``version``. ValueError
    for ``parts`` that is a string or names an unknown part."""
    if isinstance(parts, str):
        raise ValueError(f"parts must be a collection of part names, not the string {parts!r}")
    parts = frozenset(parts)
    if parts - PHYSICS_PARTS:
        raise ValueError(f"unknown physics parts {sorted(parts - PHYSICS_PARTS)}; known: {sorted(PHYSICS_PARTS)}")
    if isinstance(version, bool) or not isinstance(version, _numbers.Integral) or not 1 <= version <= PHYSICS_VERSION:
        return False
    return all(not (PHYSICS_CHANGES[v] & parts) for v in range(int(version) + 1, PHYSICS_VERSION + 1))


__all__ = ["Simulation", "SimulationState", "ContactParameters", "SimulationError", "__version__", "PHYSICS_VERSION",
           "PHYSICS_CHANGES", "PHYSICS_PARTS", "unchanged_since", "kernel_cache_warm"]
