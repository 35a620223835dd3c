"""A boundary that moves with the slope is recovered: a synthetic release whose mechanism changes at openings
that grow with θ/φ, and whose E_m follows the mechanism, answered at slopes between the sampled ones.

The truth (φ = 30°, seven slopes θ/φ 1/3 to 4/3, openings S/r 2 to 12, one seed): R below b(θ/φ) = 2.5 + 3 θ/φ
(3.5 to 6.5), B from there to b + 4, I beyond; E_m 0.97 for R, 0.6 for B, 0.1 for I. With the defaults
(P(stop) >= 0.9, a delayed clog counts when it holds E_m >= 0.9, which B's 0.6 does not) full retention is
rapid clogging alone, so the band's upper edge is where P(R) falls below 0.9, just below b.

Decision rule, stated with the test: at every queried slope the upper edge lies in [b − 1.5, b + 0.5] (the
openings are sampled 1 apart, so a boundary is known to within one opening; the 0.9 level sits on the R side),
and the edges never fall by more than one scan step (0.1) as θ/φ grows (the boundary grows with it).
"""

from __future__ import annotations

import numpy as np
import pytest

from designkit import recommend_slit
from tests.designkit.conftest import make_store

THETAS = tuple(30.0 * k / 6.0 for k in range(2, 9))   # θ/φ = 1/3 to 4/3 at φ = 30°
OPENINGS = tuple(float(s) for s in range(2, 13))


def boundary(theta_over_phi: float) -> float:
    return 2.5 + 3.0 * theta_over_phi


def truth(theta: float, s_over_r: float) -> str:
    b = boundary(theta / 30.0)
    return "R" if s_over_r < b else "B" if s_over_r < b + 4.0 else "I"


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    e_m = {"R": 0.97, "B": 0.6, "I": 0.1}
    return make_store(tmp_path_factory.mktemp("boundary"), replicates=False, thetas=THETAS, openings=OPENINGS,
                      mechanism_of=truth, E_m_of=lambda theta, s: e_m[truth(theta, s)])


def test_the_full_retention_edge_follows_a_boundary_that_moves_with_the_slope(store):
    slopes = np.linspace(0.42, 1.25, 12)   # between and beside the sampled slopes
    edges = []
    for top in slopes:
        rec = recommend_slit(0.5, 30.0 * top, 30.0, objective="full_retention", root=store, band_uncertainty=False)
        assert rec.meets_objective, top
        edges.append(rec.s_over_r_max)
        b = boundary(top)
        assert b - 1.5 <= rec.s_over_r_max <= b + 0.5, (top, rec.s_over_r_max, b)
    assert np.all(np.diff(edges) >= -0.1 - 1e-9), edges
    assert edges[-1] - edges[0] >= 1.5                      # it moves, as the boundary does (by 2.5 here)
