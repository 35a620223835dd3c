"""Every input of recommend_slit and of the command line: a clear error naming the argument and its allowed
range, or a correct result; never a traceback from inside a library, never a silent result."""

from __future__ import annotations

import math

import pandas as pd
import pytest

import designkit
from designkit.__main__ import main as designkit_main
from dem.constitutive import MATERIAL_MAPS, max_repose_angle, repose_angle_range
from tests.designkit.conftest import tree_digest

#: the first check of phi: inside any release's material map; the synthetic release is of today's physics (4),
#: whose runs take the heaps' map, so it refuses what lies below that map
PHI_TOP = max(max_repose_angle(name) for name in MATERIAL_MAPS)
HEAPS_LO, HEAPS_HI = repose_angle_range("heaps")
GOOD = dict(r_star=0.5, theta=35.0, phi=30.0)

CASES = [
    # (argument, value, what the message must say)
    ("r_star", 1e300, r"r_star must lie in \[0.01, 10\] m"),
    ("r_star", 0.0, r"r_star must lie in \[0.01, 10\] m"),
    ("r_star", -1.0, "r_star must lie in"),
    ("r_star", 0.005, "r_star must lie in"),
    ("r_star", 10.5, "r_star must lie in"),
    ("r_star", math.inf, "r_star must lie in"),
    ("r_star", math.nan, "r_star must be a number in"),
    ("r_star", "0.5", "r_star must be a number in"),
    ("r_star", True, "r_star must be a number in"),
    ("r_star", None, "r_star must be a number in"),
    ("theta", -1.0, r"theta must lie in \[0, 90\) degrees"),
    ("theta", 90.0, r"theta must lie in \[0, 90\) degrees"),
    ("theta", 1e300, "theta must lie in"),
    ("theta", -math.inf, "theta must lie in"),
    ("theta", math.nan, "theta must be a number in"),
    ("theta", "20", "theta must be a number in"),
    ("phi", 0.0, rf"phi must lie in \(0, {PHI_TOP:.2f}\] degrees"),
    ("phi", -3.0, rf"phi must lie in \(0, {PHI_TOP:.2f}\]"),
    ("phi", PHI_TOP + 0.01, rf"phi must lie in \(0, {PHI_TOP:.2f}\]"),
    ("phi", 40.0, rf"phi must lie in \(0, {PHI_TOP:.2f}\]"),
    ("phi", 5.0, rf"phi must lie in \[{HEAPS_LO:.2f}, {HEAPS_HI:.2f}\] degrees .*for release 'v0' \(physics version 4"),
    ("phi", math.nan, "phi must be a number in"),
    ("phi", "30", "phi must be a number in"),
    ("retained", "0.5", r"retained must be a pair \(low, high\)"),
    ("retained", (0.9, 0.3), "retained must be a pair \\(low, high\\) with low < high"),
    ("retained", (0.3, 1.5), r"retained high must lie in \[0, 1\]"),
    ("retained", (math.nan, 0.5), "retained low must be a number"),
    ("E_K_level", 0.5, "E_K_level belongs to another objective"),
    ("probability", 0.9, "probability belongs to another objective"),
    ("objective", "cheapest", "objective must be one of"),
    ("objective", ["progressive"], "objective must be one of"),
    ("on_outside", "guess", "on_outside must be one of"),
    ("fidelity", "tiny", r"fidelity must be one of \('quick', 'standard', 'paper'\)"),
    ("s_over_r_values", [], "s_over_r_values must hold at least one opening"),
    ("s_over_r_values", [3.0, 0.0], r"s_over_r_values must lie in \(0, inf\)"),
    ("s_over_r_values", [-2.0], "s_over_r_values must lie in"),
    ("s_over_r_values", [math.nan], "s_over_r_values must be a number"),
    ("s_over_r_values", "3", "s_over_r_values must be a sequence"),
    ("s_over_r_values", 5.0, "s_over_r_values must be a sequence"),
    ("seeds", [], "seeds must be a non-empty sequence of integers >= 0"),
    ("seeds", [-1], "seeds must be a non-empty sequence of integers >= 0"),
    ("seeds", [1.5], "seeds must be a non-empty sequence of integers >= 0"),
    ("seeds", [True], "seeds must be a non-empty sequence of integers >= 0"),
    ("seeds", 1, "seeds must be a sequence"),
    ("workers", -1, "workers must be an integer >= 0"),
    ("workers", 1.5, "workers must be an integer >= 0"),
    ("workers", True, "workers must be an integer >= 0"),
    ("progress", "yes", "progress must be True or False"),
    ("release", "../v0", "release must be a release name"),
    ("release", 5, "release must be a release name"),
]


