"""The named material maps of dem.constitutive: Eq. 6 (the article's) and the heaps' map (this engine's)."""
import json
import math
from pathlib import Path

import numpy as np
import pytest

from dem import constitutive as c

RESULTS = Path(__file__).resolve().parents[2] / "benchmarks" / "results" / "material_map.json"


def test_the_default_map_is_eq6_and_maps_30_degrees_to_the_article_pair():
    assert c.DEFAULT_MATERIAL_MAP == "eq6"
    assert c.friction_from_repose_angle(30.0) == c.friction_from_repose_angle(30.0, "eq6")
    mu_s, mu_r = c.friction_from_repose_angle(30.0)
    assert mu_s == pytest.approx(0.584, abs=1e-3) and mu_r / mu_s == pytest.approx(0.068 / 0.58, rel=1e-12)
    assert c.repose_angle_range("eq6") == (0.0, c.max_repose_angle())


@pytest.mark.parametrize("phi", [12.0, 20.0, 27.5, 30.0, 33.0])
def test_the_heaps_map_inverts_to_the_ratio_line(phi):
    lo, hi = c.repose_angle_range("heaps")
    if not lo <= phi <= hi:
        pytest.skip(f"phi = {phi} outside the provisional map's range [{lo:.1f}, {hi:.1f}]")
    mu_s, mu_r = c.friction_from_repose_angle(phi, "heaps")
    assert mu_r == pytest.approx(c.RATIO * mu_s, rel=1e-12)
    assert c.repose_angle(mu_s, mu_r, "heaps") == pytest.approx(phi, rel=1e-12)


def test_the_heaps_map_refuses_angles_outside_its_range_by_name():
    lo, hi = c.repose_angle_range("heaps")
    for bad in (lo - 0.1, hi + 0.1, math.nan, True):
        with pytest.raises(ValueError, match=r"phi must lie in \[.*heaps' map on the ratio line"):
            c.friction_from_repose_angle(bad, "heaps")
    with pytest.raises(ValueError, match="material_map must be one of eq6, heaps"):
        c.friction_from_repose_angle(30.0, "eq4")
    with pytest.raises(ValueError, match="mu_s and mu_r must be finite and >= 0"):
        c.repose_angle(-0.1, 0.05, "heaps")


def test_the_heaps_map_is_the_fit_of_the_heaps_it_names():
    """HEAP_MAP's coefficients come back when benchmarks/material_map.py's fit is rerun on the heaps it names,
    read from the committed results (so a refit with more heaps must update HEAP_MAP, or this fails)."""
    from benchmarks.material_map import fit_map
    rows = json.loads(RESULTS.read_text())["runs"]
    used = [rows[k] for k in c.HEAP_MAP["heaps"]]
    assert all(r["kind"] == "grid" and r["ended_by"] in ("rest", "drained") for r in used)
    fit = fit_map(*(np.array([r[k] for r in used]) for k in ("mu_s", "mu_r", "phi_ridge_deg")))
    assert fit["A"] == pytest.approx(c.HEAP_MAP["A"], rel=1e-9)
    assert fit["mu_r_star"] == pytest.approx(c.HEAP_MAP["mu_r_star"], rel=1e-9)
