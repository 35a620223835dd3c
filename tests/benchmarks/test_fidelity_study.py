"""The fidelity study's analysis on synthetic runs: pooled scatter, noise band, variant recognition."""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from benchmarks import downstream_grains as downstream
from benchmarks import fidelity_study as study


def _runs(variant, E_m, E_K, paper=None, theta=35.0, s_over_r=4.0):
    rows = []
    for seed, (em, ek) in enumerate(zip(E_m, E_K), start=1):
        row = {"variant": variant, "theta": theta, "s_over_r": s_over_r, "seed": seed, "E_m": em, "E_K": ek,
               "ended_by": "rest", "wall_seconds": 100.0 * seed, "run_id": f"{variant}-{seed}"}
        if paper is not None:
            row["dE_m"] = em - paper[0][seed - 1]
            row["dE_K"] = ek - paper[1][seed - 1]
        rows.append(row)
    return rows


def test_point_table_pools_the_scatter_resolves_errors_beyond_the_band_and_excludes_small_ones():
    from scipy.stats import t as student_t

    paper = ([0.90, 0.92, 0.91], [0.50, 0.52, 0.51])
    close = ([0.905, 0.915, 0.912], [0.505, 0.515, 0.512])
    far = ([0.99, 0.99, 0.98], [0.51, 0.52, 0.51])
    table = pd.DataFrame(_runs("paper", *paper, paper=paper) + _runs("quick", *close, paper=paper)
                         + _runs("kn_1e7", *far, paper=paper)
                         + [{**_runs("kn_1e5", [0.0], [0.0])[0], "ended_by": "failed", "E_m": np.nan}])
    points = study.point_table(table).set_index("variant")
    # a failed run is in no mean and no scatter, but counted
    assert points.loc["kn_1e5", "seeds"] == 0 and points.loc["kn_1e5", "failed"] == 1
    assert pd.isna(points.loc["kn_1e5", "verdict"])
    # pooled over the three variants with three seeds each: sqrt(sum 2 s_i^2 / 6)
    variances = [np.var(v, ddof=1) for v in (paper[0], close[0], far[0])]
    sigma = math.sqrt(np.mean(variances))
    assert points.loc["quick", "scatter_E_m"] == pytest.approx(sigma)
    assert points.loc["quick", "scatter_dof"] == 6
    se = sigma * math.sqrt(1 / 3 + 1 / 3)
    assert points.loc["quick", "band_E_m"] == pytest.approx(student_t.ppf(0.975, 6) * se)
    error = np.mean(close[0]) - np.mean(paper[0])
    assert points.loc["quick", "error_E_m"] == pytest.approx(error)
    assert points.loc["quick", "bound_E_m"] == pytest.approx(abs(error) + student_t.ppf(0.95, 6) * se)
    # quick: within 0.004 of paper at a scatter of 0.01, so any error beyond 0.05 is excluded
    assert points.loc["quick", "verdict_E_m"] == "equivalent" and points.loc["quick", "verdict"] == "equivalent"
    # kn_1e7: E_m higher by 0.077, resolved, and shown to be beyond the margin of 0.05
    assert points.loc["kn_1e7", "resolved_E_m"] and points.loc["kn_1e7", "least_E_m"] > study.MARGIN_E_M
    assert points.loc["kn_1e7", "verdict_E_m"] == "different" and points.loc["kn_1e7", "verdict"] == "different"
    # quick's E_K error of 0.0033 at a scatter of 0.01 is not resolved
    assert not points.loc["quick", "resolved_E_K"]
    assert pd.isna(points.loc["paper", "verdict"]) and pd.isna(points.loc["paper", "error_E_m"])


def test_point_table_tells_a_resolved_error_from_one_that_matters():
    # a step that shifts E_m by 0.01 at a scatter of 0.002: resolved, but shown to be smaller than the margin
    paper = ([0.900, 0.902, 0.898], [0.50, 0.51, 0.505])
    shifted = ([0.910, 0.912, 0.908], [0.50, 0.51, 0.505])
    table = pd.DataFrame(_runs("paper", *paper, paper=paper) + _runs("dt_10", *shifted, paper=paper))
    row = study.point_table(table).set_index("variant").loc["dt_10"]
    assert row["resolved_E_m"] and row["verdict_E_m"] == "equivalent"


