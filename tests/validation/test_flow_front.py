"""The flow front before impact at two slopes against the article's Table 4.

Runs: the undisturbed slit-dam run (``quick``, the design database's preset, seed 1) at θ = 20° (θ/φ = 0.67), cut
at 3 s once its front has passed the barrier plane (a run is deterministic up to its end, so its v_f and h_f are
the full run's), and at θ = 35° (θ/φ = 1.17), the full undisturbed run the Fig. 15 cases share. v_f and h_f are
read as the scene reads them (``dem/scenes/slit_dam.py``: ``dem.measurements.flow_front`` 1 m behind the foremost
grain, at the last observation before the front passes the barrier plane). Expected: Table 4
(``benchmarks/reference/flow_front_table4.csv``). Tolerance: ``TABLE4_TOLERANCE`` (20 %) relative, the spread of
the measurement itself here (``benchmarks/validation_tier.py`` says why); h_f is recorded, not judged
(its seed scatter exceeds the tolerance, see CASES). Cost: about 1 and 2.5 minutes.
"""
import math

import pytest

from benchmarks import validation_tier as tier

pytestmark = pytest.mark.validation

TOL = tier.TABLE4_TOLERANCE


@pytest.fixture(scope="module")
def undisturbed_theta20(tier_work):
    return tier.undisturbed_run(20.0, tier_work / "undisturbed_theta20", max_time=tier.FLOW_FRONT_CUT)


def _front(result, theta):
    # the front must have been read, and before it reached the barrier plane
    assert math.isfinite(result["t0"]), "the front never reached the barrier plane"
    assert math.isfinite(result["v_f"]) and math.isfinite(result["h_f"])
    return tier.flow_front_numbers(result, theta)


def _assert_within(front, key):
    ref, got = front["expected"][key], front["measured"][key]
    assert got == pytest.approx(ref, rel=TOL), (
        f"{key} = {got:.3f} against Table 4's {ref:.3f} ({100 * (got / ref - 1):+.0f} %, tolerance ±{100 * TOL:.0f} %)")


# Known disagreements, measured with the current engine (physics version 2, quick, seed 1); the tolerance is
# not loosened to hide them. The book's validation chapter discusses the gap (likely sources: the block's
# shape, which the article does not give, the floor's rolling resistance, where the article's section sits).
SLOW_FRONT = ("the engine's front is about 37 % slower than Table 4's at θ = 20-40° (book, validation "
              "chapter); measured here: ")
# h_f of one seed cannot decide against a 20 % tolerance: over seeds 1-3 of the same settings (the flow-front study
# of the physics-3 work, benchmarks/results/flow_front_study.json on that branch) the 95 % quantile reads +16, +59,
# +20 % at θ = 20° and +24, +19, +23 % at θ = 35°, and on a CPU of another instruction set a run is another
# realization. So h_f is measured and recorded (the tier's record, printed by the book) but is not a verdict:
# a non-strict expected failure, which neither a pass nor a failure of one realization turns into a CI failure.
H_F_SCATTER = ("h_f of one realization: its seed-to-seed scatter (+16 to +59 % at θ = 20°, +19 to +24 % at 35°) "
               "exceeds the 20 % tolerance, so it is recorded, not judged")
CASES = [
    pytest.param(20.0, "v_f", marks=[pytest.mark.xdist_group("theta20"), pytest.mark.xfail(
        strict=True, reason=SLOW_FRONT + "v_f = 3.41 m/s against 5.38 m/s at θ = 20° (-37 %)")], id="theta20-v_f"),
    pytest.param(20.0, "h_f", marks=[pytest.mark.xdist_group("theta20"), pytest.mark.xfail(
        strict=False, reason=H_F_SCATTER)], id="theta20-h_f"),
    pytest.param(35.0, "v_f", marks=[pytest.mark.xdist_group("theta35"), pytest.mark.xfail(
        strict=True, reason=SLOW_FRONT + "v_f = 4.94 m/s against 7.83 m/s at θ = 35° (-37 %)")], id="theta35-v_f"),
    pytest.param(35.0, "h_f", marks=[pytest.mark.xdist_group("theta35"), pytest.mark.xfail(
        strict=False, reason=H_F_SCATTER)], id="theta35-h_f"),
]


@pytest.mark.parametrize("theta, key", CASES)
def test_flow_front_against_table4(theta, key, request):
    result = request.getfixturevalue("undisturbed_theta20" if theta == 20.0 else "undisturbed_theta35")
    _assert_within(_front(result, theta), key)


@pytest.mark.xdist_group("theta20")
def test_cut_run_reads_the_front_before_its_end(undisturbed_theta20):
    # the cut must not be what ended the reading: the front passed the barrier plane well before 3 s
    assert undisturbed_theta20["t0"] < tier.FLOW_FRONT_CUT - 0.5
