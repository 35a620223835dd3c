"""The validation tier's decision rules on hand-made numbers (no run; the tier itself is tests/validation)."""
import math

import pytest

from benchmarks import validation_tier as tier


@pytest.mark.parametrize("letter, E_m, f, tau, holds", [
    ("R", 0.914, 0.8, 11.2, True),          # a rapid clog of eight layers, most material kept
    ("R", 0.914, 0.4, 11.2, False),         # under half the layers
    ("R", 0.914, 0.8, 136.0, False),        # clogged after the rapid time
    ("R", 0.49, 0.8, 11.2, False),          # lets most material go
    ("R", 0.914, 0.8, math.nan, False),     # never clogged
    ("I", 0.08, 0.0, math.nan, True),
    ("I", 0.11, 0.3, 50.0, True),           # a late basal jam with little behind it (read B by the rule)
    ("I", 0.2, 0.0, math.nan, False),       # at the bound: not "little"
    ("I", math.nan, 0.0, math.nan, False),
])
def test_fig15_properties_by_hand(letter, E_m, f, tau, holds):
    """The criteria on hand-made cases (no run): each bound decides on its own."""
    assert tier.fig15_properties_hold(letter, E_m, f, tau) is holds
