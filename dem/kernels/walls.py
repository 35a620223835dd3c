"""Walls: infinite one-sided planes and axis-aligned boxes (faces, edges and corners), as numba kernels.

A wall is a row of ``wall_type`` (:data:`PLANE` or :data:`BOX`) and of ``wall_geom`` (n_walls, 6): a plane's
point and unit normal (the side grains live on), or a box's lower and upper corner [m]. A new wall type is a
new code here, a branch of :func:`wall_geometry` and its description in :mod:`dem.simulation`.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .variants import variants

PLANE, BOX = 0, 1


@njit(cache=True, inline="always")
def wall_geometry(wall_type, wall_geom, wi, x0, x1, x2, r):
    """Overlap [m], outward normal (wall to grain) and centre-to-surface distance [m] of a grain and a wall.

    A plane is one-sided (point, unit normal); a box is axis-aligned (lower, upper corner) and is hit on its
    faces, edges or corners through the closest point of the box to the centre. A centre inside a box is
    pushed out through the nearest face.
    """
    if wall_type[wi] == PLANE:
        nx = wall_geom[wi, 3]
        ny = wall_geom[wi, 4]
        nz = wall_geom[wi, 5]
        dist = (x0 - wall_geom[wi, 0]) * nx + (x1 - wall_geom[wi, 1]) * ny + (x2 - wall_geom[wi, 2]) * nz
        return r - dist, nx, ny, nz, dist
    lo0 = wall_geom[wi, 0]
    lo1 = wall_geom[wi, 1]
    lo2 = wall_geom[wi, 2]
    hi0 = wall_geom[wi, 3]
    hi1 = wall_geom[wi, 4]
    hi2 = wall_geom[wi, 5]
    q0 = min(max(x0, lo0), hi0)
    q1 = min(max(x1, lo1), hi1)
    q2 = min(max(x2, lo2), hi2)
    e0 = x0 - q0
    e1 = x1 - q1
    e2 = x2 - q2
    dist2 = e0 * e0 + e1 * e1 + e2 * e2
    if dist2 > 0.0:
        dist = math.sqrt(dist2)
        return r - dist, e0 / dist, e1 / dist, e2 / dist, dist
    # centre inside the box: nearest face
    best = x0 - lo0
    n0, n1, n2 = -1.0, 0.0, 0.0
    if hi0 - x0 < best:
        best = hi0 - x0
        n0, n1, n2 = 1.0, 0.0, 0.0
    if x1 - lo1 < best:
        best = x1 - lo1
        n0, n1, n2 = 0.0, -1.0, 0.0
    if hi1 - x1 < best:
        best = hi1 - x1
        n0, n1, n2 = 0.0, 1.0, 0.0
    if x2 - lo2 < best:
        best = x2 - lo2
        n0, n1, n2 = 0.0, 0.0, -1.0
    if hi2 - x2 < best:
        best = hi2 - x2
        n0, n1, n2 = 0.0, 0.0, 1.0
    return r + best, n0, n1, n2, -best


@njit(cache=True)
def wall_overlaps(x, radius, wall_type, wall_geom):
    """Overlap [m] of every grain with every wall, shape (n, n_walls) (≤ 0: no contact)."""
    n = x.shape[0]
    nw = wall_type.shape[0]
    out = np.zeros((n, nw))
    for i in prange(n):
        for wi in range(nw):
            delta, n0, n1, n2, dist = wall_geometry(wall_type, wall_geom, wi, x[i, 0], x[i, 1], x[i, 2],
                                                    radius[i])
            out[i, wi] = delta
    return out


@variants
def near_wall_list(x, radius, fixed, wall_type, wall_geom, skin, near_walls, n_near):
    """Per grain, the walls (ascending) within ``skin`` [m] of its surface: ``near_walls[i, :n_near[i]]``;
    none for a fixed sphere (``fixed[i]``), which never interacts with a wall."""
    n = x.shape[0]
    nw = wall_type.shape[0]
    for i in prange(n):
        c = 0
        if fixed[i]:
            n_near[i] = 0
            continue
        for wi in range(nw):
            delta, n0, n1, n2, dist = wall_geometry(wall_type, wall_geom, wi, x[i, 0], x[i, 1], x[i, 2],
                                                    radius[i])
            if delta > -skin:
                near_walls[i, c] = wi
                c += 1
        n_near[i] = c

