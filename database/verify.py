"""Integrity check of a store: checksums, schema, run ids and release manifests.

``verify(root)`` reads every committed part and every release manifest and reports what is wrong:

- ``store.json`` and every part carry this code's schema version;
- every part file has the sha256 its ``part.json`` recorded, and the sha256 every release recorded;
- every table has the documented columns and types (database.schema);
- every run_id is the hash of the row's own settings and provenance, every series row belongs to a run
  of its part, and every status is "ok" or "failed";
- every release manifest can be read, and its run list agrees with itself (``n_runs``, each run once, the
  checksums of exactly the parts of its runs: database.release.manifest_problems);
- every run a release lists is in the part it names, succeeded, and has the release's physics version, and
  every successful run of that physics version in a part it names is listed (or recorded as superseded or
  left out), so a run dropped from the list is found;
- a release's ``not_final`` (when it records one) names exactly its runs whose ``final`` flag is false, and a
  row's ``final`` agrees with how it ended (rows of part files from before the flag get it from ``ended_by``).

Leftovers of writers that were killed (in ``tmp/``) are harmless and reported as warnings; ``python -m database
clean`` removes them.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import pyarrow.parquet as pq

from .provenance import compute_run_id
from .release import IntegrityError, manifest_problems, read_manifest_file, releases_dir, sha256_file
from .schema import SCHEMA_VERSION, check_arrow_schema
from .store import PART_FILES, STATUSES, Store, final_of, problems_of_successful_run

__all__ = ["VerifyReport", "verify"]


@dataclass
class VerifyReport:
    """Outcome of :func:`verify`.

    problems (list of str): integrity failures; the store is sound when empty.
    warnings (list of str): harmless findings, such as temporaries of killed writers.
    n_parts (int), n_rows (int), n_releases (int): what was checked.
    """

    problems: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    n_parts: int = 0
    n_rows: int = 0
    n_releases: int = 0

    @property
    def ok(self) -> bool:
        return not self.problems

    def summary(self) -> str:
        head = (f"{'OK' if self.ok else 'FAILED'}: {self.n_parts} parts, {self.n_rows} run rows, "
                f"{self.n_releases} releases, {len(self.problems)} problems, {len(self.warnings)} warnings")
        return "\n".join([head] + [f"problem: {p}" for p in self.problems] + [f"warning: {w}" for w in self.warnings])


def verify(root: str | Path | None = None) -> VerifyReport:
    """Check the store at ``root`` (default: the repository's store) and return a :class:`VerifyReport`; a root
    that is not a folder is a problem (nothing there can be checked)."""
    store = Store(root)
    report = VerifyReport()
    if not store.root.is_dir():
        what = "is not a folder" if store.root.exists() else "does not exist"
        report.problems.append(f"store folder {store.root} {what}: there is no store to verify")
        return report
    try:
        version = store.schema_version()
    except IntegrityError as exc:
        report.problems.append(str(exc))
        version = SCHEMA_VERSION
    if version is None and store.part_names():
        report.problems.append(f"{store.meta_path} is missing")
    elif version is not None and version != SCHEMA_VERSION:
        report.problems.append(f"store.json has schema version {version}, expected {SCHEMA_VERSION}")

    rows_of_part: dict[str, dict[str, tuple[str, int | None, bool]]] = {}
    for part in store.part_names():
        report.n_parts += 1
        rows_of_part[part] = _verify_part(store.parts_dir / part, report)
    folder = releases_dir(store.root)
    for path in sorted(folder.glob("*.json")) if folder.is_dir() else []:
        report.n_releases += 1
        try:
            manifest = read_manifest_file(path)
        except IntegrityError as exc:
            report.problems.append(str(exc))
            continue
        _verify_release(store, manifest, path, rows_of_part, report)
    for entry, reason in store.abandoned_temporaries(min_age_seconds=0.0):
        report.warnings.append(f"temporary {entry.relative_to(store.root)} left by a writer that stopped ({reason}); "
                               f"it is never read, and `python -m database clean` removes it")
    return report


def _verify_part(folder: Path, report: VerifyReport) -> dict[str, tuple[str, int | None, bool]]:
    """Check one part; return {run_id: (status, physics_version, final)} of its runs (empty if unreadable)."""
    name = folder.name
    meta_path = folder / "part.json"
    try:
        meta = json.loads(meta_path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        report.problems.append(f"part {name}: part.json unreadable ({exc})")
        return {}
    if meta.get("schema_version") != SCHEMA_VERSION:
        report.problems.append(f"part {name}: schema version {meta.get('schema_version')}, expected {SCHEMA_VERSION}")
    readable = True
    for file_name in PART_FILES:
        path = folder / file_name
        if not path.is_file():
            report.problems.append(f"part {name}: {file_name} is missing")
            readable = False
            continue
        if sha256_file(path) != meta.get("files", {}).get(file_name):
            report.problems.append(f"part {name}: {file_name} checksum differs from part.json (file changed "
                                   f"or corrupted)")
        try:
            schema = pq.read_schema(path)
        except Exception as exc:  # pyarrow raises several types for damaged files
            report.problems.append(f"part {name}: {file_name} is not readable Parquet ({exc})")
            readable = False
            continue
        table = file_name.removesuffix(".parquet")
        problems = check_arrow_schema(table, schema)
        report.problems += [f"part {name}: {p}" for p in problems]
        stamped = (schema.metadata or {}).get(b"slitdam.schema_version")
        if stamped is not None and stamped.decode() != str(SCHEMA_VERSION):
            report.problems.append(f"part {name}: {file_name} stamped schema version {stamped.decode()}")
        readable &= not problems
    if not readable:
        return {}
    try:
        runs = pq.read_table(folder / "runs.parquet").to_pylist()
        series_ids = {t: set(pq.read_table(folder / f"{t}.parquet", columns=["run_id"])["run_id"].to_pylist())
                      for t in ("kinetic_energy", "t_stop")}
    except Exception as exc:
        report.problems.append(f"part {name}: cannot be read ({exc})")
        return {}
    report.n_rows += len(runs)
    found = {}
    for row in runs:
        run_id = row["run_id"]
        expected = compute_run_id(json.loads(row["settings_json"]), row["engine_version"], row["physics_version"],
                                  row["git_commit"], row["git_dirty"])
        if expected != run_id:
            report.problems.append(f"part {name}: run {run_id} does not hash to its own inputs ({expected})")
        if row["status"] not in STATUSES:
            report.problems.append(f"part {name}: run {run_id} has status {row['status']!r}")
        if row["status"] == "ok":
            for problem in problems_of_successful_run(row):
                report.problems.append(f"part {name}: run {run_id} is marked ok but {problem}")
        final = row.get("final")
        found[run_id] = (row["status"], row["physics_version"],
                         final_of(row.get("ended_by"), row["status"]) if final is None else bool(final))
    if sorted(found) != sorted(meta.get("run_ids", [])):
        report.problems.append(f"part {name}: runs differ from the run_ids in part.json")
    for table, ids in series_ids.items():
        orphans = ids - set(found)
        if orphans:
            report.problems.append(f"part {name}: {table} rows of runs not in the part: {sorted(orphans)[:3]}")
    return found


def _verify_release(store: Store, manifest: dict, manifest_path: Path, rows_of_part: dict,
                    report: VerifyReport) -> None:
    name = manifest["name"]
    manifest_file = manifest_path.name
    for problem in manifest_problems(manifest, manifest_path):
        report.problems.append(f"release {name}: {manifest_file}: {problem}")
    if manifest.get("schema_version") != SCHEMA_VERSION:
        report.problems.append(f"release {name}: schema version {manifest.get('schema_version')}, "
                               f"expected {SCHEMA_VERSION}")
    for rel_path, digest in manifest.get("files", {}).items():
        path = store.root / rel_path
        if not path.is_file():
            report.problems.append(f"release {name}: {rel_path} is missing")
        elif sha256_file(path) != digest:
            report.problems.append(f"release {name}: {rel_path} checksum differs from the release manifest")
    for entry in manifest.get("runs", []):
        run_id, part = entry["run_id"], entry["part"]
        stored = rows_of_part.get(part, {}).get(run_id)
        if stored is None:
            report.problems.append(f"release {name}: run {run_id} not found in part {part}")
            continue
        status, physics, _ = stored
        if status != "ok":
            report.problems.append(f"release {name}: run {run_id} has status {status!r}")
        if physics != manifest.get("physics_version"):
            report.problems.append(f"release {name}: run {run_id} has physics version {physics}, the release "
                                   f"{manifest.get('physics_version')}")
    # the other direction: what the parts it names hold that it does not list
    listed = {entry["run_id"] for entry in manifest["runs"]}
    excused = {e["run_id"] for key in ("superseded", "left_out") for e in manifest.get(key, [])}
    named = {entry["part"] for entry in manifest["runs"]} | {
        rel_path.split("/")[1] for rel_path in manifest["files"] if rel_path.count("/") == 2}
    for part in sorted(named):
        for run_id, (status, physics, _) in sorted(rows_of_part.get(part, {}).items()):
            if (status == "ok" and physics == manifest["physics_version"] and run_id not in listed
                    and run_id not in excused):
                report.problems.append(f"release {name}: part {part} holds the successful run {run_id}, which "
                                       f"{manifest_file} does not list (dropped from the list?)")
    if "not_final" in manifest:
        stored_final = {entry["run_id"]: rows_of_part.get(entry["part"], {}).get(entry["run_id"])
                        for entry in manifest["runs"]}
        not_final = sorted(r for r, row in stored_final.items() if row is not None and not row[2])
        recorded = sorted(manifest["not_final"])
        if recorded != not_final:
            report.problems.append(f"release {name}: {manifest_file} records not_final runs {recorded[:5]}, but the "
                                   f"runs it lists whose final flag is false are {not_final[:5]}")
