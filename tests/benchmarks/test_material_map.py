"""benchmarks/material_map.py without a production heap: the fit, its inverse, the plan and the resuming.

* the map fit recovers the coefficients of synthetic φ data made with its own form on the study's grid
  (exactly without noise, A within 3 % and μ_r* within 10 % with 0.5° of noise), and says when the data show no
  saturation;
* the inverse along the ratio line and at fixed μ_s returns (μ_s, μ_r) whose φ is the one asked, on both sides
  of the saturation, and refuses φ outside the map's range with that range;
* the study, with ``run_heap`` replaced by a fake that writes a heap of known slope: the results file is written
  after every run, a finished run is read and not rerun, an interrupted one is resumed from its checkpoint, a
  run made with other settings is refused, and ``--plan`` runs nothing.
"""
import csv
import json
import math

import numpy as np
import pytest

from benchmarks import material_map as mm
from dem.scenes.parameters import jsonable_settings

TRUE = {"A": 20000.0, "mu_r_star": 0.11}


def _grid_data(fit, noise=0.0, seed=0):
    ms = np.array([p[0] for p in mm.GRID for _ in mm.SEEDS])
    mr = np.array([p[1] for p in mm.GRID for _ in mm.SEEDS])
    phi = mm.model(ms, mr, fit["A"], fit["mu_r_star"])
    return ms, mr, phi + np.random.default_rng(seed).normal(0.0, noise, phi.size)


def test_grid_covers_the_asked_region_and_holds_the_articles_pair_and_ratio_line():
    ms, mr = np.array(mm.GRID).T
    assert len(set(mm.GRID)) == len(mm.GRID) >= 15
    assert ms.min() == 0.2 and ms.max() == 1.0 and mr.min() == 0.0 and mr.max() == 0.2
    assert mm.ARTICLE_PAIR in mm.GRID
    on_line = [p for p in mm.GRID if abs(p[1] - mm.RATIO * p[0]) < 1e-4]
    assert sorted(p[0] for p in on_line) == [0.2, 0.4, 0.58, 0.8, 1.0]
    assert {(0.4, 0.02), (0.4, 0.04), (0.4, 0.05)} <= set(mm.GRID)


def test_fit_recovers_known_coefficients():
    fit = mm.fit_map(*_grid_data(TRUE))
    assert fit["A"] == pytest.approx(TRUE["A"], rel=1e-4)
    assert fit["mu_r_star"] == pytest.approx(TRUE["mu_r_star"], rel=1e-3) and fit["mu_r_star_resolved"]
    assert fit["rms_residual_deg"] < 1e-2 and len(fit["residuals_deg"]) == 2 * len(mm.GRID)
    noisy = mm.fit_map(*_grid_data(TRUE, noise=0.5, seed=3))
    assert noisy["A"] == pytest.approx(TRUE["A"], rel=0.03)
    assert noisy["mu_r_star"] == pytest.approx(TRUE["mu_r_star"], rel=0.10)
    assert 0.3 < noisy["rms_residual_deg"] < 0.7
    # the article's own constants are recovered from data made with them
    article = mm.fit_map(*_grid_data(mm.ARTICLE_FIT))
    assert article["A"] == pytest.approx(23000.0, rel=1e-4) and article["mu_r_star"] == pytest.approx(0.12, rel=1e-3)


def test_fit_without_saturation_in_the_data_leaves_mu_r_star_unresolved():
    ms, mr, phi = _grid_data({"A": 22500.0, "mu_r_star": math.inf})  # Eq. 6: no saturation
    fit = mm.fit_map(ms, mr, phi)
    assert fit["A"] == pytest.approx(22500.0, rel=1e-4)
    assert not fit["mu_r_star_resolved"] and fit["mu_r_star"] == math.inf
    with pytest.raises(ValueError, match="at least 3"):
        mm.fit_map([0.5, 0.6], [0.1, 0.1], [30.0, 31.0])


@pytest.mark.parametrize("phi", [12.0, 20.0, 30.0, 38.0, 45.0])
def test_inverse_on_the_ratio_line_round_trips(phi):
    m_s, m_r = mm.material_for_phi(phi, TRUE)
    assert m_r == pytest.approx(mm.RATIO * m_s, rel=1e-12)
    assert float(mm.phi_of(m_s, m_r, TRUE)) == pytest.approx(phi, rel=1e-10)
    assert 0.2 <= m_s <= 1.0


