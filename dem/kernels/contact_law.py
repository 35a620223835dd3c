"""The contact law, written once: normal spring-dashpot, tangential history spring, rolling resistance.

Every function here is an inlined numba kernel of one contact; the pair and the wall passes
(:mod:`dem.kernels.forces`) both call them, so a change of the law is a change of this file.

* normal: F_n = k_n δ − γ_n v_n, γ_n = 2 ζ sqrt(k_n m_eff) (m_eff = m for a wall); optionally clamped at
  F_n ≥ 0 (:func:`normal_force`).
* tangential: ξ is rotated into the current tangent plane (keeping its length), incremented by v_t dt;
  F_t = −k_t ξ − γ_t v_t with γ_t = α_t γ_n; if |F_t| > μ_s |F_n| then F_t is scaled onto the cap and
  ξ = −(F_t + γ_t v_t)/k_t so that the spring sits on it (Luding 2008). ξ is reset when the contact opens
  (:func:`tangential_force`).
* rolling: M_r = −min(μ_r (k_n δ) r̃, cap) ω*_rel/|ω*_rel|, r̃ = r_i r_j/(r_i+r_j) (wall: r̃ = r_i); as in
  LIGGGHTS' ``cdt`` model the elastic part k_n δ of the normal force is used, so that the torque never
  changes sign with the dashpot (:func:`rolling_torque_magnitude`; the cap is explained in
  :mod:`dem.kernels`).

Contact onset and end within a step: the dashpot force jumps to −γ_n v_n as soon as δ > 0, so evaluating it
over the whole step in which a contact begins (or ends) gives an impulse error of first order in dt (about
3 % on the restitution at c = 0.2, dt = t_c/100). The dashpot and the tangential spring increment of a
contact's first and last evaluation are weighted by the time the contact actually acts in the kick windows
(:func:`step_fraction_in_contact`), which makes the impulse second-order accurate again.

Contact parameters ``cp`` (float64 array, filled by :meth:`dem.contact.ContactParameters.as_array`):
0 k_n [N/m], 1 k_t [N/m], 2 ζ particle–particle, 3 ζ particle–wall, 4 μ_s, 5 μ_r, 6 μ_s,w, 7 μ_r,w,
8 α_t, 9 clamp (0/1), 10 largest admissible overlap as a fraction of the smaller radius.
"""
from __future__ import annotations

import math

from numba import njit

# parameter slots of cp
K_N, K_T, ZETA_PP, ZETA_PW, MU_S, MU_R, MU_S_W, MU_R_W, ALPHA_T, CLAMP, MAX_OVERLAP = range(11)
N_CONTACT_PARAMS = 11


@njit(cache=True, inline="always")
def cross(a0, a1, a2, b0, b1, b2):
    """a × b of two vectors given by their components."""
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
def normal_force(k_n, zeta, m_eff, delta, vn, dt, clamp):
    """Normal force F_n [N] (positive: repulsive) and the dashpot γ_n [N s/m] it used.

    k_n [N/m], damping ratio ζ [-], effective mass m_eff [kg] (the grain's mass against a wall), overlap
    δ [m], normal approach rate v_n [m/s] (positive: separating), dt [s]; ``clamp`` sets F_n ≥ 0. The
    dashpot is weighted by :func:`step_fraction_in_contact`.
    """
    part = step_fraction_in_contact(delta, vn, dt)
    gamma_n = 2.0 * zeta * math.sqrt(k_n * m_eff) * part
    fn = k_n * delta - gamma_n * vn
    if clamp and fn < 0.0:
        fn = 0.0
    return fn, gamma_n, part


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


@njit(cache=True, inline="always")
def rolling_torque_magnitude(mu_r, k_n, delta, r_eff, cap):
    """|M_r| = min(μ_r k_n δ r̃, cap) [N m]: rolling coefficient μ_r [-], k_n [N/m], overlap δ [m], rolling
    radius r̃ [m], and the regularising cap [N m] that keeps the torque from reversing a rotation."""
    return min(mu_r * k_n * delta * r_eff, cap)


@njit(cache=True, inline="always")
def pair_rolling_torque(wstar, radius, inv_I, qsum, pdelta, i, j, k, k_n, mu_r, dt):
    """Rolling torque [N m] on the first grain i of pair k (the second, j, gets the opposite).

    M = −min(μ_r k_n δ r̃, |ω*_rel|² / (dt (Q_i/I_i + Q_j/I_j))) ω*_rel/|ω*_rel| (:mod:`dem.kernels`).
    """
    p0 = wstar[i, 0] - wstar[j, 0]
    p1 = wstar[i, 1] - wstar[j, 1]
    p2 = wstar[i, 2] - wstar[j, 2]
    pmag = math.sqrt(p0 * p0 + p1 * p1 + p2 * p2)
    if pmag == 0.0:
        return 0.0, 0.0, 0.0
    r_eff = radius[i] * radius[j] / (radius[i] + radius[j])
    cap = pmag * pmag / (dt * (qsum[i] * inv_I[i] + qsum[j] * inv_I[j]))
    mag = rolling_torque_magnitude(mu_r, k_n, pdelta[k], r_eff, cap)
    return -mag * p0 / pmag, -mag * p1 / pmag, -mag * p2 / pmag
