"""Smoke and plumbing tests of the slit-dam scene (SPEC §2c); the physics is validated in benchmarks."""
import dataclasses
import json
import math

import numpy as np
import pytest

from dem.constitutive import friction_from_repose_angle, max_repose_angle, repose_angle_eq6
from dem.scenes import runner, slit_dam
from dem.scenes.runner import Interrupted
from dem.scenes.slit_dam import SlitDamParameters, build, lattice, run_slit_dam
from tests.dem.conftest import interrupt_after


def test_constitutive_rule_returns_the_article_pair_for_30_degrees_by_eq6_and_the_heaps_answer_by_default():
    mu_s, mu_r = friction_from_repose_angle(30.0, "eq6")
    assert mu_s == pytest.approx(0.58, rel=0.01)   # Table 3: mu_s = 0.58, mu_r = 0.068 (Eq. 6)
    assert mu_r == pytest.approx(0.068, rel=0.01)
    assert repose_angle_eq6(mu_s, mu_r) == pytest.approx(30.0, abs=1e-9)
    with pytest.raises(ValueError, match="phi"):
        friction_from_repose_angle(max_repose_angle("eq6") + 0.1, "eq6")
    # the default (physics 4): this engine's heaps, whose 30 deg lies 1.6 % up the same ratio line
    mu_s, mu_r = friction_from_repose_angle(30.0)
    assert mu_s == pytest.approx(0.590, abs=2e-3) and mu_r == pytest.approx(0.068 / 0.58 * mu_s, rel=1e-12)
    params = SlitDamParameters(theta=35.0, phi=30.0)
    assert (params.mu_s, params.mu_r) == (mu_s, mu_r)
    with pytest.raises(ValueError, match="phi"):
        friction_from_repose_angle(max_repose_angle("heaps") + 0.1)


def test_lattice_matches_the_peer_layout():
    # SPEC 2c: spacing 1.05 D, 18 across, 12 high, 36 long, x-major fill to 7,640, centred across W
    p = SlitDamParameters(lattice_jitter=0.0)
    pts, radii = lattice(p)
    assert pts.shape == (7640, 3)
    assert radii.min() >= 0.05 * 0.95 and radii.max() <= 0.05 * 1.05
    assert pts[:, 1].min() + pts[:, 1].max() == pytest.approx(p.W, abs=1e-12)
    assert pts[:, 2].max() == pytest.approx(11.5 * 0.105, abs=1e-12)
    # 7640 = 35 full x-columns of 216 sites plus 80 sites of the 36th
    assert np.sum(np.isclose(pts[:, 0], 35.5 * 0.105)) == 80
    solid = np.sum(4 / 3 * math.pi * radii**3)
    assert solid == pytest.approx(4.0, rel=0.02)   # article: released volume 4.03 m^3


def test_lattice_jitter_breaks_the_lanes_without_overlap():
    exact, radii = lattice(SlitDamParameters(lattice_jitter=0.0))
    pts, radii_j = lattice(SlitDamParameters())
    np.testing.assert_array_equal(radii, radii_j)            # radii stay the peer's draw
    offset = np.abs(pts - exact)
    room = 0.5 * 1.05 * 0.1 - radii
    assert np.all(offset <= room[:, None] + 1e-15)
    assert offset[:, 1].mean() > 0.3 * room.mean()           # lanes broken: y offsets of the order of the room
    from scipy.spatial import cKDTree
    pairs = cKDTree(pts).query_pairs(0.106, output_type="ndarray")
    gap = np.linalg.norm(pts[pairs[:, 0]] - pts[pairs[:, 1]], axis=1) - radii[pairs[:, 0]] - radii[pairs[:, 1]]
    assert gap.min() >= -1e-12
    other, _ = lattice(SlitDamParameters(seed=2))
    assert not np.allclose(other, pts)


def test_barrier_geometry():
    p = SlitDamParameters(s_over_r=6)
    sim, geo = build(p)
    pts, _ = lattice(p)
    assert geo["x_barrier"] == pytest.approx(pts[:, 0].max() + 0.05 + 3.4)
    assert geo["slit_y_max"] - geo["slit_y_min"] == pytest.approx(6 * 0.05)
    walls = sim.walls
    boxes = [w for w in walls if w["kind"] == "box"]
    assert len(boxes) == 2 and boxes[0]["upper"][2] == pytest.approx(1.35)
    closed = build(SlitDamParameters(s_over_r=0))[0].walls
    assert sum(w["kind"] == "box" for w in closed) == 1  # S/r = 0: one box across the whole width
    none = build(SlitDamParameters(no_barrier=True))[0].walls
    assert sum(w["kind"] == "box" for w in none) == 0