def test_inverse_at_the_articles_constants_gives_the_articles_pair_for_30_degrees():
    m_s, m_r = mm.material_for_phi(30.0, {"A": 150.0**2, "mu_r_star": math.inf})  # Eq. 6
    assert m_s == pytest.approx(0.58, abs=0.005) and m_r == pytest.approx(0.068, abs=0.001)


def test_inverse_at_fixed_mu_s_and_outside_the_range():
    m_s, m_r = mm.material_for_phi(25.0, TRUE, path="fixed_mu_s", mu_s=0.58)
    assert m_s == 0.58 and float(mm.phi_of(m_s, m_r, TRUE)) == pytest.approx(25.0, rel=1e-10)
    hi = float(mm.phi_of(1.0, mm.RATIO, TRUE))
    with pytest.raises(ValueError, match=r"outside the map's range .*\[.*, %.2f\]" % hi):
        mm.material_for_phi(hi + 0.5, TRUE)
    with pytest.raises(ValueError, match="outside"):
        mm.material_for_phi(1.0, TRUE)
    with pytest.raises(ValueError, match="outside"):  # past the saturation at this μ_s
        mm.material_for_phi(40.0, TRUE, path="fixed_mu_s", mu_s=0.58)
    with pytest.raises(ValueError, match="path"):
        mm.material_for_phi(30.0, TRUE, path="eq6")


SATURATING = {"phi_inf": 42.0, "C": 60.0, "a": 0.7, "b": 1.0, "form_name": "saturating"}


def _grid_data_saturating(coef, noise=0.0, seed=0):
    ms = np.array([p[0] for p in mm.GRID for _ in mm.SEEDS])
    mr = np.array([p[1] for p in mm.GRID for _ in mm.SEEDS])
    phi = mm.predict(coef, ms, mr)
    return ms, mr, phi + np.random.default_rng(seed).normal(0.0, noise, phi.size)


def test_saturating_fit_recovers_known_coefficients_and_is_zero_without_rolling_resistance():
    fit = mm.fit_saturating(*_grid_data_saturating(SATURATING))
    for name in ("phi_inf", "C", "a", "b"):
        assert fit[name] == pytest.approx(SATURATING[name], rel=1e-4), name
    assert fit["rms_residual_deg"] < 1e-3
    noisy = mm.fit_saturating(*_grid_data_saturating(SATURATING, noise=0.5, seed=4))
    assert noisy["phi_inf"] == pytest.approx(42.0, rel=0.08) and noisy["b"] == pytest.approx(1.0, rel=0.15)
    assert 0.3 < noisy["rms_residual_deg"] < 0.7
    assert float(mm.saturating_model(0.58, 0.0, 42.0, 60.0, 0.7, 1.0)) == 0.0
    assert float(mm.saturating_model(0.0, 0.1, 42.0, 60.0, 0.7, 1.0)) == 0.0
    with pytest.raises(ValueError, match="at least 5"):
        mm.fit_saturating([0.5, 0.6, 0.7, 0.8], [0.1] * 4, [30.0, 31.0, 32.0, 33.0])


@pytest.mark.parametrize("truth", ["eq4_5", "saturating"])
def test_the_rule_chooses_the_form_the_heaps_were_made_with(truth):
    """Leave-one-pair-out picks the form that made the data (0.7 deg of noise, two seeds per pair)."""
    data = _grid_data(TRUE, noise=0.7, seed=5) if truth == "eq4_5" else _grid_data_saturating(SATURATING, 0.7, 5)
    keys = [mm.run_key(m, r, seed) for m, r in mm.GRID for seed in mm.SEEDS]
    choice = mm.choose_form(keys, *data)
    assert choice["chosen"] == truth
    other = "saturating" if truth == "eq4_5" else "eq4_5"
    lopo = choice["leave_one_pair_out"]
    assert lopo[truth]["rms_deg"] < lopo[other]["rms_deg"] and set(lopo[truth]["errors_deg"]) == set(keys)
    # the prospective test: fitted to the heaps seen when the second form was written, scored on the others
    seen = set(mm.SEEN_BEFORE_SECOND_FORM)
    assert seen < set(keys) and len(seen) == 14
    pro = choice["prospective"]
    assert set(pro["seen"]) == seen and set(pro[truth]["errors_deg"]) == set(keys) - seen
    assert pro[truth]["rms_deg"] < 2.0
    # with every heap seen there is nothing to predict
    assert mm.choose_form(keys, *data, seen=keys)["prospective"] is None


