"""Per-step kernels: contact law, wall contacts, rolling resistance and velocity-Verlet integration.

Every function here is a numba kernel over flat arrays. Each parallel loop writes only the entries of its own
grain or its own pair and sums in a fixed order, so a run is bitwise identical for any number of threads.

One step (velocity Verlet as LIGGGHTS' ``nve/sphere``; the dashpots see end-of-step velocities predicted from
the half-step ones, see ``pair_contacts``):

1. ``drift``: v += ½ dt F/m, ω += ½ dt T/I, x += dt v; count grains that moved more than skin/2.
2. (driver) rebuild the neighbour list if any did, carrying the tangential history over.
3. ``pair_contacts``: normal spring-dashpot, tangential history spring with Coulomb cap, per pair; per grain,
   gravity plus the forces of its own row.
4. ``gather_and_walls``: add the forces of the pairs in which the grain is second, and the wall contacts.
5. ``rolling_shares``: per grain, the sums that regularise the rolling torques (article Eq. 1, see below),
   and the rolling torques of its wall contacts (skipped when μ_r = μ_r,w = 0).
6. ``kick``: add the pair rolling torques (``pair_rolling_torque``), v += ½ dt F/m, ω += ½ dt T/I, check for
   NaN.

Contact law (SPEC §1). Pair normal n points from j to i, overlap δ = r_i + r_j − |x_i − x_j|.
The tangential force acts at the contact point: lever arms a_i = r_i − δ/2, a_j = r_j − δ/2 for a pair (they
add up to the centre distance, so angular momentum is conserved exactly) and r_i − δ for a wall, whose surface
is the contact point. Rigid-body closed forms neglect δ/r and agree to that order.

Contact onset and end within a step: the dashpot force jumps to −γ_n v_n as soon as δ > 0, so evaluating it
over the whole step in which a contact begins (or ends) gives an impulse error of first order in dt (about
3 % on the restitution at c = 0.2, dt = t_c/100). The dashpot and the tangential spring increment of a
contact's first and last evaluation are weighted by the time the contact actually acts in the kick windows
(:func:`step_fraction_in_contact`), which makes the impulse second-order accurate again.

* normal: F_n = k_n δ − γ_n v_n, γ_n = 2 ζ sqrt(k_n m_eff); optionally clamped at F_n ≥ 0.
* tangential: ξ is rotated into the current tangent plane (keeping its length), incremented by v_t dt;
  F_t = −k_t ξ − γ_t v_t with γ_t = α_t γ_n; if |F_t| > μ_s |F_n| then F_t is scaled onto the cap and
  ξ = −(F_t + γ_t v_t)/k_t so that the spring sits on it (Luding 2008). ξ is reset when the contact opens.
* rolling: M_r = −μ_r (k_n δ) r̃ ω_rel/|ω_rel|, r̃ = r_i r_j/(r_i+r_j) (wall: r̃ = r_i); as in LIGGGHTS'
  ``cdt`` model the elastic part k_n δ of the normal force is used, so that the torque never changes sign
  with the dashpot.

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
5e-6 m/s at dt = 1e-5 s, growing with dt; the xfail test in tests/test_engine.py). As in the article's
Eq. 1 (and unlike LIGGGHTS' ``cdt``, which drops the component along the normal), the full ω_rel is
resisted, spin about the contact normal included: otherwise a grain alone on the floor keeps spinning for
ever.

Contact parameters ``cp`` (float64 array):
0 k_n [N/m], 1 k_t [N/m], 2 ζ particle–particle, 3 ζ particle–wall, 4 μ_s, 5 μ_r, 6 μ_s,w, 7 μ_r,w,
8 α_t, 9 clamp (0/1), 10 largest admissible overlap as a fraction of the smaller radius.

Error codes written to ``err[0]`` (with step in err[1], grain in err[2], other grain or wall in err[3] and the
offending value in errval[0]): 1 non-finite velocity, 2 particle–particle overlap too large, 3 particle–wall
overlap too large.
"""
from __future__ import annotations

import math
import types

import numpy as np
from numba import njit, prange