@pytest.mark.parametrize("kwargs, name", [({"theta": 90}, "theta"), ({"theta": -1}, "theta"),
                                          ({"s_over_r": 40}, "s_over_r"), ({"fidelity": "fast"}, "fidelity"),
                                          ({"phi": 50}, "phi"), ({"dt": 1.0}, "dt"), ({"r": 0}, "r"),
                                          ({"seed": 1.5}, "seed"), ({"lattice_jitter": 2}, "lattice_jitter"),
                                          ({"lattice_spacing": 1.0}, "lattice_spacing"),
                                          # 18 columns of 1.1 x 0.1 m are 1.98 m, wider than W = 1.9 m: the
                                          # bound is 1.9 / 1.8 = 1.0556
                                          ({"lattice_spacing": 1.1},
                                           r"lattice_spacing must lie in \[1.05, 1.0555"),
                                          ({"seed": -1}, "seed"),
                                          # the grains would leave the channel before reaching the barrier
                                          ({"channel_length": 5.0}, "channel_length must exceed 7.430 m")])
def test_parameter_errors_name_the_parameter(kwargs, name):
    with pytest.raises(ValueError, match=name):
        SlitDamParameters(**kwargs)


def test_a_channel_just_longer_than_the_barrier_is_accepted():
    # the bound is where the barrier's downstream face may stand at the latest: the built barrier is upstream
    params = SlitDamParameters(channel_length=7.431)
    sim, geometry = build(params)
    assert geometry["x_barrier"] + params.barrier_thickness < params.channel_length


def test_smoke_run_writes_every_measurement(tmp_path):
    result = run_slit_dam(SlitDamParameters(fidelity="smoke", theta=35, s_over_r=4), tmp_path)
    on_disk = json.loads((tmp_path / "result.json").read_text())
    for key in ("E_m", "E_K", "mechanism", "v_f", "h_f", "Fr", "t0", "t_stop", "m_tot", "m_stop", "m_base",
                "ended_by", "settings", "engine_version", "physics_version", "git_commit", "wall_seconds",
                "particle_steps", "status", "overlap_max", "overlap_mean_max"):
        assert key in on_disk, key
    # the block settles on the floor under gravity: contacts open, overlaps small but not zero
    assert 0.0 < result["overlap_mean_max"] <= result["overlap_max"] < 0.5
    assert not any("rigid limit" in w for w in result["warnings"])
    assert result["status"] == "ok"
    assert result["ended_by"] == "max_time"  # 0.2 s is far too short to come to rest
    assert len(result["t_stop"]) == 10
    # 0.2 s is also too short for the front to travel the 3.4 m to the barrier: nothing of it is measured
    assert result["mechanism"] is None and math.isnan(result["E_m"]) and math.isnan(result["t0"])
    assert any("before the flow front reached the barrier" in w for w in result["warnings"])
    assert result["m_tot"] == pytest.approx(np.sum(2500 * 4 / 3 * math.pi * lattice(
        SlitDamParameters(fidelity="smoke"))[1] ** 3))
    assert (tmp_path / "undisturbed" / "result.json").exists()
    assert (tmp_path / "kinetic_energy.csv").read_text().startswith("t,K,n_upstream")
    # the grains fall and accelerate: K(t) grows from zero during the first 0.2 s on a 35 degree slope
    K = result["kinetic_energy"]["K"]
    assert K[0] == 0.0 and K[-1] > 0.0


def test_a_barrier_run_whose_reference_failed_fails_unrun(tmp_path):
    failed_reference = {"status": "failed", "error": "nan: NaN in the velocities at step 120"}
    result = run_slit_dam(SlitDamParameters(fidelity="smoke", theta=35, s_over_r=4), tmp_path,
                          undisturbed=failed_reference)
    assert result["status"] == "failed" and "undisturbed reference run failed" in result["error"]
    assert result["particle_steps"] == 0 and math.isnan(result["E_m"])
    assert json.loads((tmp_path / "result.json").read_text())["status"] == "failed"


