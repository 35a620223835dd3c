"""The φ study's rule (its docstring), on synthetic runs whose verdicts are worked out by hand."""
import json
import math

import pytest

from benchmarks import phi_study as ps


def test_welch_interval_matches_the_hand_computation():
    # equal sizes and variances: df = 2 (n - 1) = 4, se = sqrt(2 s²/n); t(0.95, 4) = 2.131847
    a, b = [0.1, 0.2, 0.3], [0.3, 0.4, 0.5]
    d, lo, hi = ps.welch_interval(a, b)
    se = math.sqrt(2 * 0.01 / 3)
    assert d == pytest.approx(0.2)
    assert lo == pytest.approx(0.2 - 2.131847 * se, abs=1e-6) and hi == pytest.approx(0.2 + 2.131847 * se, abs=1e-6)
    assert ps.welch_interval([0.5, 0.5], [0.6, 0.6]) == pytest.approx((0.1, 0.1, 0.1))
    assert ps.welch_interval([0.5], [0.6, 0.7]) is None


@pytest.mark.parametrize("interval, margin, expected", [
    ((0.01, -0.05, 0.07), 0.1, "equivalent"),
    ((0.2, 0.15, 0.25), 0.1, "different"),
    ((0.05, 0.01, 0.09), 0.1, "equivalent"),       # excludes 0 but inside the margin: equivalent
    ((0.08, 0.01, 0.15), 0.1, "inconclusive"),     # excludes 0, |d| within the margin, interval beyond it
    ((0.12, -0.02, 0.26), 0.1, "inconclusive"),    # |d| beyond the margin, interval includes 0
    ((0.1, 0.1, 0.1), 0.1, "inconclusive"),        # on the margin: neither inside nor beyond it
    (None, 0.1, "inconclusive"),
])
def test_verdict_of_an_interval(interval, margin, expected):
    assert ps.verdict(interval, margin) == expected


def rows_of(material, t_over_phi, s, outcomes, ended_by="rest"):
    """Runs of one material at one point: seed -> (mechanism, E_m, E_K)."""
    return [{"name": f"{material}_{t_over_phi:.3f}_{s}_{seed}", "material": material, "theta_over_phi": t_over_phi,
             "s_over_r": s, "seed": seed, "status": "ok", "ended_by": ended_by, "mechanism": m, "E_m": e_m,
             "E_K": e_k} for seed, (m, e_m, e_k) in outcomes.items()]


SAME = {1: ("R", 0.90, 0.50), 2: ("R", 0.92, 0.51), 3: ("P", 0.88, 0.49)}


def test_a_point_agrees_differs_or_stays_inconclusive():
    near = {k: (m, e_m + 0.01, e_k + 0.005) for k, (m, e_m, e_k) in SAME.items()}
    out = ps.compare_point(rows_of("a", 1, 4, SAME), rows_of("b", 1, 4, near))
    assert out["E_m"]["verdict"] == "equivalent" and out["E_K"]["verdict"] == "equivalent"
    assert out["mechanism"]["modal_A"] == out["mechanism"]["modal_B"] == "R"
    assert out["verdict"] == "agrees"
    lower = {k: ("B", e_m - 0.5, e_k) for k, (m, e_m, e_k) in SAME.items()}
    out = ps.compare_point(rows_of("a", 1, 4, SAME), rows_of("b", 1, 4, lower))
    assert out["E_m"]["verdict"] == "different" and out["mechanism"]["verdict"] == "differs"
    assert out["verdict"] == "differs"
    tied = {1: ("R", 0.90, 0.50), 2: ("P", 0.91, 0.50), 3: ("B", 0.89, 0.50)}
    out = ps.compare_point(rows_of("a", 1, 4, SAME), rows_of("b", 1, 4, tied))
    assert out["mechanism"]["modal_B"] is None and out["verdict"] == "inconclusive"


def test_runs_cut_by_the_time_limit_give_E_K_but_no_E_m_or_mechanism():
    out = ps.compare_point(rows_of("a", 1, 4, SAME), rows_of("b", 1, 4, SAME, ended_by="max_time"))
    assert out["E_m"]["B"] == [] and out["E_m"]["verdict"] == "inconclusive"
    assert out["E_K"]["verdict"] == "equivalent" and out["mechanism"]["B"] == []


def every_run(outcome_of):
    rows = []
    for material in ps.MATERIALS:
        for t in ps.THETA_OVER_PHI:
            for s in ps.S_OVER_R:
                rows += rows_of(material, t, s, outcome_of(material, t, s))
    return rows


def test_claims_hold_are_refuted_or_pending():
    summary = ps.summarize(every_run(lambda m, t, s: SAME))
    assert summary["claims"] == {"phi_enough": "holds", "theta_over_phi_scaling": "holds"}

    def alt_differs_at_one_point(m, t, s):
        if m == "phi30_alt" and s == 6.0 and t == ps.THETA_OVER_PHI[1]:
            return {k: ("I", 0.05, e_k) for k, (_, _, e_k) in SAME.items()}
        return SAME
    summary = ps.summarize(every_run(alt_differs_at_one_point))
    assert summary["claims"] == {"phi_enough": "refuted", "theta_over_phi_scaling": "holds"}
    rows = [r for r in every_run(lambda m, t, s: SAME) if not (r["material"] == "phi35" and r["seed"] == 3)]
    assert ps.summarize(rows)["claims"] == {"phi_enough": "holds", "theta_over_phi_scaling": "pending"}


