"""The named material maps of dem.constitutive: Eq. 6 (the article's) and the heaps' map (this engine's)."""
import json
import math
from pathlib import Path

import numpy as np
import pytest

from dem import constitutive as c

RESULTS = Path(__file__).resolve().parents[2] / "benchmarks" / "results" / "material_map.json"


def test_the_default_map_is_the_heaps_and_eq6_still_maps_30_degrees_to_the_article_pair_by_name():
    assert c.DEFAULT_MATERIAL_MAP == "heaps" and c.HEAP_MAP["complete"]
    assert c.friction_from_repose_angle(30.0) == c.friction_from_repose_angle(30.0, "heaps")
    mu_s, mu_r = c.friction_from_repose_angle(30.0, "eq6")
    assert mu_s == pytest.approx(0.584, abs=1e-3) and mu_r / mu_s == pytest.approx(0.068 / 0.58, rel=1e-12)
    mu_s, mu_r = c.friction_from_repose_angle(30.0)  # the heaps' answer lies beside it, on the same ratio line
    assert mu_s == pytest.approx(0.590, abs=2e-3) and mu_r / mu_s == pytest.approx(0.068 / 0.58, rel=1e-12)
    assert c.repose_angle_range("eq6") == (0.0, c.max_repose_angle("eq6"))
    assert c.max_repose_angle() == c.max_repose_angle(c.DEFAULT_MATERIAL_MAP)


@pytest.mark.parametrize("fraction", [0.0, 0.1, 0.3, 0.5, 0.7, 0.85, 0.95, 1.0])
def test_the_heaps_map_inverts_along_the_ratio_line_then_up_in_mu_r(fraction):
    lo, hi = c.repose_angle_range("heaps")
    phi = lo + fraction * (hi - lo)
    mu_s, mu_r = c.friction_from_repose_angle(phi, "heaps")
    assert c.repose_angle(mu_s, mu_r, "heaps") == pytest.approx(phi, rel=1e-12)
    m_lo, m_hi = c.HEAP_MAP["mu_s_range"]
    if phi <= c.repose_angle(m_hi, c.RATIO * m_hi, "heaps"):
        assert mu_r == pytest.approx(c.RATIO * mu_s, rel=1e-12) and m_lo <= mu_s <= m_hi
    else:  # beyond the ratio line's reach: more rolling resistance at the top of the mu_s range
        assert mu_s == m_hi and c.RATIO * m_hi < mu_r <= c.HEAP_MAP["mu_r_top"]


def test_the_heaps_map_reaches_the_ends_of_its_path_and_grows_along_it():
    lo, hi = c.repose_angle_range("heaps")
    m_lo, m_hi = c.HEAP_MAP["mu_s_range"]
    assert c.friction_from_repose_angle(lo, "heaps") == pytest.approx((m_lo, c.RATIO * m_lo), rel=1e-9)
    assert c.friction_from_repose_angle(hi, "heaps") == pytest.approx((m_hi, c.HEAP_MAP["mu_r_top"]), rel=1e-9)
    phis = np.linspace(lo, hi, 60)
    pairs = np.array([c.friction_from_repose_angle(float(p), "heaps") for p in phis])
    assert np.all(np.diff(pairs[:, 0]) >= 0) and np.all(np.diff(pairs[:, 1]) >= 0)
    assert c.repose_angle(0.58, 0.0, "heaps") == 0.0 and c.repose_angle(0.0, 0.1, "heaps") == 0.0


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
    """HEAP_MAP's coefficients come back when benchmarks/material_map.py's fit of its form is rerun on the heaps
    it names, read from the committed results (HEAP_MAP is refitted by hand when the heaps it names change),
    and its stated uncertainty is that form's leave-one-pair-out error over them."""
    from benchmarks.material_map import fit_form, leave_one_pair_out
    rows = json.loads(RESULTS.read_text())["runs"]
    used = [rows[k] for k in c.HEAP_MAP["heaps"]]
    assert all(r["kind"] in ("grid", "extension") and r["ended_by"] in ("rest", "drained") for r in used)
    data = [np.array([r[k] for r in used]) for k in ("mu_s", "mu_r", "phi_ridge_deg")]
    fit = fit_form(c.HEAP_MAP["form"], *data)
    for name in ("phi_inf", "C", "a", "b"):
        assert fit[name] == pytest.approx(c.HEAP_MAP[name], rel=1e-6), name
    assert leave_one_pair_out(c.HEAP_MAP["form"], *data)["rms_deg"] == pytest.approx(c.HEAP_MAP["lopo_rms_deg"],
                                                                                      abs=0.005)
    assert c.HEAP_MAP["mu_r_top"] == max(r["mu_r"] for r in used if r["mu_s"] == 1.0)


