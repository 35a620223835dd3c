"""Data the book's pages read: the committed database release and committed result files, nothing else.

Every page imports this module; none starts a DEM run.
"""
from __future__ import annotations

import csv
import json
import os
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results"
REFERENCE = ROOT / "benchmarks" / "reference"
# the release the pages read, unless SLITDAM_BOOK_RELEASE names another (with SLITDAM_BOOK_STORE, to preview one)
RELEASE = os.environ.get("SLITDAM_BOOK_RELEASE", "v0")
# the store the pages read: the shipped one, unless SLITDAM_BOOK_STORE names another (e.g. to preview a release)
STORE = Path(os.environ.get("SLITDAM_BOOK_STORE", ROOT / "database" / "store"))


def result(name: str) -> dict:
    """A committed result file of benchmarks/results, by file name."""
    with open(RESULTS / name, encoding="utf-8") as handle:
        return json.load(handle)


def runs():
    """One row per run of the book's release."""
    import database

    return database.load(RELEASE, root=STORE)


def series(name: str):
    import database

    return database.load_series(name, RELEASE, root=STORE)


def table4() -> list[dict]:
    """The article's Table 4 (flow front before impact), from benchmarks/reference."""
    return reference_csv("flow_front_table4.csv")


def reference_csv(name: str) -> list[dict]:
    """Rows of a reference table of benchmarks/reference (comment lines starting with '#' skipped)."""
    with open(REFERENCE / name, encoding="utf-8") as handle:
        return list(csv.DictReader(line for line in handle if not line.startswith("#")))


# release v1 (book chapter release_v1): its name, and the campaign's initial sweep whose lines it samples
V1 = os.environ.get("SLITDAM_BOOK_V1", "v1")
V1_SWEEP = Path(os.environ.get("SLITDAM_BOOK_V1_SWEEP", ROOT / "database" / "sweeps" / "v1.toml"))


def v1_table() -> dict:
    """The barrier runs of release v1 on the lines of its initial sweep (designkit.adaptive.campaign_table), or,
    before the release is made, the campaign's runs stored so far: {"status": a sentence, "table": frame or
    None, "runs": the store rows read or None}."""
    import database
    from database.sweep import load_sweep
    from designkit.adaptive import campaign_table

    names = {m["name"] for m in database.list_releases(STORE)}
    if not V1_SWEEP.exists():
        state = (f"release {V1} exists, but its initial sweep {V1_SWEEP.name} is missing" if V1 in names
                 else f"the campaign of release {V1} has not started ({V1_SWEEP.name} is not written yet)")
        return {"status": state, "table": None, "runs": None}
    sweep = load_sweep(V1_SWEEP)
    if V1 in names:
        runs = database.load(V1, root=STORE)
        where = f"release {V1}"
    else:
        try:
            runs = database.load(database.WORKING, root=STORE, physics_version=sweep.physics_version)
        except database.ReleaseError:
            runs = None
        where = f"release {V1} is not made yet; the campaign's runs stored so far"
    if runs is None or runs.empty:
        return {"status": f"{where}: none", "table": None, "runs": runs}
    table = campaign_table(runs, sweep, None)
    mine = runs[runs["run_id"].isin(set(table["run_id"]))]
    commits = ", ".join(f"{c[:7]} ({n})" for c, n in mine["git_commit"].value_counts().items())
    return {"status": f"{where}: {len(table)} barrier runs with an outcome on the {sweep.name} sweep's lines"
                      f" (physics {sweep.physics_version}, preset {sweep.fidelity}; commits: {commits or '-'})",
            "table": table, "runs": runs}


def v1_campaign(v1: dict) -> dict | None:
    """What the campaign of release v1 has run so far, from :func:`v1_table`'s result: the runs at its preset
    and physics on its sweep's lines (barrier and undisturbed, failed ones included), of every commit (the status
    table counts them per commit), and their cost.

    Returns None before any run, else a dict: ``rows`` (the store rows), ``planned`` (barrier runs of the initial
    sweep per φ), ``stored`` (barrier runs stored per φ), and the numbers of the status table (``summary``)."""
    import database
    from database.sweep import load_sweep

    if v1["runs"] is None or not V1_SWEEP.exists():
        return None
    sweep = load_sweep(V1_SWEEP)
    lines = {(round(p["theta"] / p["phi"], 6), round(p["phi"], 6)) for p in sweep.points}
    try:
        every = database.load(database.WORKING, root=STORE, physics_version=sweep.physics_version,
                              include_failed=True)
    except database.ReleaseError:  # e.g. a sweep without a physics version over a store of several
        return None
    on_lines = every.apply(lambda r: (round(r["theta"] / r["phi"], 6), round(r["phi"], 6)) in lines, axis=1)
    rows = every[on_lines.astype(bool) & (every["fidelity"] == sweep.fidelity)]
    if rows.empty:
        return None
    ok = rows["status"] == "ok"
    barrier = rows[~rows["no_barrier"].astype(bool)]
    walls = barrier["wall_seconds"].astype(float)
    start, end = rows["start_utc"].min(), rows["end_utc"].max()
    planned = {}
    for p in sweep.points:
        planned[float(p["phi"])] = planned.get(float(p["phi"]), 0) + 1
    cut = ok & ~rows["final"].astype(bool)  # a failed run is not final either: counted as failed only
    summary = {"runs": len(rows), "barrier runs": len(barrier), "undisturbed runs": int(rows["no_barrier"].sum()),
               "commits": ", ".join(f"{c[:7]} ({n})" for c, n in rows["git_commit"].value_counts().items()),
               "failed": int((~ok).sum()),
               "barrier runs not final": int((cut & ~rows["no_barrier"].astype(bool)).sum()),
               "undisturbed runs not final": int((cut & rows["no_barrier"].astype(bool)).sum()),
               "core-hours": round(float(rows["wall_seconds"].sum()) / 3600.0, 1),
               "barrier run, mean [s]": round(float(walls.mean()), 0) if len(walls) else None,
               "barrier run, median [s]": round(float(walls.median()), 0) if len(walls) else None,
               "first start (UTC)": str(start)[:16], "last end (UTC)": str(end)[:16]}
    stored = barrier.groupby("phi").size().to_dict()
    return {"rows": rows, "planned": planned, "stored": {float(k): int(v) for k, v in stored.items()},
            "summary": summary}
