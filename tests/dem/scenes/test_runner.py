"""The one scene runner: every scene resumes bitwise, fails into a result, and names itself; the parameter
declarations feed validation, sweeps, the store's units and the command line."""
from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from dem import Simulation
from dem.scenes import runner
from dem.scenes.heap import HeapParameters, run_heap
from dem.scenes.parameters import declared
from dem.scenes.runner import Interrupted
from dem.scenes.slit_dam import SlitDamParameters, run_slit_dam
from dem.scenes.triaxial import TriaxialParameters, run_triaxial
from tests.dem.conftest import interrupt_after


def test_a_triaxial_test_interrupted_in_its_axial_phase_resumes_to_the_same_result(tmp_path, monkeypatch):
    # 100 servo updates of phase 1 (max_steps 1000, 10 steps each), then phase 2: interrupted at its 60th update
    params = TriaxialParameters(fidelity="smoke", lattice_spacing=1.05, max_axial_strain=0.01, record_strain=0.0002)
    straight = run_triaxial(params, tmp_path / "straight", max_steps=1000)
    assert straight["isotropic"]["ended_by"] == "max_steps" and len(straight["series"]["eps_z"]) > 4
    restore = interrupt_after(monkeypatch, 160)
    with pytest.raises(Interrupted):
        run_triaxial(params, tmp_path / "resumed", max_steps=1000)
    saved = json.loads((tmp_path / "resumed" / "scene_state.json").read_text())
    assert saved["phase"] == 2 and 0 < len(saved["rows"]) < len(straight["series"]["eps_z"])
    restore()
    resumed = run_triaxial(params, tmp_path / "resumed", max_steps=1000, resume=True)
    for key in ("eps_z", "eps_v", "p", "q"):
        assert resumed["series"][key] == straight["series"][key], key  # bitwise
    assert resumed["particle_steps"] == straight["particle_steps"]
    assert resumed["t_end"] == straight["t_end"] and resumed["warnings"] == straight["warnings"]


def test_a_heap_interrupted_resumes_to_the_same_result(tmp_path, monkeypatch):
    params = HeapParameters(fidelity="smoke", k_n=1e4)
    params = HeapParameters(fidelity="smoke", k_n=1e4, t_open=50 * params.dt)
    straight = run_heap(params, tmp_path / "straight", max_steps=6000)
    restore = interrupt_after(monkeypatch, 3)
    with pytest.raises(Interrupted):
        run_heap(params, tmp_path / "resumed", max_steps=6000)
    restore()
    # max_steps counts the steps of each call: the resumed call needs only those left
    done = Simulation.load_checkpoint(tmp_path / "resumed" / "checkpoint.npz").step_count
    assert 0 < done < 6000
    resumed = run_heap(params, tmp_path / "resumed", max_steps=6000 - done, resume=True)
    assert resumed["kinetic_energy"] == straight["kinetic_energy"]  # bitwise
    assert (tmp_path / "resumed" / "heap_final.csv").read_text() == (tmp_path / "straight" / "heap_final.csv").read_text()


def test_every_scene_result_names_its_scene(tmp_path):
    slit = run_slit_dam(SlitDamParameters(fidelity="smoke", no_barrier=True), tmp_path / "slit", max_steps=20)
    heap = run_heap(HeapParameters(fidelity="smoke", k_n=1e4), tmp_path / "heap", max_steps=20)
    triaxial = run_triaxial(TriaxialParameters(fidelity="smoke"), tmp_path / "triaxial", max_steps=20)
    assert [r["scene"] for r in (slit, heap, triaxial)] == ["slit-dam", "heap", "triaxial"]


def test_every_slit_dam_parameter_is_declared_with_unit_bounds_and_description():
    specs = declared(SlitDamParameters)
    assert set(specs) == {f.name for f in dataclasses.fields(SlitDamParameters)}
    for name, spec in specs.items():
        assert spec.unit and spec.doc, name
    base = SlitDamParameters()
    for name, spec in specs.items():
        if spec.kind is not float:
            continue
        for bound, is_open, outside in ((spec.low, spec.low_open, -1), (spec.high, spec.high_open, +1)):
            if bound is None:
                continue
            step = 1e-9 * max(abs(bound), 1.0)
            bad = bound + outside * step if not is_open else bound
            with pytest.raises(ValueError, match=name):
                dataclasses.replace(base, **{name: bad})


