"""Velocity-Verlet integration and the stepping loop :func:`advance`.

One step (velocity Verlet as LIGGGHTS' ``nve/sphere``; the dashpots see end-of-step velocities predicted from
the half-step ones, see :func:`dem.kernels.forces.pair_contacts`):

1. :func:`drift`: v += ½ dt F/m, ω += ½ dt T/I, x += dt v; count grains that moved more than skin/2.
2. rebuild the neighbour list if any did, carrying the tangential history over.
3. ``pair_contacts``: normal and tangential forces per pair; per grain, gravity plus the forces of its own row.
4. ``gather_and_walls``: add the forces of the pairs in which the grain is second, and the wall contacts.
5. ``rolling_shares``: per grain, the sums that regularise the rolling torques, and the rolling torques of its
   wall contacts (skipped when μ_r = μ_r,w = 0).
6. :func:`kick`: add the pair rolling torques, v += ½ dt F/m, ω += ½ dt T/I, check for NaN.
"""
from __future__ import annotations

import math

import numpy as np
from numba import prange

from .contact_law import K_N, MU_R, MU_R_W, pair_rolling_torque
from .forces import ERR_NAN, gather_and_walls, pair_contacts, pair_owner, rolling_shares

SLEEP = False  # the sleeping flavour's switch (dem.kernels.variants; dem.kernels.forces)
from .neighbours import build_half_list, carry_history, transpose_list
from .variants import variants
from .walls import near_wall_list


@variants
def drift(x, v, w, f, tq, inv_m, inv_I, asleep, dt, x_ref, half_skin):
    """First half kick and drift; returns how many grains moved more than half the skin since the last build.
    A sleeping grain (``asleep``) is not moved."""
    n = x.shape[0]
    moved = 0
    lim2 = half_skin * half_skin
    for i in prange(n):
        if SLEEP:
            if asleep[i]:
                continue
        d2 = 0.0
        for a in range(3):
            v[i, a] += 0.5 * dt * f[i, a] * inv_m[i]
            w[i, a] += 0.5 * dt * tq[i, a] * inv_I[i]
            x[i, a] += dt * v[i, a]
            d = x[i, a] - x_ref[i, a]
            d2 += d * d
        if d2 > lim2:
            moved += 1
    return moved


@variants
def kick(v, w, f, tq, tq_other, tq_wall_roll, wstar, qsum, radius, inv_m, inv_I, asleep, cstart, cpair, cother,
         n_pair_contacts, pdelta, cp, dt, step, err, errval):
    """Assemble the torque of every grain (with its pair rolling torques) and apply the second half kick.

    Each pair's rolling torque is evaluated by both of its grains, with the same operands in the same order,
    so the two are exactly opposite and no per-pair array is needed. A contact with a fixed sphere takes μ_r,w.
    A fixed sphere (``inv_m = 0``) is skipped: it keeps v = ω = 0 and its last torque; so is a sleeping grain
    (``asleep``), whose v, ω, force and torque were set to zero when it fell asleep. Flags non-finite
    velocities.
    """
    n = v.shape[0]
    k_n = cp[K_N]
    mu_pp = cp[MU_R]
    mu_w = cp[MU_R_W]
    for i in prange(n):
        if inv_m[i] == 0.0 or (SLEEP and asleep[i]):
            continue
        T0 = tq_other[i, 0] + tq_wall_roll[i, 0]
        T1 = tq_other[i, 1] + tq_wall_roll[i, 1]
        T2 = tq_other[i, 2] + tq_wall_roll[i, 2]
        if mu_pp > 0.0 or mu_w > 0.0:
            for c in range(cstart[i], cstart[i] + n_pair_contacts[i]):
                k = cpair[c]
                mu_r = mu_pp if inv_I[cother[c]] > 0.0 else mu_w
                if mu_r == 0.0:
                    continue
                if k >= 0:
                    m0, m1, m2 = pair_rolling_torque(wstar, radius, inv_I, qsum, pdelta, i, cother[c], k, k_n,
                                                     mu_r, dt)
                    T0 += m0
                    T1 += m1
                    T2 += m2
                else:
                    m0, m1, m2 = pair_rolling_torque(wstar, radius, inv_I, qsum, pdelta, cother[c], i, -(k + 1),
                                                     k_n, mu_r, dt)
                    T0 -= m0
                    T1 -= m1
                    T2 -= m2
        tq[i, 0] = T0
        tq[i, 1] = T1
        tq[i, 2] = T2
        s = 0.0
        for a in range(3):
            v[i, a] += 0.5 * dt * f[i, a] * inv_m[i]
            w[i, a] += 0.5 * dt * tq[i, a] * inv_I[i]
            s += v[i, a] + w[i, a]
        if not math.isfinite(s):
            err[0] = ERR_NAN
            err[1] = step
            err[2] = i
            errval[0] = s


@variants
def wake_islands(asleep, island, calm_since, wake):
    """Wake every sleeping grain whose island is marked in ``wake`` (by :func:`dem.kernels.pair_contacts`), then
    clear the marks; returns how many grains woke. A woken grain starts from rest (its v, ω, force and torque
    were zeroed when it fell asleep), so waking adds no energy; its calm time starts again (``calm_since`` =
    inf)."""
    n = asleep.shape[0]
    woke = 0
    for i in prange(n):
        if asleep[i] and wake[island[i]]:
            asleep[i] = False
            island[i] = -1
            calm_since[i] = math.inf
            woke += 1
    for i in prange(wake.shape[0]):
        wake[i] = False
    return woke