from .neighbours import build_half_list, carry_history, transpose_list

# parameter slots of cp
K_N, K_T, ZETA_PP, ZETA_PW, MU_S, MU_R, MU_S_W, MU_R_W, ALPHA_T, CLAMP, MAX_OVERLAP = range(11)
N_CONTACT_PARAMS = 11

ERR_NAN, ERR_OVERLAP_PAIR, ERR_OVERLAP_WALL = 1, 2, 3
PLANE, BOX = 0, 1


@njit(cache=True, inline="always")
def _cross(a0, a1, a2, b0, b1, b2):
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@njit(cache=True, inline="always")
def step_fraction_in_contact(delta, vn, dt):
    """Weight [-] of the dashpot in a force evaluation at the first (or last) step of a contact.

    A force evaluated at step end t_k acts through the two half kicks on [t_k − dt/2, t_k + dt/2]. A contact
    of overlap ``delta`` [m] opening or closing at rate |vn| [m/s] began τ = δ/|v_n| before t_k (or ends that
    long after it). If τ < dt this is the contact's first (last) evaluation: it covers ½ dt + τ of its own
    window, and the previous (next) evaluation, which saw no contact, missed τ − ½ dt of its window when
    τ > ½ dt, so the weight is ½ + τ/dt (between ½ and 3/2). Later evaluations weigh 1.
    """
    rate = abs(vn) * dt
    return 0.5 + delta / rate if delta < rate else 1.0


@njit(cache=True, inline="always")
def tangential_force(xi, k, vt0, vt1, vt2, n0, n1, n2, fn, k_t, gamma_t, mu, dt):
    """Update the tangential spring ξ of contact k in place and return the tangential force (3 floats) [N].

    ξ [m] is first rotated into the tangent plane of normal n (length kept), then incremented by v_t dt.
    """
    x0, x1, x2 = xi[k, 0], xi[k, 1], xi[k, 2]
    old = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
    if old > 0.0:
        dn = x0 * n0 + x1 * n1 + x2 * n2
        x0 -= dn * n0
        x1 -= dn * n1
        x2 -= dn * n2
        new = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
        if new > 0.0:
            s = old / new
            x0 *= s
            x1 *= s
            x2 *= s
    x0 += vt0 * dt
    x1 += vt1 * dt
    x2 += vt2 * dt
    f0 = -k_t * x0 - gamma_t * vt0
    f1 = -k_t * x1 - gamma_t * vt1
    f2 = -k_t * x2 - gamma_t * vt2
    ft = math.sqrt(f0 * f0 + f1 * f1 + f2 * f2)
    cap = mu * abs(fn)
    if ft > cap:
        s = cap / ft if ft > 0.0 else 0.0
        f0 *= s
        f1 *= s
        f2 *= s
        x0 = -(f0 + gamma_t * vt0) / k_t
        x1 = -(f1 + gamma_t * vt1) / k_t
        x2 = -(f2 + gamma_t * vt2) / k_t
    xi[k, 0] = x0
    xi[k, 1] = x1
    xi[k, 2] = x2
    return f0, f1, f2


def drift(x, v, w, f, tq, inv_m, inv_I, dt, x_ref, half_skin):
    """First half kick and drift; returns how many grains moved more than half the skin since the last build."""
    n = x.shape[0]
    moved = 0
    lim2 = half_skin * half_skin
    for i in prange(n):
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


