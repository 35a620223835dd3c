"""Fresh DEM runs of recommend_slit outside the sampled region: where they go, which presets they may use, what
they change (nothing for other queries), what an answer says about its data, and Ctrl-C.

The scene is replaced by :class:`tests.designkit.conftest.FakeSlitDam`, which returns at once a run of the
planned settings with the synthetic truth's outcomes, so that the answers are known and no test pays for a DEM
run; the campaign runs in this process (``workers=0``).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import database
import dem
import dem.scenes.slit_dam
import designkit
from database.release import newest_release
from designkit.__main__ import main as designkit_main
from tests.designkit.conftest import (S_OVER_R, THETAS, FakeSlitDam, make_store, synthetic_result, tree_digest)

SHIPPED = Path(database.DEFAULT_ROOT)


@pytest.fixture(autouse=True)
def quick_calibration(monkeypatch, tmp_path, private_cache):
    """These tests are not about the interval calibration: a factor of 1 spares its cross-validation fits. Each
    test has its own cache folder (so its own default user store) and its own fitted surrogates."""
    import designkit.surrogate

    monkeypatch.setattr(designkit.surrogate, "calibration_factor", lambda table, target, family=None, link=None: 1.0)
    monkeypatch.setattr(designkit.surrogate, "_CACHE", {})
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))


def fresh(root, **kwargs):
    """recommend_slit at theta = 20 deg, phi = 25 deg (a material no synthetic store sampled), r* = 0.3 m."""
    args = dict(root=root, workers=0, progress=False)
    args.update(kwargs)
    return designkit.recommend_slit(0.3, 20.0, 25.0, **args)


# -- presets --------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("fidelity", ["tiny", "smoke", "fast", None])
def test_fresh_runs_refuse_presets_the_fidelity_study_did_not_accept(tmp_path, fake_scene, fidelity):
    root = make_store(tmp_path / "store")
    before = tree_digest(root)
    with pytest.raises(ValueError, match=r"fidelity must be one of \('quick', 'standard', 'paper'\)"):
        fresh(root, fidelity=fidelity, s_over_r_values=[3.0])
    assert fake_scene.calls == [] and tree_digest(root) == before


def test_command_line_offers_only_the_accepted_presets(capsys):
    with pytest.raises(SystemExit) as info:
        designkit_main(["recommend", "--r-star", "0.5", "--theta", "89.9", "--phi", "30", "--fidelity", "tiny"])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert "--fidelity" in err and "'tiny'" in err and "quick" in err and "paper" in err


# -- the shipped store is never written, and its release stays the default -------------------------------------


def test_fresh_runs_go_to_the_user_store_and_never_change_the_shipped_answers(tmp_path, monkeypatch, fake_scene):
    user = tmp_path / "cache" / "slitdam" / "user_store"
    shipped_files = tree_digest(SHIPPED)
    shipped = newest_release(SHIPPED)
    unrelated = designkit.recommend_slit(0.5, 20.0, 30.0, on_outside="raise")

    rec = fresh(None, s_over_r_values=[3.0, 5.0, 8.0])
    assert tree_digest(SHIPPED) == shipped_files                  # not one byte of the shipped store changed
    assert (rec.source, rec.origin, rec.release) == ("dem", "user", f"{shipped['name']}-dem1")
    assert Path(rec.store) == user.resolve()
    assert any("your own runs" in w and str(user.resolve()) in w for w in rec.warnings)
    # the user store's release: the shipped release's runs as they were, and the fresh ones (one undisturbed run
    # and three openings)
    runs = database.load(rec.release, root=user)
    shipped_ids = {r["run_id"] for r in shipped["runs"]}
    made = runs[~runs["run_id"].isin(shipped_ids)]
    assert set(runs["run_id"]) >= shipped_ids and len(runs) == len(shipped_ids) + 4
    assert sorted(made["s_over_r"].dropna()) == [3.0, 5.0, 8.0] and made["no_barrier"].sum() == 1
    assert np.allclose(made["phi"], 25.0)
    assert database.verify(user).ok

    # the unrelated query of the issue answers as before, from the shipped release, with its warnings
    assert designkit.recommend_slit(0.5, 20.0, 30.0, on_outside="raise") == unrelated
    assert unrelated.origin == "shipped" and unrelated.release == shipped["name"]
    assert Path(unrelated.store) == SHIPPED.resolve()
    development = "development" in shipped["note"].lower()
    assert any("development release" in w for w in unrelated.warnings) == development
    assert not any("your own runs" in w for w in unrelated.warnings)

    # asking again makes no run and no new release; naming the release reads it without running anything
    calls = len(fake_scene.calls)
    again = fresh(None, s_over_r_values=[3.0, 5.0, 8.0])
    assert len(fake_scene.calls) == calls and again.release == rec.release
    assert [m["name"] for m in database.list_releases(user)] == [rec.release]
    named = designkit.recommend_slit(0.3, 20.0, 25.0, release=rec.release, on_outside="raise")
    assert (named.source, named.origin, named.release) == ("surrogate", "user", rec.release)
    with pytest.raises(designkit.OutsideSampledRegion):      # by default the shipped release answers
        designkit.recommend_slit(0.3, 20.0, 25.0, on_outside="raise")


def test_shipped_store_named_as_root_is_still_never_written(tmp_path, monkeypatch, fake_scene):
    before = tree_digest(SHIPPED)
    rec = fresh(SHIPPED, s_over_r_values=[3.0, 8.0])
    assert tree_digest(SHIPPED) == before
    assert rec.origin == "user" and Path(rec.store) == (tmp_path / "cache" / "slitdam" / "user_store").resolve()


def test_in_a_users_own_store_a_fresh_run_release_is_never_the_default(tmp_path, fake_scene):
    root = make_store(tmp_path / "store")
    v0_ids = set(database.load("v0", root=root)["run_id"])
    # after the release the store gains runs the fresh release must leave out: a replicate of another campaign
    # and a run of an older physics version (with it the store holds two versions)
    store = database.Store(root)
    store.append(synthetic_result(35.0, 4.0, seed=3))
    store.append({**synthetic_result(35.0, 5.0, seed=4), "physics_version": dem.PHYSICS_VERSION - 1})
    asked = designkit.recommend_slit(0.5, 35.0, 30.0, root=root)

    rec = fresh(root, s_over_r_values=S_OVER_R)
    assert (rec.source, rec.origin, rec.release) == ("dem", "user", "v0-dem1")
    # the synthetic truth at the new material: P from S/r 3.9 to 5.9, learnt from runs at S/r 2, 3, ..., 12
    assert rec.mechanism == "P" and 3.5 <= rec.s_over_r_min <= 4.5 and 5.0 <= rec.s_over_r_max <= 6.5
    assert rec.s_min == pytest.approx(0.3 * rec.s_over_r_min)
    made = database.load("v0-dem1", root=root)
    made = made[~made["run_id"].isin(v0_ids)]
    assert len(made) == len(S_OVER_R) + 1 and set(made["fidelity"]) == {"quick"}
    assert set(database.load("v0-dem1", root=root)["run_id"]) == v0_ids | set(made["run_id"])
    assert set(database.load("v0", root=root)["run_id"]) == v0_ids            # the old release is untouched

    # other queries still read v0: the same answer as before the fresh runs
    assert designkit.recommend_slit(0.5, 35.0, 30.0, root=root) == asked
    with pytest.raises(designkit.OutsideSampledRegion):
        fresh(root, on_outside="raise")
    named = fresh(root, release="v0-dem1", on_outside="raise")
    assert (named.source, named.release, named.band_rule) == ("surrogate", "v0-dem1", rec.band_rule)


def test_a_store_of_fresh_run_releases_only_asks_for_a_name(tmp_path, fake_scene, monkeypatch):
    fresh(None, s_over_r_values=[3.0, 8.0])
    user = tmp_path / "cache" / "slitdam" / "user_store"
    with pytest.raises(database.ReleaseError, match="only releases made by recommend_slit"):
        designkit.recommend_slit(0.5, 20.0, 30.0, root=user)


def test_fresh_runs_an_older_version_left_in_the_shipped_store_are_the_users(tmp_path, monkeypatch, fake_scene):
    # a checkout whose shipped store an older designkit wrote to: v0 and a fresh-run release with the old note
    shipped = make_store(tmp_path / "shipped")
    v0_ids = list(database.load("v0", root=shipped)["run_id"])
    database.create_release(database.Store(shipped), "v0-dem1", run_ids=v0_ids,
                            note="v0 and DEM runs made by recommend_slit at theta = 89.9 deg, phi = 30 deg, fidelity "
                                 "tiny (20 runs planned, 0 already stored, 20 run now, 0 failed)")
    monkeypatch.setattr(database, "DEFAULT_ROOT", shipped)
    before = tree_digest(shipped)
    rec = designkit.recommend_slit(0.5, 35.0, 30.0)
    assert (rec.origin, rec.release) == ("shipped", "v0")                 # not the newer fresh-run release
    named = designkit.recommend_slit(0.5, 35.0, 30.0, release="v0-dem1")
    assert named.origin == "user" and any("your own runs" in w for w in named.warnings)
    made = fresh(None, release="v0-dem1", s_over_r_values=[3.0, 8.0])    # fresh runs joining it: not written there
    assert made.origin == "user" and Path(made.store) == (tmp_path / "cache" / "slitdam" / "user_store").resolve()
    assert tree_digest(shipped) == before


def test_unknown_release_names_both_stores(tmp_path, monkeypatch):
    with pytest.raises(database.ReleaseError, match="no release 'nope' in the shipped store .* nor in the user store"):
        designkit.recommend_slit(0.5, 20.0, 30.0, release="nope")


def test_answers_from_a_users_own_store_say_so(synthetic_store):
    rec = designkit.recommend_slit(0.5, 35.0, 30.0, root=synthetic_store)
    assert rec.origin == "user" and Path(rec.store) == Path(synthetic_store).resolve()
    assert any(w.startswith("this answer comes from your own runs, not from the shipped database: release 'v0' of "
                            f"store {Path(synthetic_store).resolve()}; drop --root") for w in rec.warnings)


def test_fresh_runs_refuse_before_running_when_the_release_is_of_a_physics_version_the_engine_cannot_make(
        tmp_path, fake_scene):
    # version 1 (the unjittered lattice) stepped another flow: no setting of this engine makes its runs
    root = make_store(tmp_path / "store", replicates=False, physics_version=1, note="synthetic, older physics")
    before = tree_digest(root)
    with pytest.raises(database.ReleaseError, match="physics version 1; this engine makes runs of version 2 or 3"):
        fresh(root, s_over_r_values=[3.0])
    assert fake_scene.calls == [] and tree_digest(root) == before


def test_fresh_runs_for_a_release_of_physics_2_are_read_as_version_2_read_its_runs(tmp_path, fake_scene):
    # versions 2 and 3 step the same flow and differ in how it is read: the fresh runs take version 2's readings
    # (t0 at the first observation of a contact, the slab-mean v_f and 95 % h_f, mechanism rule v1) and are
    # runs of version 2, so they join the release
    root = make_store(tmp_path / "store", replicates=False, physics_version=2, note="synthetic, physics 2")
    v0_ids = set(database.load("v0", root=root)["run_id"])
    rec = fresh(root, s_over_r_values=[3.0, 5.0])
    assert rec.source == "dem" and rec.release == "v0-dem1"
    runs = database.load(rec.release, root=root)
    made = runs[~runs["run_id"].isin(v0_ids)]
    assert len(made) == 3 and set(made["physics_version"]) == {2} and set(runs["physics_version"]) == {2}
    store = database.Store(root)
    for run_id in made["run_id"]:
        settings = store.get_result(run_id)["settings"]
        assert (settings["t0_from"], settings["front_velocity"], settings["front_height_quantile"],
                settings["mechanism_rule"]) == ("observation", "mean", 0.95, "v1")


def test_an_opening_the_scene_refuses_is_named_before_anything_is_written(tmp_path, fake_scene):
    root = make_store(tmp_path / "store")
    before = tree_digest(root)
    with pytest.raises(ValueError, match="s_over_r"):
        fresh(root, s_over_r_values=[3.0, 50.0])         # wider than the channel (W/r = 38)
    assert fake_scene.calls == [] and tree_digest(root) == before


def test_a_damaged_copy_of_a_release_part_is_named(tmp_path):
    from designkit.stores import copy_release_parts

    source = make_store(tmp_path / "source", replicates=False)
    manifest = database.list_releases(source)[0]
    target = tmp_path / "target"
    assert copy_release_parts(manifest, source, target) == len({r["part"] for r in manifest["runs"]})
    assert copy_release_parts(manifest, source, target) == 0           # already there, and checked
    part = manifest["runs"][0]["part"]
    (target / "parts" / part / "runs.parquet").write_bytes(b"damaged")
    with pytest.raises(database.ReleaseError, match=f"{part}/runs.parquet does not match the sha256"):
        copy_release_parts(manifest, source, target)


# -- Ctrl-C ---------------------------------------------------------------------------------------------------


def test_ctrl_c_keeps_the_finished_runs_and_the_run_in_flight_resumes(tmp_path, monkeypatch):
    from dem.scenes.runner import CHECKPOINT

    root = make_store(tmp_path / "store")
    scene = FakeSlitDam(interrupt_at=5.0)
    monkeypatch.setattr(dem.scenes.slit_dam, "run_slit_dam", scene)
    with pytest.raises(KeyboardInterrupt) as info:
        fresh(root, s_over_r_values=[3.0, 5.0, 8.0])
    # the undisturbed run and S/r = 3 ended and are stored; S/r = 5 was stopped part-way, with its checkpoint
    assert scene.calls == [(None, False), (3.0, False), (5.0, False)]
    stopped = info.value
    assert isinstance(stopped, designkit.FreshRunsInterrupted)
    assert (stopped.finished, stopped.planned) == (2, 4) and stopped.store == Path(root).resolve()
    assert "2 of the 4 fresh runs are stored" in str(stopped) and "ask the same question again" in str(stopped)
    stored = database.Store(root).run_status()
    assert sum(status == "ok" for status in stored.values()) == len(database.load("v0", root=root)) + 2
    assert [p.name for p in stopped.work_dir.glob(f"*/{CHECKPOINT}")] == [CHECKPOINT]

    rec = fresh(root, s_over_r_values=[3.0, 5.0, 8.0])
    # asked again: the stored runs are skipped, S/r = 5 continues from its checkpoint, S/r = 8 runs
    assert scene.calls[3:] == [(5.0, True), (8.0, False)]
    assert rec.source == "dem" and rec.release == "v0-dem1"
    assert list(stopped.work_dir.iterdir()) == []          # the outputs of stored runs are not kept


def test_ctrl_c_outside_a_checkpointed_step_keeps_the_finished_runs(tmp_path, monkeypatch):
    root = make_store(tmp_path / "store")
    scene = FakeSlitDam(keyboard_interrupt_at=8.0)
    monkeypatch.setattr(dem.scenes.slit_dam, "run_slit_dam", scene)
    with pytest.raises(designkit.FreshRunsInterrupted, match="3 of the 4 fresh runs are stored"):
        fresh(root, s_over_r_values=[3.0, 5.0, 8.0])
    fresh(root, s_over_r_values=[3.0, 5.0, 8.0])
    assert scene.calls == [(None, False), (3.0, False), (5.0, False), (8.0, False), (8.0, False)]


def test_command_line_says_how_to_resume_after_ctrl_c(tmp_path, monkeypatch, capsys):
    root = make_store(tmp_path / "store")
    monkeypatch.setattr(dem.scenes.slit_dam, "run_slit_dam", FakeSlitDam(interrupt_at=5.0))
    argv = ["recommend", "--r-star", "0.3", "--theta", "20", "--phi", "25", "--root", str(root), "--workers", "0"]
    assert designkit_main(argv) == 130
    err = capsys.readouterr().err
    assert "fresh runs are stored in" in err and "run the same command again" in err
    assert "Traceback" not in err
    assert designkit_main(argv + ["--json"]) == 0
    said = capsys.readouterr()
    out = json.loads(said.out)                                   # stdout holds the JSON alone ...
    assert (out["source"], out["origin"], out["release"]) == ("dem", "user", "v0-dem1")
    assert "plan:" in said.err                                   # ... and stderr the plan of the runs it made
