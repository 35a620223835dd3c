"""The sleep study's screen (its docstring's rule), on synthetic rows whose outcome is counted by hand."""
from benchmarks import sleep_study as ss


def rows(variant, outcomes, share=1.0):
    """One row per (θ, S/r, seed) -> (mechanism, E_m, E_K)."""
    return [{"name": ss.run_name(t, s, seed, variant), "theta": t, "s_over_r": s, "seed": seed,
             "variant": variant, "status": "ok", "ended_by": "rest", "E_m": e_m, "E_K": e_k, "mechanism": m,
             "t_end": 10.0, "wall_seconds": 100.0 if variant == "none" else 50.0, "awake_share": share,
             "particle_steps": 1} for (t, s, seed), (m, e_m, e_k) in outcomes.items()]


NONE = {(35.0, 4.0, 1): ("R", 0.90, 0.50), (35.0, 4.0, 2): ("R", 0.92, 0.52), (35.0, 4.0, 3): ("P", 0.86, 0.48)}


def test_replicate_agreement_and_margins_come_from_the_none_runs():
    out = ss.screen(rows("none", NONE), ("none",), True)
    assert out["replicate_mechanism_agreement"] == 1 / 3  # of the three seed pairs only (1, 2) agree
    assert abs(out["E_m_margin"] - 0.0305505) < 1e-6  # sample standard deviation of 0.90, 0.92, 0.86


def test_a_variant_within_the_scatter_and_saving_a_tenth_passes():
    close = {k: (m, e_m + 0.01, e_k) for k, (m, e_m, e_k) in NONE.items()}
    out = ss.screen(rows("none", NONE) + rows("sleep1mm", close, share=0.5), ("none", "sleep1mm"), True)
    entry = out["variants"]["sleep1mm"]
    assert entry["runs"] == 3 and entry["mechanism_agreement"] == 1.0
    assert abs(entry["mean_abs_dE_m"] - 0.01) < 1e-12 and entry["wall_ratio_median"] == 2.0
    assert entry["passes_screen"] is True


def test_a_variant_that_saves_too_little_or_moves_E_m_fails_and_a_partial_study_does_not_screen():
    same = dict(NONE)
    out = ss.screen(rows("none", NONE) + rows("sleep1mm", same, share=0.95), ("none", "sleep1mm"), True)
    assert out["variants"]["sleep1mm"]["passes_screen"] is False  # awake share 0.95 >= 0.9
    moved = {k: (m, e_m - 0.1, e_k) for k, (m, e_m, e_k) in NONE.items()}
    out = ss.screen(rows("none", NONE) + rows("sleep5mm", moved, share=0.5), ("none", "sleep5mm"), True)
    assert out["variants"]["sleep5mm"]["passes_screen"] is False  # |dE_m| 0.1 > scatter 0.03
    out = ss.screen(rows("none", NONE) + rows("sleep1mm", same, share=0.5), ("none", "sleep1mm"), False)
    assert out["variants"]["sleep1mm"]["passes_screen"] is None