@pytest.mark.parametrize("name, value, message", CASES, ids=[f"{n}={v!r}" for n, v, _ in CASES])
def test_invalid_input_names_the_argument_and_its_range(synthetic_store, name, value, message):
    before = tree_digest(synthetic_store)
    kwargs = {**GOOD, name: value}
    with pytest.raises(ValueError, match=message) as info:
        designkit.recommend_slit(kwargs.pop("r_star"), kwargs.pop("theta"), kwargs.pop("phi"), root=synthetic_store,
                                 **kwargs)
    assert not isinstance(info.value, designkit.OutsideSampledRegion)  # bad input, not an unsampled point
    assert tree_digest(synthetic_store) == before


def test_the_borders_of_the_ranges_are_answered(synthetic_store):
    # r* at both ends of its range, phi exactly at both ends of the release's material map (the heaps') and at
    # the top of Eq. 6's domain inside it: answers or an unsampled point, never an input error
    for r_star in (0.01, 10.0):
        rec = designkit.recommend_slit(r_star, 35.0, 30.0, root=synthetic_store)
        assert rec.s_min == pytest.approx(r_star * rec.s_over_r_min)
    for theta, phi in ((0.0, 30.0), (35.0, max_repose_angle("eq6")), (35.0, HEAPS_LO), (35.0, HEAPS_HI), (89.9, 30.0)):
        with pytest.raises(designkit.OutsideSampledRegion):
            designkit.recommend_slit(0.5, theta, phi, root=synthetic_store, on_outside="raise")
    assert designkit.recommend_slit(0.5, 35.0, 30.0, objective="full_retention", probability=1e-9,
                                    root=synthetic_store).band_rule == "as_asked"
    for level in (0.0, 1.0):
        designkit.recommend_slit(0.5, 35.0, 30.0, objective="energy_breaking", E_K_level=level, root=synthetic_store)


def test_numpy_numbers_are_numbers(synthetic_store):
    import numpy as np

    rec = designkit.recommend_slit(np.float32(0.5), np.int64(35), np.float64(30.0), retained=(np.float64(0.3), np.float32(0.9)),
                                   root=synthetic_store)
    assert rec.theta == 35.0 and isinstance(rec.theta, float)


# -- the command line -----------------------------------------------------------------------------------------


@pytest.mark.parametrize("argv, message", [
    (["--objective", "full_retention", "--probability", "1.5"], "probability must lie in (0, 1]"),
    (["--holding", "0.5"], "holding belongs to another objective"),
    (["--r-star", "1e300"], "r_star must lie in [0.01, 10] m"),
    (["--theta", "inf"], "theta must lie in [0, 90) degrees"),
    (["--theta", "nan"], "theta must be a number"),
    (["--workers", "-2"], "workers must be an integer >= 0"),
    (["--release", "nope"], "no release 'nope' in store"),
])
def test_command_line_errors_name_the_argument(synthetic_store, capsys, argv, message):
    base = {"--r-star": "0.5", "--theta": "35", "--phi": "30"}
    for flag, value in zip(argv[::2], argv[1::2]):
        base[flag] = value
    args = ["recommend", "--root", str(synthetic_store)] + [x for kv in base.items() for x in kv]
    assert designkit_main(args) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


@pytest.mark.parametrize("flag, value", [("--ek-level", "abc"), ("--r-star", "half"), ("--workers", "two")])
def test_command_line_refuses_what_is_not_a_number(capsys, flag, value):
    args = {"--r-star": "0.5", "--theta": "35", "--phi": "30", flag: value}
    with pytest.raises(SystemExit) as info:
        designkit_main(["recommend"] + [x for kv in args.items() for x in kv])
    assert info.value.code == 2 and flag in capsys.readouterr().err


def test_select_names_a_release_that_does_not_exist(synthetic_store, capsys):
    assert designkit_main(["select", "--release", "nope", "--root", str(synthetic_store)]) == 2
    err = capsys.readouterr().err
    assert "no release 'nope'" in err and "v0" in err and "Traceback" not in err
    assert designkit_main(["select", "--release", "nope"]) == 2        # the shipped store and the user store
    assert "no release 'nope' in the shipped store" in capsys.readouterr().err


def test_select_names_a_store_without_releases(tmp_path, capsys):
    assert designkit_main(["select", "--root", str(tmp_path / "nowhere")]) == 2
    assert "has no release" in capsys.readouterr().err


def test_select_names_an_output_it_cannot_write(synthetic_store, tmp_path, capsys, monkeypatch):
    import designkit.selection

    monkeypatch.setattr(designkit.selection, "compare_families",
                        lambda table: pd.DataFrame({"target": ["E_m"], "family": ["x"], "rmse": [0.1],
                                                      "coverage_90_calibrated": [0.9]}))
    out = tmp_path / "missing-folder" / "scores.csv"
    assert designkit_main(["select", "--root", str(synthetic_store), "--out", str(out)]) == 2
    assert f"--out {out}" in capsys.readouterr().err