def test_sweep_keys_and_store_units_come_from_the_scene_declaration():
    from database.schema import SETTING_COLUMNS
    from database.sweep import FIDELITIES, POINT_KEYS
    specs = declared(SlitDamParameters)
    assert set(POINT_KEYS) == {name for name, spec in specs.items() if spec.sweep}
    for name, key in POINT_KEYS.items():
        assert key.kind is specs[name].kind and (key.low, key.low_open) == (
            -np.inf if specs[name].low is None else specs[name].low, specs[name].low_open)
    for column in SETTING_COLUMNS:
        assert column.unit == specs[column.name].unit and column.description == specs[column.name].doc
    assert FIDELITIES == specs["fidelity"].choices


def test_the_undisturbed_run_has_one_identity_whatever_barrier_it_serves():
    # the CLI and the scene make the reference of a barrier run from that run's settings, the campaign from its
    # sweep's reference opening: the reference has no barrier, so all must give the same settings and run id
    from database.campaign import plan_runs
    from database.provenance import compute_run_id
    from database.sweep import Sweep
    prov = {"engine_version": "0", "physics_version": 2, "git_commit": "c", "git_dirty": False}
    via_scene = [dataclasses.asdict(dataclasses.replace(SlitDamParameters(fidelity="quick", s_over_r=s), no_barrier=True))
                 for s in (4.0, 6.0, 10.0)]
    via_cli = dataclasses.asdict(SlitDamParameters(fidelity="quick", s_over_r=6.0, no_barrier=True))
    sweep = Sweep(name="s", fidelity="quick", points=[{"theta": 35.0, "phi": 30.0, "s_over_r": 5.0, "seed": 1}],
                  reference_s_over_r=4.0)
    reference = plan_runs(sweep, provenance=prov)[0]
    assert reference.reference is None and reference.settings["s_over_r"] is None
    ids = {compute_run_id(s, **prov) for s in via_scene + [via_cli, reference.settings]}
    assert len(ids) == 1
    with pytest.raises(ValueError, match="s_over_r must be given"):
        SlitDamParameters(s_over_r=None)


@pytest.mark.parametrize("t0_from", ["observation", "contact"])
def test_a_barrier_run_interrupted_after_the_impact_resumes_to_the_same_outcome(tmp_path, monkeypatch, t0_from):
    # tiny: the front hits the barrier within the first second; the run is interrupted at 1.2 s, after t0,
    # while the slit clogs, and resumed: every outcome must be that of the run never interrupted
    params = SlitDamParameters(fidelity="tiny", theta=35.0, s_over_r=4.0, t0_from=t0_from)
    reference = run_slit_dam(SlitDamParameters(fidelity="tiny", theta=35.0, no_barrier=True), tmp_path / "ref")
    straight = run_slit_dam(params, tmp_path / "straight", undisturbed=reference)
    assert math.isfinite(straight["t0"]) and straight["t0"] < 1.0 and straight["t_end"] > 1.5
    restore = interrupt_after(monkeypatch, 60)  # 60 observations of 0.02 s, after the start's
    with pytest.raises(Interrupted):
        run_slit_dam(params, tmp_path / "resumed", undisturbed=reference)
    saved = json.loads((tmp_path / "resumed" / "scene_state.json").read_text())
    assert saved["t0"] is not None and saved["clog_t"]  # interrupted after the impact, with clogging recorded
    restore()
    resumed = run_slit_dam(params, tmp_path / "resumed", undisturbed=reference, resume=True)
    for key in ("status", "ended_by", "t0", "E_m", "E_K", "mechanism", "mechanism_features", "t_stop", "m_stop",
                "m_base", "v_f", "h_f", "Fr", "t_end", "kinetic_energy", "removed_mass", "overlap_max",
                "overlap_mean_max", "particle_steps", "warnings"):
        # JSON text: exact numbers, and NaN (a layer that never clogged) equal to NaN
        assert json.dumps(straight[key]) == json.dumps(resumed[key]), key
    assert (tmp_path / "resumed" / "clogging.csv").read_text() == (tmp_path / "straight" / "clogging.csv").read_text()