def test_leave_one_pair_out_leaves_both_seeds_of_a_pair_out():
    ms, mr, phi = _grid_data_saturating(SATURATING)
    phi = phi.copy()
    phi[0] += 10.0  # one seed of the first pair far off: the other seed's prediction is unaffected by it
    lopo = mm.leave_one_pair_out("saturating", ms, mr, phi)
    assert lopo["errors_deg"][0] == pytest.approx(-10.0, abs=1e-3) and abs(lopo["errors_deg"][1]) < 1e-3


@pytest.mark.parametrize("phi", [15.0, 30.0, 37.0, 39.5])
def test_inverse_along_the_ratio_line_then_up_in_mu_r_round_trips_for_both_forms(phi):
    for fit in (SATURATING, {**TRUE, "mu_r_star": 0.2}):
        hi = float(mm.predict(fit, 1.0, 0.2))
        if phi > hi:
            with pytest.raises(ValueError, match=r"outside the map's range on the path 'ratio_then_mu_r'"):
                mm.material_for_phi(phi, fit, path="ratio_then_mu_r")
            continue
        m_s, m_r = mm.material_for_phi(phi, fit, path="ratio_then_mu_r")
        assert float(mm.predict(fit, m_s, m_r)) == pytest.approx(phi, abs=1e-8)
        on_line = m_r == pytest.approx(mm.RATIO * m_s, rel=1e-9)
        beyond = float(mm.predict(fit, 1.0, mm.RATIO)) < phi
        assert (m_s == 1.0 and m_r > mm.RATIO) if beyond else (on_line and 0.2 <= m_s <= 1.0)


def test_the_first_forms_last_leg_ends_at_its_saturation_and_the_bottom_of_a_path_is_its_start():
    fit = {"A": 10000.0, "mu_r_star": 0.15}  # the ratio line ends at 34.2 deg, the leg at mu_s 1.0 is flat past 0.15
    corner, top = float(mm.phi_of(1.0, mm.RATIO, fit)), float(mm.phi_of(1.0, 0.15, fit))
    m_s, m_r = mm.material_for_phi(0.5 * (corner + top), fit, path="ratio_then_mu_r")
    assert m_s == 1.0 and mm.RATIO < m_r < 0.15
    assert mm.material_for_phi(top, fit, path="ratio_then_mu_r") == pytest.approx((1.0, 0.15), rel=1e-9)
    with pytest.raises(ValueError, match="outside"):
        mm.material_for_phi(top + 0.01, fit, path="ratio_then_mu_r")
    lo = float(mm.phi_of(0.2, 0.2 * mm.RATIO, SATURATING))
    assert mm.material_for_phi(lo, SATURATING, path="ratio_then_mu_r") == (0.2, 0.2 * mm.RATIO)


def test_no_form_is_chosen_when_one_of_them_cannot_be_scored():
    """Six heaps at three pairs: leaving a pair out leaves four, too few for the saturating form's four
    parameters, so the rule compares nothing and chooses nothing (rather than the other form by forfeit)."""
    ms, mr = np.array([0.2, 0.2, 0.58, 0.58, 1.0, 1.0]), np.array([0.0234, 0.0234, 0.068, 0.068, 0.1172, 0.1172])
    phi = mm.predict(SATURATING, ms, mr)
    keys = [f"k{i}" for i in range(6)]
    choice = mm.choose_form(keys, ms, mr, phi, seen=keys[:4])
    assert choice["chosen"] is None and "at least 5" in choice["leave_one_pair_out"]["saturating"]["error"]
    assert "rms_deg" in choice["leave_one_pair_out"]["eq4_5"]
    assert "at least 5" in choice["prospective"]["saturating"]["error"] and "rms_deg" in choice["prospective"]["eq4_5"]


