"""The clogging-mechanism rule v2 on a database release: its state diagram beside rule v1's, and how it moves
when each of its thresholds moves.

Rule v1 (:func:`dem.measurements.classify_mechanism`) is the letter the database stores for every barrier run;
rule v2 (:func:`dem.measurements.classify_mechanism_v2`) reads the same stored inputs, each run's t_stop(z) (ten
layers) and E_m, and with ``--runs DIR`` also the whole clogged history of the runs whose folder
``DIR/<run_id>/clogging.csv`` is there (the layout of ``python -m database campaign --work-dir DIR``), which lets
an unlocking be seen. Every folder of DIR holding ``result.json`` and ``clogging.csv`` is also classified on its
own (its settings, v1 letter, E_m and t_stop from its result.json), release run or not.

Printed and written to ``benchmarks/results/mechanism_rule_v2.json``:

* every barrier run of the release: θ, θ/φ, S/r, seed, E_m, v1's stored letter, v2's letter (and v2's with the
  history where there is one), the features v2 decided on; the count of each letter under each rule;
* the sensitivity table: each threshold of v2 moved by -50 % and +50 % of its default, the others at their
  defaults, and the number of runs whose v2 letter changes (with which runs, from which letter to which). A
  moved value outside the threshold's allowed range is clipped to it (full_height = 0.9 +50 % is 1.0) and the
  row says so.

    python -m benchmarks.mechanism_rule_v2 [--release v0] [--root STORE] [--runs DIR]
                                          [--out benchmarks/results/mechanism_rule_v2.json]
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from collections import Counter
from pathlib import Path

if not __package__ and str(Path(__file__).resolve().parents[1]) not in sys.path[:1]:
    # run as python benchmarks/mechanism_rule_v2.py: import this work tree's packages, not installed ones
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

import database  # noqa: E402
from dem.measurements import MECHANISMS, STEP_TIME, classify_mechanism_v2, mechanism_features_v2  # noqa: E402

ROOT = Path(__file__).resolve().parent
OUT = ROOT / "results" / "mechanism_rule_v2.json"
G = 9.81  # m/s^2, the scenes' gravity (dem.scenes.slit_dam.G)

#: rule v2's thresholds: default and the upper end of the allowed range (None: unbounded); each moved value
#: stays > 0 at -50 %, so only the upper end ever clips
THRESHOLDS = {
    "full_height": (0.9, 1.0),
    "rapid_time": (135.0, None),
    "significant_height": (0.5, 1.0),
    "small_retention": (0.1, 1.0),
    "step_time": (STEP_TIME, None),
}
#: used only where a clogged history is given
HISTORY_THRESHOLDS = {"min_lock_time": (STEP_TIME, None)}
FACTORS = (0.5, 1.5)


def barrier_runs(release: str = "v0", root=None) -> list[dict]:
    """The release's barrier runs, sorted by θ, S/r and seed: run_id, theta, phi, theta_over_phi, s_over_r,
    seed, H [m], E_m, v1 (the stored letter), t_stop (ndarray of the layers from the floor up [s])."""
    runs = database.load(release, root=root)
    t_stop = database.load_series("t_stop", release, root=root)
    by_run = {run_id: g.sort_values("layer")["t_stop"].to_numpy(dtype=float) for run_id, g in t_stop.groupby("run_id")}
    rows = []
    for run in runs[~runs["no_barrier"]].itertuples():
        rows.append({"run_id": run.run_id, "theta": float(run.theta), "phi": float(run.phi),
                     "theta_over_phi": round(float(run.theta) / float(run.phi), 2), "s_over_r": float(run.s_over_r),
                     "seed": int(run.seed), "H": float(run.H), "E_m": float(run.E_m), "v1": run.mechanism,
                     "t_stop": by_run[run.run_id]})
    return sorted(rows, key=lambda r: (r["theta"], r["s_over_r"], r["seed"], r["run_id"]))


def read_history(path) -> tuple[np.ndarray, np.ndarray]:
    """(times [s], clogged bool of shape (n_times, n_layers)) from a run's clogging.csv (t, layer_0 ...)."""
    with open(path, newline="") as handle:
        reader = csv.reader(handle)
        header = next(reader)
        if not header or header[0] != "t" or any(h != f"layer_{k}" for k, h in enumerate(header[1:])):
            raise ValueError(f"{path}: expected the columns t, layer_0, layer_1, ..., got {header}")
        rows = [[float(x) for x in row] for row in reader if row]
    a = np.array(rows, dtype=float).reshape(-1, len(header))
    return a[:, 0], a[:, 1:] != 0.0