def test_the_adopted_map_holds_every_heap_the_study_fitted_and_its_chosen_form():
    """The complete map is the study's: the heaps it names are those the study's analysis entered into its
    fit (at rest or drained, and passing its test of what is a heap), and its form the one the rule chose."""
    stored = json.loads(RESULTS.read_text())
    assert c.HEAP_MAP["complete"] and stored["form_choice"]["chosen"] == c.HEAP_MAP["form"]
    assert set(c.HEAP_MAP["heaps"]) == set(stored["fit_saturating"]["residuals_deg"])
    assert not set(c.HEAP_MAP["heaps"]) & set(stored["left_out"])


def test_the_closed_form_inverse_is_the_studys_inverse_along_the_same_path():
    """dem.constitutive inverts the heaps' map in closed form; benchmarks/material_map.py by bisection along the
    path: the two agree over the whole range."""
    from benchmarks.material_map import material_for_phi
    fit = {k: c.HEAP_MAP[k] for k in ("phi_inf", "C", "a", "b")} | {"form_name": "saturating"}
    lo, hi = c.repose_angle_range("heaps")
    for phi in np.linspace(lo, hi, 41):
        ours = c.friction_from_repose_angle(float(phi), "heaps")
        theirs = material_for_phi(float(phi), fit, path="ratio_then_mu_r", mu_s_range=c.HEAP_MAP["mu_s_range"],
                                  mu_r_range=(0.0, c.HEAP_MAP["mu_r_top"]))
        assert ours == pytest.approx(theirs, rel=1e-9, abs=1e-12)


def test_unchanged_since_names_the_versions_that_changed_a_part():
    import dem
    assert set(dem.PHYSICS_CHANGES) == set(range(2, dem.PHYSICS_VERSION + 1))  # every version says what it changed
    assert all(changed <= dem.PHYSICS_PARTS for changed in dem.PHYSICS_CHANGES.values())
    assert dem.unchanged_since(3, {"engine", "heap"}) and dem.unchanged_since(1, ["heap"])
    assert dem.unchanged_since(np.int64(3), {"heap"})
    assert not dem.unchanged_since(3, {"material_map"}) and not dem.unchanged_since(2, {"heap", "slit_dam"})
    assert dem.unchanged_since(3, set())  # nothing depended on: nothing changed
    for version in (dem.PHYSICS_VERSION + 1, 0, -7, True, 3.0, "3", None):  # not a version of this engine
        assert not dem.unchanged_since(version, {"heap"}), version
    with pytest.raises(ValueError, match="not the string 'material_map'"):
        dem.unchanged_since(3, "material_map")
    with pytest.raises(ValueError, match=r"unknown physics parts \['heaps'\]"):
        dem.unchanged_since(3, {"heaps"})


def test_a_heap_is_given_its_friction_so_no_material_map_reaches_it():
    """The heap scene's settings hold (μ_s, μ_r) and no angle of repose: the material map, which physics 4
    changed, cannot change a heap, which is why heap records of version 3 stand (tests/validation/test_heap.py)."""
    import dataclasses
    from dem.scenes.heap import PHYSICS_PARTS, HeapParameters
    names = {f.name for f in dataclasses.fields(HeapParameters)}
    assert {"mu_s", "mu_r"} <= names and "phi" not in names and "material_map" not in names
    assert "material_map" not in PHYSICS_PARTS
