"""The article's findings judged on synthetic replicate tables whose answers are known (designkit.findings)."""
import pandas as pd

from designkit.findings import FINDINGS, check_findings


def table(points, e_k=0.85):
    """{(θ/φ, φ, S/r): letters (one per seed) or (letters, E_m, E_K)} -> rows of a campaign table."""
    rows = []
    for (t, p, s), spec in points.items():
        letters, e_m, ek = spec if isinstance(spec, tuple) else (spec, None, e_k)
        for seed, m in enumerate(letters, start=1):
            rows.append({"theta_over_phi": t, "phi": p, "s_over_r": s, "mechanism": m,
                         "E_m": e_m if e_m is not None else {"R": 0.95, "P": 0.6, "B": 0.3, "I": 0.05}[m],
                         "E_K": ek, "seed": seed})
    return pd.DataFrame(rows)


def article_like(phi=30.0, shift=0.0, e_k=0.85):
    """Steep (7/6) and gentle (2/3) lines with the article's order; P at S/r 6 + shift."""
    pts = {}
    for t in (2 / 3, 7 / 6):
        for s, m in ((2.0, "R"), (4.0, "R"), (6.0 + shift, "P"), (8.0 + shift, "B"), (10.0 + shift, "I"),
                     (14.0 + shift, "I")):
            pts[(t, phi, s)] = ([m] * 3, None, e_k + (0.05 if t > 1 else 0.0))
    return pts


def verdicts(points):
    return {f.name: f.verdict for f in check_findings(table(points))}


def test_the_articles_state_diagram_holds_every_finding():
    pts = {**article_like(30.0), **article_like(25.0), **article_like(35.0)}
    assert verdicts(pts) == {name: "holds" for name in FINDINGS}


def test_an_inversion_between_settled_points_fails_the_order_and_a_split_point_does_not():
    pts = article_like()
    pts[(7 / 6, 30.0, 8.0)] = ["R"] * 3  # R after P on a steep line, settled
    assert verdicts(pts)["order"] == "fails"
    pts[(7 / 6, 30.0, 8.0)] = ["R", "B", "B"]  # two of three: not settled, no inversion counted
    assert verdicts(pts)["order"] == "holds"


def test_a_progressive_band_outside_6_7_is_shifted_and_none_at_all_fails():
    later = article_like(shift=4.0)
    later[(7 / 6, 30.0, 6.0)] = ["R"] * 3  # the band sampled, and R there: P at S/r 10 only
    assert verdicts(later)["progressive_band"] == "shifted"
    no_p = {k: (["B"] * 3 if v[0][0] == "P" else v[0], v[1], v[2]) for k, v in article_like().items()}
    assert verdicts(no_p)["progressive_band"] == "fails"


def test_small_openings_that_retain_less_are_shifted_and_not_clogging_fails():
    pts = article_like()
    pts[(7 / 6, 30.0, 2.0)] = (["R"] * 3, 0.8, 0.9)
    assert verdicts(pts)["small_openings"] == "shifted"
    pts[(7 / 6, 30.0, 2.0)] = ["B"] * 3
    assert verdicts(pts)["small_openings"] == "fails"


def test_wide_openings_clogging_beyond_10_shift_the_threshold_or_fail_it():
    pts = article_like()
    pts[(7 / 6, 30.0, 10.0)] = ["B"] * 3  # I only from 14: the threshold moved up
    assert verdicts(pts)["wide_openings"] == "shifted"
    pts[(7 / 6, 30.0, 14.0)] = ["B"] * 3  # no settled I on that steep line
    assert verdicts(pts)["wide_openings"] == "fails"


def test_theta_over_phi_collapse_is_judged_by_the_share_of_agreeing_comparisons():
    assert verdicts({**article_like(30.0), **article_like(25.0)})["theta_over_phi"] == "holds"
    # P from S/r 8 at 25 deg: matched openings 2, 4, 8, 10 (12 and 16 are not sampled at 30 deg); 2 and 4 agree,
    # 8 (P against B) and 10 (B against I) do not: 4 of 8 comparisons, 50 %, which is not below one half
    assert verdicts({**article_like(30.0), **article_like(25.0, shift=2.0)})["theta_over_phi"] == "shifted"
    later = {(t, 25.0, s): ["R" if s < 14 else "B"] * 3  # R up to S/r 10
             for t in (2 / 3, 7 / 6) for s in (2.0, 4.0, 6.0, 8.0, 10.0, 14.0)}
    assert verdicts({**article_like(30.0), **later})["theta_over_phi"] == "fails"  # 2 of 6 per slope agree
    other = article_like(25.0)
    other[(7 / 6, 25.0, 6.0)] = (["P"] * 3, 0.8, 0.9)  # same letter, E_m off by 0.2: disagrees
    other[(7 / 6, 25.0, 8.0)] = ["I"] * 3
    assert verdicts({**article_like(30.0), **other})["theta_over_phi"] == "shifted"  # 10 of 12 agree
    assert verdicts(article_like(30.0))["theta_over_phi"] == "not shown"


def test_energy_breaking_at_half_is_shifted_and_a_strong_slope_dependence_fails():
    assert verdicts(article_like(e_k=0.5))["energy_breaking"] == "shifted"
    pts = article_like()
    pts[(7 / 6, 30.0, 4.0)] = (["R"] * 3, 0.95, 0.4)  # 0.45 below the gentle slope's E_K at S/r 4
    assert verdicts(pts)["energy_breaking"] == "fails"


def test_an_empty_table_shows_nothing():
    empty = pd.DataFrame(columns=["theta_over_phi", "phi", "s_over_r", "mechanism", "E_m", "E_K", "seed"])
    assert {f.verdict for f in check_findings(empty)} == {"not shown"}


def test_points_of_fewer_than_three_runs_do_not_count():
    single = {k: (v[0][:1], v[1], v[2]) for k, v in article_like().items()}  # one seed per point, as in v0
    assert set(verdicts(single).values()) == {"not shown"}


def test_a_wide_opening_that_clogs_beyond_an_ineffective_one_fails_and_a_line_without_the_band_is_not_judged():
    pts = article_like()
    pts[(7 / 6, 30.0, 14.0)] = ["B"] * 3  # I at 10, B at 14: not I beyond the first settled I
    found = {f.name: f for f in check_findings(table(pts))}
    assert found["wide_openings"].verdict == "fails"
    assert "not I beyond the first settled I" in " ".join(found["wide_openings"].evidence)
    # a steep line sampling no opening in [5, 8] says nothing about the band; the other lines decide
    pts = article_like()
    pts.update({(4 / 3, 30.0, s): ["R" if s < 10 else "I"] * 3 for s in (2.0, 4.0, 10.0)})
    assert verdicts(pts)["progressive_band"] == "holds"
    only = {k: v for k, v in pts.items() if k[0] == 4 / 3}
    assert verdicts(only)["progressive_band"] == "not shown"