def pair_contacts(x, v, w, f, tq, radius, mass, inv_m, inv_I, gravity, row_start, nbr, xi, cp, dt, step, pf, pnxf,
                  pdelta, f_own, tq_own, cstart, cpair, cother, n_own, err, errval):
    """Normal and tangential forces of every listed pair.

    Velocities enter at the end of the step, predicted from the half-step ones with the previous forces
    (v + ½ dt F/m, ω + ½ dt T/I): the dashpots then act on a second-order accurate velocity, which keeps the
    returned restitution within 1 % at dt = t_c/20 even for c = 0.2 (with the bare half-step velocity the
    error is first order in dt, a few per cent there).

    Writes, per pair k: overlap ``pdelta[k]`` [m] (0: no contact) and, for pairs in contact only, the force on
    its first grain ``pf[k]`` [N] and n × F_t ``pnxf[k]`` [N] (the torques are −a_i n × F_t on i and
    −a_j n × F_t on j); readers look at ``pf`` and ``pnxf`` only where ``pdelta > 0``. A pair out of contact
    costs a distance and, once when its contact opens, the reset of its history; ``pdelta`` < 0 marks a pair
    whose state is unknown (fresh list), so that its history is reset too.

    Per grain i it also starts the sums that :func:`gather_and_walls` completes: ``f_own[i]`` = m_i g plus the
    forces of the contacts in its own row, ``tq_own[i]`` their torques, and the first ``n_own[i]`` entries of
    its compact contact list (``cpair``, ``cother`` from ``cstart[i]``).
    """
    n = x.shape[0]
    k_n = cp[K_N]
    k_t = cp[K_T]
    zeta = cp[ZETA_PP]
    mu = cp[MU_S]
    alpha_t = cp[ALPHA_T]
    clamp = cp[CLAMP] > 0.5
    max_ov = cp[MAX_OVERLAP]
    for i in prange(n):
        F0 = mass[i] * gravity[0]
        F1 = mass[i] * gravity[1]
        F2 = mass[i] * gravity[2]
        T0 = 0.0
        T1 = 0.0
        T2 = 0.0
        c = cstart[i]
        for k in range(row_start[i], row_start[i + 1]):
            j = nbr[k]
            dx = x[i, 0] - x[j, 0]
            dy = x[i, 1] - x[j, 1]
            dz = x[i, 2] - x[j, 2]
            d2 = dx * dx + dy * dy + dz * dz
            rsum = radius[i] + radius[j]
            if d2 >= rsum * rsum:
                if pdelta[k] != 0.0:
                    # the contact opened (or, after a list build, its state is unknown): reset its history
                    pdelta[k] = 0.0
                    xi[k, 0] = 0.0
                    xi[k, 1] = 0.0
                    xi[k, 2] = 0.0
                continue
            d = math.sqrt(d2)
            delta = rsum - d
            if delta > max_ov * min(radius[i], radius[j]):
                err[0] = ERR_OVERLAP_PAIR
                err[1] = step
                err[2] = i
                err[3] = j
                errval[0] = delta / min(radius[i], radius[j])
            inv_d = 1.0 / d if d > 0.0 else 0.0
            n0 = dx * inv_d
            n1 = dy * inv_d
            n2 = dz * inv_d
            a_i = radius[i] - 0.5 * delta
            a_j = radius[j] - 0.5 * delta
            hi = 0.5 * dt * inv_m[i]
            hj = 0.5 * dt * inv_m[j]
            gi = 0.5 * dt * inv_I[i]
            gj = 0.5 * dt * inv_I[j]
            wi0 = a_i * (w[i, 0] + gi * tq[i, 0]) + a_j * (w[j, 0] + gj * tq[j, 0])
            wi1 = a_i * (w[i, 1] + gi * tq[i, 1]) + a_j * (w[j, 1] + gj * tq[j, 1])
            wi2 = a_i * (w[i, 2] + gi * tq[i, 2]) + a_j * (w[j, 2] + gj * tq[j, 2])
            # relative velocity of the contact point of i with respect to that of j
            c0, c1, c2 = _cross(wi0, wi1, wi2, n0, n1, n2)
            vr0 = v[i, 0] + hi * f[i, 0] - v[j, 0] - hj * f[j, 0] - c0
            vr1 = v[i, 1] + hi * f[i, 1] - v[j, 1] - hj * f[j, 1] - c1
            vr2 = v[i, 2] + hi * f[i, 2] - v[j, 2] - hj * f[j, 2] - c2
            vn = vr0 * n0 + vr1 * n1 + vr2 * n2
            m_eff = mass[i] * mass[j] / (mass[i] + mass[j])
            part = step_fraction_in_contact(delta, vn, dt)
            gamma_n = 2.0 * zeta * math.sqrt(k_n * m_eff) * part
            fn = k_n * delta - gamma_n * vn
            if clamp and fn < 0.0:
                fn = 0.0
            f0, f1, f2 = tangential_force(xi, k, vr0 - vn * n0, vr1 - vn * n1, vr2 - vn * n2, n0, n1, n2,
                                          fn, k_t, alpha_t * gamma_n, mu, dt * part)
            p0 = fn * n0 + f0
            p1 = fn * n1 + f1
            p2 = fn * n2 + f2
            pf[k, 0] = p0
            pf[k, 1] = p1
            pf[k, 2] = p2
            t0, t1, t2 = _cross(n0, n1, n2, f0, f1, f2)
            pnxf[k, 0] = t0
            pnxf[k, 1] = t1
            pnxf[k, 2] = t2
            pdelta[k] = delta
            F0 += p0
            F1 += p1
            F2 += p2
            T0 -= a_i * t0
            T1 -= a_i * t1
            T2 -= a_i * t2
            cpair[c] = k
            cother[c] = j
            c += 1
        f_own[i, 0] = F0
        f_own[i, 1] = F1
        f_own[i, 2] = F2
        tq_own[i, 0] = T0
        tq_own[i, 1] = T1
        tq_own[i, 2] = T2
        n_own[i] = c - cstart[i]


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


