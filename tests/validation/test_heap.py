"""Heaps against the article's Eq. 3, from the committed record of the heap benchmark.

The check is the Table 1 heap itself (10,640 grains, the D = 10 mm friction μ_s = 0.4, μ_r = 0.02, walls 1.5 μ_s
and 2 μ_r, c = 0.2, at the benchmark's stiffness k_n D/(m g) = 7.8e3), run by the documented command
``python benchmarks/heap_validation.py --cases D10mm`` (about 15 minutes on one core) and committed as
``benchmarks/results/heap_validation.json``; the book's validation chapter reads the same file. The tier does not
run it: a cheaper heap does not stand in for it. With 2,000 grains (seeds 1-3) the heap came out at 16.2°, 15.4°,
16.4° and with 5,000 at 14.5°, against 16.6° and, at an earlier engine commit, 18.3° for the full reservoir
(``benchmarks/validation_tier.py``, finding ``heap_reduced``): the full heap's realizations differ by more than
the reduced heaps' seeds, so a smaller reservoir is not shown to stand in for it. Expected: Eq. 3 (``benchmarks/reference/heap_zhou2002.csv``); tolerance 3° (the
project's, book chapter "Validation"). Cost: none (reads the record).
"""
import pytest

import dem
from benchmarks import validation_tier as tier
from dem.scenes.heap import PHYSICS_PARTS

pytestmark = pytest.mark.validation

# A heap is one realization of a chaotic fill. Rerun at physics 3 (901206f), the three heaps came out at 16.6,
# 22.5 and 28.2 deg where the engine of c024ebb (physics 2; the same contact law, other floating-point summation
# orders in the rebuilt kernels) gave 18.3, 26.0 and 27.5 deg: realizations of one heap differ by up to 3.5 deg,
# more than the 3 deg tolerance. So a case is judged where both realizations lie within the tolerance (D10mm:
# -1.0 and -2.7 deg), recorded as a known disagreement where both lie outside (D2mm: +4.0 and +4.7 deg), and
# recorded, not judged, where they straddle it (D5mm: +3.8 and +0.3 deg).
EQ3_CASES = [
    pytest.param("D10mm", id="D10mm"),
    pytest.param("D5mm", id="D5mm", marks=pytest.mark.xfail(strict=False, reason=(
        "one realization of the 5 mm heap: two engine versions gave +3.8 and +0.3 deg against Eq. 3's 22.2 deg, "
        "straddling the 3 deg tolerance, so it is recorded, not judged (book, validation chapter)"))),
    pytest.param("D2mm", id="D2mm", marks=pytest.mark.xfail(strict=True, reason=(
        "the 2 mm heap is steeper than Eq. 3 beyond the 3 deg in both realizations: phi = 27.5 and 28.2 deg "
        "against 23.5 deg (+4.0 and +4.7 deg; book, validation chapter)"))),
]


@pytest.mark.parametrize("case", [c.values[0] for c in EQ3_CASES])
def test_heap_record_is_of_the_current_physics_and_at_rest(case):
    # a record made before a version that changed nothing a heap depends on (physics 4 changed only how phi
    # becomes friction, and a heap is given its friction) is one of the current physics
    rec = tier.heap_record(case)
    assert dem.unchanged_since(rec["physics_version"], PHYSICS_PARTS), (
        f"{case} was made at physics version {rec['physics_version']}, and a later version changed a part a heap "
        f"depends on: run python benchmarks/heap_validation.py --cases {case} again")
    assert rec["status"] == "ok" and rec["ended_by"] == "rest", rec["warnings"]
    assert rec["n_grains"] == 10640   # Table 1


@pytest.mark.parametrize("case", EQ3_CASES)
def test_heap_record_against_eq3(case):
    rec = tier.heap_record(case)
    expected = tier.eq3_heap(rec["D"])["phi_eq3_deg"]
    assert abs(rec["phi_deg"] - expected) <= tier.HEAP_TOLERANCE_DEG, (
        f"phi = {rec['phi_deg']:.2f} deg (flanks {rec['phi_left_deg']:.2f}, {rec['phi_right_deg']:.2f}) against "
        f"Eq. 3's {expected} deg, tolerance ±{tier.HEAP_TOLERANCE_DEG} deg")


def test_heap_record_uses_table1_friction():
    # the record's friction is Table 1's for each size, so Eq. 3's row applies to it
    for case, D in (("D10mm", 0.010), ("D5mm", 0.005), ("D2mm", 0.002)):
        rec, ref = tier.heap_record(case), tier.eq3_heap(D)
        for key in ("mu_s", "mu_s_w", "mu_r", "mu_r_w"):
            assert rec[key] == pytest.approx(ref[key], rel=1e-9), (case, key)
