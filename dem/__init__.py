"""dem: a discrete element engine for frictional spheres with rolling resistance (numba).

The contact law and scenes follow Marchelli et al. (2020), "On the efficiency of slit-check dams in retaining
granular flows", Géotechnique 70(3); see ``SPEC`` notes in each module's docstring for where the engine makes
an engineering decision the article leaves open.

>>> import dem
>>> sim = dem.Simulation(gravity=(0.0, 0.0, -9.81))
"""
import os as _os

import numba as _numba

# OpenMP starts and stops its thread team in microseconds; TBB's idle workers were measured here to slow the
# serial kernels that small systems use by 10-40x. A user's NUMBA_THREADING_LAYER still wins.
if "NUMBA_THREADING_LAYER" not in _os.environ and "NUMBA_THREADING_LAYER_PRIORITY" not in _os.environ:
    _numba.config.THREADING_LAYER_PRIORITY = ["omp", "tbb", "workqueue"]

from .errors import SimulationError  # noqa: E402
from .simulation import ContactParameters, Simulation  # noqa: E402

__version__ = "0.1.0"
# Changes whenever the contact law, the integration, a scene's default set-up or a measurement changes in a
# way that can change results. 2: the slit-dam lattice is jittered by default (dem.scenes.slit_dam).
PHYSICS_VERSION = 2

__all__ = ["Simulation", "ContactParameters", "SimulationError", "__version__", "PHYSICS_VERSION"]