def test_cli_prints_json(synthetic_store, capsys):
    import json

    assert designkit_main(["recommend", "--r-star", "0.5", "--theta", "35", "--phi", "30", "--json",
                           "--root", str(synthetic_store)]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("s_min", "s_max", "s_over_r_min", "s_over_r_max", "mechanism", "probability", "E_m", "E_K",
                "E_m_interval", "E_K_interval", "source", "release", "warnings", "origin", "store", "band_rule",
                "meets_objective", "why", "parameters", "s_over_r_min_interval", "s_over_r_max_interval"):
        assert key in out
    assert out["origin"] == "user" and out["release"] == "v0"


def test_cli_says_where_the_answer_comes_from(synthetic_store, capsys):
    assert designkit_main(["recommend", "--r-star", "0.5", "--theta", "35", "--phi", "30",
                           "--root", str(synthetic_store)]) == 0
    assert "source: your own runs, release v0 of store" in capsys.readouterr().out


# -- the report and the dry run ---------------------------------------------------------------------------------


@pytest.mark.parametrize("suffix", [".png", ".html"])
def test_report_writes_its_figure(synthetic_store, tmp_path, capsys, suffix):
    out = tmp_path / f"report{suffix}"
    assert designkit_main(["report", "--r-star", "0.5", "--theta", "35", "--phi", "30", "--root",
                           str(synthetic_store), "--out", str(out)]) == 0
    data = out.read_bytes()
    assert data.startswith(b"\x89PNG") if suffix == ".png" else b"data:image/png;base64," in data
    assert f"report written to {out}" in capsys.readouterr().out


def test_report_refuses_another_format_before_answering(synthetic_store, tmp_path, capsys):
    assert designkit_main(["report", "--r-star", "0.5", "--theta", "35", "--phi", "30", "--root",
                           str(synthetic_store), "--out", str(tmp_path / "report.pdf")]) == 2
    assert ".png or .html" in capsys.readouterr().err


def test_dry_run_prints_the_plan_and_runs_nothing(synthetic_store, capsys):
    before = tree_digest(synthetic_store)
    assert designkit_main(["recommend", "--r-star", "0.5", "--theta", "20", "--phi", "25", "--root",
                           str(synthetic_store), "--dry-run", "--workers", "3"]) == 0
    err = capsys.readouterr().err
    # 9 openings and one undisturbed run at 60 s each, on 3 processes: 600 s / 3 = 200 s
    assert "plan: 9 barrier runs" in err and "10 in all" in err and "seeds: 1" in err
    assert f"about {200 / 3600:.2g} h of wall time on 3 processes" in err and "nothing was run" in err
    assert tree_digest(synthetic_store) == before


def test_every_flag_says_its_default():
    from designkit.__main__ import _parser

    parser = _parser()
    for name in ("recommend", "report", "select", "adaptive", "initial-design"):
        sub = parser._subparsers._group_actions[0].choices[name]
        for action in sub._actions:
            if action.dest != "help":
                assert "default" in action.help or "required" in action.help, action.dest


def test_the_readme_names_only_flags_the_commands_take():
    import re
    from pathlib import Path

    from designkit.__main__ import _parser

    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text(encoding="utf-8")
    section = readme.split("## Command line", 1)[1].split("\n## ", 1)[0]
    commands = _parser()._subparsers._group_actions[0].choices
    named, command = {}, None
    for line in section.splitlines():
        start = re.match(r"python -m designkit (\S+)", line)
        if start:
            command = start.group(1)
        elif not line.startswith(" "):
            command = None                        # a line of another program, or a comment
        if command is not None:
            flags = re.findall(r"(--[a-z][a-z-]*)", line.split("#", 1)[0])
            named.setdefault(command, set()).update(flags)
    assert set(named) == set(commands)            # every command is shown
    for command, flags in named.items():
        known = {o for action in commands[command]._actions for o in action.option_strings}
        assert flags <= known, (command, flags - known)


def test_select_prints_the_reliability_table_of_its_choice(synthetic_store, capsys):
    from designkit.data import training_table

    assert designkit_main(["select", "--root", str(synthetic_store)]) == 0
    out = capsys.readouterr().out
    assert "reliability of the chosen mechanism probabilities, leave-one-theta/phi-out" in out
    table = out.split("frequency of that letter):\n", 1)[1].split("\nin use by designkit")[0].splitlines()
    assert table[0].split() == ["bin_low", "bin_high", "count", "confidence", "accuracy"] and len(table) == 6
    assert sum(int(line.split()[2]) for line in table[1:]) == len(training_table(root=synthetic_store))