def gather_and_walls(x, v, w, tq, radius, mass, inv_I, trow_start, tpair, owner, pf, pnxf, pdelta, f_own, tq_own,
                     n_own, wall_type, wall_geom, wall_active, near_walls, n_near, wxi, wdelta, cp, dt, step,
                     f, tq_other, wstar, cstart, cpair, cother, n_pair_contacts, err, errval):
    """Total force and non-rolling torque of every grain, and its rotation predicted for the next step.

    Completes the sums begun by :func:`pair_contacts` (gravity and the grain's own row) with the pairs in which
    it is the second grain, in list order, and adds the contacts with every active wall that was
    within r + skin at the last list build (``near_walls[i, :n_near[i]]``; no other wall can be reached before
    the next one). Writes ``tq_other`` (torque without rolling resistance) [N m], ``wstar`` = ω + dt T_other/I
    [rad/s], from which the rolling torques are regularised, and the grain's pair contacts of this step as a
    compact list for the rolling passes: ``cpair[cstart[i] + c]`` is the pair index k (own row) or −(k + 1)
    (k in the transposed row), ``cother`` the other grain, for c < ``n_pair_contacts[i]``.
    """
    n = x.shape[0]
    nw = wall_type.shape[0]
    k_n = cp[K_N]
    k_t = cp[K_T]
    zeta_w = cp[ZETA_PW]
    mu_w = cp[MU_S_W]
    alpha_t = cp[ALPHA_T]
    clamp = cp[CLAMP] > 0.5
    max_ov = cp[MAX_OVERLAP]
    for i in prange(n):
        r = radius[i]
        m = mass[i]
        # end-of-step velocity predicted with the previous force (see pair_contacts)
        h = 0.5 * dt / m
        g = 0.5 * dt * inv_I[i]
        u0 = v[i, 0] + h * f[i, 0]
        u1 = v[i, 1] + h * f[i, 1]
        u2 = v[i, 2] + h * f[i, 2]
        o0 = w[i, 0] + g * tq[i, 0]
        o1 = w[i, 1] + g * tq[i, 1]
        o2 = w[i, 2] + g * tq[i, 2]
        F0 = f_own[i, 0]
        F1 = f_own[i, 1]
        F2 = f_own[i, 2]
        T0 = tq_own[i, 0]
        T1 = tq_own[i, 1]
        T2 = tq_own[i, 2]
        c = cstart[i] + n_own[i]
        for t in range(trow_start[i], trow_start[i + 1]):
            k = tpair[t]
            if pdelta[k] > 0.0:
                a = r - 0.5 * pdelta[k]
                F0 -= pf[k, 0]
                F1 -= pf[k, 1]
                F2 -= pf[k, 2]
                T0 -= a * pnxf[k, 0]
                T1 -= a * pnxf[k, 1]
                T2 -= a * pnxf[k, 2]
                cpair[c] = -(k + 1)
                cother[c] = owner[k]
                c += 1
        n_pair_contacts[i] = c - cstart[i]
        for q in range(n_near[i]):
            wi = near_walls[i, q]
            delta = 0.0
            if wall_active[wi]:
                delta, n0, n1, n2, dist = wall_geometry(wall_type, wall_geom, wi, x[i, 0], x[i, 1], x[i, 2], r)
            if delta <= 0.0:
                if wdelta[i, wi] != 0.0:  # the contact opened: reset its history
                    wdelta[i, wi] = 0.0
                    wxi[i, wi, 0] = 0.0
                    wxi[i, wi, 1] = 0.0
                    wxi[i, wi, 2] = 0.0
                continue
            if delta > max_ov * r:
                err[0] = ERR_OVERLAP_WALL
                err[1] = step
                err[2] = i
                err[3] = wi
                errval[0] = delta / r
            a = min(max(dist, 0.0), r)
            c0, c1, c2 = _cross(a * o0, a * o1, a * o2, n0, n1, n2)
            vr0 = u0 - c0
            vr1 = u1 - c1
            vr2 = u2 - c2
            vn = vr0 * n0 + vr1 * n1 + vr2 * n2
            part = step_fraction_in_contact(delta, vn, dt)
            gamma_n = 2.0 * zeta_w * math.sqrt(k_n * m) * part
            fn = k_n * delta - gamma_n * vn
            if clamp and fn < 0.0:
                fn = 0.0
            f0, f1, f2 = tangential_force(wxi[i], wi, vr0 - vn * n0, vr1 - vn * n1, vr2 - vn * n2,
                                          n0, n1, n2, fn, k_t, alpha_t * gamma_n, mu_w, dt * part)
            F0 += fn * n0 + f0
            F1 += fn * n1 + f1
            F2 += fn * n2 + f2
            t0, t1, t2 = _cross(n0, n1, n2, f0, f1, f2)
            T0 -= a * t0
            T1 -= a * t1
            T2 -= a * t2
            wdelta[i, wi] = delta
        f[i, 0] = F0
        f[i, 1] = F1
        f[i, 2] = F2
        tq_other[i, 0] = T0
        tq_other[i, 1] = T1
        tq_other[i, 2] = T2
        wstar[i, 0] = w[i, 0] + dt * T0 * inv_I[i]
        wstar[i, 1] = w[i, 1] + dt * T1 * inv_I[i]
        wstar[i, 2] = w[i, 2] + dt * T2 * inv_I[i]