def test_chance_agreement_of_mechanisms_counts_each_run_once():
    rows = [{"variant": v, "theta": 35.0, "s_over_r": 4.0, "seed": i, "mechanism": m, "ended_by": "rest",
             "run_id": f"{v}-{i}"} for v, i, m in (("paper", 1, "R"), ("quick", 1, "R"), ("quick", 2, "P"),
                                                    ("quick", 3, "B"))]
    rows.append({**rows[1], "variant": "quick_60s"})  # the same run under the other limit's name: left out
    rows.append({**rows[0], "variant": "dt_50"})      # paper's run under its other name: once
    chance = study.chance_agreement(pd.DataFrame(rows))
    # R, R, P, B: of the six pairs of distinct runs one agrees (the two R)
    assert chance[(35.0, 4.0)] == pytest.approx(1 / 6)


def test_t_stop_baseline_compares_every_pair_of_distinct_runs():
    nan = float("nan")
    profiles = {"p1": [1.0, 2.0, nan], "q1": [1.5, 3.0, nan], "q2": [1.0, nan, nan]}
    rows = [{"variant": v, "theta": 20.0, "s_over_r": 6.0, "seed": i, "ended_by": "rest", "run_id": rid}
            for v, i, rid in (("paper", 1, "p1"), ("quick", 1, "q1"), ("quick", 2, "q2"))]
    rows.append({**rows[1], "variant": "quick_60s"})  # the same run again: not a pair with itself
    base = study.t_stop_baseline(pd.DataFrame(rows), profiles).iloc[0]
    # pairs p1-q1: no mismatch, |0.5| and |1.0| -> 0.75; p1-q2: 1 of 3 layers, 0; q1-q2: 1 of 3, 0.5
    assert base["t_stop_mismatch_seeds"] == pytest.approx((0 + 1 / 3 + 1 / 3) / 3)
    assert base["t_stop_mae_seeds"] == pytest.approx((0.75 + 0.0 + 0.5) / 3)


def test_point_table_calls_an_error_undecided_where_the_scatter_hides_it():
    # a wide slit that arches over in some runs only: E_m scatters by ~0.2, so three seeds can neither
    # resolve the 0.1 difference nor exclude one of 0.05
    paper = ([0.30, 0.60, 0.40], [0.50, 0.51, 0.50])
    quick = ([0.35, 0.70, 0.55], [0.50, 0.51, 0.505])
    table = pd.DataFrame(_runs("paper", *paper, paper=paper) + _runs("quick", *quick, paper=paper))
    row = study.point_table(table).set_index("variant").loc["quick"]
    assert row["verdict_E_m"] == "undecided" and not row["decidable_E_m"]
    assert row["verdict_E_K"] == "equivalent" and row["verdict"] == "undecided"


def test_point_table_counts_a_shared_run_once_and_pools_only_the_presets_time_limit():
    paper = ([0.90, 0.92, 0.91], [0.50, 0.52, 0.51])
    # quick's seed 3 drained to the 150 s limit without an arch: a valid outcome under that limit
    quick = _runs("quick", [0.905, 0.915, 0.70], [0.505, 0.515, 0.512], paper=paper)
    quick[2]["ended_by"] = "max_time"
    shared = [dict(row, variant="quick_60s") for row in quick[:2]]  # the same runs, rest before 60 s
    cut = dict(_runs("quick_60s", [0.40], [0.45], paper=paper)[0], seed=3, run_id="cut", ended_by="max_time")
    table = pd.DataFrame(_runs("paper", *paper, paper=paper) + quick + shared + [cut])
    points = study.point_table(table).set_index("variant")
    variances = [np.var(v, ddof=1) for v in (paper[0], [0.905, 0.915, 0.70])]
    assert study.OTHER_TIME_LIMIT == ("quick_60s",)
    assert points.loc["quick", "scatter_dof"] == 4  # paper's and quick's three runs, each once; not quick_60s'
    assert points.loc["quick", "scatter_E_m"] == pytest.approx(math.sqrt(np.mean(variances)))
    assert points.loc["quick_60s", "seeds"] == 3  # its own cut-off run is in its means, not in the scatter