def release_histories(rows: list[dict], runs_dir) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The clogged histories of the runs of ``rows`` whose folder runs_dir/<run_id>/clogging.csv exists."""
    found = {}
    for row in rows:
        path = Path(runs_dir) / row["run_id"] / "clogging.csv"
        if path.exists():
            found[row["run_id"]] = read_history(path)
    return found


def letter(row: dict, history=None, **thresholds) -> str:
    """Rule v2's letter of one run (a row of :func:`barrier_runs`), with its history if given."""
    times, clogged = history if history is not None else (None, None)
    return classify_mechanism_v2(row["t_stop"], row["E_m"], H=row["H"], g=G, times=times, clogged_history=clogged,
                                 **thresholds)


def letters(rows: list[dict], histories=None, **thresholds) -> list[str]:
    """Rule v2's letter of each run, with the run's history where ``histories`` has one."""
    histories = histories or {}
    return [letter(row, histories.get(row["run_id"]), **thresholds) for row in rows]


def moved_value(name: str, factor: float) -> tuple[float, bool]:
    """(default × factor clipped to the threshold's range, whether it was clipped)."""
    default, high = {**THRESHOLDS, **HISTORY_THRESHOLDS}[name]
    value = default * factor
    if high is not None and value > high:
        return high, True
    return value, False


def sensitivity(rows: list[dict], histories=None, factors=FACTORS) -> list[dict]:
    """One row per threshold and factor: the moved value, whether clipped, and the runs whose v2 letter
    differs from their letter at the defaults (``n_changed`` and ``changed``: theta, s_over_r, seed, from, to)."""
    base = letters(rows, histories)
    names = list(THRESHOLDS) + (list(HISTORY_THRESHOLDS) if histories else [])
    table = []
    for name in names:
        for factor in factors:
            value, clipped = moved_value(name, factor)
            moved = letters(rows, histories, **{name: value})
            changed = [{"theta": r["theta"], "s_over_r": r["s_over_r"], "seed": r["seed"], "from": a, "to": b}
                       for r, a, b in zip(rows, base, moved) if a != b]
            table.append({"threshold": name, "default": {**THRESHOLDS, **HISTORY_THRESHOLDS}[name][0],
                          "change": f"{factor - 1.0:+.0%}", "value": value, "clipped": clipped,
                          "n_changed": len(changed), "changed": changed})
    return table


def _features(row: dict, history=None) -> dict:
    times, clogged = history if history is not None else (None, None)
    f = mechanism_features_v2(row["t_stop"], row["E_m"], H=row["H"], g=G, times=times, clogged_history=clogged)
    return {k: f[k] for k in ("h_end", "tau_first", "tau_top", "tau_full", "growth", "n_unlockings")}


def state_diagram(rows: list[dict], histories=None) -> list[dict]:
    """One row per run: its place in the state diagram, v1's stored letter, v2's letter from t_stop alone and
    (key ``v2_history``, None without one) with its history, and v2's features."""
    histories = histories or {}
    table = []
    for row in rows:
        history = histories.get(row["run_id"])
        entry = {k: row[k] for k in ("run_id", "theta", "theta_over_phi", "s_over_r", "seed", "E_m", "v1")}
        entry["v2"] = letter(row)
        entry["v2_history"] = letter(row, history) if history is not None else None
        entry.update(_features(row, history))
        table.append(entry)
    return table


def folder_runs(runs_dir) -> list[dict]:
    """Every folder of runs_dir with result.json and clogging.csv: its settings, v1 letter (its result.json's),
    E_m, and v2's letter from its t_stop alone and with its history."""
    table = []
    for folder in sorted(p for p in Path(runs_dir).iterdir() if p.is_dir()):
        if not ((folder / "result.json").exists() and (folder / "clogging.csv").exists()):
            continue
        result = json.loads((folder / "result.json").read_text())
        s = result["settings"]
        row = {"run_id": folder.name, "t_stop": np.array(result["t_stop"], dtype=float), "E_m": float(result["E_m"]),
               "H": float(s["H"])}
        history = read_history(folder / "clogging.csv")
        entry = {"folder": folder.name, "theta": s["theta"], "phi": s["phi"], "s_over_r": s["s_over_r"],
                 "seed": s["seed"], "fidelity": s["fidelity"], "ended_by": result["ended_by"], "E_m": row["E_m"],
                 "v1": result["mechanism"], "v2": letter(row), "v2_history": letter(row, history)}
        entry.update(_features(row, history))
        table.append(entry)
    return table


def letter_counts(column: list[str]) -> dict[str, int]:
    counts = Counter(column)
    return {m: counts.get(m, 0) for m in MECHANISMS}