def rolling_shares(wstar, radius, inv_I, cstart, cother, n_pair_contacts, near_walls, n_near, wdelta, cp, dt,
                   qsum, tq_wall_roll):
    """Per grain: the sum Q_i of |ω*_rel| over its contacts, and the rolling torques of its wall contacts.

    ω* = ω + dt T_other/I (``wstar``, from :func:`gather_and_walls`) is the rotation predicted for the next
    step without rolling resistance.
    """
    n = wstar.shape[0]
    mu_r = cp[MU_R]
    mur_w = cp[MU_R_W]
    k_n = cp[K_N]
    for i in prange(n):
        p0 = wstar[i, 0]
        p1 = wstar[i, 1]
        p2 = wstar[i, 2]
        total = 0.0
        if mu_r > 0.0:
            for c in range(cstart[i], cstart[i] + n_pair_contacts[i]):
                j = cother[c]
                total += math.sqrt((p0 - wstar[j, 0]) ** 2 + (p1 - wstar[j, 1]) ** 2 + (p2 - wstar[j, 2]) ** 2)
        pmag = math.sqrt(p0 * p0 + p1 * p1 + p2 * p2)
        n_wall = 0
        if mur_w > 0.0:
            for q in range(n_near[i]):
                if wdelta[i, near_walls[i, q]] > 0.0:
                    n_wall += 1
        total += n_wall * pmag
        qsum[i] = total
        R0 = 0.0
        R1 = 0.0
        R2 = 0.0
        if n_wall > 0 and pmag > 0.0:
            cap = pmag * pmag / (dt * total * inv_I[i])
            for q in range(n_near[i]):
                wi = near_walls[i, q]
                if wdelta[i, wi] > 0.0:
                    mag = min(mur_w * k_n * wdelta[i, wi] * radius[i], cap)
                    R0 -= mag * p0 / pmag
                    R1 -= mag * p1 / pmag
                    R2 -= mag * p2 / pmag
        tq_wall_roll[i, 0] = R0
        tq_wall_roll[i, 1] = R1
        tq_wall_roll[i, 2] = R2