def test_point_table_leaves_the_verdict_open_without_replicate_seeds():
    paper = ([0.90], [0.50])
    table = pd.DataFrame(_runs("paper", *paper, paper=paper) + _runs("quick", [0.99], [0.60], paper=paper))
    points = study.point_table(table).set_index("variant")
    assert points.loc["quick", "scatter_dof"] == 0
    assert math.isnan(points.loc["quick", "scatter_E_m"])
    assert points.loc["quick", "error_E_m"] == pytest.approx(0.09)  # the error is measured,
    assert "verdict" not in points or pd.isna(points.loc["quick", "verdict"])  # but not judged without a σ


def test_stored_runs_are_assigned_to_their_variants():
    from dem.scenes.presets import SLIT_DAM_PRESETS

    t_c = 2.0e-3

    def run(fidelity, dt, k_n=1e6, max_time=None, ended_by="rest", t_end=30.0):
        return {"fidelity": fidelity, "k_n": k_n, "contact_duration": t_c, "dt": dt, "ended_by": ended_by,
                "max_time": SLIT_DAM_PRESETS[fidelity]["max_time"] if max_time is None else max_time, "t_end": t_end}

    paper_dt = SLIT_DAM_PRESETS["paper"]["time_step_fraction"] * t_c
    standard_dt = SLIT_DAM_PRESETS["standard"]["time_step_fraction"] * t_c
    quick_dt = SLIT_DAM_PRESETS["quick"]["time_step_fraction"] * t_c
    # presets are compared by their settings: paper is standard at t_c/50
    assert study.variants_of(run("paper", paper_dt)) == ["paper", "dt_50"]
    assert study.variants_of(run("standard", t_c / 50)) == ["paper", "dt_50"]
    assert study.variants_of(run("paper", t_c / 100)) == ["dt_100"]
    assert study.variants_of(run("standard", t_c / 100)) == ["dt_100"]
    assert study.variants_of(run("standard", standard_dt, k_n=1e7)) == ["kn_1e7"]
    assert study.variants_of(run("standard", t_c / 33)) == []
    # at rest before 60 s: the same run under either time limit
    assert sorted(study.variants_of(run("quick", quick_dt, max_time=60.0))) == ["quick", "quick_60s"]
    # cut off by the 60 s limit: only the old preset
    assert study.variants_of(run("quick", quick_dt, max_time=60.0, ended_by="max_time", t_end=60.0)) == ["quick_60s"]
    # at rest after 60 s under the longer limit: not what the 60 s run would have been
    assert study.variants_of(run("quick", quick_dt, t_end=90.0)) == ["quick"]
    assert study.variants_of(run("quick", quick_dt, ended_by=None, t_end=None)) == ["quick"]
    # a numerical failure at 1 s under the old standard limit (120 s) is the same failure under the new one
    assert study.variants_of(run("standard", t_c / 10, max_time=120.0, ended_by="error", t_end=1.0)) == ["dt_10"]
    assert study.variants_of(run("standard", t_c / 10, max_time=120.0, ended_by="max_time", t_end=120.0)) == []
    # quick's coarser steps are quick in every other setting
    assert study.variants_of(run("quick", t_c / 6)) == ["quick_dt6"]
    assert study.variants_of(run("quick", t_c / 8)) == ["quick_dt8"]


def test_the_study_runs_and_reads_its_own_physics_version(monkeypatch):
    import database
    from dem.scenes.slit_dam import SlitDamParameters

    sweep = study.variant_sweep("quick_dt6", seeds=(1,), points_wanted=[(35.0, 4.0)])
    assert sweep.physics_version == study.STUDY_PHYSICS_VERSION == 2
    (point,) = sweep.points
    params = SlitDamParameters(theta=35.0, phi=30.0, s_over_r=4.0, seed=1, fidelity="quick")
    assert point["dt"] == pytest.approx(params.contact_duration / 6, rel=1e-12)
    # the stored runs are looked for under the study's version, not the engine's
    seen = {}

    def load(release, root, physics_version, include_failed):
        seen["version"] = physics_version
        raise database.ReleaseError("nothing stored")

    monkeypatch.setattr(database, "load", load)
    assert study.stored_study_runs("unused").empty
    assert seen["version"] == 2


