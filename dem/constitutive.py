"""Constitutive link between the angle of repose φ and the contact parameters (μ_s, μ_r), SPEC §2d.

The article fits φ = sqrt(μ_s a(μ_r)), a = 23000 μ_r for μ_r ≤ 0.12 and 2800 otherwise (Eqs. 4-5), and
simplifies it to φ = 150 sqrt(μ_s μ_r) for μ_r ≤ 0.12, μ_s ≤ 0.7 (Eq. 6), φ in degrees. Many pairs give the
same φ; the rule used here keeps the ratio μ_r/μ_s of the article's own choice for φ = 30° (μ_s = 0.58,
μ_r = 0.068, Table 3), so that φ = 30° maps to (0.584, 0.0685), within 1 % of the article's pair. The pair
must stay inside Eq. 6's domain, which caps φ at about 35.9°.
"""
from __future__ import annotations

import math

ARTICLE_MU_S = 0.58
ARTICLE_MU_R = 0.068
RATIO = ARTICLE_MU_R / ARTICLE_MU_S  # μ_r / μ_s kept along the map
MU_S_MAX = 0.7
MU_R_MAX = 0.12


def repose_angle_eq6(mu_s: float, mu_r: float) -> float:
    """Angle of repose φ [deg] from Eq. 6, φ = 150 sqrt(μ_s μ_r)."""
    if not (0 <= mu_s <= MU_S_MAX and 0 <= mu_r <= MU_R_MAX):
        raise ValueError(f"Eq. 6 holds for 0 <= mu_s <= {MU_S_MAX} and 0 <= mu_r <= {MU_R_MAX}, "
                         f"got mu_s={mu_s}, mu_r={mu_r}")
    return 150.0 * math.sqrt(mu_s * mu_r)


def max_repose_angle() -> float:
    """Largest φ [deg] the rule reaches inside Eq. 6's domain."""
    mu_s = min(MU_S_MAX, MU_R_MAX / RATIO)
    return 150.0 * math.sqrt(mu_s * RATIO * mu_s)


def friction_from_repose_angle(phi: float) -> tuple[float, float]:
    """(μ_s, μ_r) [-] for an angle of repose ``phi`` [deg] by Eq. 6 at the article's ratio μ_r/μ_s."""
    phi_max = max_repose_angle()
    if not (isinstance(phi, (int, float)) and math.isfinite(phi) and 0.0 < phi <= phi_max):
        raise ValueError(f"phi must lie in (0, {phi_max:.2f}] degrees (Eq. 6 domain), got {phi!r}")
    product = (phi / 150.0) ** 2
    mu_s = math.sqrt(product / RATIO)
    return mu_s, RATIO * mu_s
