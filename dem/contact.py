"""The contact model: its parameters, the damping calibration, the contact duration t_c and the stability bound.

Every scene and the engine take t_c and the time-step bound from here, so a new contact law changes this
module and :mod:`dem.kernels.contact_law` only. The normal law is a linear spring-dashpot (SPEC §1,
Marchelli et al. 2020 Fig. 2):

    F_n = k_n δ − γ_n v_n,    γ_n = 2 ζ sqrt(k_n m_eff)

with ζ chosen so that a binary impact returns the restitution coefficient c.

Two variants are offered and the choice is recorded with every run:

* ``normal_clamp=False`` (default, as LIGGGHTS' ``hooke/stiffness``): the unclamped law. Its damping ratio is
  the textbook ζ = −ln c / sqrt(π² + ln² c) and an impact returns c exactly; the price is a small attractive
  force at the very end of a contact, when the dashpot outweighs the spring.
* ``normal_clamp=True``: F_n is clamped at zero (no attraction). With the textbook ζ this returns 0.55 for
  c = 0.5, so ζ is recalibrated here (:func:`clamped_damping_ratio`) by solving the clamped oscillator in
  closed form so that c still holds.

All quantities SI. Functions here run once per simulation setup, in Python; the per-step kernels are in
:mod:`dem.kernels`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .kernels import contact_law as slots


def damping_ratio(restitution: float) -> float:
    """Damping ratio ζ [-] of the unclamped linear spring-dashpot that returns ``restitution``.

    ζ = −ln c / sqrt(π² + ln² c); c = 1 gives ζ = 0.
    """
    _check_restitution(restitution)
    ln_c = math.log(restitution)
    return -ln_c / math.sqrt(math.pi**2 + ln_c**2)


def _clamped_oscillator(zeta: float):
    """Overlap x(τ) and rate x'(τ) of the unit oscillator x'' = −x − 2ζx', x(0)=0, x'(0)=1 (τ = ω0 t)."""
    if zeta < 1.0 - 1e-9:
        wd = math.sqrt(1.0 - zeta * zeta)

        def x(t):
            return math.exp(-zeta * t) * math.sin(wd * t) / wd

        def xdot(t):
            return math.exp(-zeta * t) * (math.cos(wd * t) - zeta / wd * math.sin(wd * t))
    elif zeta > 1.0 + 1e-9:
        root = math.sqrt(zeta * zeta - 1.0)
        s1, s2 = -zeta + root, -zeta - root

        def x(t):
            return (math.exp(s1 * t) - math.exp(s2 * t)) / (s1 - s2)

        def xdot(t):
            return (s1 * math.exp(s1 * t) - s2 * math.exp(s2 * t)) / (s1 - s2)
    else:
        def x(t):
            return t * math.exp(-t)

        def xdot(t):
            return (1.0 - t) * math.exp(-t)
    return x, xdot


def clamped_restitution(zeta: float) -> float:
    """Restitution [-] returned by the linear spring-dashpot with F_n clamped at zero, for damping ratio ζ.

    The contact force (per unit mass and ω0²) is x + 2ζx'; the grains separate when it first reaches zero,
    after which they fly apart freely at the rate they had, so c = −x'(τ*).
    """
    if zeta <= 0.0:
        return 1.0
    x, xdot = _clamped_oscillator(zeta)

    def force(t):
        return x(t) + 2.0 * zeta * xdot(t)

    # The force is positive at τ=0+ and turns negative before the unclamped contact would end.
    t_hi = 0.1
    while force(t_hi) > 0.0:
        t_hi *= 1.5
        if t_hi > 1e4:
            raise RuntimeError(f"clamped contact does not end for zeta={zeta}")
    t_lo = t_hi / 1.5 if t_hi > 0.1 else 1e-12
    from scipy.optimize import brentq  # here, not at the top: scipy.optimize costs about 1 s to import

    t_star = brentq(force, t_lo, t_hi, xtol=1e-15, rtol=1e-15)
    return -xdot(t_star)


def clamped_damping_ratio(restitution: float) -> float:
    """Damping ratio ζ [-] for which the clamped (no-attraction) law returns ``restitution`` exactly."""
    _check_restitution(restitution)
    if restitution == 1.0:
        return 0.0
    from scipy.optimize import brentq

    return brentq(lambda z: clamped_restitution(z) - restitution, 1e-9, 50.0, xtol=1e-14, rtol=1e-14)