def test_run_skips_what_an_equivalent_stored_run_already_covers(monkeypatch):
    import argparse

    import database.campaign

    covered = {("dt_50", 35.0, 4.0, 1), ("dt_50", 35.0, 4.0, 2), ("quick", 35.0, 4.0, 1)}
    monkeypatch.setattr(study, "stored_coverage", lambda root, with_e_k_runs=False: covered)
    sweeps = []
    monkeypatch.setattr(database.campaign, "run_campaign", lambda sweep, **kw: sweeps.append(sweep) or "ran")
    args = argparse.Namespace(variants="dt_50,quick", seeds="1,2", points="35:4", root="unused", workers=1,
                              threads=1, work_dir="unused", no_progress=True)
    assert study.run(args) == 0
    # dt_50 fully covered (by paper's runs): no campaign; quick: only seed 2 left
    assert [s.name for s in sweeps] == ["fidelity-quick"]
    assert [(p["theta"], p["s_over_r"], p["seed"]) for p in sweeps[0].points] == [(35.0, 4.0, 2)]


def test_status_lists_the_missing_runs_of_each_variant(monkeypatch, capsys):
    import argparse

    rows = [{"variant": "quick", "theta": t, "s_over_r": s, "seed": seed, "status": "ok", "wall_seconds": 360.0}
            for t in study.THETAS for s in study.S_OVER_R for seed in study.SEEDS if (t, s, seed) != (20.0, 10.0, 3)]
    monkeypatch.setattr(study, "stored_study_runs", lambda root: pd.DataFrame(rows))
    assert study.status(argparse.Namespace(root="unused")) == 0
    lines = {line.split(":")[0].strip(): line for line in capsys.readouterr().out.splitlines()}
    assert "17 of 18 stored" in lines["quick"] and lines["quick"].endswith("20:10/3")
    assert "≈ 0.1 core-hours" in lines["quick"]  # the missing run priced at quick's 360 s there
    assert "0 of 18 stored" in lines["paper"]
    # paper has no run yet: 18 runs at quick's cost times its steps per quick step, 50/12
    assert f"≈ {18 * 360 * 50 / 12 / 3600:.1f} core-hours" in lines["paper"]
    # an E_K-window run of paper: still missing as a full run, but marked, and counted for E_K
    window = {"variant": "paper", "theta": 20.0, "s_over_r": 10.0, "seed": 1, "status": "ok", "wall_seconds": 30.0,
              "e_k_only": True}
    frame = pd.DataFrame([dict(r, e_k_only=False) for r in rows] + [window])
    monkeypatch.setattr(study, "stored_study_runs", lambda root: frame)
    assert study.status(argparse.Namespace(root="unused")) == 0
    paper_line = [line for line in capsys.readouterr().out.splitlines() if line.strip().startswith("paper:")][0]
    assert "0 of 18 stored, E_K at 1 (with E_K-window runs)" in paper_line and "20:10/1 (E_K)" in paper_line
    total = [line for line in lines.values() if line.endswith("median cost ratio to quick)")]
    assert total and total[0].startswith(f"{1 + 18 * (len(study.RUN_ORDER) - 1)} runs of the default variants missing")


