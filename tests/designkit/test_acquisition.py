"""The acquisition rule of v1's adaptive batches (designkit.acquisition), on synthetic stores with known answers."""
import pandas as pd
import pytest

from designkit.acquisition import (AcquisitionRule, campaign_done, jeffreys_interval, point_statistics,
                                   proposals_as_points, propose_batch)


def runs(points):
    """Rows of the training table: {(θ/φ, φ, S/r): [(mechanism, E_m), ...]} one entry per seed 1, 2, ..."""
    rows = []
    for (t, p, s), outcomes in points.items():
        for seed, (m, e_m) in enumerate(outcomes, start=1):
            rows.append({"theta_over_phi": t, "phi": p, "s_over_r": s, "mechanism": m, "E_m": e_m, "E_K": 0.5,
                         "seed": seed})
    return pd.DataFrame(rows)


def test_jeffreys_interval_widths_of_the_docstring():
    widths = {(k, n): round(jeffreys_interval(k, n)[1] - jeffreys_interval(k, n)[0], 2)
              for k, n in ((3, 3), (2, 3), (4, 6), (5, 6), (6, 9))}
    assert widths == {(3, 3): 0.44, (2, 3): 0.70, (4, 6): 0.55, (5, 6): 0.46, (6, 9): 0.47}
    assert jeffreys_interval(0, 0) == (0.0, 1.0)


def test_a_split_point_gets_seeds_and_a_unanimous_one_none():
    table = runs({(1.0, 30.0, 4.0): [("R", 0.9)] * 3, (1.0, 30.0, 5.0): [("R", 0.85), ("R", 0.8), ("P", 0.7)]})
    stats = point_statistics(table)
    assert list(stats["settled"]) == [True, False]
    batch = propose_batch(table)
    assert [(p.s_over_r, p.reason, p.seeds) for p in batch] == [(5.0, "seeds", (4, 5, 6))]


def test_a_change_of_letter_between_openings_is_split_at_its_midpoint():
    # a step from R (E_m 0.9) at S/r <= 4 to I (E_m 0.05) at S/r >= 8: the rule must look between 4 and 8
    table = runs({(1.0, 30.0, s): [("R" if s <= 4 else "I", 0.9 if s <= 4 else 0.05)] * 3 for s in (2.0, 4.0, 8.0)})
    batch = propose_batch(table)
    assert [(p.s_over_r, p.reason) for p in batch] == [(6.0, "boundary")]
    assert batch[0].score == pytest.approx(1.0 + 0.85)
    # once 6 is sampled (still R), the step lies in (6, 8): split again at 7, and not where nothing changes
    table = pd.concat([table, runs({(1.0, 30.0, 6.0): [("R", 0.85)] * 3})])
    assert [p.s_over_r for p in propose_batch(table)] == [7.0]
    # at 7 the letter is I: the step lies within (6, 7), closer than min_gap: the line is done
    table = pd.concat([table, runs({(1.0, 30.0, 7.0): [("I", 0.1)] * 3})])
    assert propose_batch(table) == [] and campaign_done(table)


def test_a_fast_change_of_retention_without_a_change_of_letter_is_split_too():
    table = runs({(0.67, 30.0, 6.0): [("B", 0.8)] * 3, (0.67, 30.0, 10.0): [("B", 0.3)] * 3})
    assert [(p.s_over_r, round(p.score, 6)) for p in propose_batch(table)] == [(8.0, 0.5)]
    quiet = runs({(0.67, 30.0, 6.0): [("B", 0.8)] * 3, (0.67, 30.0, 10.0): [("B", 0.65)] * 3})
    assert propose_batch(quiet) == []


def test_the_batch_is_ranked_and_bounded_by_size_and_budget():
    points = {(t, 30.0, s): [("R", 0.9), ("P", 0.7), ("R", 0.9)] for t in (0.5, 1.0) for s in (4.0, 5.0)}
    table = runs(points)
    rule = AcquisitionRule(batch_runs=6)
    batch = propose_batch(table, rule)
    assert len(batch) == 2 and sum(len(p.seeds) for p in batch) == 6
    assert [(p.theta_over_phi, p.s_over_r) for p in batch] == [(0.5, 4.0), (0.5, 5.0)]  # equal scores: order
    assert sum(len(p.seeds) for p in propose_batch(table, rule, budget_left=4)) == 3
    assert propose_batch(table, rule, budget_left=0) == [] and campaign_done(table, rule, budget_left=0)
    points = proposals_as_points(batch)
    assert points[0] == {"theta": 15.0, "phi": 30.0, "s_over_r": 4.0, "seed": 4} and len(points) == 6


def test_bad_thresholds_and_tables_are_refused_by_name():
    with pytest.raises(ValueError, match="width must lie in"):
        AcquisitionRule(width=0.0)
    with pytest.raises(ValueError, match="batch_runs must be an integer >= 1"):
        AcquisitionRule(batch_runs=0)
    with pytest.raises(ValueError, match="min_gap must be a finite number > 0"):
        AcquisitionRule(min_gap=float("nan"))
    with pytest.raises(ValueError, match="lacks the columns"):
        point_statistics(pd.DataFrame({"theta_over_phi": [1.0]}))
    with pytest.raises(ValueError, match="budget_left must be an integer >= 0"):
        propose_batch(runs({(1.0, 30.0, 4.0): [("R", 0.9)]}), budget_left=-1)


def test_point_statistics_give_E_K_mean_and_scatter_leaving_out_missing_values():
    table = runs({(1.0, 30.0, 4.0): [("R", 0.9)] * 3, (1.0, 30.0, 6.0): [("B", 0.5)] * 3})
    table.loc[table["s_over_r"] == 4.0, "E_K"] = [0.4, 0.6, 0.8]
    table.loc[(table["s_over_r"] == 6.0) & (table["seed"] == 3), "E_K"] = float("nan")
    stats = point_statistics(table).set_index("s_over_r")
    assert stats.loc[4.0, "E_K_mean"] == pytest.approx(0.6) and stats.loc[4.0, "E_K_sd"] == pytest.approx(0.2)
    assert stats.loc[6.0, "E_K_n"] == 2 and stats.loc[6.0, "E_K_mean"] == pytest.approx(0.5)
    assert "E_K_mean" not in point_statistics(table.drop(columns="E_K")).columns