def normal_damping(k_n: float, m_eff: float, restitution: float, clamp: bool) -> float:
    """Normal dashpot coefficient γ_n = 2 ζ sqrt(k_n m_eff) [N s/m]."""
    zeta = clamped_damping_ratio(restitution) if clamp else damping_ratio(restitution)
    return 2.0 * zeta * math.sqrt(k_n * m_eff)


def contact_duration(k_n: float, m_eff: float, gamma_n: float) -> float:
    """Damped contact duration t_c = π / sqrt(k_n/m_eff − (γ_n / 2 m_eff)²) [s] (infinite when overdamped)."""
    arg = k_n / m_eff - (gamma_n / (2.0 * m_eff)) ** 2
    return math.pi / math.sqrt(arg) if arg > 0.0 else math.inf


def stability_bound(k_n: float, m_eff: float, zeta: float = 0.0) -> float:
    """Largest stable time step [s] of the engine's scheme for a spring k_n [N/m] and mass m_eff [kg] with
    damping ratio ζ [-]: 2 (sqrt(1 + 4ζ²) − 2ζ) / ω, ω = sqrt(k_n / m_eff).

    Velocity Verlet with the dashpot evaluated on the end-of-step velocity predicted from the previous force
    (:func:`dem.kernels.forces.pair_contacts`) is the linear map (x, v, F) → (x', v', F') whose spectral radius
    reaches 1 at ω dt = 2 (sqrt(1 + 4ζ²) − 2ζ): the central-difference bound 2 (sqrt(1 + ζ²) − ζ) with ζ
    doubled. Undamped (ζ = 0) it is the classical 2 sqrt(m_eff / k_n); at c = 0.8 (ζ = 0.071) 0.87 of it, at
    c = 0.2 (ζ = 0.456) 0.44.
    """
    if zeta < 0.0:
        raise ValueError(f"zeta must be >= 0, got {zeta!r}")
    return 2.0 * (math.sqrt(1.0 + 4.0 * zeta * zeta) - 2.0 * zeta) * math.sqrt(m_eff / k_n)


def pair_contact_duration(k_n: float, mass: float, restitution: float, clamp: bool = False) -> float:
    """Damped duration t_c [s] of a contact between two grains of mass ``mass`` [kg] (m_eff = m/2), normal
    stiffness k_n [N/m] and restitution c [-]; ``clamp`` selects the damping of the clamped law."""
    m_eff = mass / 2.0
    return contact_duration(k_n, m_eff, normal_damping(k_n, m_eff, restitution, clamp))


def pair_time_step_bound(k: float, mass: float, restitution: float = 1.0, clamp: bool = False) -> float:
    """Stability bound [s] of two grains of mass ``mass`` [kg] (m_eff = m/2) on a spring of stiffness k [N/m]
    (the stiffer of k_n and k_t) damped to the restitution c [-] (:func:`stability_bound`)."""
    zeta = clamped_damping_ratio(restitution) if clamp else damping_ratio(restitution)
    return stability_bound(k, mass / 2.0, zeta)


