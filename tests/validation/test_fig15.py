"""The article's Fig. 15 cases R and I at θ/φ = 1.17 (θ = 35°, φ = 30°).

Runs: the barrier run at S/r = 4 (article: R, rapid) and S/r = 10 (article: I, ineffective), ``quick`` (the
design database's preset, 150 s at most), seed 1, against the shared undisturbed run at θ = 35°. Cost: about 4
and 4-15 minutes (S/r = 10 drains for about 55 s of simulated time).

Both letters are realizations of a chaotic flow: at S/r = 4 R and P alternate between seeds (8 or 9 of the ten
layers clogged decides), and at S/r = 10 five of nine runs of the fidelity study read B (the last grains jam in the
lowest layers, E_m <= 0.11) and four read I (book, fidelity chapter). One seed's letter is therefore not a test
that another CPU would reproduce. What each case is checked by is the article's description of it, measured with
the thresholds of the mechanism rule itself (``benchmarks.validation_tier.FIG15_PROPERTIES``, fixed before these
runs were looked at): R, "rapid" clogging that keeps the material, is at least half the layers clogged within the
rule's rapid time with E_m >= 0.5; I, "little material behind the wings", is E_m below the rule's low retention
0.2. Either would fail if the slit stayed open at S/r = 4 or held the flow at S/r = 10. The letter and whether it
is the article's go to the tier's record, which the book prints.
"""
import pytest

from benchmarks import validation_tier as tier

pytestmark = [pytest.mark.validation, pytest.mark.xdist_group("theta35")]


def _case(s_over_r, tier_work, undisturbed):
    result = tier.fig15_run(s_over_r, tier_work / f"fig15_sr{s_over_r:g}", undisturbed)
    assert result["status"] == "ok", result.get("error")
    return tier.fig15_numbers(result, s_over_r)


def _describe(case):
    m = case["measured"]
    return (f"mechanism {m['mechanism']} (article {case['expected']}): E_m = {m['E_m']:.3f}, clogged fraction "
            f"{m['clogged_fraction']}, tau_last = {m['tau_last']}, ended by {m['ended_by']} at {m['t_end']:.1f} s; "
            f"criteria {case['criteria']}")


def test_fig15_rapid_at_s_over_r_4(tier_work, undisturbed_theta35):
    case = _case(4.0, tier_work, undisturbed_theta35)
    assert case["expected"] == "R"
    assert case["passed"], _describe(case)


def test_fig15_ineffective_at_s_over_r_10(tier_work, undisturbed_theta35):
    case = _case(10.0, tier_work, undisturbed_theta35)
    assert case["expected"] == "I"
    assert case["passed"], _describe(case)
