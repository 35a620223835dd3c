"""Force passes of one step: pair contacts, their gathering with the wall contacts, and the rolling shares.

Each parallel loop writes only the entries of its own grain or its own pair and sums in a fixed order, so a
run is bitwise identical for any number of threads. The contact law itself is in
:mod:`dem.kernels.contact_law`; these passes apply it to the listed pairs and the nearby walls.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .contact_law import (ALPHA_T, CLAMP, K_N, K_T, MAX_OVERLAP, MU_R, MU_R_W, MU_S, MU_S_W, ZETA_PP, ZETA_PW,
                          cross, normal_force, rolling_torque_magnitude, tangential_force)
from .variants import variants
from .walls import wall_geometry

ERR_NAN, ERR_OVERLAP_PAIR, ERR_OVERLAP_WALL = 1, 2, 3
# sleeping grains: the kernels reading it are compiled with it False and True (dem.kernels.variants); the code
# under ``if SLEEP:`` exists only in the sleeping flavour
SLEEP = False


@variants
def pair_contacts(x, v, w, f, tq, radius, mass, inv_m, inv_I, asleep, island, wake, gravity, row_start, nbr, xi, cp,
                  dt, step, pf, pnxf, pdelta, f_own, tq_own, cstart, cpair, cother, n_own, fixed_first_contact, t_now,
                  err, errval):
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

    A fixed sphere (``inv_m = 0``: infinite mass, never moved) meets a grain as a wall does: m_eff is the
    grain's mass and the wall values ζ_pw and μ_s,w apply (two fixed spheres are never listed together). A
    fixed sphere overlapped for the first time gets ``fixed_first_contact[sphere] = t_now``, the time of this
    force evaluation [s] (the grain's thread writes it; every thread writes the same value, so their order does
    not matter).

    Sleeping grains (``asleep``; :meth:`dem.Simulation.update_sleep`) do not move: a pair of two of them, or of
    one and a fixed sphere, is not evaluated and keeps its tangential history (``pdelta[k] = -1``, state
    unknown, so that no reader takes its force and the history is reset if the pair is found apart once it is
    evaluated again). A pair of a sleeping grain and an awake one is evaluated as any other, and if it is in
    contact the sleeping grain's island is marked to wake (``wake[island[sleeper]] = True``, after the step;
    every thread writes the same value).

    Per grain i it also starts the sums that :func:`gather_and_walls` completes: ``f_own[i]`` = m_i g plus the
    forces of the contacts in its own row, ``tq_own[i]`` their torques, and the first ``n_own[i]`` entries of
    its compact contact list (``cpair``, ``cother`` from ``cstart[i]``).
    """
    n = x.shape[0]
    k_n = cp[K_N]
    k_t = cp[K_T]
    zeta_pp = cp[ZETA_PP]
    zeta_pw = cp[ZETA_PW]
    mu_pp = cp[MU_S]
    mu_w = cp[MU_S_W]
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
            if SLEEP:
                if (asleep[i] or asleep[j]) and (asleep[i] or inv_m[i] == 0.0) and (asleep[j] or inv_m[j] == 0.0):
                    pdelta[k] = -1.0  # both at rest for good: not evaluated, history kept
                    continue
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
            if SLEEP:
                if asleep[i]:
                    wake[island[i]] = True
                elif asleep[j]:
                    wake[island[j]] = True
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
            c0, c1, c2 = cross(wi0, wi1, wi2, n0, n1, n2)
            vr0 = v[i, 0] + hi * f[i, 0] - v[j, 0] - hj * f[j, 0] - c0
            vr1 = v[i, 1] + hi * f[i, 1] - v[j, 1] - hj * f[j, 1] - c1
            vr2 = v[i, 2] + hi * f[i, 2] - v[j, 2] - hj * f[j, 2] - c2
            vn = vr0 * n0 + vr1 * n1 + vr2 * n2
            if inv_m[i] == 0.0 or inv_m[j] == 0.0:  # a grain against a fixed sphere
                # (two branches, not one index variable: the loop's i and a listed j would unify to a float)
                if inv_m[i] == 0.0:
                    m_eff = mass[j]
                    if fixed_first_contact[i] > t_now:
                        fixed_first_contact[i] = t_now
                else:
                    m_eff = mass[i]
                    if fixed_first_contact[j] > t_now:
                        fixed_first_contact[j] = t_now
                zeta = zeta_pw
                mu = mu_w
            else:
                m_eff = mass[i] * mass[j] / (mass[i] + mass[j])
                zeta = zeta_pp
                mu = mu_pp
            fn, gamma_n, part = normal_force(k_n, zeta, m_eff, delta, vn, dt, clamp)
            f0, f1, f2 = tangential_force(xi, k, vr0 - vn * n0, vr1 - vn * n1, vr2 - vn * n2, n0, n1, n2,
                                          fn, k_t, alpha_t * gamma_n, mu, dt * part)
            p0 = fn * n0 + f0
            p1 = fn * n1 + f1
            p2 = fn * n2 + f2
            pf[k, 0] = p0
            pf[k, 1] = p1
            pf[k, 2] = p2
            t0, t1, t2 = cross(n0, n1, n2, f0, f1, f2)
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