@njit(cache=True, inline="always")
def pair_rolling_torque(wstar, radius, inv_I, qsum, pdelta, i, j, k, k_n, mu_r, dt):
    """Rolling torque [N m] on the first grain i of pair k (the second, j, gets the opposite).

    M = −min(μ_r k_n δ r̃, |ω*_rel|² / (dt (Q_i/I_i + Q_j/I_j))) ω*_rel/|ω*_rel| (module docstring).
    """
    p0 = wstar[i, 0] - wstar[j, 0]
    p1 = wstar[i, 1] - wstar[j, 1]
    p2 = wstar[i, 2] - wstar[j, 2]
    pmag = math.sqrt(p0 * p0 + p1 * p1 + p2 * p2)
    if pmag == 0.0:
        return 0.0, 0.0, 0.0
    r_eff = radius[i] * radius[j] / (radius[i] + radius[j])
    cap = pmag * pmag / (dt * (qsum[i] * inv_I[i] + qsum[j] * inv_I[j]))
    mag = min(mu_r * k_n * pdelta[k] * r_eff, cap)
    return -mag * p0 / pmag, -mag * p1 / pmag, -mag * p2 / pmag


def kick(v, w, f, tq, tq_other, tq_wall_roll, wstar, qsum, radius, inv_m, inv_I, cstart, cpair, cother,
         n_pair_contacts, pdelta, cp, dt, step, err, errval):
    """Assemble the torque of every grain (with its pair rolling torques) and apply the second half kick.

    Each pair's rolling torque is evaluated by both of its grains, with the same operands in the same order,
    so the two are exactly opposite and no per-pair array is needed. Flags non-finite velocities.
    """
    n = v.shape[0]
    k_n = cp[K_N]
    mu_r = cp[MU_R]
    for i in prange(n):
        T0 = tq_other[i, 0] + tq_wall_roll[i, 0]
        T1 = tq_other[i, 1] + tq_wall_roll[i, 1]
        T2 = tq_other[i, 2] + tq_wall_roll[i, 2]
        if mu_r > 0.0:
            for c in range(cstart[i], cstart[i] + n_pair_contacts[i]):
                k = cpair[c]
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


def near_wall_list(x, radius, wall_type, wall_geom, skin, near_walls, n_near):
    """Per grain, the walls (ascending) within ``skin`` [m] of its surface: ``near_walls[i, :n_near[i]]``."""
    n = x.shape[0]
    nw = wall_type.shape[0]
    for i in prange(n):
        c = 0
        for wi in range(nw):
            delta, n0, n1, n2, dist = wall_geometry(wall_type, wall_geom, wi, x[i, 0], x[i, 1], x[i, 2],
                                                    radius[i])
            if delta > -skin:
                near_walls[i, c] = wi
                c += 1
        n_near[i] = c


def pair_owner(row_start):
    """First grain of every pair of the half list, int64 (m,)."""
    n = row_start.shape[0] - 1
    owner = np.empty(row_start[n], dtype=np.int64)
    for i in prange(n):
        for k in range(row_start[i], row_start[i + 1]):
            owner[k] = i
    return owner


