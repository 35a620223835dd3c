"""The committed record of the tier, ``benchmarks/results/validation_tier.json`` (written by
``python benchmarks/validation_tier.py``, printed by the book's verification chapter), is of the current physics
and of the checks as they are defined now. Cost: none (reads one file)."""
import json

import pytest

import dem
from benchmarks import validation_tier as tier

pytestmark = pytest.mark.validation


@pytest.fixture(scope="module")
def record():
    return json.loads(tier.OUT.read_text())


def test_record_is_of_the_current_physics_version(record):
    assert record["physics_version"] == dem.PHYSICS_VERSION
    for name, row in record["checks"].items():
        assert row["physics_version"] == dem.PHYSICS_VERSION, f"{name} was made at another physics version"


def test_record_holds_every_check(record):
    assert set(record["checks"]) == set(tier.CHECKS)


def test_record_was_made_with_the_current_tolerances_and_settings(record):
    assert record["tolerances"] == {"table4_relative": tier.TABLE4_TOLERANCE, "heap_deg": tier.HEAP_TOLERANCE_DEG,
                                    "readme_factor": tier.README_FACTOR_TOLERANCE}
    assert record["settings"]["fidelity"] == tier.FIDELITY and record["settings"]["seed"] == tier.SEED
    assert record["settings"]["heap_case"] == tier.HEAP_CASE
    assert record["settings"]["heap_reduced"] == {str(n): list(s) for n, s in tier.HEAP_REDUCED.items()}
    assert set(record["findings"]) == set(tier.FINDINGS)
    for name, row in record["findings"].items():
        assert row["physics_version"] == dem.PHYSICS_VERSION, f"finding {name} was made at another physics version"


def test_record_expected_values_are_the_references(record):
    # the record compares with what benchmarks/reference and the README say now
    checks = record["checks"]
    for name, theta in tier.FLOW_FRONT_THETAS.items():
        assert checks[name]["expected"] == tier.table4(theta)
    for name, s_over_r in tier.FIG15_CASES.items():
        assert checks[name]["expected"] == tier.fig15_mechanism(s_over_r)
    assert checks["heap_D10mm"]["expected"]["phi_deg"] == tier.eq3_heap(tier.HEAP_D)["phi_eq3_deg"]
    # the heap check restates the committed heap record: it must be the record as it is now
    assert checks["heap_D10mm"]["measured"]["phi_deg"] == tier.heap_record()["phi_deg"]
    assert checks["readme_calibration"]["expected"] == tier.readme_factors()
