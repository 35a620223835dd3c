"""The sort study's rule (its docstring), on synthetic rows."""
from benchmarks import sort_study as ss


def rows(sorted_, outcomes):
    return [{"material": "sorted" if sorted_ else "off", "theta_over_phi": 35 / 30, "s_over_r": s, "seed": seed,
             "status": "ok", "ended_by": "rest", "E_m": e_m, "E_K": e_k, "mechanism": m}
            for (s, seed), (m, e_m, e_k) in outcomes.items()]


OFF = {(4.0, 1): ("R", 0.914, 0.494), (4.0, 2): ("R", 0.913, 0.490), (4.0, 3): ("R", 0.914, 0.497),
       (10.0, 1): ("I", 0.084, 0.445), (10.0, 2): ("I", 0.038, 0.458), (10.0, 3): ("I", 0.099, 0.449)}


def test_adopted_only_when_fast_enough_and_the_outcomes_agree():
    near = {k: (m, e_m + 0.002, e_k - 0.001) for k, (m, e_m, e_k) in OFF.items()}
    d = ss.decide(rows(True, near), rows(False, OFF), {"rate_ratio_median": 1.2})
    assert d["complete"] and d["outcomes_agree"] and d["adopt"] is True
    assert ss.decide(rows(True, near), rows(False, OFF), {"rate_ratio_median": 1.04})["adopt"] is False
    moved = dict(near)
    moved.update({(10.0, s): ("B", 0.5, 0.45) for s in (1, 2, 3)})
    d = ss.decide(rows(True, moved), rows(False, OFF), {"rate_ratio_median": 1.3})
    assert not d["outcomes_agree"] and d["points"]["10"]["verdict"] == "differs" and d["adopt"] is False


def test_no_decision_before_every_run_and_the_speed_are_in():
    near = {k: v for k, v in OFF.items() if k != (10.0, 3)}
    assert ss.decide(rows(True, near), rows(False, OFF), {"rate_ratio_median": 1.2})["adopt"] is None
    assert ss.decide(rows(True, OFF), rows(False, OFF), None)["adopt"] is None