def test_cost_estimate_scales_quick_by_the_variants_measured_ratio():
    costs = pd.DataFrame([
        {"variant": "quick", "theta": 35.0, "s_over_r": 4.0, "seed": 1, "status": "ok", "wall_seconds": 100.0},
        {"variant": "quick", "theta": 35.0, "s_over_r": 4.0, "seed": 2, "status": "ok", "wall_seconds": 120.0},
        {"variant": "quick", "theta": 20.0, "s_over_r": 6.0, "seed": 1, "status": "ok", "wall_seconds": 200.0},
        {"variant": "standard", "theta": 35.0, "s_over_r": 4.0, "seed": 1, "status": "ok", "wall_seconds": 330.0},
        # a refused run records no cost and is left out
        {"variant": "standard", "theta": 35.0, "s_over_r": 4.0, "seed": 2, "status": "failed", "wall_seconds": 0.0},
    ])
    # standard ran where quick took 110 s (median) for 330 s: three times quick
    assert study.estimated_wall_seconds(costs, "standard", 20.0, 6.0) == pytest.approx(600.0)
    assert study.estimated_wall_seconds(costs, "quick", 20.0, 6.0) == pytest.approx(200.0)
    # no kn_1e7 run yet: steps per quick step, (25 / 12) * sqrt(10)
    assert study.steps_per_quick_step("kn_1e7") == pytest.approx(25 / 12 * math.sqrt(10))
    assert study.estimated_wall_seconds(costs, "kn_1e7", 20.0, 6.0) == pytest.approx(200.0 * 25 / 12 * math.sqrt(10))
    assert math.isnan(study.estimated_wall_seconds(costs, "paper", 35.0, 10.0))  # no quick run there


def test_verdicts_apply_the_decision_rule():
    def point(variant, theta, s_over_r, m, k, decidable=True, failed=0):
        verdict = "different" if "different" in (m, k) else "equivalent" if m == k == "equivalent" else "undecided"
        return {"variant": variant, "theta": theta, "s_over_r": s_over_r, "failed": failed, "verdict_E_m": m,
                "verdict_E_K": k, "decidable_E_m": decidable, "verdict": verdict,
                "resolved_E_m": m == "different", "resolved_E_K": k == "different"}

    six = [(t, s) for t in study.THETAS for s in study.S_OVER_R]
    # E_K equivalent everywhere, E_m equivalent where three seeds can decide it, undecidable at two points
    fit = [point("quick", t, s, "undecided" if s == 10.0 else "equivalent", "equivalent", decidable=s != 10.0)
           for t, s in six]
    # the same, but E_m undecided at a point where it could be decided: not yet
    open_ = [point("standard", t, s, "undecided" if (t, s) == (35.0, 4.0) else "equivalent", "equivalent")
             for t, s in six]
    wrong = [point("kn_1e5", 20.0, 4.0, "equivalent", "different")]
    refused = [point("kn_1e7", 35.0, 4.0, "equivalent", "equivalent", failed=1)]
    partial = [point("dt_10", 20.0, 4.0, "equivalent", "equivalent")]
    v = study.verdicts(pd.DataFrame(fit + open_ + wrong + refused + partial)).set_index("variant")
    assert v.loc["quick", "stands_in"] is True or v.loc["quick", "stands_in"] == True  # noqa: E712
    assert v.loc["quick", "points_undecided"] == "20:10* 35:10*"
    assert v.loc["quick", "points_judged"] == 6
    assert pd.isna(v.loc["standard", "stands_in"]) and v.loc["standard", "points_undecided"] == "35:4"
    assert v.loc["kn_1e5", "stands_in"] == False and v.loc["kn_1e5", "points_different"] == "20:4"  # noqa: E712
    assert v.loc["kn_1e7", "stands_in"] == False and v.loc["kn_1e7", "points_failed"] == "35:4"  # noqa: E712
    assert pd.isna(v.loc["dt_10", "stands_in"])  # one point judged of six


def test_run_groups_the_missing_runs_by_reference_into_one_worker_campaigns(monkeypatch):
    import argparse
    import threading

    import database.campaign

    monkeypatch.setattr(study, "stored_coverage", lambda root, with_e_k_runs=False: {("quick", 20.0, 4.0, 1)})
    calls, lock = [], threading.Lock()

    def fake_campaign(sweep, **kw):
        with lock:
            calls.append((sweep, kw["workers"]))
        return "ran"

    monkeypatch.setattr(database.campaign, "run_campaign", fake_campaign)
    args = argparse.Namespace(variants="quick", seeds="1,2", points="20:4,20:6,35:4", root="unused", workers=2,
                              threads=1, work_dir="unused", no_progress=True)
    assert study.run(args) == 0
    assert all(workers == 1 for _, workers in calls)  # each group a one-worker campaign, two at once
    groups = sorted(tuple((p["theta"], p["s_over_r"], p["seed"]) for p in sweep.points) for sweep, _ in calls)
    # one sweep per (θ, seed), so its barrier runs share their reference; the stored run is left out
    assert groups == [((20.0, 4.0, 2), (20.0, 6.0, 2)), ((20.0, 6.0, 1),), ((35.0, 4.0, 1),), ((35.0, 4.0, 2),)]