def test_a_reference_cut_off_by_a_step_limit_is_not_reused(tmp_path):
    params = SlitDamParameters(fidelity="smoke", theta=35, s_over_r=4)
    run_slit_dam(params, tmp_path, max_steps=20)
    reference = tmp_path / "undisturbed" / "result.json"
    assert json.loads(reference.read_text())["ended_by"] == "max_steps"
    result = run_slit_dam(params, tmp_path)
    assert json.loads(reference.read_text())["ended_by"] == "max_time"  # run again, to its end
    assert result["status"] == "ok" and result["ended_by"] == "max_time"


def test_interrupted_run_resumes_to_the_same_result(tmp_path, monkeypatch):
    params = SlitDamParameters(fidelity="smoke", no_barrier=True)
    straight = run_slit_dam(params, tmp_path / "straight")

    stop_interrupting = interrupt_after(monkeypatch, 4)
    with pytest.raises(Interrupted):
        run_slit_dam(params, tmp_path / "resumed")
    assert (tmp_path / "resumed" / "checkpoint.npz").exists()
    stop_interrupting()
    resumed = run_slit_dam(params, tmp_path / "resumed", resume=True)
    assert resumed["kinetic_energy"]["t"] == straight["kinetic_energy"]["t"]
    assert resumed["kinetic_energy"]["K"] == straight["kinetic_energy"]["K"]  # bitwise
    assert not (tmp_path / "resumed" / "checkpoint.npz").exists()


def test_ctrl_c_during_a_chunk_checkpoints_after_it_and_resumes_to_the_same_result(tmp_path, monkeypatch):
    import os
    import signal

    params = SlitDamParameters(fidelity="smoke", theta=35, s_over_r=4, no_barrier=True)
    straight = run_slit_dam(params, tmp_path / "straight")
    original = runner.observe
    handler = signal.getsignal(signal.SIGINT)

    def observe_with_ctrl_c(sim, **kw):
        record, calls = kw["record"], []

        def record_then_ctrl_c(s):
            calls.append(s.time)
            if len(calls) == 3:
                os.kill(os.getpid(), signal.SIGINT)  # arrives in the middle of the observation
            record(s)
        kw["record"] = record_then_ctrl_c
        return original(sim, **kw)

    monkeypatch.setattr(runner, "observe", observe_with_ctrl_c)
    with pytest.raises(Interrupted):
        run_slit_dam(params, tmp_path / "resumed")
    saved = json.loads((tmp_path / "resumed" / "scene_state.json").read_text())
    assert len(saved["t"]) == 1 + 3  # the start and three whole observations: the third was finished
    monkeypatch.setattr(runner, "observe", original)
    resumed = run_slit_dam(params, tmp_path / "resumed", resume=True)
    assert resumed["kinetic_energy"]["K"] == straight["kinetic_energy"]["K"]  # bitwise
    assert resumed["particle_steps"] == straight["particle_steps"]
    assert signal.getsignal(signal.SIGINT) is handler  # the handler is given back


def test_cli_runs_and_rejects_bad_arguments(tmp_path, capsys):
    from dem.__main__ import main
    assert main(["run", "slit-dam", "--fidelity", "smoke", "--no-barrier", "--no-progress",
                 "--out", str(tmp_path / "cli")]) == 0
    printed = capsys.readouterr().out
    assert '"status": "ok"' in printed
    assert main(["run", "slit-dam", "--theta", "95", "--out", str(tmp_path / "bad")]) == 2
    assert "theta must lie in" in capsys.readouterr().err
    with pytest.raises(SystemExit) as info:
        main(["run", "slit-dam", "--threads", "0", "--out", str(tmp_path / "bad")])
    assert info.value.code == 2 and "--threads: must be an integer >= 1" in capsys.readouterr().err
    # --resume on a folder without a checkpoint says that it starts afresh
    assert main(["run", "slit-dam", "--fidelity", "smoke", "--no-barrier", "--no-progress",
                 "--resume", str(tmp_path / "empty")]) == 0
    assert "no checkpoint in" in capsys.readouterr().err


def test_settings_round_trip_through_asdict():
    p = SlitDamParameters(fidelity="quick", theta=20)
    again = SlitDamParameters(**dataclasses.asdict(p))
    assert again == p


def test_soft_contacts_are_flagged_outside_the_rigid_limit(tmp_path):
    # k_n = 3e4 N/m: the 12-grain columns of the smoke block press into each other by several % of r
    result = run_slit_dam(SlitDamParameters(fidelity="smoke", theta=35, s_over_r=4, k_n=3e4, no_barrier=True),
                          tmp_path)
    assert result["status"] == "ok"
    assert result["overlap_mean_max"] > slit_dam.RIGID_MEAN_OVERLAP
    assert any("rigid limit" in w for w in result["warnings"])


