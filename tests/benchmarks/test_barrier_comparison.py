"""The boxes-against-spheres study's summary and decision rule, on synthetic run results.

The expected decisions are counted by hand from the article's letters at θ/φ = 1.17 (Fig. 15: R at S/r = 4,
P at 5, B at 6, I at 10) and the modal letters given to each barrier below.
"""
import json

from benchmarks import barrier_comparison as bc


def rows_for(letters_by_point: dict, barrier: str, seeds=(1, 2, 3), ended_by="rest") -> list[dict]:
    """Synthetic summary rows: ``letters_by_point[(θ, S/r)]`` gives one mechanism letter per seed."""
    rows = []
    for (theta, s), letters in letters_by_point.items():
        for seed, letter in zip(seeds, letters):
            rows.append({"name": bc.run_name(theta, s, seed, barrier), "theta": theta, "s_over_r": s, "seed": seed,
                         "barrier": barrier, "ended_by": ended_by, "mechanism": letter, "E_m": 0.5,
                         "E_K": 0.4, "wall_seconds": 10.0 if barrier == "boxes" else 20.0})
    return rows


ARTICLE_LIKE = {(35.0, 4.0): "RRP", (35.0, 5.0): "PPB", (35.0, 6.0): "BBB", (35.0, 10.0): "III",
                (20.0, 6.0): "BBB", (20.0, 10.0): "III"}


def test_modal_letter_and_ties():
    assert bc.modal_letter(["R", "P", "R"]) == "R"
    assert bc.modal_letter(["R", "P", "B"]) is None  # a three-way tie: no modal letter
    assert bc.modal_letter(["R", None, "P"]) is None  # a failed run's None is skipped; R and P tie
    assert bc.modal_letter([None, None]) is None
    assert bc.modal_letter(["I", None, "I"]) == "I"


def test_spheres_win_when_they_agree_at_more_points():
    # boxes: modal P at S/r 4 (article R) and I at 6 (article B): 2 of 4 agree; spheres: all 4 agree
    boxes = {**ARTICLE_LIKE, (35.0, 4.0): "PPR", (35.0, 6.0): "IIB"}
    s = bc.summarize(rows_for(boxes, "boxes") + rows_for(ARTICLE_LIKE, "spheres"))
    assert s["agreement"] == {"boxes": 2, "spheres": 4}
    assert s["complete"] and s["default_barrier"] == "spheres"
    point = [p for p in s["points"] if (p["theta"], p["s_over_r"], p["barrier"]) == (35.0, 4.0, "boxes")][0]
    assert point["modal"] == "P" and point["article"] == "R" and point["agrees"] is False
    assert point["wall_seconds_mean"] == 10.0
    # the θ/φ = 0.67 points are reported but not scored
    gentle = [p for p in s["points"] if p["theta"] == 20.0]
    assert len(gentle) == 4 and all(p["agrees"] is None for p in gentle)


def test_a_tie_goes_to_boxes():
    # both agree at 3 of 4 points (spheres miss S/r = 10, boxes S/r = 5 through a three-way tie)
    boxes = {**ARTICLE_LIKE, (35.0, 5.0): "PBR"}
    spheres = {**ARTICLE_LIKE, (35.0, 10.0): "BBI"}
    s = bc.summarize(rows_for(boxes, "boxes") + rows_for(spheres, "spheres"))
    assert s["agreement"] == {"boxes": 3, "spheres": 3}
    assert s["default_barrier"] == "boxes"


def test_no_decision_before_every_scored_run_has_finished():
    spheres = rows_for(ARTICLE_LIKE, "spheres")
    boxes = rows_for({**ARTICLE_LIKE, (35.0, 4.0): "PPP"}, "boxes")
    boxes = [r for r in boxes if not (r["s_over_r"] == 10.0 and r["seed"] == 3)]  # one run still missing
    s = bc.summarize(boxes + spheres)
    assert not s["complete"] and s["default_barrier"] is None
    assert s["leading_so_far"] == "spheres" and s["agreement"] == {"boxes": 3, "spheres": 4}
    # a run stopped part-way (max_steps) is not finished either
    cut = rows_for(ARTICLE_LIKE, "boxes", ended_by="max_steps")
    assert not bc.summarize(cut + spheres)["complete"]


def test_the_summary_reads_finished_runs_from_their_folders(tmp_path):
    # a finished run's folder: its result is read (not rerun), and the summary JSON is written from it
    params = bc.parameters(35.0, 4.0, 1, "spheres", "tiny")
    folder = tmp_path / bc.run_name(35.0, 4.0, 1, "spheres")
    folder.mkdir()
    from dem.scenes.parameters import jsonable_settings
    (folder / "result.json").write_text(json.dumps({"settings": jsonable_settings(params), "ended_by": "rest",
                                                    "status": "ok", "E_m": 0.9, "mechanism": "R",
                                                    "wall_seconds": 3.0}))
    assert bc.finished_result(folder, params)["E_m"] == 0.9
    assert bc.finished_result(folder, bc.parameters(35.0, 4.0, 1, "boxes", "tiny")) is None  # other settings
    assert bc.main(["--work", str(tmp_path), "--fidelity", "tiny", "--seeds", "1", "--points", "35:4",
                    "--summary-only"]) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert [r["name"] for r in summary["runs"]] == ["theta35_sr4_seed1_spheres"]
    assert summary["points"][1]["modal"] == "R" and summary["points"][1]["agrees"] is True
    assert summary["points"][0]["seeds_done"] == [] and not summary["complete"]
    assert summary["fidelity"] == "tiny"
    assert summary["full_study"] is False and summary["default_barrier"] is None  # one point: no decision
