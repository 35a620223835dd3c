"""The shipped release: its stores pass ``python -m database verify``, and the README's calibration factors still
hold on it.

Expected values: 0 problems (the store's integrity rule), and the factors the README states ("by 1.21 for E_m and
3.55 for E_K on v0", on the logit of each fraction), parsed from README.md so that the test follows the text a user reads. The factors are
recomputed by designkit's public functions (``designkit.data.training_table``,
``designkit.surrogate.calibration_factor``), never read from the calibration cache. Cost: about a minute.
"""
import pytest

import database
from benchmarks import validation_tier as tier
from database.release import newest_release

pytestmark = pytest.mark.validation


@pytest.mark.parametrize("name", sorted(tier.STORES))
def test_store_verifies_with_no_problem(name):
    out = tier.verify_store(tier.STORES[name])
    assert out["returncode"] == 0, out["output"]
    assert out["problems"] == 0, out["output"]


def test_readme_names_the_shipped_release():
    # the README's factors are "on v0"; the toolkit answers from the newest release of the shipped store
    assert tier.readme_factors()["release"] == newest_release(database.DEFAULT_ROOT)["name"]


def test_readme_calibration_factors_hold_on_the_shipped_release():
    stated = tier.readme_factors()
    measured = tier.recompute_calibration(stated["release"])
    for target in ("E_m", "E_K"):
        assert measured[target] == pytest.approx(stated[target], abs=tier.README_FACTOR_TOLERANCE), (
            f"{target}: README states {stated[target]}, the release gives {measured[target]:.4f}")


def test_readme_factor_parser_reads_the_sentence_across_lines():
    text = "(calibrated ... of its runs;\nby 1.33 for E_m and 2.98\nfor E_K on v0), the release"
    assert tier.readme_factors(text) == {"E_m": 1.33, "E_K": 2.98, "release": "v0"}
    with pytest.raises(ValueError, match="README"):
        tier.readme_factors("no factors here")
