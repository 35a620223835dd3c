"""Neighbour search: cell lists and a Verlet half list in CSR form, with contact history carried across rebuilds.

The list holds every pair (i, j), i < j, whose centres are closer than r_i + r_j + skin when it is built; it
stays valid until some grain has moved more than skin/2 since then (the driver checks this every step).
Building is linear in the number of grains: grains are counting-sorted into cubic cells at least as wide as
the largest cut-off, and each grain looks only at the 27 cells around its own. The scan visits the grains in cell
order on a copy of the positions and radii in that order (so that each neighbour block is read contiguously),
reads the three cells of a z-column as one block, and finds the pairs in a single pass into a per-grain buffer
(rows longer than ``ROW_CAPACITY`` trigger one rescan with a wider buffer).

Layout (all int64): ``row_start[n+1]``, ``nbr[m]`` — the neighbours j > i of grain i are
``nbr[row_start[i]:row_start[i+1]]``, ascending. The transposed list (``trow_start``, ``tpair``) gives, for
each grain j, the indices k of the pairs in which it is the second member, so that forces can be gathered
per grain without write conflicts between threads (which is what makes runs bitwise reproducible for any
thread count).
"""
from __future__ import annotations

import numpy as np
from numba import njit, prange

from .variants import variants


@variants
def _assign_cells(x, lo, width, dims, cell_of, coord):
    """Cell coordinates ``coord`` and flat cell index ``cell_of`` of every grain."""
    for i in prange(x.shape[0]):
        cx = min(int((x[i, 0] - lo[0]) / width), dims[0] - 1)
        cy = min(int((x[i, 1] - lo[1]) / width), dims[1] - 1)
        cz = min(int((x[i, 2] - lo[2]) / width), dims[2] - 1)
        coord[i, 0] = cx
        coord[i, 1] = cy
        coord[i, 2] = cz
        cell_of[i] = (cx * dims[1] + cy) * dims[2] + cz