def _checkpoint(folder, x, v, x_remove=20.0, no_barrier=False, t=(0.5, 42.0)):
    import json

    folder.mkdir()
    settings = {"fidelity": "standard", "theta": 20.0, "s_over_r": 10.0, "seed": 2, "no_barrier": no_barrier,
                "barrier_thickness": 0.2, "channel_length": 20.0}
    state = {"settings": settings, "geometry": {"x_barrier": 7.0, "x_remove": x_remove}, "t": list(t)}
    (folder / "scene_state.json").write_text(json.dumps(state))
    np.savez(folder / "checkpoint.npz", x=np.asarray(x, float), v=np.asarray(v, float))


def test_downstream_grains_bands_the_passed_grains_and_skips_runs_that_remove_them(tmp_path):
    work = tmp_path / "runs"
    work.mkdir()
    # x_back = 7.2: one grain upstream, one in the slit, then one per band past the back face
    x = [[5.0, 1.0, 0.05], [7.1, 1.0, 0.05], [7.4, 1.0, 0.05], [8.0, 1.0, 0.3], [9.5, 1.0, 0.05], [15.0, 1.0, 0.05]]
    v = [[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.005, 0.0, 0.0], [-0.2, 0.0, 0.0], [2.0, 0.0, 0.0], [5.0, 0.0, 0.0]]
    _checkpoint(work / "keeps", x, v)
    _checkpoint(work / "removes", x, v, x_remove=9.2)  # quick-like: its passed grains tell nothing
    _checkpoint(work / "reference", x, v, no_barrier=True)
    (work / "no_checkpoint_yet").mkdir()
    out = tmp_path / "downstream.csv"
    assert downstream.main(["--work-dir", str(work), "--out", str(out)]) == 0
    table = pd.read_csv(out)
    assert list(table["run_dir"]) == ["keeps"]
    row = table.iloc[0]
    assert (row["t"], row["n_upstream"], row["n_passed"]) == (42.0, 1, 4)
    assert (row["n_near"], row["n_rest_near"], row["n_back_near"]) == (1, 1, 0)
    assert (row["n_mid"], row["n_back_mid"], row["vx_min_mid"], row["z_max_mid"]) == (1, 1, -0.2, 0.3)
    assert (row["n_far"], row["vx_min_far"], row["vx_median_far"], row["n_back_far"]) == (2, 2.0, 3.5, 0)
    # called again on the same checkpoint: no second row; a later checkpoint of the run: appended
    assert downstream.main(["--work-dir", str(work), "--out", str(out)]) == 0
    assert len(pd.read_csv(out)) == 1
    import shutil

    shutil.rmtree(work / "keeps")
    _checkpoint(work / "keeps", x, v, t=(43.0,))
    assert downstream.main(["--work-dir", str(work), "--out", str(out)]) == 0
    assert list(pd.read_csv(out)["t"]) == [42.0, 43.0]


def test_an_e_k_window_run_stands_for_its_variants_full_run_in_e_k_only():
    from dem.scenes.presets import SLIT_DAM_PRESETS

    t_c = 2.0e-3
    quick_dt = SLIT_DAM_PRESETS["quick"]["time_step_fraction"] * t_c
    base = {"fidelity": "quick", "k_n": 1e6, "contact_duration": t_c, "dt": quick_dt}
    window = dict(base, max_time=study.E_K_TIME_LIMIT, ended_by="max_time", t_end=study.E_K_TIME_LIMIT)
    assert study.is_e_k_run(window)
    # the E_K-window run of quick and of quick_60s alike (both limits are past the window), a full run of neither
    assert sorted(study.e_k_variants_of(window)) == ["quick", "quick_60s"]
    assert study.variants_of(window) == []
    # a run cut by another limit is no E_K-window run; one at rest before 6 s is the full run itself
    assert study.e_k_variants_of(dict(window, max_time=60.0, t_end=60.0)) == []
    at_rest = dict(window, ended_by="rest", t_end=5.0)
    assert study.e_k_variants_of(at_rest) == [] and sorted(study.variants_of(at_rest)) == ["quick", "quick_60s"]


