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
RELEASE = "v0"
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