def _compiled(func, variant: str, parallel: bool):
    """``func`` compiled with or without numba threads, under its own name.

    numba names a kernel's cache files after the function's qualified name and first line, not after its
    compile options, so the two variants of one function get distinct qualified names; otherwise whichever
    was compiled first would be loaded for both.
    """
    copy = types.FunctionType(func.__code__, func.__globals__, f"{func.__name__}_{variant}", func.__defaults__,
                              func.__closure__)
    copy.__qualname__ = f"{func.__qualname__}_{variant}"
    copy.__doc__ = func.__doc__
    return njit(parallel=parallel, cache=True)(copy)


# Each per-step kernel is compiled twice: with numba threads for large systems, and serial for small ones,
# where starting the thread team every step would cost more than the work. Both sum in the same order and
# give bitwise identical results.
drift_threads = _compiled(drift, "threads", True)
drift_serial = _compiled(drift, "serial", False)
pair_contacts_threads = _compiled(pair_contacts, "threads", True)
pair_contacts_serial = _compiled(pair_contacts, "serial", False)
gather_and_walls_threads = _compiled(gather_and_walls, "threads", True)
gather_and_walls_serial = _compiled(gather_and_walls, "serial", False)
rolling_shares_threads = _compiled(rolling_shares, "threads", True)
rolling_shares_serial = _compiled(rolling_shares, "serial", False)
kick_threads = _compiled(kick, "threads", True)
kick_serial = _compiled(kick, "serial", False)
near_wall_list_threads = _compiled(near_wall_list, "threads", True)
near_wall_list_serial = _compiled(near_wall_list, "serial", False)
pair_owner_threads = _compiled(pair_owner, "threads", True)
pair_owner_serial = _compiled(pair_owner, "serial", False)