def test_a_run_cut_once_the_e_k_window_has_closed_measures_the_full_runs_e_k(tmp_path):
    # the premise of the fidelity study's E_K-window runs: a run is deterministic up to its end, so one cut by
    # its time limit after t0 + 10 sqrt(H/g) gives the full run's t0 and E_K to the last bit
    from dem.scenes.slit_dam import SlitDamParameters, run_slit_dam

    # a long rest duration, so that the 300 grains jammed at a narrow slit do not end the full run at the
    # window's end by the stop rule
    common = {"fidelity": "tiny", "s_over_r": 2.0, "rest_duration": 10.0}
    full_params = SlitDamParameters(**common, max_time=5.0)
    full_ref = run_slit_dam(SlitDamParameters(**common, max_time=5.0, no_barrier=True), tmp_path / "ref")
    full = run_slit_dam(full_params, tmp_path / "full", undisturbed=full_ref)
    cut_at = full["t0"] + 10.0 * full_params.time_scale + 0.05
    assert cut_at < full["t_end"] - 0.5  # a real cut: the full run goes on past it
    cut_ref = run_slit_dam(SlitDamParameters(**common, max_time=cut_at, no_barrier=True), tmp_path / "ref_cut")
    cut = run_slit_dam(SlitDamParameters(**common, max_time=cut_at), tmp_path / "cut", undisturbed=cut_ref)
    assert cut["ended_by"] == "max_time" and full["status"] == cut["status"] == "ok"
    assert math.isfinite(full["E_K"])
    assert (cut["t0"], cut["E_K"]) == (full["t0"], full["E_K"])
    # K(t) the same up to the cut (its last sample is taken at the cut itself, off the observation grid)
    n = len(cut["kinetic_energy"]["K"]) - 1
    assert n > 100
    for key in ("t", "K"):
        assert cut["kinetic_energy"][key][:n] == full["kinetic_energy"][key][:n]


def test_the_run_records_both_mechanism_rules_and_names_its_own(tmp_path):
    # wiring only (the rules are tested on hand-made histories in tests/dem/test_mechanism_v2.py): both
    # letters come from the run's own t_stop, E_m and, for v2, the clogged history it wrote to clogging.csv
    import csv

    from dem import measurements
    reference = run_slit_dam(SlitDamParameters(fidelity="tiny", theta=35.0, no_barrier=True), tmp_path / "ref")
    result = run_slit_dam(SlitDamParameters(fidelity="tiny", theta=35.0, s_over_r=4.0, mechanism_rule="v2"),
                          tmp_path / "v2", undisturbed=reference)
    assert result["status"] == "ok" and math.isfinite(result["E_m"])
    with open(tmp_path / "v2" / "clogging.csv") as fh:
        rows = list(csv.reader(fh))[1:]
    times = np.array([float(r[0]) for r in rows])
    history = np.array([[c == "1" for c in r[1:]] for r in rows])
    t_stop = np.asarray(result["t_stop"], dtype=float)
    assert result["mechanism_v1"] == measurements.classify_mechanism(t_stop, result["E_m"], H=1.35)
    assert result["mechanism_v2"] == measurements.classify_mechanism_v2(t_stop, result["E_m"], H=1.35, times=times,
                                                                        clogged_history=history)
    assert result["mechanism"] == result["mechanism_v2"]
    assert result["mechanism_features_v2"]["n_unlockings"] is not None  # the history was used


def test_the_channel_kinetic_energy_holds_the_upstream_one(tmp_path):
    # K_all sums Eq. 7 over every grain in the channel, K over those upstream of the barrier face: equal while
    # every grain is upstream, never smaller after (same grains' energies, a superset)
    result = run_slit_dam(SlitDamParameters(fidelity="tiny", theta=35.0, s_over_r=4.0), tmp_path)
    rows = np.loadtxt(tmp_path / "kinetic_energy.csv", delimiter=",", skiprows=1)
    t, K, n_upstream, K_all = rows[:, 0], rows[:, 1], rows[:, 2], rows[:, 4]
    all_upstream = n_upstream == 300
    assert all_upstream[0] and not all_upstream.all(), "the tiny run must start upstream and pass the barrier"
    assert np.array_equal(K_all[all_upstream], K[all_upstream])
    assert np.all(K_all >= K * (1 - 1e-12))
    assert result["status"] == "ok"
