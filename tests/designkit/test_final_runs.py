"""Not-final runs in designkit: the training table carries ``final``, keeps those runs by its rule (or leaves
them out when asked), and an answer warns when one lies next to its band, naming it, and only then."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

import database
from designkit import recommend_slit
from designkit.data import training_table
from designkit.recommend import not_final_caveat, not_final_near
from designkit.region import SampledRegion
from designkit.surrogate import Surrogate
from tests.designkit.conftest import S_OVER_R, THETAS, synthetic_result


def make_store_with_cut_runs(root, cut) -> str:
    """The synthetic grid (φ = 30°, THETAS × S_OVER_R and the undisturbed runs) as release v0, the barrier runs at
    the (θ, S/r) of ``cut`` ended by the time limit (not final)."""
    store = database.Store(root)
    results = [synthetic_result(t, None) for t in THETAS]
    for t in THETAS:
        for s in S_OVER_R:
            r = synthetic_result(t, s)
            if (t, s) in cut:
                r["ended_by"] = "max_time"
            results.append(r)
    store.append_many(results)
    database.create_release(store, "v0", note="synthetic runs for the tests")
    return root


@pytest.fixture(scope="module")
def cut_wide(tmp_path_factory):
    """Not final: θ = 35°, S/r = 10 and 12, the widest openings."""
    return make_store_with_cut_runs(tmp_path_factory.mktemp("wide"), {(35.0, 10.0), (35.0, 12.0)})


@pytest.fixture(scope="module")
def cut_narrow(tmp_path_factory):
    """Not final: θ = 35°, S/r = 2 and 3, the narrowest openings."""
    return make_store_with_cut_runs(tmp_path_factory.mktemp("narrow"), {(35.0, 2.0), (35.0, 3.0)})


def test_the_training_table_carries_final_and_keeps_the_not_final_runs(cut_wide):
    table = training_table(root=cut_wide)
    assert len(table) == 5 * 9  # every barrier run of the grid, the two cut ones too
    cut = table[~table["final"]]
    assert sorted(zip(cut["theta"], cut["s_over_r"])) == [(35.0, 10.0), (35.0, 12.0)]
    assert table["final"].dtype == bool
    only_final = training_table(root=cut_wide, final_only=True)
    assert len(only_final) == 45 - 2 and only_final["final"].all()
    assert len(Surrogate(table, "v0").table) == 45  # the rule: kept in the fit
    with pytest.raises(ValueError, match="final_only"):
        training_table(root=cut_wide, final_only="yes")


def test_a_frame_without_the_flag_gets_it_from_how_each_run_ended():
    runs = database.load("v0").drop(columns="final")
    table = training_table(runs=runs)
    # release v0: 13 of its 45 barrier runs stopped at the 60 s limit (book/design.md)
    assert len(table) == 45 and int((~table["final"]).sum()) == 13


# a hand-made table: two sampled slopes, four openings each; not final at (1.0, 6), (1.0, 8) and (0.5, 4)
HAND = pd.DataFrame({
    "theta_over_phi": [0.5] * 4 + [1.0] * 4, "phi": [30.0] * 8, "s_over_r": [2.0, 4.0, 6.0, 8.0] * 2,
    "theta": [15.0] * 4 + [30.0] * 4, "fidelity": ["quick"] * 8,
    "final": [True, False, True, True, True, True, False, False]})
REGION = SampledRegion(HAND[["theta_over_phi", "phi"]].to_numpy())


def test_runs_next_to_the_band_at_the_slope_of_the_query_count():
    # at θ/φ = 1.0 a band S/r 4 to 5 is drawn between the openings 2 and 6 (its neighbours) through 4: the cut run
    # at 6 counts, the one at 8 lies beyond the neighbour and cannot move the band, nor (0.5, 4) at another slope
    near = not_final_near(HAND, REGION, 1.0, 30.0, 4.0, 5.0)
    assert list(zip(near["theta_over_phi"], near["s_over_r"])) == [(1.0, 6.0)]
    # a band reaching 6.5: 8 is then its upper neighbour
    near = not_final_near(HAND, REGION, 1.0, 30.0, 4.0, 6.5)
    assert list(zip(near["theta_over_phi"], near["s_over_r"])) == [(1.0, 6.0), (1.0, 8.0)]
    # between the two slopes both are read: (0.5, 4) inside the band joins
    near = not_final_near(HAND, REGION, 0.75, 30.0, 4.0, 5.0)
    assert list(zip(near["theta_over_phi"], near["s_over_r"])) == [(0.5, 4.0), (1.0, 6.0)]
    # a band of S/r 2 to 2 at θ/φ = 1.0: neighbour 4 only, which is final
    assert not_final_near(HAND, REGION, 1.0, 30.0, 2.0, 2.0).empty


def test_the_caveat_names_the_runs_and_what_to_do():
    assert not_final_caveat(HAND.iloc[0:0], "v0") == []
    (text,) = not_final_caveat(HAND.iloc[[6, 7]], "v0")
    assert "2 run(s) of release 'v0'" in text and "theta = 30 deg at S/r = 6, 8" in text
    assert "--max-time SECONDS" in text and "longer max_time" in text    # a flag of dem run and a key of a sweep
    assert "--fidelity quick" in text                                     # the runs' own preset


def test_an_answer_warns_of_cut_runs_inside_its_band(cut_narrow):
    # a full-retention band always starts at the narrowest sampled opening (S/r = 2), where a run was cut
    rec = recommend_slit(0.5, theta=35.0, phi=30.0, objective="full_retention", root=cut_narrow,
                         band_uncertainty=False, progress=False)
    assert rec.s_over_r_min == 2.0
    cut = [w for w in rec.warnings if "cut by the time limit" in w]
    assert len(cut) == 1 and "theta = 35 deg at S/r = 2" in cut[0]


def test_an_answer_does_not_warn_of_cut_runs_far_from_its_band(cut_wide):
    # the synthetic truth clogs rapidly below S/r = 3.9 and is ineffective from 8.9: a full-retention band ends well
    # before 10, so the runs cut at 10 and 12 cannot move it
    rec = recommend_slit(0.5, theta=35.0, phi=30.0, objective="full_retention", root=cut_wide,
                         band_uncertainty=False, progress=False)
    assert rec.s_over_r_max < 8.0
    assert not any("cut by the time limit" in w for w in rec.warnings)
    # and at the widest openings, where the energy-breaking band of the lowest E_K level reaches, it does
    rec = recommend_slit(0.5, theta=35.0, phi=30.0, objective="energy_breaking", E_K_level=0.0, root=cut_wide,
                         band_uncertainty=False, progress=False)
    assert rec.s_over_r_max == 12.0 and np.isfinite(rec.E_K)
    assert any("theta = 35 deg at S/r = 10, 12" in w for w in rec.warnings)


# -- a verdict the bootstrap refits do not share ----------------------------------------------------------------

def test_a_verdict_few_refits_reach_is_qualified_and_says_what_to_do():
    from designkit.recommend import VERDICT_AGREEMENT, uncertain_verdict_caveat

    where = dict(theta=20.0, phi=30.0, fidelity="quick", objective="full_retention")
    assert uncertain_verdict_caveat(True, None, **where) == []                     # no refits: nothing to say
    assert uncertain_verdict_caveat(True, VERDICT_AGREEMENT, **where) == []         # enough refits agree
    assert uncertain_verdict_caveat(False, 1.0 - VERDICT_AGREEMENT, **where) == []
    (met,) = uncertain_verdict_caveat(True, 0.55, **where)
    assert "the objective is met, but only 55 % of the models refitted" in met and "tentative" in met
    assert "python -m dem run slit-dam --theta 20 --phi 30 --s-over-r S_OVER_R --fidelity quick" in met
    (unmet,) = uncertain_verdict_caveat(False, 0.35, **where)
    assert "no opening meets the objective, but 35 % of the models refitted" in unmet and "within reach" in unmet


def test_the_answer_carries_the_warning_of_an_uncertain_verdict(synthetic_store, monkeypatch):
    import designkit.recommend as recommend

    def edges(surrogate, theta_over_phi, phi, objective, params, level=0.9):
        return {"min": (2.0, 2.0), "max": (3.0, 5.0), "met_fraction": 0.5}

    monkeypatch.setattr(recommend, "band_edge_intervals", edges)
    rec = recommend.recommend_slit(0.5, 20.0, 30.0, objective="full_retention", root=synthetic_store)
    said = [w for w in rec.warnings if "refitted to resampled runs" in w]
    assert len(said) == 1 and "50 %" in said[0] and rec.band_met_fraction == 0.5


def test_a_level_above_what_the_models_predict_is_named_with_what_to_ask_for():
    from designkit.common import FRACTION_CLIP
    from designkit.recommend import unreachable_level_caveat

    top = 1.0 - FRACTION_CLIP
    assert unreachable_level_caveat("full_retention", {"probability": 0.9, "holding": top}) == []
    assert unreachable_level_caveat("progressive", {"retained": (0.3, 0.99)}) == []
    (held,) = unreachable_level_caveat("full_retention", {"probability": 0.9, "holding": 0.99})
    assert held.startswith(f"holding = 0.99 is above {top:g}") and "rests on rapid clogging R" in held
    (level,) = unreachable_level_caveat("energy_breaking", {"E_K_level": 0.995})
    assert level.startswith("E_K_level = 0.995") and f"Ask for a level below {top:g}" in level