@njit(cache=True)
def advance(x, v, w, f, tq, radius, mass, inv_m, inv_I, gravity, cp,
            wall_type, wall_geom, wall_remove_at, wxi, wdelta,
            row_start, nbr, xi, x_ref, skin, time, dt, n_steps, first_step, parallel, n_chunks, err, errval):
    """Advance the system by up to ``n_steps`` steps of ``dt`` [s] from ``time`` [s].

    ``parallel`` selects the threaded kernels; ``n_chunks`` (the thread count) splits the list rebuild's
    counting sorts among them (the result does not depend on it). Stops early, with ``err[0] != 0``, at the
    first step that produces an error; the state is then that at the end of the failing step. Returns the
    number of steps done, the (possibly rebuilt) neighbour list and tangential history, and the number of list
    rebuilds.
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
    rebuilds = 0
    done = 0
    fresh = True  # the per-list arrays below are made at the first step
    for s in range(n_steps):
        step = first_step + s
        t_new = time + (s + 1) * dt
        for wi in range(nw):
            wall_active[wi] = t_new <= wall_remove_at[wi]
        if parallel:
            moved = drift_threads(x, v, w, f, tq, inv_m, inv_I, dt, x_ref, 0.5 * skin)
        else:
            moved = drift_serial(x, v, w, f, tq, inv_m, inv_I, dt, x_ref, 0.5 * skin)
        if moved > 0:
            new_row_start, new_nbr = build_half_list(x, radius, skin, parallel, n_chunks)
            xi = carry_history(new_row_start, new_nbr, row_start, nbr, xi, identity, parallel)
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
            trow_start, tpair = transpose_list(n, row_start, nbr, parallel, n_chunks)
            if parallel:
                owner = pair_owner_threads(row_start)
            else:
                owner = pair_owner_serial(row_start)
            cstart = row_start + trow_start
            cpair = np.empty(2 * m, dtype=np.int64)
            cother = np.empty(2 * m, dtype=np.int64)
            if parallel:
                near_wall_list_threads(x_ref, radius, wall_type, wall_geom, skin, near_walls, n_near)
            else:
                near_wall_list_serial(x_ref, radius, wall_type, wall_geom, skin, near_walls, n_near)
            fresh = False
        if parallel:
            pair_contacts_threads(x, v, w, f, tq, radius, mass, inv_m, inv_I, gravity, row_start, nbr, xi, cp, dt,
                                  step, pf, pnxf, pdelta, f_own, tq_own, cstart, cpair, cother, n_own, err, errval)
            gather_and_walls_threads(x, v, w, tq, radius, mass, inv_I, trow_start, tpair, owner, pf, pnxf, pdelta,
                                     f_own, tq_own, n_own, wall_type, wall_geom, wall_active, near_walls, n_near,
                                     wxi, wdelta, cp, dt, step, f, tq_other, wstar, cstart, cpair, cother,
                                     n_pair_contacts, err, errval)
            if rolling:
                rolling_shares_threads(wstar, radius, inv_I, cstart, cother, n_pair_contacts, near_walls, n_near,
                                       wdelta, cp, dt, qsum, tq_wall_roll)
            kick_threads(v, w, f, tq, tq_other, tq_wall_roll, wstar, qsum, radius, inv_m, inv_I, cstart, cpair,
                         cother, n_pair_contacts, pdelta, cp, dt, step, err, errval)
        else:
            pair_contacts_serial(x, v, w, f, tq, radius, mass, inv_m, inv_I, gravity, row_start, nbr, xi, cp, dt,
                                 step, pf, pnxf, pdelta, f_own, tq_own, cstart, cpair, cother, n_own, err, errval)
            gather_and_walls_serial(x, v, w, tq, radius, mass, inv_I, trow_start, tpair, owner, pf, pnxf, pdelta,
                                    f_own, tq_own, n_own, wall_type, wall_geom, wall_active, near_walls, n_near,
                                    wxi, wdelta, cp, dt, step, f, tq_other, wstar, cstart, cpair, cother,
                                    n_pair_contacts, err, errval)
            if rolling:
                rolling_shares_serial(wstar, radius, inv_I, cstart, cother, n_pair_contacts, near_walls, n_near,
                                      wdelta, cp, dt, qsum, tq_wall_roll)
            kick_serial(v, w, f, tq, tq_other, tq_wall_roll, wstar, qsum, radius, inv_m, inv_I, cstart, cpair,
                        cother, n_pair_contacts, pdelta, cp, dt, step, err, errval)
        done += 1
        if err[0] != 0:
            break
    return done, row_start, nbr, xi, rebuilds


@njit(cache=True)
def contact_state(x, radius, row_start, nbr, xi, wdelta, wxi, cp):
    """Elastic energy stored in the contacts [J], and the largest and mean overlap ratio δ/r_min [-] over the
    open contacts, pairs and walls together (0 and 0 without any)."""
    n = x.shape[0]
    k_n = cp[K_N]
    k_t = cp[K_T]
    energy = np.zeros(n)
    ratio = np.zeros(n)
    total = np.zeros(n)
    count = np.zeros(n, dtype=np.int64)
    for i in prange(n):
        e = 0.0
        worst = 0.0
        for k in range(row_start[i], row_start[i + 1]):
            j = nbr[k]
            d = math.sqrt((x[i, 0] - x[j, 0]) ** 2 + (x[i, 1] - x[j, 1]) ** 2 + (x[i, 2] - x[j, 2]) ** 2)
            delta = radius[i] + radius[j] - d
            if delta > 0.0:
                e += 0.5 * k_n * delta * delta
                e += 0.5 * k_t * (xi[k, 0] ** 2 + xi[k, 1] ** 2 + xi[k, 2] ** 2)
                r_ij = delta / min(radius[i], radius[j])
                worst = max(worst, r_ij)
                total[i] += r_ij
                count[i] += 1
        for wi in range(wdelta.shape[1]):
            if wdelta[i, wi] > 0.0:
                e += 0.5 * k_n * wdelta[i, wi] ** 2
                e += 0.5 * k_t * (wxi[i, wi, 0] ** 2 + wxi[i, wi, 1] ** 2 + wxi[i, wi, 2] ** 2)
                r_iw = wdelta[i, wi] / radius[i]
                worst = max(worst, r_iw)
                total[i] += r_iw
                count[i] += 1
        energy[i] = e
        ratio[i] = worst
    contacts = count.sum()
    if contacts == 0:
        return energy.sum(), 0.0, 0.0
    return energy.sum(), ratio.max(), total.sum() / contacts