@variants
def gather_and_walls(x, v, w, tq, radius, mass, inv_I, asleep, trow_start, tpair, owner, pf, pnxf, pdelta, f_own,
                     tq_own, n_own, wall_type, wall_geom, wall_active, near_walls, n_near, wxi, wdelta,
                     wall_first_contact, t_now, cp, dt, step, f, tq_other, wstar, cstart, cpair, cother,
                     n_pair_contacts, err, errval):
    """Total force and non-rolling torque of every grain, and its rotation predicted for the next step.

    Completes the sums begun by :func:`pair_contacts` (gravity and the grain's own row) with the pairs in which
    it is the second grain, in list order, and adds the contacts with every active wall that was
    within r + skin at the last list build (``near_walls[i, :n_near[i]]``; no other wall can be reached before
    the next one). Writes ``tq_other`` (torque without rolling resistance) [N m], ``wstar`` = ω + dt T_other/I
    [rad/s], from which the rolling torques are regularised, and the grain's pair contacts of this step as a
    compact list for the rolling passes: ``cpair[cstart[i] + c]`` is the pair index k (own row) or −(k + 1)
    (k in the transposed row), ``cother`` the other grain, for c < ``n_pair_contacts[i]``. A wall overlapped
    for the first time gets ``wall_first_contact[wall] = t_now``, the time of this force evaluation [s] (every
    thread writes the same value, so the order of the threads does not matter). A sleeping grain gets zero force,
    torque and ω*, no contact list, and its wall contacts are not evaluated (their history is kept).
    """
    n = x.shape[0]
    k_n = cp[K_N]
    k_t = cp[K_T]
    zeta_w = cp[ZETA_PW]
    mu_w = cp[MU_S_W]
    alpha_t = cp[ALPHA_T]
    clamp = cp[CLAMP] > 0.5
    max_ov = cp[MAX_OVERLAP]
    for i in prange(n):
        if SLEEP:
            if asleep[i]:
                for a in range(3):
                    f[i, a] = 0.0
                    tq_other[i, a] = 0.0
                    wstar[i, a] = 0.0
                n_pair_contacts[i] = 0
                continue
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
            c0, c1, c2 = cross(a * o0, a * o1, a * o2, n0, n1, n2)
            vr0 = u0 - c0
            vr1 = u1 - c1
            vr2 = u2 - c2
            vn = vr0 * n0 + vr1 * n1 + vr2 * n2
            fn, gamma_n, part = normal_force(k_n, zeta_w, m, delta, vn, dt, clamp)
            f0, f1, f2 = tangential_force(wxi[i], wi, vr0 - vn * n0, vr1 - vn * n1, vr2 - vn * n2,
                                          n0, n1, n2, fn, k_t, alpha_t * gamma_n, mu_w, dt * part)
            F0 += fn * n0 + f0
            F1 += fn * n1 + f1
            F2 += fn * n2 + f2
            t0, t1, t2 = cross(n0, n1, n2, f0, f1, f2)
            T0 -= a * t0
            T1 -= a * t1
            T2 -= a * t2
            wdelta[i, wi] = delta
            if wall_first_contact[wi] > t_now:
                wall_first_contact[wi] = t_now
        f[i, 0] = F0
        f[i, 1] = F1
        f[i, 2] = F2
        tq_other[i, 0] = T0
        tq_other[i, 1] = T1
        tq_other[i, 2] = T2
        wstar[i, 0] = w[i, 0] + dt * T0 * inv_I[i]
        wstar[i, 1] = w[i, 1] + dt * T1 * inv_I[i]
        wstar[i, 2] = w[i, 2] + dt * T2 * inv_I[i]


@variants
def rolling_shares(wstar, radius, inv_I, asleep, cstart, cother, n_pair_contacts, near_walls, n_near, wdelta, cp,
                   dt, qsum, tq_wall_roll):
    """Per grain: the sum Q_i of |ω*_rel| over its contacts, and the rolling torques of its wall contacts.

    ω* = ω + dt T_other/I (``wstar``, from :func:`gather_and_walls`) is the rotation predicted for the next
    step without rolling resistance. A contact with a fixed sphere (``inv_I = 0``) counts if μ_r,w > 0, others if
    μ_r > 0; a fixed sphere and a sleeping grain need no sums (nothing turns them).
    """
    n = wstar.shape[0]
    mu_r = cp[MU_R]
    mur_w = cp[MU_R_W]
    k_n = cp[K_N]
    for i in prange(n):
        if inv_I[i] == 0.0 or (SLEEP and asleep[i]):
            qsum[i] = 0.0
            tq_wall_roll[i, 0] = 0.0
            tq_wall_roll[i, 1] = 0.0
            tq_wall_roll[i, 2] = 0.0
            continue
        p0 = wstar[i, 0]
        p1 = wstar[i, 1]
        p2 = wstar[i, 2]
        total = 0.0
        if mu_r > 0.0 or mur_w > 0.0:
            for c in range(cstart[i], cstart[i] + n_pair_contacts[i]):
                j = cother[c]
                if (mu_r if inv_I[j] > 0.0 else mur_w) > 0.0:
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
                    mag = rolling_torque_magnitude(mur_w, k_n, wdelta[i, wi], radius[i], cap)
                    R0 -= mag * p0 / pmag
                    R1 -= mag * p1 / pmag
                    R2 -= mag * p2 / pmag
        tq_wall_roll[i, 0] = R0
        tq_wall_roll[i, 1] = R1
        tq_wall_roll[i, 2] = R2


@variants
def pair_owner(row_start):
    """First grain of every pair of the half list, int64 (m,)."""
    n = row_start.shape[0] - 1
    owner = np.empty(row_start[n], dtype=np.int64)
    for i in prange(n):
        for k in range(row_start[i], row_start[i + 1]):
            owner[k] = i
    return owner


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
