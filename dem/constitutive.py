"""Constitutive link between the angle of repose φ and the contact parameters (μ_s, μ_r), SPEC §2d.

Two maps, by name (:data:`MATERIAL_MAPS`):

* ``"eq6"``: the article's. It fits φ = sqrt(μ_s a(μ_r)), a = 23000 μ_r for μ_r ≤ 0.12 and 2800 otherwise
  (Eqs. 4-5), and simplifies it to φ = 150 sqrt(μ_s μ_r) for μ_r ≤ 0.12, μ_s ≤ 0.7 (Eq. 6), φ in degrees. The
  pair must stay inside Eq. 6's domain, which caps φ at about 35.9°.
* ``"heaps"``: this engine's, fitted to heaps of the slit-dam scene's grains (``benchmarks/material_map.py``)
  in the form that study's rule chooses, today the saturating product φ = φ_∞ x / (1 + x), x = C μ_s^a μ_r^b,
  with the coefficients of :data:`HEAP_MAP`, inside the span of the heaps along its path: the ratio line over
  μ_s 0.2-1.0, then μ_r up to ``mu_r_top`` at μ_s = 1.0.

Many pairs give the same φ; the inverse used here keeps the ratio μ_r/μ_s of the article's own choice for
φ = 30° (μ_s = 0.58, μ_r = 0.068, Table 3), so that with Eq. 6 φ = 30° maps to (0.584, 0.0685), within 1 % of the
article's pair; on the heaps' map an angle above the ratio line's reach leaves it at μ_s = 1.0 for more μ_r.
The default map is :data:`DEFAULT_MATERIAL_MAP`, the heaps' since physics version 4 (Eq. 6 before: changing it
changes every run's friction for a given φ, a new physics version); the article's Eq. 6 stays selectable by name.
"""
from __future__ import annotations

import math

ARTICLE_MU_S = 0.58
ARTICLE_MU_R = 0.068
RATIO = ARTICLE_MU_R / ARTICLE_MU_S  # μ_r / μ_s kept along the map
MU_S_MAX = 0.7
MU_R_MAX = 0.12

MATERIAL_MAPS = ("eq6", "heaps")
DEFAULT_MATERIAL_MAP = "heaps"
#: the engine's map of heaps, φ = φ_∞ x / (1 + x), x = C μ_s^a μ_r^b [deg]: the fit of
#: ``benchmarks/material_map.py`` (``fit_saturating``) to the heaps named in ``heaps`` (their rows in
#: ``benchmarks/results/material_map.json``; ``tests/dem/test_constitutive.py`` refits them), valid along the
#: path in ``mu_s_range`` and up to ``mu_r_top``; ``lopo_rms_deg`` is the form's leave-one-pair-out error over
#: those heaps, the map's uncertainty in φ. Fitted to the 30 grid heaps that came to rest and pass the study's
#: test of what is a heap (the four without rolling resistance did not come to rest; beyond the grid, (1.0, 0.3)
#: and (1.0, 0.5) formed none), the map of physics version 4. It reaches φ from 13.7° to 37.0°, not 45°.
HEAP_MAP = {
    "form": "saturating",
    "phi_inf": 39.59921640202442,  # [deg]
    "C": 94.66752685720691,  # [-]
    "a": 0.45419102286007373,  # [-]
    "b": 1.1867635574040118,  # [-]
    "mu_s_range": (0.2, 1.0),
    "mu_r_top": 0.2,
    "lopo_rms_deg": 2.43,
    "complete": True,
    "heaps": ("mu_s0.2_mu_r0.0234_seed1", "mu_s0.2_mu_r0.0234_seed2", "mu_s0.4_mu_r0.0469_seed1",
              "mu_s0.4_mu_r0.0469_seed2", "mu_s0.58_mu_r0.068_seed1", "mu_s0.58_mu_r0.068_seed2",
              "mu_s0.8_mu_r0.0938_seed1", "mu_s0.8_mu_r0.0938_seed2", "mu_s1_mu_r0.1172_seed1",
              "mu_s1_mu_r0.1172_seed2", "mu_s0.4_mu_r0.02_seed1", "mu_s0.4_mu_r0.02_seed2", "mu_s0.4_mu_r0.04_seed1",
              "mu_s0.4_mu_r0.04_seed2", "mu_s0.4_mu_r0.05_seed1", "mu_s0.4_mu_r0.05_seed2", "mu_s0.2_mu_r0.2_seed1",
              "mu_s0.2_mu_r0.2_seed2", "mu_s0.58_mu_r0.15_seed1", "mu_s0.58_mu_r0.15_seed2", "mu_s0.58_mu_r0.2_seed1",
              "mu_s0.58_mu_r0.2_seed2", "mu_s1_mu_r0.2_seed1", "mu_s1_mu_r0.2_seed2", "mu_s0.2_mu_r0.1_seed1",
              "mu_s0.2_mu_r0.1_seed2", "mu_s1_mu_r0.04_seed1", "mu_s1_mu_r0.04_seed2", "mu_s0.8_mu_r0.15_seed1",
              "mu_s0.8_mu_r0.15_seed2"),
}