def test_the_plan_refuses_an_incomplete_map_and_freezes_the_materials(tmp_path):
    from benchmarks.material_map import GRID, SEEDS, RATIO, model
    fit = {"A": 30000.0, "mu_r_star": 0.08, "n_heaps": 3}
    partial = {"fit": fit, "runs": {"x": {"kind": "grid", "ended_by": "rest"}}}
    (tmp_path / "map.json").write_text(json.dumps(partial))
    with pytest.raises(RuntimeError, match="1 of the map's 34 grid heaps"):
        ps.load_plan(tmp_path / "work", tmp_path / "map.json")
    full = {"fit": fit, "runs": {f"k{i}": {"kind": "grid", "ended_by": "rest"} for i in range(len(GRID) * len(SEEDS))}}
    (tmp_path / "map.json").write_text(json.dumps(full))
    plan = ps.load_plan(tmp_path / "work", tmp_path / "map.json")
    for name, m in plan["materials"].items():
        assert float(model(m["mu_s"], m["mu_r"], fit["A"], fit["mu_r_star"])) == pytest.approx(m["phi"])
    assert plan["materials"]["phi30"]["mu_r"] == pytest.approx(RATIO * plan["materials"]["phi30"]["mu_s"])
    assert plan["materials"]["phi30_alt"]["mu_s"] == 1.0
    # the plan is frozen: a refitted map does not change a study under way
    (tmp_path / "map.json").write_text(json.dumps({**full, "fit": {**fit, "A": 40000.0}}))
    assert ps.load_plan(tmp_path / "work", tmp_path / "map.json") == plan


def test_the_plan_takes_the_form_the_maps_rule_chose(tmp_path):
    from benchmarks.material_map import GRID, SEEDS, RATIO, predict
    first = {"A": 30000.0, "mu_r_star": 0.08, "n_heaps": 34}
    second = {"phi_inf": 41.0, "C": 70.0, "a": 0.7, "b": 1.0, "n_heaps": 34}
    runs = {f"k{i}": {"kind": "grid", "ended_by": "rest"} for i in range(len(GRID) * len(SEEDS))}
    (tmp_path / "map.json").write_text(json.dumps({"fit": first, "fit_saturating": second, "runs": runs,
                                                   "form_choice": {"chosen": "saturating"}}))
    plan = ps.load_plan(tmp_path / "work", tmp_path / "map.json")
    assert plan["map"]["form"] == "saturating" and plan["map"]["phi_inf"] == 41.0
    fit = {**second, "form_name": "saturating"}
    for name, m in plan["materials"].items():
        assert float(predict(fit, m["mu_s"], m["mu_r"])) == pytest.approx(m["phi"], abs=1e-8), name
    assert plan["materials"]["phi30"]["mu_r"] == pytest.approx(RATIO * plan["materials"]["phi30"]["mu_s"])
    assert plan["materials"]["phi30_alt"]["mu_s"] == 1.0
    # results written before the choice existed take the first form
    from benchmarks.material_map import chosen_fit
    assert chosen_fit({"fit": first})["form_name"] == "eq4_5"
    with pytest.raises(ValueError, match="no fit of its chosen form 'saturating'"):
        chosen_fit({"fit": first, "form_choice": {"chosen": "saturating"}})


def test_runs_of_a_material_carry_its_friction_and_phi_label():
    material = {"phi": 25.0, "mu_s": 0.5, "mu_r": 0.05}
    p = ps.parameters(material, ps.theta_of(material, 2 / 3), 4.0, 1, "quick")
    assert (p.mu_s, p.mu_r, p.phi) == (0.5, 0.05, 25.0)
    assert p.theta == pytest.approx(16.666667) and p.wall_mu_r == pytest.approx(0.1)
    ref = ps.parameters(material, p.theta, None, 1, "quick")
    assert ref.no_barrier and ref.mu_s == 0.5


def test_the_plan_from_the_committed_map_gives_the_toolkits_friction(tmp_path):
    """The study's materials of one φ are the friction dem.constitutive gives that φ by default (physics 4): the
    committed map's chosen fit is the toolkit's HEAP_MAP, and the study walks the toolkit's path."""
    from benchmarks.material_map import OUT
    from dem.constitutive import friction_from_repose_angle
    plan = ps.load_plan(tmp_path / "work", OUT)
    for name in ("phi25", "phi30", "phi35"):
        m = plan["materials"][name]
        assert (m["mu_s"], m["mu_r"]) == pytest.approx(friction_from_repose_angle(m["phi"]), rel=1e-9), name
    assert plan["materials"]["phi35"]["mu_s"] == 1.0  # past the ratio line's end