def test_point_table_judges_e_k_window_runs_on_e_k_alone():
    paper = ([0.30, 0.60, 0.40], [0.50, 0.51, 0.50])
    table = pd.DataFrame(_runs("paper", *paper, paper=paper)
                         + _runs("quick", [0.35, 0.70, 0.55], [0.50, 0.51, 0.505], paper=paper)
                         + [dict(r, E_m=np.nan, dE_m=np.nan, ended_by=study.E_K_WINDOW, wall_seconds=5.0)
                            for r in _runs("dt_100", [0.0] * 3, [0.502, 0.508, 0.504], paper=paper)])
    points = study.point_table(table).set_index("variant")
    row = points.loc["dt_100"]
    assert (row["seeds"], row["seeds_E_K"]) == (0, 3)
    assert row["verdict_E_K"] == "equivalent" and pd.isna(row["verdict_E_m"]) and pd.isna(row["error_E_m"])
    assert row["verdict"] == "undecided"  # E_m not measured: equivalence is not shown
    assert not row["decidable_E_m"]  # from the point's scatter: three seeds could not decide E_m here anyway
    assert pd.isna(row["median_wall_seconds"])  # an E_K-window run's cost is not the full run's
    # the E_K scatter pools dt_100's three values (dof 2 + 2 + 2), the E_m scatter only the full runs (2 + 2)
    assert (row["scatter_dof"], row["scatter_dof_E_K"]) == (4, 6)
    six = [(t, s) for t in study.THETAS for s in study.S_OVER_R]
    rows = [{"variant": "dt_100", "theta": t, "s_over_r": s, "failed": 0, "verdict_E_m": "equivalent",
             "verdict_E_K": "equivalent", "decidable_E_m": True, "verdict": "equivalent", "resolved_E_m": False,
             "resolved_E_K": False} for t, s in six if s != 10.0]
    rows += [{**{k: row[k] for k in ("verdict_E_K", "decidable_E_m", "verdict", "resolved_E_K")},
              "variant": "dt_100", "theta": t, "s_over_r": 10.0, "failed": 0, "verdict_E_m": np.nan,
              "resolved_E_m": np.nan} for t in study.THETAS]
    v = study.verdicts(pd.DataFrame(rows)).set_index("variant").loc["dt_100"]
    assert v["points_undecided"] == "20:10*(E_K) 35:10*(E_K)" and v["points_resolved"] == ""
    assert v["stands_in"] == True  # noqa: E712  E_m undecidable where it was not run
    rows[-1]["decidable_E_m"] = True  # where E_m could be decided, a point judged on E_K alone is not enough
    assert pd.isna(study.verdicts(pd.DataFrame(rows)).set_index("variant").loc["dt_100", "stands_in"])


def test_run_e_k_only_stops_at_the_window_and_counts_either_kind_of_stored_run(monkeypatch):
    import argparse

    import database.campaign

    seen = {}

    def coverage(root, with_e_k_runs=False):
        seen["with_e_k_runs"] = with_e_k_runs
        return {("dt_100", 20.0, 10.0, 1)}

    monkeypatch.setattr(study, "stored_coverage", coverage)
    sweeps = []
    monkeypatch.setattr(database.campaign, "run_campaign", lambda sweep, **kw: sweeps.append(sweep) or "ran")
    args = argparse.Namespace(variants="dt_100", seeds="1,2", points="20:10", root="unused", workers=1, threads=1,
                              work_dir="unused", no_progress=True, e_k_only=True)
    assert study.run(args) == 0
    assert seen["with_e_k_runs"] is True
    assert [(p["seed"], p["max_time"]) for s in sweeps for p in s.points] == [(2, study.E_K_TIME_LIMIT)]
    assert sweeps[0].name == "fidelity-dt_100-e_k"
    with pytest.raises(SystemExit, match="own time limit"):
        study.run(argparse.Namespace(**{**vars(args), "variants": "quick_60s"}))