def _check_map(material_map) -> str:
    name = DEFAULT_MATERIAL_MAP if material_map is None else material_map
    if name not in MATERIAL_MAPS:
        raise ValueError(f"material_map must be one of {', '.join(MATERIAL_MAPS)}, got {material_map!r}")
    return name


def repose_angle_eq6(mu_s: float, mu_r: float) -> float:
    """Angle of repose φ [deg] from Eq. 6, φ = 150 sqrt(μ_s μ_r)."""
    if not (0 <= mu_s <= MU_S_MAX and 0 <= mu_r <= MU_R_MAX):
        raise ValueError(f"Eq. 6 holds for 0 <= mu_s <= {MU_S_MAX} and 0 <= mu_r <= {MU_R_MAX}, "
                         f"got mu_s={mu_s}, mu_r={mu_r}")
    return 150.0 * math.sqrt(mu_s * mu_r)


def repose_angle(mu_s: float, mu_r: float, material_map: str | None = None) -> float:
    """Angle of repose φ [deg] of the pair (μ_s, μ_r) [-] on the named map (default :data:`DEFAULT_MATERIAL_MAP`);
    ValueError outside the map's domain (Eq. 6's, or μ_s and μ_r ≥ 0 for the heaps' form)."""
    if _check_map(material_map) == "eq6":
        return repose_angle_eq6(mu_s, mu_r)
    if not (math.isfinite(mu_s) and math.isfinite(mu_r) and mu_s >= 0 and mu_r >= 0):
        raise ValueError(f"mu_s and mu_r must be finite and >= 0, got mu_s={mu_s}, mu_r={mu_r}")
    if mu_s == 0.0 or mu_r == 0.0:
        return 0.0
    x = HEAP_MAP["C"] * mu_s ** HEAP_MAP["a"] * mu_r ** HEAP_MAP["b"]
    return HEAP_MAP["phi_inf"] * x / (1.0 + x)


def repose_angle_range(material_map: str | None = None) -> tuple[float, float]:
    """(lowest, highest) φ [deg] the named map reaches: (0, 35.95) for Eq. 6 on the ratio line μ_r = RATIO μ_s
    (0 excluded); for the heaps' map, from the bottom of the ratio line to its path's end at (1.0, mu_r_top)."""
    if _check_map(material_map) == "eq6":
        return 0.0, max_repose_angle("eq6")
    lo, hi = HEAP_MAP["mu_s_range"]
    return repose_angle(lo, RATIO * lo, "heaps"), repose_angle(hi, HEAP_MAP["mu_r_top"], "heaps")


def max_repose_angle(material_map: str | None = None) -> float:
    """Largest φ [deg] the named map reaches (default :data:`DEFAULT_MATERIAL_MAP`): inside Eq. 6's domain for
    ``"eq6"``."""
    if _check_map(material_map) == "heaps":
        return repose_angle_range("heaps")[1]
    mu_s = min(MU_S_MAX, MU_R_MAX / RATIO)
    return 150.0 * math.sqrt(mu_s * RATIO * mu_s)


def friction_from_repose_angle(phi: float, material_map: str | None = None) -> tuple[float, float]:
    """(μ_s, μ_r) [-] for an angle of repose ``phi`` [deg] on the named map (default
    :data:`DEFAULT_MATERIAL_MAP`), at the article's ratio μ_r/μ_s (on the heaps' map, beyond the ratio line's
    reach: μ_s at the top of its range and more μ_r); ValueError naming ``phi`` and the range the map reaches."""
    name = _check_map(material_map)
    finite = isinstance(phi, (int, float)) and not isinstance(phi, bool) and math.isfinite(phi)
    if name == "eq6":
        phi_max = max_repose_angle("eq6")
        if not (finite and 0.0 < phi <= phi_max):
            raise ValueError(f"phi must lie in (0, {phi_max:.2f}] degrees (Eq. 6 domain), got {phi!r}")
        product = (phi / 150.0) ** 2
        mu_s = math.sqrt(product / RATIO)
        return mu_s, RATIO * mu_s
    lo, hi = repose_angle_range("heaps")
    m_lo, m_hi = HEAP_MAP["mu_s_range"]
    if not (finite and lo <= phi <= hi):
        raise ValueError(f"phi must lie in [{lo:.2f}, {hi:.2f}] degrees (the heaps' map on the ratio line, mu_s "
                         f"{m_lo:g}-{m_hi:g}, then mu_r up to {HEAP_MAP['mu_r_top']:g} at mu_s {m_hi:g}), "
                         f"got {phi!r}")
    x = phi / (HEAP_MAP["phi_inf"] - phi)   # φ = φ_∞ x / (1 + x)
    C, a, b = HEAP_MAP["C"], HEAP_MAP["a"], HEAP_MAP["b"]
    mu_s = (x / (C * RATIO**b)) ** (1.0 / (a + b))   # on the ratio line: x = C k^b μ_s^(a+b)
    if mu_s <= m_hi:
        mu_s = max(mu_s, m_lo)   # the bottom of the range, where rounding may put it a hair below
        return mu_s, RATIO * mu_s
    mu_r = (x / (C * m_hi**a)) ** (1.0 / b)           # at μ_s = m_hi: x = C m_hi^a μ_r^b
    return m_hi, min(max(mu_r, RATIO * m_hi), HEAP_MAP["mu_r_top"])