@variants(loops=False)
def advance(x, v, w, f, tq, radius, mass, inv_m, inv_I, asleep, island, calm_since, gravity, cp,
            wall_type, wall_geom, wall_remove_at, wxi, wdelta, wall_first_contact, fixed_first_contact,
            row_start, nbr, xi, x_ref, skin, time, dt, n_steps, first_step, n_chunks, err, errval):
    """Advance the system by up to ``n_steps`` steps of ``dt`` [s] from ``time`` [s].

    ``advance.threads`` runs the threaded kernels, ``advance.serial`` the serial ones; ``n_chunks`` (the
    thread count, 1 for serial) splits the list rebuild's counting sorts among them (the result does not
    depend on it). Stops early, with ``err[0] != 0``, at the first step that produces an error; the state is
    then that at the end of the failing step.

    In the sleeping flavour (``advance.pick(parallel, True)``), grains marked ``asleep`` are neither moved nor
    evaluated against each other, and a contact with an awake grain wakes the sleeper's whole island
    (``island``, its label) at the end of that step (:func:`wake_islands`); the ordinary flavour ignores
    ``asleep``, ``island`` and ``calm_since`` and is the loop of an engine without sleep. Returns the number of
    steps done, the (possibly rebuilt) neighbour list and tangential history, the number of list rebuilds and the
    number of awake grain-steps (free grains not asleep, summed over the steps).
    """
    n = x.shape[0]
    m = nbr.shape[0]
    nw = wall_type.shape[0]
    pf = np.empty((m, 3))
    pnxf = np.empty((m, 3))
    pdelta = np.full(m, -1.0)  # state unknown: pair_contacts resets the history of pairs found apart
    tq_other = np.zeros((n, 3))
    tq_wall_roll = np.zeros((n, 3))
    wstar = np.zeros((n, 3))
    qsum = np.zeros(n)
    n_pair_contacts = np.zeros(n, dtype=np.int64)
    f_own = np.zeros((n, 3))
    tq_own = np.zeros((n, 3))
    n_own = np.zeros(n, dtype=np.int64)
    near_walls = np.empty((n, nw), dtype=np.int64)
    n_near = np.zeros(n, dtype=np.int64)
    wall_active = np.ones(nw, dtype=np.bool_)
    rolling = cp[MU_R] > 0.0 or cp[MU_R_W] > 0.0
    identity = np.arange(n)
    fixed = inv_m == 0.0  # fixed spheres: infinite mass
    wake = np.zeros(n, dtype=np.bool_)  # per island label: marked to wake
    n_awake = 0
    for i in range(n):
        if not (fixed[i] or asleep[i]):
            n_awake += 1
    awake_steps = 0
    rebuilds = 0
    done = 0
    fresh = True  # the per-list arrays below are made at the first step
    for s in range(n_steps):
        step = first_step + s
        t_new = time + (s + 1) * dt
        for wi in range(nw):
            wall_active[wi] = t_new <= wall_remove_at[wi]
        moved = drift(x, v, w, f, tq, inv_m, inv_I, asleep, dt, x_ref, 0.5 * skin)
        if moved > 0:
            new_row_start, new_nbr = build_half_list(x, radius, fixed, skin, n_chunks)
            xi = carry_history(new_row_start, new_nbr, row_start, nbr, xi, identity)
            row_start = new_row_start
            nbr = new_nbr
            m = nbr.shape[0]
            pf = np.empty((m, 3))
            pnxf = np.empty((m, 3))
            pdelta = np.full(m, -1.0)
            x_ref[:, :] = x
            rebuilds += 1
            fresh = True
        if fresh:
            # walls within the skin at the list build (x_ref): no other wall can be reached before the next one
            trow_start, tpair = transpose_list(n, row_start, nbr, n_chunks)
            owner = pair_owner(row_start)
            cstart = row_start + trow_start
            cpair = np.empty(2 * m, dtype=np.int64)
            cother = np.empty(2 * m, dtype=np.int64)
            near_wall_list(x_ref, radius, fixed, wall_type, wall_geom, skin, near_walls, n_near)
            fresh = False
        pair_contacts(x, v, w, f, tq, radius, mass, inv_m, inv_I, asleep, island, wake, gravity, row_start, nbr, xi,
                      cp, dt, step, pf, pnxf, pdelta, f_own, tq_own, cstart, cpair, cother, n_own, fixed_first_contact,
                      t_new, err, errval)
        gather_and_walls(x, v, w, tq, radius, mass, inv_I, asleep, trow_start, tpair, owner, pf, pnxf, pdelta, f_own,
                         tq_own, n_own, wall_type, wall_geom, wall_active, near_walls, n_near, wxi, wdelta,
                         wall_first_contact, t_new, cp, dt, step, f, tq_other, wstar, cstart, cpair, cother,
                         n_pair_contacts, err, errval)
        if rolling:
            rolling_shares(wstar, radius, inv_I, asleep, cstart, cother, n_pair_contacts, near_walls, n_near, wdelta,
                           cp, dt, qsum, tq_wall_roll)
        kick(v, w, f, tq, tq_other, tq_wall_roll, wstar, qsum, radius, inv_m, inv_I, asleep, cstart, cpair, cother,
             n_pair_contacts, pdelta, cp, dt, step, err, errval)
        awake_steps += n_awake
        if SLEEP:
            n_awake += wake_islands(asleep, island, calm_since, wake)
        done += 1
        if err[0] != 0:
            break
    return done, row_start, nbr, xi, rebuilds, awake_steps