def test_path_points_join_at_the_corner_and_bad_paths_are_refused():
    assert mm.path_point(0.5, "ratio_then_mu_r") == pytest.approx((1.0, mm.RATIO))
    assert mm.path_point(1.0, "ratio_then_mu_r") == pytest.approx((1.0, 0.2))
    assert mm.path_point(0.0, "ratio_then_mu_r") == pytest.approx((0.2, 0.2 * mm.RATIO))
    with pytest.raises(ValueError, match="path must be one of ratio, fixed_mu_s, ratio_then_mu_r"):
        mm.path_point(0.3, "straight")
    with pytest.raises(ValueError, match="form must be one of"):
        mm.fit_form("eq7", [0.5] * 5, [0.1] * 5, [30.0] * 5)


# ---------------------------------------------------------------------------------------------------------------
# the study's runs, with a fake heap
# ---------------------------------------------------------------------------------------------------------------

def _write_fake_heap(params, out, phi):
    """A ridge of grains with flanks of ``phi`` deg over the plate, as heap_final.csv, and its result.json."""
    half = 0.5 * params.width_in_D * params.D
    r = 0.5 * params.D
    rows = []
    x = np.linspace(-half + r, half - r, 60)
    z = r + np.tan(np.radians(phi)) * (half - np.abs(x))
    for i, (xi, zi) in enumerate(zip(x, z)):
        rows.append([i, xi, 0.0, zi - r, r, 1])
    with open(out / "heap_final.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["id", "x", "y", "z", "radius", "on_plate"])
        w.writerows(rows)
    result = {"settings": jsonable_settings(params),
              "geometry": {"half_width": half, "gate_height": params.gate_in_D * params.D}, "status": "ok",
              "ended_by": "rest", "n_grains": params.n_grains, "wall_seconds": 10.0, "particle_steps": 1,
              "dt": params.dt, "t_end": 1.0, "warnings": [], "error": None, "engine_version": "x",
              "physics_version": 0, "git_commit": "c", "git_dirty": False, "host": "h"}
    (out / "result.json").write_text(json.dumps(result))
    return result


class FakeRunHeap:
    """Stands for dem.scenes.heap.run_heap: a heap of φ = 10 + 30 μ_s deg; ``interrupt`` keys stop once."""

    def __init__(self, interrupt=()):
        self.calls = []
        self.interrupt = set(interrupt)

    def __call__(self, params, out, *, threads=1, progress=False, resume=False, **kw):
        self.calls.append((out.name, resume))
        if out.name in self.interrupt:
            self.interrupt.discard(out.name)
            (out / "checkpoint.npz").write_bytes(b"")
            raise KeyboardInterrupt
        if resume:
            (out / "checkpoint.npz").unlink()
        return _write_fake_heap(params, out, 10.0 + 30.0 * params.mu_s)


def test_study_writes_after_every_run_reads_finished_runs_and_resumes_interrupted_ones(tmp_path, monkeypatch):
    work, out = tmp_path / "work", tmp_path / "material_map.json"
    args = ["--pairs", "2,5", "--seeds", "1,2", "--work", str(work), "--out", str(out)]
    second = mm.run_key(0.4, 0.02, 1)
    fake = FakeRunHeap(interrupt={second})
    monkeypatch.setattr("dem.scenes.heap.run_heap", fake)
    with pytest.raises(KeyboardInterrupt):
        mm.main(args)
    first_pair = [mm.run_key(0.58, 0.068, s) for s in (1, 2)]
    stored = json.loads(out.read_text())
    assert sorted(stored["runs"]) == sorted(first_pair)  # written after each finished run
    row = stored["runs"][first_pair[0]]
    assert row["phi_ridge_deg"] == pytest.approx(10 + 30 * 0.58, abs=0.3)
    assert row["mu_s_w"] == pytest.approx(0.87) and row["mu_r_w"] == pytest.approx(0.136)
    for key in ("engine_version", "physics_version", "git_commit", "git_dirty", "host", "wall_seconds"):
        assert key in row
    assert "written_by" in stored and stored["pilot_wall_seconds"] == 10.0

    fake.calls.clear()
    assert mm.main(args) == 0
    # the finished runs were read, the interrupted one resumed, the last one run fresh
    assert fake.calls == [(second, True), (mm.run_key(0.4, 0.02, 2), False)]
    stored = json.loads(out.read_text())
    assert len(stored["runs"]) == 4 and stored["fit"]["n_heaps"] == 4
    fake.calls.clear()
    assert mm.main(args) == 0 and fake.calls == []


def test_the_interior_ridge_leaves_out_grains_on_the_front_and_back_walls(tmp_path):
    """A packed ridge of 35 deg flanks in the container's interior plus grains held on the back wall above its
    right flank: the diagnostic's φ is the interior ridge's, the study's φ is pulled down by the held grains."""
    r, half_w, half_t = 0.05, 1.0, 0.6
    rows = []
    for x in np.arange(-half_w + r, half_w, 2 * r):
        top = np.tan(np.radians(35.0)) * (half_w - abs(x))
        for z in np.arange(r, top + 1e-9, 2 * r):
            rows.append([len(rows), x, 0.0, z, r, 1])
    for x in (0.8, 0.85, 0.9, 0.95):  # held on the back wall, well above the flank
        rows.append([len(rows), x, -(half_t - r), 0.5, r, 1])
    folder = tmp_path / "mu_s0.58_mu_r0.2_seed1"
    folder.mkdir()
    with open(folder / "heap_final.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["id", "x", "y", "z", "radius", "on_plate"])
        w.writerows(rows)
    (folder / "result.json").write_text(json.dumps({"geometry": {"half_width": half_w, "half_thickness": half_t}}))
    from dem.scenes.heap import heap_repose_angle
    x, radii = mm.read_final(folder / "heap_final.csv")
    full = heap_repose_angle(x, radii, half_width=half_w)["phi_ridge_deg"]
    out = mm.interior_ridge_angles({folder.name: {"status": "ok", "ended_by": "rest"}}, tmp_path)[folder.name]
    assert out["n_on_plate_touching_walls"] == 4 and out["n_on_plate"] == len(rows)
    assert out["phi_ridge_interior_deg"] == pytest.approx(35.0, abs=1.5)
    assert full < out["phi_ridge_interior_deg"] - 1.0
    # heaps that did not come to rest, or whose folder lacks the container's geometry, are not measured
    assert mm.interior_ridge_angles({folder.name: {"status": "ok", "ended_by": "max_time"}}, tmp_path) == {}


def _write_pile(folder, profile, r=0.05, half_w=1.0, gate=0.5):
    """Grains packed under the surface ``profile(x)`` [m] over a plate of half-width ``half_w``, as a run folder
    that came to rest."""
    rows = []
    for x in np.arange(-half_w + r, half_w, 2 * r):
        for z in np.arange(r, profile(x) + 1e-9, 2 * r):
            rows.append([len(rows), x, 0.0, z, r, 1])
    folder.mkdir(parents=True)
    with open(folder / "heap_final.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["id", "x", "y", "z", "radius", "on_plate"])
        w.writerows(rows)
    (folder / "result.json").write_text(json.dumps({"geometry": {"half_width": half_w, "gate_height": gate}}))


def test_the_heap_test_passes_free_flanks_and_fails_piles_that_lean_on_the_side_walls(tmp_path):
    """A 35 deg ridge whose flanks reach the plate's edges one grain high passes; a block standing 12-14 D at
    the edges and a heap whose right flank stops on a 6 D shoulder at the edge fail, with their edge heights."""
    t = np.tan(np.radians(35.0))
    piles = {"ridge": lambda x: 0.05 + t * (1.0 - abs(x)),
             "block": lambda x: 1.4 - 0.1 * (x + 1.0),
             "shoulder": lambda x: max(0.05 + t * (1.0 - abs(x)), 0.6) if x > 0 else 0.05 + t * (1.0 - abs(x))}
    rows = {}
    for name, profile in piles.items():
        _write_pile(tmp_path / name, profile)
        rows[name] = {"key": name, "status": "ok", "ended_by": "rest"}
    rows["cut"] = {"key": "cut", "status": "ok", "ended_by": "max_time"}
    rows["lost"] = {"key": "lost", "status": "ok", "ended_by": "rest"}  # no run folder
    out = mm.heap_test(rows, tmp_path)
    assert set(out) == {"ridge", "block", "shoulder", "lost"}  # only heaps at rest are tested
    assert out["ridge"]["passes"] and max(out["ridge"]["edge_left_m"], out["ridge"]["edge_right_m"]) < 0.25
    assert not out["block"]["passes"] and min(out["block"]["edge_left_m"], out["block"]["edge_right_m"]) > 1.0
    assert not out["shoulder"]["passes"] and out["shoulder"]["edge_left_m"] < 0.5 < out["shoulder"]["edge_right_m"]
    assert "side wall" in out["block"]["reason"] and not out["lost"]["passes"] and "lacks" in out["lost"]["reason"]
    # the stricter reading beside it: the highest grain top within 1 D of each edge against the gate
    assert out["ridge"]["grain_tops_below_gate"] and out["ridge"]["edge_top_left_m"] < 0.25
    assert not out["shoulder"]["grain_tops_below_gate"] and out["shoulder"]["edge_top_right_m"] > 0.6


def test_heaps_that_fail_the_heap_test_are_left_out_of_the_fits_and_listed():
    rows = {}
    for (mu_s, mu_r) in mm.GRID:
        for seed in mm.SEEDS:
            key = mm.run_key(mu_s, mu_r, seed)
            rows[key] = {"key": key, "mu_s": mu_s, "mu_r": mu_r, "seed": seed, "status": "ok", "ended_by": "rest",
                         "phi_ridge_deg": float(mm.saturating_model(mu_s, mu_r, 40.0, 90.0, 0.5, 1.2))}
    held = mm.run_key(1.0, 0.2, 2)
    tests = {key: {"passes": key != held, **({} if key != held else {"reason": "it leans on the side wall"})}
             for key in rows}
    applied, alone = mm.analyse(rows, tests), mm.analyse(rows)
    assert alone["fit_saturating"]["n_heaps"] == len(rows) and held not in alone["left_out"]
    assert applied["fit_saturating"]["n_heaps"] == len(rows) - 1
    assert applied["left_out"][held] == "not a heap: it leans on the side wall"
    # the stricter reading is reported: the heaps it would leave out and the path's end without them
    strict = mm.run_key(1.0, 0.2, 1)
    tests[strict]["grain_tops_below_gate"] = False
    reading = mm.analyse(rows, tests)["stricter_heap_reading"]
    assert reading["would_leave_out"] == [strict] and reading["n_heaps"] == len(rows) - 2
    # both seeds at (1.0, 0.2) out (seed 2 is not a heap, seed 1 fails the stricter reading): the path ends at the
    # ratio line's (1.0, 0.117), below the adopted path's end
    assert reading["mu_r_top"] == pytest.approx(mm.RATIO)
    assert reading["phi_at_path_end_deg"] == pytest.approx(reading["phi_at_ratio_line_end_deg"])
    del tests[mm.run_key(0.2, 0.2, 1)]  # a heap the test has no word on does not enter either
    assert mm.analyse(rows, tests)["left_out"][mm.run_key(0.2, 0.2, 1)] == "not a heap: not tested"


def test_study_refuses_a_finished_run_made_with_other_settings(tmp_path, monkeypatch):
    work = tmp_path / "work"
    run = mm.plan_runs([2], [1])[0]
    (work / run["key"]).mkdir(parents=True)
    other = mm.params_for({**run, "overrides": {"k_n": 2e6}})
    _write_fake_heap(other, work / run["key"], 30.0)
    monkeypatch.setattr("dem.scenes.heap.run_heap", FakeRunHeap())
    with pytest.raises(RuntimeError, match="other settings"):
        mm.run_one(run, str(work))


def test_plan_runs_nothing_and_lists_the_checks(tmp_path, monkeypatch, capsys):
    fake = FakeRunHeap()
    monkeypatch.setattr("dem.scenes.heap.run_heap", fake)
    assert mm.main(["--plan", "--checks", "stiffness,thickness", "--work", str(tmp_path),
                    "--out", str(tmp_path / "x.json")]) == 0
    text = capsys.readouterr().out
    assert fake.calls == [] and not (tmp_path / "x.json").exists()
    assert f"{2 * len(mm.GRID) + 4} run(s)" in text
    for variant in ("kn1e5", "kn1e7", "T6", "T24"):
        assert variant + "_mu_s0.58_mu_r0.068_seed1" in text
    runs = {r["key"]: r for r in mm.plan_runs([], [], ["thickness"])}
    p = mm.params_for(runs["T24_mu_s0.58_mu_r0.068_seed1"])
    assert p.thickness_in_D == 24.0 and p.n_grains == 15280  # the column keeps its height


def test_the_extension_runs_only_when_asked_and_its_heaps_enter_the_fit_and_the_path(tmp_path, monkeypatch, capsys):
    assert mm.MAP_PAIRS[: len(mm.GRID)] == mm.GRID and set(mm.EXTENSION) == {(1.0, 0.3), (1.0, 0.5)}
    assert all(r["kind"] == "grid" for r in mm.plan_runs())  # the default plan is the grid's
    ext = mm.plan_runs(range(len(mm.GRID), len(mm.MAP_PAIRS)))
    assert [(r["mu_s"], r["mu_r"], r["seed"]) for r in ext] == [(1.0, 0.3, 1), (1.0, 0.3, 2), (1.0, 0.5, 1),
                                                                  (1.0, 0.5, 2)]
    assert {r["kind"] for r in ext} == {"extension"}
    fake = FakeRunHeap()
    monkeypatch.setattr("dem.scenes.heap.run_heap", fake)
    out = tmp_path / "m.json"
    with pytest.raises(SystemExit):
        mm.main(["--pairs", str(len(mm.MAP_PAIRS)), "--work", str(tmp_path), "--out", str(out)])
    assert "indices run from 0 to 18" in capsys.readouterr().err
    assert mm.main(["--pairs", "4,8", "--work", str(tmp_path), "--out", str(out)]) == 0
    assert mm.main(["--pairs", "extension", "--work", str(tmp_path), "--out", str(out)]) == 0
    stored = json.loads(out.read_text())
    assert stored["extension"] == [[1.0, 0.3], [1.0, 0.5]]
    assert stored["fit"]["n_heaps"] == 4 + 4 and stored["fit_saturating"]["n_heaps"] == 8
    assert stored["inverse_of_chosen_form"]["mu_r_top"] == 0.5


def test_the_extension_is_due_once_the_grid_is_complete_and_its_largest_phi_is_below_45_degrees():
    def rows(phi_of_pair, upto=None):
        out = {}
        for pair in mm.GRID[:upto]:
            for seed in mm.SEEDS:
                key = mm.run_key(*pair, seed)
                out[key] = {"status": "ok", "ended_by": "rest", "phi_ridge_deg": phi_of_pair(pair) + seed - 1.5}
        return out
    partial = mm.extension_due(rows(lambda p: 30.0, upto=5))
    assert partial["due"] is None and not partial["grid_complete"] and partial["largest_pair_mean_deg"] == 30.0
    low = mm.extension_due(rows(lambda p: 20.0 + 20.0 * p[1]))  # largest at mu_r 0.2: 24 deg
    assert low["due"] is True and low["largest_pair_mean_deg"] == pytest.approx(24.0) and low["at"][1] == 0.2
    high = mm.extension_due(rows(lambda p: 46.0 if p == (1.0, 0.2) else 30.0))
    assert high["due"] is False and high["at"] == [1.0, 0.2]


def test_only_restricts_and_orders_the_runs(tmp_path, monkeypatch):
    fake = FakeRunHeap()
    monkeypatch.setattr("dem.scenes.heap.run_heap", fake)
    keys = ["T6_mu_s0.58_mu_r0.068_seed1", "kn1e5_mu_s0.58_mu_r0.068_seed1", mm.run_key(0.58, 0.068, 2)]
    assert mm.main(["--pairs", "2", "--checks", "stiffness,thickness", "--only", ",".join(keys), "--work",
                    str(tmp_path), "--out", str(tmp_path / "x.json")]) == 0
    assert [name for name, _ in fake.calls] == keys
    stored = json.loads((tmp_path / "x.json").read_text())
    assert stored["checks"]["stiffness"]["variants"]["kn1e5"]["ended_by"] == "rest"
    with pytest.raises(SystemExit):
        mm.main(["--pairs", "2", "--only", "kn1e5_mu_s0.58_mu_r0.068_seed1", "--work", str(tmp_path)])


def _time_step_rows(deltas, ended=("rest", "rest")):
    """Rows of the time-step check's twenty heaps: φ at t_c/50 from the ratio line, the t_c/12 rerun off by
    ``deltas`` [deg] heap by heap."""
    rows = {}
    c = mm.TIME_STEP_CHECK
    k = 0
    for i in c["pairs"]:
        mu_s, mu_r = mm.GRID[i]
        for seed in c["seeds"]:
            phi = 10.0 + 25.0 * mu_s
            rows[mm.run_key(mu_s, mu_r, seed)] = {"phi_ridge_deg": phi, "ended_by": ended[0], "kind": "grid"}
            rows[mm.run_key(mu_s, mu_r, seed, c["variant"])] = {"phi_ridge_deg": phi + deltas[k],
                                                                "ended_by": ended[1], "kind": "time_step"}
            k += 1
    return rows


def test_time_step_check_passes_inside_the_margin_and_fails_outside_it():
    from scipy.stats import t as student_t

    small = [0.3, -0.5, 0.8, -0.2, 0.1, 0.4, -0.6, 0.2, 0.0, 0.5]
    check = mm.time_step_check(_time_step_rows(small))
    half = student_t.ppf(0.95, 9) * np.std(small, ddof=1) / math.sqrt(10)
    assert check["mean_delta_deg"] == pytest.approx(np.mean(small))
    assert check["interval_deg"] == pytest.approx([np.mean(small) - half, np.mean(small) + half])
    assert check["passes"] is True
    # the same scatter about a 1.5 deg shift: the interval leaves the margin
    assert mm.time_step_check(_time_step_rows([d + 1.5 for d in small]))["passes"] is False
    # a wide scatter about zero is not equivalence either
    assert mm.time_step_check(_time_step_rows([8.0 * d for d in small]))["passes"] is False


def test_time_step_check_waits_for_every_heap_and_needs_every_one_at_rest():
    rows = _time_step_rows([0.0] * 10)
    del rows[mm.run_key(1.0, 0.1172, 2, "dt12")]
    assert mm.time_step_check(rows)["passes"] is None
    assert mm.time_step_check(_time_step_rows([0.0] * 10, ended=("rest", "max_time")))["passes"] is False


def test_time_step_runs_are_the_ratio_line_at_a_twelfth_of_t_c():
    runs = mm.plan_runs(pairs=[], checks=["time_step"])
    assert [r["key"] for r in runs][:2] == ["dt12_mu_s0.2_mu_r0.0234_seed1", "dt12_mu_s0.2_mu_r0.0234_seed2"]
    assert len(runs) == 10 and {r["kind"] for r in runs} == {"time_step"}
    p = mm.params_for(runs[0])
    assert p.dt == pytest.approx(p.contact_duration / 12.0)


def test_at_the_coarser_grid_step_the_grid_and_checks_move_and_the_t_c_50_heaps_become_the_reference(monkeypatch):
    monkeypatch.setattr(mm, "GRID_STEP", "dt12")
    runs = {r["key"]: r for r in mm.plan_runs([2], [1], ["stiffness", "time_step"])}
    grid = runs["dt12_mu_s0.58_mu_r0.068_seed1"]
    assert grid["kind"] == "grid" and grid["overrides"] == {"time_step_fraction": 1.0 / 12.0}
    assert runs["dt12_kn1e5_mu_s0.58_mu_r0.068_seed1"]["overrides"] == {"time_step_fraction": 1.0 / 12.0,
                                                                         "k_n": 1.0e5}
    reference = runs["mu_s0.58_mu_r0.068_seed1"]
    assert reference["kind"] == "time_step" and reference["overrides"] == {}
    # the fit takes the grid heaps of the grid's step only
    rows = _time_step_rows([1.0] * 10)
    for key, row in rows.items():
        mu_s = float(key.split("mu_s")[1].split("_")[0])
        mu_r = float(key.split("mu_r")[1].split("_")[0])
        seed = int(key.split("seed")[1])
        row.update(key=key, mu_s=mu_s, mu_r=mu_r, seed=seed, status="ok")
    fitted = mm.analyse(rows)
    assert fitted["fit"]["n_heaps"] == 10
    assert all(k.startswith("dt12_") for k in fitted["fit"]["residuals_deg"])
    assert fitted["checks"]["time_step"]["mean_delta_deg"] == pytest.approx(1.0)