def summary(rows: list[dict], histories=None, folders=None, release: str = "v0") -> dict:
    """Everything the script writes: the state diagram, the letter counts, the sensitivity table."""
    diagram = state_diagram(rows, histories)
    out = {
        "release": release,
        "n_barrier_runs": len(rows),
        "defaults": {name: d for name, (d, _) in {**THRESHOLDS, **HISTORY_THRESHOLDS}.items()},
        "counts": {"v1": letter_counts([r["v1"] for r in diagram]), "v2": letter_counts([r["v2"] for r in diagram])},
        "n_v1_v2_differ": sum(r["v1"] != r["v2"] for r in diagram),
        "n_with_history": sum(r["v2_history"] is not None for r in diagram),
        "runs": diagram,
        "sensitivity": sensitivity(rows, histories),
    }
    if out["n_with_history"]:
        out["counts"]["v2_with_histories"] = letter_counts([r["v2_history"] or r["v2"] for r in diagram])
    if folders is not None:
        out["folders"] = folders
    return out


def _grid(diagram: list[dict], key: str) -> str:
    thetas = sorted({(r["theta"], r["theta_over_phi"]) for r in diagram})
    srs = sorted({r["s_over_r"] for r in diagram})
    cells = {}
    for r in diagram:
        cells.setdefault((r["theta"], r["s_over_r"]), []).append(f"{r['v1']}>{r[key]}" if r[key] else f"{r['v1']}>-")
    lines = ["θ/φ \\ S/r " + "".join(f"{s:>7g}" for s in srs)]
    for theta, ratio in reversed(thetas):
        lines.append(f"{ratio:>10.2f} " + "".join(f"{','.join(cells.get((theta, s), ['']))[:6]:>7}" for s in srs))
    return "\n".join(lines)


def report(out: dict) -> str:
    """The printed form of :func:`summary`'s result."""
    lines = [f"release {out['release']}: {out['n_barrier_runs']} barrier runs; state diagram, v1 (stored) > v2:",
             _grid(out["runs"], "v2"),
             "letters  " + "  ".join(f"{m}: v1 {out['counts']['v1'][m]}, v2 {out['counts']['v2'][m]}" for m in MECHANISMS),
             f"v1 and v2 differ on {out['n_v1_v2_differ']} runs:"]
    for r in out["runs"]:
        if r["v1"] != r["v2"]:
            lines.append(f"  θ = {r['theta']:g}°, S/r = {r['s_over_r']:g}: {r['v1']} > {r['v2']}  (E_m = {r['E_m']:.3f}, "
                         f"h_end = {r['h_end']:.1f}, τ_first = {r['tau_first']:.1f}, growth = {r['growth']:.2f})")
    if out["n_with_history"]:
        lines += [f"with the clogged history ({out['n_with_history']} runs), v1 > v2 from the history:",
                  _grid([r for r in out["runs"] if r["v2_history"]], "v2_history"),
                  "letters with the histories  " + "  ".join(f"{m}: {n}" for m, n in
                                                             out["counts"]["v2_with_histories"].items())]
    lines.append("sensitivity: runs whose v2 letter changes when one threshold moves")
    for s in out["sensitivity"]:
        moves = ", ".join(f"{c['theta']:g}/{c['s_over_r']:g} {c['from']}>{c['to']}" for c in s["changed"])
        lines.append(f"  {s['threshold']:>18} {s['change']:>5} = {s['value']:<8.4g}{' (clipped)' if s['clipped'] else '':10}"
                     f" {s['n_changed']:>3}  {moves}")
    for f in out.get("folders", []):
        lines.append(f"folder {f['folder']}: θ = {f['theta']:g}°, S/r = {f['s_over_r']:g}, ended by {f['ended_by']}, "
                     f"E_m = {f['E_m']:.3f}: v1 {f['v1']}, v2 {f['v2']}, v2 with history {f['v2_history']} "
                     f"({f['n_unlockings']} unlockings, growth {f['growth']:.2f})")
    return "\n".join(lines)


def _jsonable(x):
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.floating, float)):
        return None if math.isnan(x) else float(x)
    if isinstance(x, np.integer):
        return int(x)
    return x


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--release", default="v0")
    parser.add_argument("--root", default=None, help="store folder (default: the repository's)")
    parser.add_argument("--runs", default=None, help="folder of run folders <run_id>/clogging.csv")
    parser.add_argument("--out", default=str(OUT))
    args = parser.parse_args(argv)
    if args.runs is not None and not Path(args.runs).is_dir():
        parser.error(f"--runs: {args.runs} is not a folder")
    from dem.provenance import git_state

    rows = barrier_runs(args.release, args.root)
    histories = release_histories(rows, args.runs) if args.runs else {}
    folders = folder_runs(args.runs) if args.runs else None
    out = summary(rows, histories, folders, release=args.release)
    commit, dirty = git_state(ROOT)
    out["written_by"] = {"git_commit": commit, "git_dirty": dirty, "runs_dir": args.runs}
    print(report(out))
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(_jsonable(out), indent=1, ensure_ascii=False) + "\n")
    print(f"written {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