def test_the_rest_rule_end_follows_an_exponential_decay_of_K_to_its_level():
    from dem.scenes.runner import rest_rule_end
    t = np.arange(0.0, 3.0, 0.02)
    K = 1000.0 * np.exp(-2.0 * t)  # falls to 1 J at ln(1000)/2 = 3.454 s
    end = rest_rule_end(t, K, 1.0, None, 1.0)
    assert end == pytest.approx(math.log(1000.0) / 2.0 + 1.0, rel=1e-9)
    assert rest_rule_end(t, K, 1.0, None, 1.0, earliest=10.0) == 10.0  # not before the stop rule's window
    assert rest_rule_end(t, K, 1.0, None, 1.0, latest=4.0) == 4.0  # not after the time limit
    assert rest_rule_end(t, K, 1.0, 2.5, 1.0) == 3.5  # below the level since 2.5 s: its rest ends at 3.5 s
    assert rest_rule_end(t, 1000.0 * np.exp(2.0 * t), 1.0, None, 1.0) is None  # K rises: not foreseeable
    assert rest_rule_end(t[:3], K[:3], 1.0, None, 1.0) is None  # too few observations


def test_the_drained_rule_end_follows_the_grains_leaving_the_upstream_region():
    from dem.scenes.runner import drain_rule_end

    t = np.arange(0.0, 3.0 + 1e-9, 0.1)
    n = 1000.0 - 100.0 * t                    # 100 grains a second: none left at 10 s
    assert drain_rule_end(t, n) == pytest.approx(10.0, rel=1e-9)
    assert drain_rule_end(t, n, earliest=12.0) == 12.0 and drain_rule_end(t, n, latest=8.0) == 8.0
    assert drain_rule_end(t, np.r_[n[:-1], 0.0]) == pytest.approx(3.0)  # none left now: it ends now
    assert drain_rule_end(t, np.full_like(t, 500.0)) is None            # not draining: not foreseeable
    assert drain_rule_end(t, np.full_like(t, 500.0) - 1e-9 * t) is None  # a fall of rounding size is no drain
    assert drain_rule_end(t, 500.0 - 0.25 * t) is None                  # nor one of less than a grain
    assert drain_rule_end(t[:3], n[:3]) is None                          # too few observations


def test_the_progress_bar_names_the_kernels_first_and_runs_to_the_stop_rules_end(tmp_path, capsys, monkeypatch):
    import functools

    import tqdm
    # tqdm draws at most every 0.1 s of wall time: with that made endless, what is drawn is only what the
    # runner draws on purpose (a change of what the bar runs to) and the closing line, on any machine's speed
    monkeypatch.setattr(tqdm.tqdm, "__init__", functools.partialmethod(tqdm.tqdm.__init__, mininterval=1e9))
    monkeypatch.setattr(runner, "_STEPPED_IN_THIS_PROCESS", False)
    monkeypatch.setattr(runner, "kernel_cache_warm", lambda: False)
    params = SlitDamParameters(fidelity="tiny", theta=35.0, no_barrier=True, max_time=1.0)
    run_slit_dam(params, tmp_path / "a", progress=True)
    first = capsys.readouterr().err
    assert "compiling the numba kernels (once per engine version, about 30 s)" in first   # 300 grains: serial
    assert "to the time limit" in first
    # the tiny front reaches the barrier's place within the first second: from then on the end is foreseen
    run_slit_dam(SlitDamParameters(fidelity="tiny", theta=35.0, no_barrier=True), tmp_path / "b", progress=True)
    second = capsys.readouterr().err
    assert "compiling" not in second and "loading" not in second
    assert "end=~" in second


def test_the_compile_time_said_is_the_threaded_kernels_only_when_a_run_steps_on_them():
    from types import SimpleNamespace

    def sim(threads, n):
        return SimpleNamespace(threads=threads, n_particles=n, parallel_threshold=2000)

    serial, threaded = runner.COMPILE_SECONDS["serial"], runner.COMPILE_SECONDS["threaded"]
    assert serial < threaded
    assert runner._compile_seconds(sim(1, 7640)) == serial          # one thread: the serial kernels only
    assert runner._compile_seconds(sim(2, 300)) == serial           # too few grains for the threaded ones
    assert runner._compile_seconds(sim(2, 7640)) == threaded


def test_the_kernel_cache_is_warm_once_it_holds_an_index_file(tmp_path, monkeypatch):
    import numba

    import dem
    monkeypatch.setattr(numba.config, "CACHE_DIR", str(tmp_path))
    assert dem.kernel_cache_warm() is False
    (tmp_path / "dem" / "kernels").mkdir(parents=True)
    (tmp_path / "dem" / "kernels" / "forces.pair_contacts-25.py311.nbi").write_bytes(b"")
    assert dem.kernel_cache_warm() is True
