"""Per-step numba kernels over flat arrays: the contact law, walls, neighbour lists and integration.

Nothing here imports the rest of the engine. Modules, one concern each:

* :mod:`~dem.kernels.contact_law` — the normal, tangential and rolling laws of one contact, written once and
  called by the pair and the wall passes; the slots of the contact-parameter array ``cp``.
* :mod:`~dem.kernels.walls` — plane and box geometry, the walls near each grain.
* :mod:`~dem.kernels.neighbours` — cell lists, the Verlet half list, its transpose, history carried over.
* :mod:`~dem.kernels.forces` — the pair pass, the gather-and-walls pass, the rolling shares, contact energy.
* :mod:`~dem.kernels.integration` — velocity-Verlet drift and kick, the waking of sleeping islands, and the
  stepping loop :func:`advance`.
* :mod:`~dem.kernels.variants` — the one place that compiles each kernel serial and threaded
  (``kernel.serial``, ``kernel.threads``, or ``kernel[parallel]``).

Each parallel loop writes only the entries of its own grain or its own pair and sums in a fixed order, so a
run is bitwise identical for any number of threads.

Lever arms: the tangential force acts at the contact point, a_i = r_i − δ/2, a_j = r_j − δ/2 for a pair (they
add up to the centre distance, so angular momentum is conserved exactly) and r_i − δ for a wall, whose surface
is the contact point. Rigid-body closed forms neglect δ/r and agree to that order.

Regularisation of the rolling torque (the constant directional torque chatters when ω_rel → 0, Ai et al.
2011): the torque is computed from the relative rotation *predicted* for the next step from all other
torques, ω*_rel = ω*_i − ω*_j with ω* = ω + dt T_other/I, and its magnitude is capped at
|ω*_rel|² / (dt (Q_i/I_i + Q_j/I_j)), where Q_i is the sum of |ω*_rel| over all contacts of grain i (walls
included). Each contact thus takes the share |ω*_rel|/Q_i of what it would take to stop grain i's rotation;
the shares add up to one, so the capped torques of one step can at most bring a grain's relative rotations
to rest, never reverse them, and a contact across which nothing rotates takes no share. A single grain whose
driving torque is below the available μ_r F_n r̃ is therefore held exactly at rest (static rolling
resistance), without chattering. Where several contacts share the hold and rotate slightly differently, each
step leaves a little of the rotation: such grains creep slowly (two grains in a row on a 5° incline: about
5e-6 m/s at dt = 1e-5 s, growing with dt; the xfail test in tests/dem/test_engine.py). As in the article's
Eq. 1 (and unlike LIGGGHTS' ``cdt``, which drops the component along the normal), the full ω_rel is
resisted, spin about the contact normal included: otherwise a grain alone on the floor keeps spinning for
ever.

Error codes written to ``err[0]`` (with step in err[1], grain in err[2], other grain or wall in err[3] and the
offending value in errval[0]): 1 non-finite velocity, 2 particle–particle overlap too large, 3 particle–wall
overlap too large.
"""
from .contact_law import (ALPHA_T, CLAMP, K_N, K_T, MAX_OVERLAP, MU_R, MU_R_W, MU_S, MU_S_W, N_CONTACT_PARAMS,
                          ZETA_PP, ZETA_PW)
from .forces import (ERR_NAN, ERR_OVERLAP_PAIR, ERR_OVERLAP_WALL, contact_state, gather_and_walls, pair_contacts,
                     pair_owner, rolling_shares)
from .integration import advance, drift, kick, wake_islands
from .neighbours import ROW_CAPACITY, build_cells, build_half_list, carry_history, transpose_list
from .variants import Variants, variants
from .walls import BOX, PLANE, near_wall_list, wall_geometry, wall_overlaps

__all__ = ["ALPHA_T", "BOX", "CLAMP", "ERR_NAN", "ERR_OVERLAP_PAIR", "ERR_OVERLAP_WALL", "K_N", "K_T", "MAX_OVERLAP",
           "MU_R", "MU_R_W", "MU_S", "MU_S_W", "N_CONTACT_PARAMS", "PLANE", "ROW_CAPACITY", "Variants", "ZETA_PP",
           "ZETA_PW", "advance", "build_cells", "build_half_list", "carry_history", "contact_state", "drift",
           "gather_and_walls", "kick", "near_wall_list", "pair_contacts", "pair_owner", "rolling_shares",
           "transpose_list", "variants", "wake_islands", "wall_geometry", "wall_overlaps"]
