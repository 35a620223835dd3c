"""The article's Fig. 15 cases R and I at θ/φ = 1.17 (θ = 35°, φ = 30°).

Runs: the barrier run at S/r = 4 (article: R, rapid) and S/r = 10 (article: I, ineffective), ``quick`` (the
design database's preset, 150 s at most), seed 1, against the shared undisturbed run at θ = 35°. The letter comes
from ``dem.measurements.classify_mechanism`` as the scene applies it. Expected: Fig. 15
(``benchmarks/reference/slit_dam_article_findings.csv``); exact. Cost: about 4 and 4-15 minutes (S/r = 10
drains for about 55 s of simulated time).

Both letters are realizations of a chaotic flow: at S/r = 4 R and P alternate between seeds, and at S/r = 10
five of nine runs of the fidelity study read B (the last grains jam in the lowest layers, E_m <= 0.11) and four
read I (book, fidelity chapter). Seed 1 at ``quick`` reads P and I here, as it did in the study. On a CPU of
another instruction set the run is another realization and either letter may change; that is a finding to
report, not a tolerance to widen.
"""
import pytest

from benchmarks import validation_tier as tier

pytestmark = [pytest.mark.validation, pytest.mark.xdist_group("theta35")]


def _case(s_over_r, tier_work, undisturbed):
    result = tier.fig15_run(s_over_r, tier_work / f"fig15_sr{s_over_r:g}", undisturbed)
    assert result["status"] == "ok", result.get("error")
    return tier.fig15_numbers(result, s_over_r)


def _assert_article(case):
    m = case["measured"]
    assert m["mechanism"] == case["expected"], (
        f"{m['mechanism']} against the article's {case['expected']}: E_m = {m['E_m']:.3f}, clogged fraction "
        f"{m['clogged_fraction']}, tau_last = {m['tau_last']}, ended by {m['ended_by']} at {m['t_end']:.1f} s")


@pytest.mark.xfail(strict=True, reason=(
    "measured P, not R: the slit clogs within tau = 11.2 (rapid) and holds E_m = 0.914, but only 8 of the 10 "
    "layers in front of it are clogged at the end (the rule's R needs 9), so rule 4 reads P; at S/r = 4 R and P "
    "alternate between seeds and presets (book, fidelity chapter: quick seeds 1 and 2 P, seed 3 R)"))
def test_fig15_rapid_at_s_over_r_4(tier_work, undisturbed_theta35):
    _assert_article(_case(4.0, tier_work, undisturbed_theta35))


def test_fig15_ineffective_at_s_over_r_10(tier_work, undisturbed_theta35):
    _assert_article(_case(10.0, tier_work, undisturbed_theta35))