@variants
def _count_chunks(keys, counts):
    """``counts[c, key]``: how often each key occurs in chunk c of ``keys`` (chunks of equal length, in order)."""
    n_chunks = counts.shape[0]
    m = keys.shape[0]
    for c in prange(n_chunks):
        for k in range(c * m // n_chunks, (c + 1) * m // n_chunks):
            counts[c, keys[k]] += 1


@variants
def _fill_chunks(keys, offsets, order):
    """Counting sort's scatter: ``order[offsets[c, key]++] = k`` for every k of chunk c, chunk by chunk.

    With ``offsets`` from :func:`_chunk_offsets`, equal keys keep their order in ``keys`` whatever the number
    of chunks (a stable sort), so the result does not depend on the thread count.
    """
    n_chunks = offsets.shape[0]
    m = keys.shape[0]
    for c in prange(n_chunks):
        for k in range(c * m // n_chunks, (c + 1) * m // n_chunks):
            key = keys[k]
            order[offsets[c, key]] = k
            offsets[c, key] += 1


@njit(cache=True)
def _chunk_offsets(counts):
    """Exclusive prefix over (key, chunk) of ``counts[c, key]``: returns (start (n_keys + 1,), offsets)."""
    n_chunks, n_keys = counts.shape
    start = np.zeros(n_keys + 1, dtype=np.int64)
    offsets = np.empty((n_chunks, n_keys), dtype=np.int64)
    total = 0
    for key in range(n_keys):
        start[key] = total
        for c in range(n_chunks):
            offsets[c, key] = total
            total += counts[c, key]
    start[n_keys] = total
    return start, offsets


@variants
def _scan_cells(xs, fixed, skin, dims, cell_start, cell_list, coord, buf, counts):
    """Candidates j > i of every grain i within r_i + r_j + skin, except pairs of two fixed spheres.

    The grains are visited in cell order; ``xs`` holds their (x, y, z, r) in that order, so that the grains
    of each neighbour block are read contiguously (the three cells of a z-column form one block of
    ``cell_list``). Each grain writes only ``counts[i]`` and ``buf[i]``, and the loop is over grains rather
    than cells, so that threads share the work evenly however the grains are spread in space. Rows longer than
    ``buf``'s width are counted but not stored (the caller rescans with a wider buffer).
    """
    cap = buf.shape[1]
    n = xs.shape[0]
    for p in prange(n):
        i = cell_list[p]
        cx0 = coord[i, 0]
        cy0 = coord[i, 1]
        cz0 = coord[i, 2]
        cz_lo = max(cz0 - 1, 0)
        cz_hi = min(cz0 + 1, dims[2] - 1)
        x0 = xs[p, 0]
        x1 = xs[p, 1]
        x2 = xs[p, 2]
        ri = xs[p, 3] + skin
        mobile_i = not fixed[i]
        cnt = 0
        for cx in range(max(cx0 - 1, 0), min(cx0 + 2, dims[0])):
            for cy in range(max(cy0 - 1, 0), min(cy0 + 2, dims[1])):
                q0 = cell_start[(cx * dims[1] + cy) * dims[2] + cz_lo]
                q1 = cell_start[(cx * dims[1] + cy) * dims[2] + cz_hi + 1]
                for q in range(q0, q1):
                    j = cell_list[q]
                    dx = x0 - xs[q, 0]
                    dy = x1 - xs[q, 1]
                    dz = x2 - xs[q, 2]
                    cut = ri + xs[q, 3]
                    # branch-free: every candidate is written to the next free slot, which only a hit keeps
                    # (a row that outgrows the buffer overwrites its last slot and is rescanned anyway)
                    hit = (dx * dx + dy * dy + dz * dz < cut * cut) & (j > i) & (mobile_i | (not fixed[j]))
                    buf[i, min(cnt, cap - 1)] = j
                    cnt += hit
        counts[i] = cnt


@variants
def _cell_ordered_copy(x, radius, cell_list, xs):
    """(x, y, z, r) of the grains in cell order."""
    for p in prange(cell_list.shape[0]):
        i = cell_list[p]
        xs[p, 0] = x[i, 0]
        xs[p, 1] = x[i, 1]
        xs[p, 2] = x[i, 2]
        xs[p, 3] = radius[i]


@variants
def _compact_rows(buf, counts, row_start, nbr):
    """Copy each grain's candidates into its CSR row, in ascending order (independent of the cell traversal)."""
    n = counts.shape[0]
    for i in prange(n):
        s = row_start[i]
        for a in range(counts[i]):
            v = buf[i, a]
            b = s + a - 1
            while b >= s and nbr[b] > v:
                nbr[b + 1] = nbr[b]
                b -= 1
            nbr[b + 1] = v


@variants(loops=False)
def counting_sort(keys, n_keys, n_chunks=1):
    """Stable counting sort of ``keys`` (int64, each in [0, n_keys)): returns (start (n_keys + 1,), order).

    ``order`` lists the indices k ascending by keys[k], equal keys in their order in ``keys``;
    ``order[start[key]:start[key + 1]]`` are those of ``key``. The keys are split into ``n_chunks`` pieces (the
    thread count; 1 for the serial variant) counted and scattered chunk by chunk; the result is the same for
    any count.
    """
    counts = np.zeros((max(n_chunks, 1), n_keys), dtype=np.int64)
    order = np.empty(keys.shape[0], dtype=np.int64)
    _count_chunks(keys, counts)
    start, offsets = _chunk_offsets(counts)
    _fill_chunks(keys, offsets, order)
    return start, order


@variants(loops=False)
def build_cells(x, cell_size, n_chunks=1):
    """Counting-sort grains into cubic cells.

    Parameters
    ----------
    x : float64 (n, 3) positions [m]
    cell_size : float, smallest admissible cell width [m] (largest cut-off distance)
    n_chunks : int, pieces the sort is split into (the thread count); the result is the same for any thread or
        chunk count

    Returns
    -------
    lo : float64 (3,) grid origin [m]; width : float64, cell width [m]; dims : int64 (3,) cells per axis;
    cell_start : int64 (ncell + 1,); cell_list : int64 (n,) grain indices sorted by cell (ascending within a
    cell); cell_of : int64 (n,); coord : int64 (n, 3) cell coordinates of each grain
    """
    n = x.shape[0]
    lo = np.empty(3)
    hi = np.empty(3)
    for a in range(3):
        lo[a] = np.inf
        hi[a] = -np.inf
    for i in range(n):
        for a in range(3):
            if x[i, a] < lo[a]:
                lo[a] = x[i, a]
            if x[i, a] > hi[a]:
                hi[a] = x[i, a]
    if n == 0:
        lo[:] = 0.0
        hi[:] = 0.0
    width = cell_size
    dims = np.ones(3, dtype=np.int64)
    # A stray grain far from the rest must not make the grid huge: widen the cells until the grid has at
    # most a few cells per grain (wider cells are always correct, only slower).
    max_cells = 4 * n + 64
    while True:
        total = 1
        for a in range(3):
            dims[a] = max(1, int((hi[a] - lo[a]) / width) + 1)
            total *= dims[a]
        if total <= max_cells:
            break
        width *= 1.25
    ncell = dims[0] * dims[1] * dims[2]
    cell_of = np.empty(n, dtype=np.int64)
    coord = np.empty((n, 3), dtype=np.int64)
    _assign_cells(x, lo, width, dims, cell_of, coord)
    cell_start, cell_list = counting_sort(cell_of, ncell, n_chunks)
    return lo, width, dims, cell_start, cell_list, cell_of, coord


ROW_CAPACITY = 32  # neighbours stored per grain in the first scan; a denser row triggers one wider rescan


@variants(loops=False)
def build_half_list(x, radius, fixed, skin, n_chunks=1):
    """Verlet half list of all pairs i < j with |x_i − x_j| < r_i + r_j + skin [m], but for pairs of two
    fixed spheres (``fixed``, (n,) bool), which never interact.

    ``n_chunks`` is the number of pieces the cell sort is split into (the thread count; the list is the same
    for any). Returns ``row_start`` (n+1,) and ``nbr`` (m,), both int64.
    """
    n = x.shape[0]
    rmax = 0.0
    for i in range(n):
        rmax = max(rmax, radius[i])
    lo, width, dims, cell_start, cell_list, cell_of, coord = build_cells(x, 2.0 * rmax + skin, n_chunks)
    xs = np.empty((n, 4))
    _cell_ordered_copy(x, radius, cell_list, xs)
    counts = np.zeros(n, dtype=np.int64)
    cap = ROW_CAPACITY
    while True:
        buf = np.empty((n, cap), dtype=np.int64)
        _scan_cells(xs, fixed, skin, dims, cell_start, cell_list, coord, buf, counts)
        longest = counts.max() if n > 0 else 0
        if longest <= cap:
            break
        cap = longest
    row_start = np.zeros(n + 1, dtype=np.int64)
    for i in range(n):
        row_start[i + 1] = row_start[i] + counts[i]
    nbr = np.empty(row_start[n], dtype=np.int64)
    _compact_rows(buf, counts, row_start, nbr)
    return row_start, nbr


@variants(loops=False)
def transpose_list(n, row_start, nbr, n_chunks=1):
    """For each grain j, the pair indices k (ascending) with nbr[k] == j: returns (trow_start, tpair).

    A stable counting sort of the pairs by second member, split into ``n_chunks`` pieces of pairs (the thread
    count); the same result for any thread or chunk count.
    """
    return counting_sort(nbr, n, n_chunks)


@variants
def carry_history(row_start, nbr, old_row_start, old_nbr, old_xi, new_to_old):
    """Tangential history of the new list, copied from the old one pair by pair.

    ``new_to_old[i]`` is the old index of new grain i (−1 for a grain that did not exist). The spring ξ of a
    pair is the displacement of its first grain relative to its second, so it changes sign when the order of
    the two grains changes. Pairs absent from the old list start with ξ = 0.
    """
    n = row_start.shape[0] - 1
    xi = np.zeros((nbr.shape[0], 3))
    for i in prange(n):
        oi = new_to_old[i]
        if oi < 0:
            continue
        for k in range(row_start[i], row_start[i + 1]):
            oj = new_to_old[nbr[k]]
            if oj < 0:
                continue
            a = min(oi, oj)
            b = max(oi, oj)
            sign = 1.0 if oi < oj else -1.0
            for ko in range(old_row_start[a], old_row_start[a + 1]):
                if old_nbr[ko] == b:
                    xi[k, 0] = sign * old_xi[ko, 0]
                    xi[k, 1] = sign * old_xi[ko, 1]
                    xi[k, 2] = sign * old_xi[ko, 2]
                    break
    return xi

