"""The sampled region: where the surrogates may answer without a fresh DEM run.

A query of :func:`designkit.recommend_slit` is a slope and a material, (θ/φ, φ); the slit S/r is what it
searches, over the S/r values the release sampled at that slope. So the region is defined in the plane
(θ/φ, φ), in scaled coordinates: θ/φ over ``scale_theta_over_phi`` (default 1, the article's span 0.33–1.33)
and φ over ``scale_phi`` [deg] (default 10°). A query is inside when

1. it lies in the convex hull of the sampled (θ/φ, φ) pairs or within ``margin`` (scaled units) of it, and
2. its distance to the nearest sampled pair is at most ``max_distance`` (scaled units).

A coordinate that the release sampled at a single value (φ = 30° in v0) has a degenerate hull: there,
condition 1 asks that the query be within ``margin`` of that value in scaled units. The default margin is 0:
the surrogates answer inside the sampled hull only and never extrapolate (a margin of 0.1 would accept ±1° of
φ around a single sampled material, or θ/φ 0.1 beyond the gentlest and steepest sampled slopes). The default
``max_distance`` of 0.25 accepts θ/φ anywhere between two sampled slopes of the v0 grid (largest gap 0.34)
and nothing further than a quarter of the article's span from every sampled slope.

:meth:`SampledRegion.check` says which coordinate is out and by how much.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import Delaunay

__all__ = ["SampledRegion", "RegionCheck"]

ROUNDING = 1e-6  # scaled units: a query this close to the hull is on it (sampled pairs are rounded to 1e-9)


@dataclass(frozen=True)
class RegionCheck:
    """Outcome of a region test.

    inside (bool); reasons (tuple[str, ...]): one line per coordinate that is out, with the amount;
    nearest (tuple[float, float]): the nearest sampled (θ/φ, φ [deg]); distance (float): scaled distance to it.
    """

    inside: bool
    reasons: tuple[str, ...]
    nearest: tuple[float, float]
    distance: float


class SampledRegion:
    """The sampled (θ/φ, φ) pairs of a release and the rule above.

    points: (n, 2) array-like of sampled (θ/φ [-], φ [deg]); duplicates are fine.
    s_over_r_by_point: dict mapping each sampled (θ/φ, φ) pair (rounded to 1e-9) to the S/r sampled there;
    the scaling, margin and max_distance keywords are those of the rule above.
    """

    def __init__(self, points, s_over_r_by_point: dict | None = None, *, scale_theta_over_phi: float = 1.0,
                 scale_phi: float = 10.0, margin: float = 0.0, max_distance: float = 0.25):
        pts = np.unique(np.round(np.asarray(points, dtype=float).reshape(-1, 2), 9), axis=0)
        if pts.shape[0] == 0:
            raise ValueError("points must hold at least one sampled (theta/phi, phi) pair")
        self.points = pts
        self.scale = np.array([scale_theta_over_phi, scale_phi], dtype=float)
        self.margin = float(margin)
        self.max_distance = float(max_distance)
        self.s_over_r_by_point = dict(s_over_r_by_point or {})
        z = pts / self.scale
        self._varying = np.ptp(z, axis=0) > 1e-12
        self._hull = None
        if self._varying.sum() == 2 and len(z) >= 3:
            try:
                self._hull = Delaunay(z)
            except Exception:  # collinear points: fall back to the per-coordinate rule below
                self._hull = None

    def check(self, theta_over_phi: float, phi: float) -> RegionCheck:
        q = np.array([theta_over_phi, phi], dtype=float)
        z = self.points / self.scale
        zq = q / self.scale
        reasons = []
        names = ("theta/phi", "phi")
        units = ("", " deg")
        if self._hull is not None:
            outside_by = self._hull_distance(zq)
            if outside_by > self.margin + ROUNDING:
                reasons.append(f"(theta/phi, phi) = ({q[0]:.3g}, {q[1]:.3g} deg) is {outside_by:.3g} scaled units "
                               f"outside the hull of the sampled pairs (allowed margin {self.margin})")
        else:
            for k in range(2):
                lo, hi = z[:, k].min(), z[:, k].max()
                if zq[k] < lo - self.margin - ROUNDING or zq[k] > hi + self.margin + ROUNDING:
                    edge = lo if zq[k] < lo else hi
                    by = abs(zq[k] - edge) * self.scale[k]
                    span = (f"{lo * self.scale[k]:.3g}" if not self._varying[k]
                            else f"{lo * self.scale[k]:.3g} to {hi * self.scale[k]:.3g}")
                    allowed = self.margin * self.scale[k]
                    reasons.append(f"{names[k]} = {q[k]:.4g}{units[k]} is {by:.3g}{units[k]} outside the sampled "
                                   f"{span}{units[k]} (allowed margin {allowed:.3g}{units[k]})")
        d = np.linalg.norm(z - zq, axis=1)
        i = int(np.argmin(d))
        if d[i] > self.max_distance:
            reasons.append(f"the nearest sampled pair (theta/phi {self.points[i, 0]:.3g}, phi {self.points[i, 1]:.3g} "
                           f"deg) is {d[i]:.3g} scaled units away, more than max_distance {self.max_distance}")
        return RegionCheck(not reasons, tuple(reasons), (float(self.points[i, 0]), float(self.points[i, 1])),
                           float(d[i]))

    def _hull_distance(self, zq: np.ndarray) -> float:
        """Scaled distance from zq to the hull of the sampled pairs (0 inside)."""
        if self._hull.find_simplex(zq) >= 0:
            return 0.0
        pts = self._hull.points
        best = np.inf
        for a, b in self._hull.convex_hull:
            p, e = pts[a], pts[b] - pts[a]
            t = np.clip(np.dot(zq - p, e) / np.dot(e, e), 0.0, 1.0)
            best = min(best, float(np.linalg.norm(zq - (p + t * e))))
        return best

    def s_over_r_values(self, theta_over_phi: float, phi: float) -> np.ndarray:
        """Sorted S/r to scan at the query: those of the sampled pair it coincides with, or else those of its two
        nearest sampled pairs within the range both cover."""
        if not self.s_over_r_by_point:
            raise ValueError("this region was built without the S/r of each sampled pair")
        q = np.array([theta_over_phi, phi], dtype=float)
        d = np.linalg.norm((self.points - q) / self.scale, axis=1)
        order = np.argsort(d)[:2]
        if d[order[0]] < 1e-6:  # the query is a sampled pair: its own openings
            order = order[:1]
        sets = [np.asarray(self.s_over_r_by_point[tuple(np.round(self.points[i], 9))]) for i in order]
        lo = max(s.min() for s in sets)
        hi = min(s.max() for s in sets)
        values = np.unique(np.concatenate(sets))
        return values[(values >= lo) & (values <= hi)]