@dataclass(frozen=True)
class ContactParameters:
    """Contact law of SPEC §1 (the equations: :mod:`dem.kernels.contact_law`).

    k_n : normal stiffness [N/m]; k_t : tangential stiffness [N/m] (default 2/7 k_n);
    restitution : normal restitution coefficient c in (0, 1] particle–particle;
    mu_s : sliding friction coefficient [-]; mu_r : rolling coefficient [-] (Eq. 1);
    alpha_t : tangential damping as a fraction of the normal dashpot, γ_t = α_t γ_n [-];
    wall_restitution, wall_mu_s, wall_mu_r : particle–wall values (defaults: c, μ_s and 2 μ_r, Table 3);
    normal_clamp : clamp F_n ≥ 0 (no attraction) with a recalibrated damping ratio (module docstring);
    max_overlap_fraction : a run stops when an overlap exceeds this fraction of the smaller radius [-].
    """

    k_n: float = 1.0e6
    k_t: float | None = None
    restitution: float = 0.8
    mu_s: float = 0.58
    mu_r: float = 0.068
    alpha_t: float = 0.0
    wall_restitution: float | None = None
    wall_mu_s: float | None = None
    wall_mu_r: float | None = None
    normal_clamp: bool = False
    max_overlap_fraction: float = 0.5

    def resolved(self) -> "ContactParameters":
        """The same parameters with every default filled in and every value checked."""
        for name in ("k_n", "k_t", "restitution", "mu_s", "mu_r", "alpha_t", "wall_restitution", "wall_mu_s",
                     "wall_mu_r", "max_overlap_fraction"):
            value = getattr(self, name)
            if value is not None and not _finite(value):
                raise ValueError(f"{name} must be a finite number, got {value!r}")
        if not isinstance(self.normal_clamp, (bool, np.bool_)):
            raise ValueError(f"normal_clamp must be true or false, got {self.normal_clamp!r}")
        if self.k_n is None or self.restitution is None or self.mu_s is None or self.mu_r is None:
            raise ValueError("k_n, restitution, mu_s and mu_r must be given (they have no default from others)")
        k_t = 2.0 / 7.0 * self.k_n if self.k_t is None else self.k_t
        c_w = self.restitution if self.wall_restitution is None else self.wall_restitution
        mu_s_w = self.mu_s if self.wall_mu_s is None else self.wall_mu_s
        mu_r_w = 2.0 * self.mu_r if self.wall_mu_r is None else self.wall_mu_r
        out = ContactParameters(self.k_n, k_t, self.restitution, self.mu_s, self.mu_r, self.alpha_t, c_w,
                                mu_s_w, mu_r_w, bool(self.normal_clamp), self.max_overlap_fraction)
        _positive("k_n", out.k_n)
        _positive("k_t", out.k_t)
        for name in ("restitution", "wall_restitution"):
            value = getattr(out, name)
            if not (_finite(value) and 0.0 < value <= 1.0):
                raise ValueError(f"{name} must lie in (0, 1], got {value!r}")
        for name in ("mu_s", "mu_r", "alpha_t", "wall_mu_s", "wall_mu_r"):
            value = getattr(out, name)
            if not (_finite(value) and value >= 0.0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        if not (_finite(out.max_overlap_fraction) and 0.0 < out.max_overlap_fraction <= 1.0):
            raise ValueError(f"max_overlap_fraction must lie in (0, 1], got {out.max_overlap_fraction!r}")
        return out

    def zeta(self, restitution: float) -> float:
        """Damping ratio ζ [-] of this law (clamped or not) for a restitution c [-]."""
        return clamped_damping_ratio(restitution) if self.normal_clamp else damping_ratio(restitution)

    def contact_duration(self, lightest_mass: float) -> float:
        """Damped duration t_c [s] of the shortest contact: the lightest pair (m_eff = m/2) or the lightest
        grain on a wall (m_eff = m), for the lightest grain's mass [kg]."""
        m = float(lightest_mass)
        t_pp = contact_duration(self.k_n, m / 2.0, 2.0 * self.zeta(self.restitution) * math.sqrt(self.k_n * m / 2.0))
        t_pw = contact_duration(self.k_n, m, 2.0 * self.zeta(self.wall_restitution) * math.sqrt(self.k_n * m))
        return min(t_pp, t_pw)

    def time_step_bound(self, lightest_mass: float) -> float:
        """Stability bound [s] of the explicit scheme: the smaller of the lightest pair's (m_eff = m/2) and the
        lightest grain's on a wall (m_eff = m), each on the stiffer spring with its own damping
        (:func:`stability_bound`)."""
        m = float(lightest_mass)
        k = max(self.k_n, self.k_t)
        return min(stability_bound(k, m / 2.0, self.zeta(self.restitution)),
                   stability_bound(k, m, self.zeta(self.wall_restitution)))

    def as_array(self) -> np.ndarray:
        """The kernels' parameter array ``cp`` (slots of :mod:`dem.kernels.contact_law`)."""
        p = self.resolved()
        cp = np.zeros(slots.N_CONTACT_PARAMS)
        cp[slots.K_N] = p.k_n
        cp[slots.K_T] = p.k_t
        cp[slots.ZETA_PP] = p.zeta(p.restitution)
        cp[slots.ZETA_PW] = p.zeta(p.wall_restitution)
        cp[slots.MU_S] = p.mu_s
        cp[slots.MU_R] = p.mu_r
        cp[slots.MU_S_W] = p.wall_mu_s
        cp[slots.MU_R_W] = p.wall_mu_r
        cp[slots.ALPHA_T] = p.alpha_t
        cp[slots.CLAMP] = 1.0 if p.normal_clamp else 0.0
        cp[slots.MAX_OVERLAP] = p.max_overlap_fraction
        return cp


def _finite(value) -> bool:
    """A finite real number (bools excluded)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.floating, np.integer)):
        return False
    try:
        return math.isfinite(value)
    except OverflowError:  # an integer too large for a float
        return False


def _positive(name: str, value) -> None:
    if not (_finite(value) and value > 0.0):
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")


def _check_restitution(restitution: float) -> None:
    if not (isinstance(restitution, (int, float)) and math.isfinite(restitution) and 0.0 < restitution <= 1.0):
        raise ValueError(f"restitution must lie in (0, 1], got {restitution!r}")
