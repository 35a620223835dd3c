"""An append-only store of DEM runs: Parquet part files queried with DuckDB.

Layout of a store root::

    store.json                     schema version of the store
    parts/<part>/runs.parquet      one row per run (see database.schema)
    parts/<part>/kinetic_energy.parquet
    parts/<part>/t_stop.parquet
    parts/<part>/part.json         run_ids, schema version and sha256 of the three files
    releases/<name>.json           release manifests (database.release)
    tmp/                           parts being written; never read

Why this shape: Parquet files are immutable, so every write adds a new part and nothing that was stored
is ever rewritten. A part is written whole into ``tmp/`` and then moved into ``parts/`` with one
``rename``, which is atomic, so a reader sees a part completely or not at all and a writer killed at any
moment loses only the part it was writing. Each writer names its parts after its host, process and a
random suffix, so any number of workers write at once without a lock and without DuckDB's single-writer
limit. Queries read the committed parts with DuckDB's ``read_parquet``.

A run may be stored more than once: a failed run retried later, or two workers that raced on the same
point. The *effective* row of a run_id is its newest "ok" row, or its newest row if none succeeded;
earlier attempts stay in the store and are returned by :meth:`Store.attempts`.

Every frame of runs read has the derived columns of :mod:`database.schema` (``final``): a part file written
before such a column existed lacks it, and the reader fills it by its rule (:func:`fill_derived_columns`), so
old stores and the shipped releases read as new ones. A row written now always carries it.

Every read checks what it reads. A release is read only if each file it reads has the sha256 the release
manifest recorded, and the parts it names hold exactly the runs it lists (:meth:`Store.select`); otherwise
:class:`~database.release.IntegrityError` names the file and ``python -m database verify``. Reads of every stored
run (``release="working"``, :meth:`Store.effective_runs`, :meth:`Store.run_status`, campaigns) check each part
against the checksums of its own ``part.json``: a damaged part that no release names is left out with a
:class:`DamagedPartWarning` naming it, so it blocks nothing else; a damaged part that a release names raises
IntegrityError. Each file is hashed once per process while its size and times stay the same, once they are more
than 2 s old (:func:`database.release.file_digest`).
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import re
import shutil
import socket
import sys
import uuid
import warnings
from dataclasses import dataclass
from pathlib import Path

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from . import release as _release
from .provenance import parse_utc, run_id_of_result, utc_now_datetime
from .schema import (
    KINETIC_ENERGY_COLUMNS,
    OUTCOME_COLUMNS,
    PROVENANCE_COLUMNS,
    RUNS_COLUMNS,
    SCHEMA_VERSION,
    SETTING_COLUMNS,
    T_STOP_COLUMNS,
    arrow_type_of_value,
    runs_arrow_schema,
    table_arrow_schema,
)

__all__ = ["DEFAULT_ROOT", "Store", "AppendOutcome", "SchemaVersionError", "DamagedPartWarning", "SERIES_TABLES",
           "ENDED_BY_OK", "fill_derived_columns", "final_of"]

# The repository's own store: shipped data lives here.
DEFAULT_ROOT = Path(__file__).resolve().parent / "store"

SERIES_TABLES = ("kinetic_energy", "t_stop")
PART_FILES = ("runs.parquet", "kinetic_energy.parquet", "t_stop.parquet")
STATUSES = ("ok", "failed")


def _part_of(column: str = "filename") -> str:
    """DuckDB expression naming the part folder of the file a row came from (read with filename=true)."""
    return f"parse_filename(parse_dirpath({column}))"


# Result entries that go to the long tables or to fixed columns rather than to generic columns.
_STRUCTURED_KEYS = {"settings", "t_stop", "t_stop_z", "kinetic_energy", "status", "error", "run_id"}
_FIXED = {c.name: c for c in RUNS_COLUMNS}
_SETTING_NAMES = [c.name for c in SETTING_COLUMNS]
_RESULT_NAMES = [c.name for c in OUTCOME_COLUMNS + PROVENANCE_COLUMNS]


class SchemaVersionError(RuntimeError):
    """The store was written with another schema version than this code reads."""


class DamagedPartWarning(UserWarning):
    """A part that no release names does not match its own checksums and is left out of what is read."""


@dataclass(frozen=True)
class AppendOutcome:
    """What :meth:`Store.append` did with one result.

    run_id (str): id of the run.
    written (bool): False if the run was already stored successfully and so skipped.
    part (str | None): part the row went to, None when skipped.
    """

    run_id: str
    written: bool
    part: str | None


class Store:
    """A store of runs rooted at a folder (created on first write).

    root (str | Path): store folder; default :data:`DEFAULT_ROOT`, the repository's ``database/store``. A root
    that is not a path (TypeError) or is an empty path (ValueError) is refused, naming ``root``.
    """

    def __init__(self, root: str | Path | None = None):
        self.root = _release.store_root(root)

    def __repr__(self) -> str:
        return f"Store({str(self.root)!r})"

    # -- layout -------------------------------------------------------------------------------------------

    @property
    def parts_dir(self) -> Path:
        return self.root / "parts"

    @property
    def tmp_dir(self) -> Path:
        return self.root / "tmp"

    @property
    def meta_path(self) -> Path:
        return self.root / "store.json"

    def initialise(self) -> None:
        """Create the folders and ``store.json`` if missing; check the schema version if present. Raises
        ValueError naming the root when it exists but is not a folder."""
        if self.root.exists() and not self.root.is_dir():
            raise ValueError(f"root {self.root} is not a folder: a store root must be a folder (or not exist yet)")
        for folder in (self.parts_dir, self.tmp_dir, _release.releases_dir(self.root)):
            folder.mkdir(parents=True, exist_ok=True)
        if not self.meta_path.exists():
            meta = {"schema_version": SCHEMA_VERSION, "created_utc": utc_now_datetime().isoformat()}
            tmp = self.tmp_dir / f"store.json.{uuid.uuid4().hex}"
            tmp.write_text(json.dumps(meta, indent=1) + "\n", encoding="utf-8")
            try:
                os.link(tmp, self.meta_path)  # another writer may have created it meanwhile: keep theirs
            except FileExistsError:
                pass
            finally:
                tmp.unlink()
        self.check_schema_version()

    def schema_version(self) -> int | None:
        """Schema version recorded in ``store.json``, or None for a store not yet written."""
        if not self.meta_path.exists():
            return None
        try:
            meta = json.loads(self.meta_path.read_bytes().decode("utf-8"))
            return meta["schema_version"]
        except (OSError, UnicodeDecodeError, ValueError, KeyError, TypeError) as exc:
            raise _release.IntegrityError(
                f"{self.meta_path} is damaged ({type(exc).__name__}: {exc}); restore it (from git or a backup; it "
                f"holds {{\"schema_version\": {SCHEMA_VERSION}}} for this code) and run "
                f"`{_release.verify_command(self.root)}`") from None

    def check_schema_version(self) -> None:
        """Raise SchemaVersionError if the store was written with another schema version."""
        version = self.schema_version()
        if version is not None and version != SCHEMA_VERSION:
            raise SchemaVersionError(f"store {self.root} has schema version {version}; this code reads and "
                                     f"writes version {SCHEMA_VERSION}")

    def part_names(self) -> list[str]:
        """Committed parts, oldest first (names start with their UTC creation stamp)."""
        if not self.parts_dir.is_dir():
            return []
        return sorted(p.name for p in self.parts_dir.iterdir() if p.is_dir() and not p.name.startswith("."))

    def part_files(self, table: str, parts: list[str] | None = None) -> list[str]:
        """Paths of ``table``'s Parquet file in each sound committed part (:meth:`sound_parts`), or in ``parts``
        (unchecked: the caller checked them)."""
        names = self.sound_parts() if parts is None else parts
        return [str(self.parts_dir / name / f"{table}.parquet") for name in names]

    def part_problem(self, name: str) -> str | None:
        """What is wrong with committed part ``name``: its ``part.json`` unreadable, or one of its files missing
        or without the sha256 ``part.json`` recorded; None when it is sound. Cached while the files keep their
        size and times, once those are older than a clock tick or two (:func:`database.release.file_digest`)."""
        folder = self.parts_dir / name
        paths = [folder / "part.json"] + [folder / f for f in PART_FILES]
        try:
            stats = [os.stat(p) for p in paths]
            key = tuple((str(p), st.st_size, st.st_mtime_ns, st.st_ctime_ns, st.st_ino) for p, st in zip(paths, stats))
            if not _release.stamps_settled(*stats):
                key = None
        except OSError:
            key = None
        if key is not None and key in _PART_VERDICTS:
            return _PART_VERDICTS[key]
        verdict = _part_problem(folder)
        if key is not None:
            _PART_VERDICTS[key] = verdict
        return verdict

    def sound_parts(self) -> list[str]:
        """Committed parts whose files have the checksums of their ``part.json``, oldest first.

        A damaged part that no readable release names is left out, with a :class:`DamagedPartWarning` naming it.
        Raises IntegrityError for a damaged part that a release names: released data is never silently dropped.
        """
        sound, damaged = [], {}
        for name in self.part_names():
            problem = self.part_problem(name)
            if problem is None:
                sound.append(name)
            else:
                damaged[name] = problem
        if damaged:
            manifests, unreadable = _release.scan_releases(self.root)
            holders: dict[str, list[str]] = {}
            for manifest in manifests:
                for entry in manifest["runs"]:
                    holders.setdefault(entry["part"], [])
                    if manifest["name"] not in holders[entry["part"]]:
                        holders[entry["part"]].append(manifest["name"])
            verify = _release.verify_command(self.root)
            for name, problem in damaged.items():
                folder = self.parts_dir / name
                if name in holders:
                    raise _release.IntegrityError(
                        f"part {folder}: {problem}; release(s) {', '.join(holders[name])} hold runs of it, so it "
                        f"cannot be left out: restore the part (from git or a backup) and run `{verify}`")
                unknown = (f" (release manifest(s) {', '.join(p.name for p in unreadable)} cannot be read, so "
                           f"whether one names it is unknown)") if unreadable else ""
                warnings.warn(f"part {folder} is left out of every read: {problem}; no release names it"
                              f"{unknown}. Its runs count as not stored, so a campaign runs them again; "
                              f"`{verify}` lists every damaged file", DamagedPartWarning, stacklevel=3)
        return sound

    # -- writing ------------------------------------------------------------------------------------------

    def append(self, result: dict, *, skip_stored: bool = True, before_commit=None) -> AppendOutcome:
        """Store one scene result dict (see the scene's ``run_slit_dam``) as a new part.

        With ``skip_stored`` nothing is written for a run_id already stored with status "ok". Failed
        results of runs without a success are always written, so every attempt is kept.
        ``before_commit``: called without arguments once the part is written, just before it becomes visible;
        if it raises, nothing becomes visible (the written temporary stays in ``tmp/`` for
        ``python -m database clean``).
        """
        return self.append_many([result], skip_stored=skip_stored, before_commit=before_commit)[0]

    def append_many(self, results: list[dict], *, skip_stored: bool = True,
                    before_commit=None) -> list[AppendOutcome]:
        """Store several results in one part (all or none of them become visible); see :meth:`append`."""
        self.initialise()
        stored_ok = {r for r, s in self.run_status().items() if s == "ok"} if skip_stored else set()
        records, outcomes = [], []
        for result in results:
            record = _record_of_result(result)
            if record.run_id in stored_ok:
                outcomes.append(AppendOutcome(record.run_id, False, None))
                continue
            if skip_stored and record.row["status"] == "ok":
                stored_ok.add(record.run_id)  # the same run twice in one batch is stored once
            records.append(record)
            outcomes.append(AppendOutcome(record.run_id, True, None))
        if not records:
            return outcomes
        part = self._write_part(records, before_commit)
        return [AppendOutcome(o.run_id, True, part) if o.written else o for o in outcomes]

    def _write_part(self, records: list[_Record], before_commit=None) -> str:
        name = _new_part_name()
        tmp = self.tmp_dir / name
        tmp.mkdir(parents=True)
        tables = {
            "runs": _runs_table(records),
            "kinetic_energy": _long_table("kinetic_energy", [r.kinetic_energy for r in records]),
            "t_stop": _long_table("t_stop", [r.t_stop for r in records]),
        }
        checksums = {}
        for table, data in tables.items():
            path = tmp / f"{table}.parquet"
            data = data.replace_schema_metadata({b"slitdam.schema_version": str(SCHEMA_VERSION).encode(),
                                                 b"slitdam.table": table.encode()})
            pq.write_table(data, path, compression="zstd")
            _fsync_file(path)
            checksums[path.name] = _release.sha256_file(path)
        manifest = {
            "schema_version": SCHEMA_VERSION,
            "created_utc": utc_now_datetime().isoformat(),
            "host": socket.gethostname(),
            "pid": os.getpid(),
            "run_ids": [r.run_id for r in records],
            "files": checksums,
        }
        (tmp / "part.json").write_text(json.dumps(manifest, indent=1) + "\n", encoding="utf-8")
        _fsync_file(tmp / "part.json")
        _fsync_dir(tmp)
        if before_commit is not None:
            before_commit()
        _publish(tmp, self.parts_dir / name)
        _fsync_dir(self.parts_dir)
        return name

    # -- temporaries left by killed writers ----------------------------------------------------------------

    def abandoned_temporaries(self, min_age_seconds: float = 3600.0) -> list[tuple[Path, str]]:
        """Entries of ``tmp/`` whose writer has stopped, each with the reason it is known to have stopped.

        An entry named after a process of this host (every part is: stamp, host, process id, suffix) is
        abandoned when that process has ended, or when the process now holding its id started after the entry
        was made; while its writer runs it is never abandoned, however old. Any other entry (from another host,
        or not named after a writer) is abandoned once older than ``min_age_seconds`` [s], by its modification
        time. An entry that vanishes meanwhile (its writer published it) is left out.
        """
        if not self.tmp_dir.is_dir():
            return []
        found, host, now = [], _safe_host(socket.gethostname()), utc_now_datetime().timestamp()
        for entry in sorted(self.tmp_dir.iterdir()):
            try:
                modified = entry.lstat().st_mtime
            except FileNotFoundError:
                continue
            if entry.name.startswith(_REMOVING):
                found.append((entry, "a removal by `python -m database clean` that was interrupted"))
                continue
            owner = _part_owner(entry.name)
            if owner is not None and owner[0] == host:
                pid = owner[1]
                if not _process_alive(pid):
                    found.append((entry, f"its writer, process {pid} on this host, has ended"))
                else:
                    started, created = _process_start_time(pid), _stamp_time(entry.name)
                    if started is not None and created is not None and started > created + 2.0:
                        found.append((entry, f"its writer has ended: process {pid} on this host started after "
                                             f"the entry was made"))
            elif now - modified > min_age_seconds:
                origin = f"from host {owner[0]}" if owner is not None else "not named after a writer"
                found.append((entry, f"{now - modified:.0f} s old (more than {min_age_seconds:g} s), {origin}"))
        return found

    def stale_temporaries(self, min_age_seconds: float = 3600.0) -> list[Path]:
        """The entries of :meth:`abandoned_temporaries`, without their reasons."""
        return [entry for entry, _ in self.abandoned_temporaries(min_age_seconds)]

    def remove_stale_temporaries(self, min_age_seconds: float = 3600.0) -> list[Path]:
        """Delete what :meth:`stale_temporaries` finds and return it.

        Each entry is first renamed within ``tmp/`` in one atomic step, so a writer that were still at work on
        it could no longer publish it half-deleted: its own rename would fail instead. Symbolic links are
        removed, never followed.
        """
        removed = []
        for entry in self.stale_temporaries(min_age_seconds):
            doomed = entry if entry.name.startswith(_REMOVING) else entry.with_name(
                f"{_REMOVING}{uuid.uuid4().hex[:8]}-{entry.name}")
            try:
                if doomed != entry:
                    os.rename(entry, doomed)
                if doomed.is_dir() and not doomed.is_symlink():
                    shutil.rmtree(doomed)
                else:
                    doomed.unlink()
            except FileNotFoundError:
                continue  # published or removed meanwhile
            removed.append(entry)
        return removed

    # -- reading ------------------------------------------------------------------------------------------

    def attempts(self, run_id: str | None = None) -> pd.DataFrame:
        """Every stored row (all attempts) with its ``part``, optionally of one run_id only, oldest first."""
        files = self.part_files("runs")
        if not files:
            return _empty_runs_frame(with_part=True)
        sql = (f"SELECT * EXCLUDE (filename), {_part_of()} AS part "
               f"FROM read_parquet(?, union_by_name=true, filename=true)")
        params = [files]
        if run_id is not None:
            sql += " WHERE run_id = ?"
            params.append(run_id)
        return fill_derived_columns(_sql(sql + " ORDER BY recorded_utc, part", params).to_pandas())

    def _effective(self, *, statuses=STATUSES, run_id: str | None = None) -> pa.Table:
        files = self.part_files("runs")
        if not files:
            return _empty_runs_table(with_part=True)
        placeholders = ", ".join("?" for _ in statuses)
        only = "AND run_id = ?" if run_id is not None else ""
        sql = f"""
            SELECT * EXCLUDE (filename, attempt_rank), {_part_of()} AS part
            FROM (
                SELECT *, row_number() OVER (
                    PARTITION BY run_id
                    ORDER BY (status = 'ok') DESC, recorded_utc DESC, filename DESC) AS attempt_rank
                FROM read_parquet(?, union_by_name=true, filename=true))
            WHERE attempt_rank = 1 AND status IN ({placeholders}) {only}
            ORDER BY run_id"""
        params = [files, *statuses] + ([run_id] if run_id is not None else [])
        return _sql(sql, params)

    def effective_runs(self, *, statuses=STATUSES) -> pd.DataFrame:
        """The effective row of every stored run_id (see module docstring), with its ``part``.

        statuses (tuple of str): keep runs whose effective status is one of these.
        """
        return fill_derived_columns(self._effective(statuses=statuses).to_pandas())

    def run_status(self) -> dict[str, str]:
        """Effective status ("ok" or "failed") of every stored run_id."""
        files = self.part_files("runs")
        if not files:
            return {}
        rows = _sql("SELECT run_id, bool_or(status = 'ok') AS any_ok FROM read_parquet(?, union_by_name=true) "
                    "GROUP BY run_id", [files]).to_pylist()
        return {row["run_id"]: "ok" if row["any_ok"] else "failed" for row in rows}

    def get_result(self, run_id: str) -> dict:
        """The effective stored run of ``run_id`` as a scene result dict (settings, outcomes, provenance,
        "t_stop", "t_stop_z" and "kinetic_energy" as the scene returned them). Raises KeyError if absent."""
        rows = self._effective(run_id=run_id).to_pylist()
        if not rows:
            raise KeyError(f"run {run_id!r} is not in store {self.root}")
        row = rows[0]
        if row.get("final") is None:  # a part file written before the column existed
            row["final"] = final_of(row.get("ended_by"), row.get("status"))
        part = row.pop("part")
        settings = json.loads(row.pop("settings_json"))
        extra_json = row.pop("extra_json")
        row.pop("recorded_utc")
        result = {"settings": settings}
        for key, value in row.items():
            if key in _SETTING_NAMES or key in settings:
                continue  # settings come whole from settings_json
            if key in ("start_utc", "end_utc") and value is not None:
                value = value.isoformat()
            if value is None and key not in _FIXED:
                continue  # an extra column that only other parts have
            result[key] = value
        if extra_json is not None:
            result.update(json.loads(extra_json))
        ke = self._series("kinetic_energy", [(run_id, part)]).sort_values("t")
        result["kinetic_energy"] = {"t": ke["t"].tolist(), "K": ke["K"].tolist()}
        ts = self._series("t_stop", [(run_id, part)]).sort_values("layer")
        result["t_stop"] = ts["t_stop"].tolist()
        result["t_stop_z"] = ts["z"].tolist()
        return result

    def _series(self, table: str, keys: list[tuple[str, str]]) -> pd.DataFrame:
        """Rows of a long table for the given (run_id, part) pairs."""
        parts = sorted({p for _, p in keys})
        files = self.part_files(table, parts)
        if not files:
            return table_arrow_schema(table).empty_table().to_pandas()
        wanted = pa.table({"run_id": [k for k, _ in keys], "part": [p for _, p in keys]})
        sql = (f"SELECT s.* EXCLUDE (filename) FROM read_parquet(?, filename=true) s JOIN wanted w "
               f"ON s.run_id = w.run_id AND {_part_of('s.filename')} = w.part")
        return _sql(sql, [files], wanted=wanted).to_pandas()

    # -- queries by release ---------------------------------------------------------------------------------

    def select(self, release: str | None = None, *, physics_version: int | None = None,
               include_failed: bool = False) -> pd.DataFrame:
        """Runs of a release (default the newest) or of the working store (``release="working"``), with their
        ``part``. See :func:`database.load` for the arguments."""
        physics_version = _release.check_physics_version(physics_version)
        if not isinstance(include_failed, bool):
            raise TypeError(f"include_failed must be True or False, got {include_failed!r:.80}")
        self.check_schema_version()
        if release is None:
            manifest = _release.newest_release(self.root)
            if manifest is None:
                raise _release.ReleaseError(
                    f"store {self.root} has no release yet: make one with `python -m database release v0`, or "
                    f"read every stored run with release={_release.WORKING!r}")
            release = manifest["name"]
        if release == _release.WORKING:
            statuses = STATUSES if include_failed else ("ok",)
            runs = self.effective_runs(statuses=statuses)
            versions = sorted({int(v) for v in runs["physics_version"].dropna()})
            if physics_version is None and len(versions) > 1:
                raise _release.MixedPhysicsError(
                    f"store {self.root} holds runs of physics versions {versions}, which must not be pooled: "
                    f"pass physics_version=<one of {versions}>")
            if physics_version is not None:
                runs = runs[runs["physics_version"] == physics_version]
            return runs.reset_index(drop=True)
        manifest = _release.read_manifest(self.root, release)
        if physics_version is not None and physics_version != manifest["physics_version"]:
            raise _release.MixedPhysicsError(
                f"release {release!r} holds physics version {manifest['physics_version']}, not {physics_version}")
        return self._release_runs(manifest)

    def _release_runs(self, manifest: dict) -> pd.DataFrame:
        """The runs a (readable, self-consistent) manifest lists, with ``part``, checked against it: each file of
        each part it names has the recorded sha256, and those parts hold exactly its runs."""
        name = manifest["name"]
        where = _release.releases_dir(self.root) / f"{name}.json"
        verify = _release.verify_command(self.root)
        keys = [(r["run_id"], r["part"]) for r in manifest["runs"]]
        parts = sorted({p for _, p in keys})
        for part in parts:
            for file_name in PART_FILES:
                rel_path = f"parts/{part}/{file_name}"
                path = self.root / rel_path
                try:
                    digest = _release.file_digest(path)
                except FileNotFoundError:
                    raise _release.IntegrityError(
                        f"{path} is missing; release {name!r} needs it ({where} records its sha256): restore it "
                        f"(from git or a backup) and run `{verify}`") from None
                if digest != manifest["files"][rel_path]:
                    raise _release.IntegrityError(
                        f"{path} does not have the sha256 that release {name!r} recorded in {where}: the file was "
                        f"changed or damaged. Restore it (from git or a backup) and run `{verify}`")
        if not parts:
            return _empty_runs_frame(with_part=True)
        sql = (f"SELECT * EXCLUDE (filename), {_part_of()} AS part "
               f"FROM read_parquet(?, union_by_name=true, filename=true)")
        rows = _sql(sql, [self.part_files("runs", parts)])
        listed = {run_id for run_id, _ in keys}
        # Runs of these parts that the release need not list: failed ones, another physics version's, and those
        # the manifest says it left out (superseded, or not asked for).
        excused = {e["run_id"] for key in ("superseded", "left_out") for e in manifest.get(key, [])}
        wanted, seen = set(keys), {}
        keep = []
        for run_id, part, status, physics in zip(rows["run_id"].to_pylist(), rows["part"].to_pylist(),
                                                 rows["status"].to_pylist(), rows["physics_version"].to_pylist()):
            take = (run_id, part) in wanted and status == "ok"
            keep.append(take)
            if take:
                seen[(run_id, part)] = seen.get((run_id, part), 0) + 1
            elif (status == "ok" and physics == manifest["physics_version"] and run_id not in listed
                  and run_id not in excused):
                raise _release.IntegrityError(
                    f"part {part} holds the successful run {run_id} of physics version {physics}, which release "
                    f"{name!r} does not list although it lists other runs of that part: {where} lost a run, or "
                    f"was edited; restore it (from git or a backup) and run `{verify}`")
        absent = [k for k in keys if k not in seen]
        if absent:
            run_id, part = absent[0]
            raise _release.IntegrityError(
                f"release {name!r} ({where}) lists {len(keys)} runs, but {len(absent)} of them are not successful "
                f"runs of the parts it names, e.g. run {run_id} in part {part}; run `{verify}`")
        twice = [k for k, n in seen.items() if n > 1]
        if twice:
            raise _release.IntegrityError(
                f"part {twice[0][1]} holds run {twice[0][0]} of release {name!r} more than once; run `{verify}`")
        runs = rows.filter(pa.array(keep, pa.bool_())).sort_by("run_id")
        return fill_derived_columns(runs.to_pandas())

    def load(self, release: str | None = None, *, physics_version: int | None = None,
             include_failed: bool = False) -> pd.DataFrame:
        """One row per run; see :func:`database.load`."""
        return self.select(release, physics_version=physics_version,
                           include_failed=include_failed).drop(columns="part")

    def load_series(self, table: str, release: str | None = None, *, physics_version: int | None = None,
                    include_failed: bool = False) -> pd.DataFrame:
        """A long table ("kinetic_energy" or "t_stop") of the runs that :meth:`load` returns."""
        if table not in SERIES_TABLES:
            raise ValueError(f"unknown series {table!r}; choose one of {SERIES_TABLES}")
        runs = self.select(release, physics_version=physics_version, include_failed=include_failed)
        order = ["run_id", "t"] if table == "kinetic_energy" else ["run_id", "layer"]
        series = self._series(table, list(zip(runs["run_id"], runs["part"])))
        return series.sort_values(order).reset_index(drop=True)


# -- records: one result dict turned into rows ----------------------------------------------------------------

ENDED_BY_OK = ("rest", "drained", "settled", "max_time")  # the stop rules of a complete run


def final_of(ended_by, status) -> bool:
    """The ``final`` flag of a run (:mod:`database.schema`): it succeeded and ended by one of
    :data:`dem.scenes.slit_dam.FINAL_ENDINGS` (rest, drained, settled); False for a run cut by max_time or
    max_steps and for a failed run."""
    from dem.scenes.slit_dam import is_final

    return is_final(ended_by, status)


def fill_derived_columns(frame: pd.DataFrame) -> pd.DataFrame:
    """``frame`` (rows of the runs table) with every derived column of :data:`database.schema.DERIVED_COLUMNS`,
    filled by its rule where the part file a row came from lacks it: ``final`` = :func:`final_of` (ended_by,
    status). Rows that carry the column keep their value. The column is bool."""
    # DERIVED_COLUMNS is ("final",): a column added to it needs its rule here
    frame = frame.copy()
    stored = frame["final"].astype(object) if "final" in frame.columns else pd.Series(None, index=frame.index,
                                                                                      dtype=object)
    derived = pd.Series([final_of(e, s) for e, s in zip(frame["ended_by"], frame["status"])], index=frame.index,
                        dtype=object)
    frame["final"] = stored.where(stored.notna(), derived).astype(bool)
    return frame


def problems_of_successful_run(row: dict, kinetic_energy=None) -> list[str]:
    """What contradicts ``status = 'ok'`` in a runs-table row (and its K(t) series, if given): an error text, a
    stop other than ``ENDED_BY_OK`` (a run cut off by a step limit, or one that stopped with an error), a
    non-finite or non-positive m_tot, a non-finite kinetic energy, or an infinite E_m or E_K. Empty when
    nothing does. A numerical blow-up must reach the store as a failed run, never as garbage. (E_m and E_K may
    be NaN: undefined, not wrong, when the flow never reached the barrier, the run ended before E_K's window
    closed, or the undisturbed mass stopped upstream entirely.)"""
    import math
    import numbers

    problems = []
    if row.get("error"):
        problems.append(f"it carries an error ({str(row['error'])[:80]!r})")
    if row.get("ended_by") not in ENDED_BY_OK:
        problems.append(f"ended_by is {row.get('ended_by')!r}, not one of {ENDED_BY_OK}")
    elif row.get("final") is not None and bool(row["final"]) != final_of(row["ended_by"], "ok"):
        problems.append(f"final is {row['final']!r} but it ended by {row['ended_by']!r}")

    def finite(value):
        return value is not None and isinstance(value, (int, float)) and math.isfinite(value)

    if row.get("m_tot") is not None and not (finite(row["m_tot"]) and row["m_tot"] > 0):
        problems.append(f"m_tot is {row['m_tot']!r}")
    for name in ("E_m", "E_K"):
        value = row.get(name)
        if isinstance(value, (int, float)) and math.isinf(value):
            problems.append(f"{name} is {value!r}")
    if kinetic_energy:
        values = kinetic_energy.get("K", []) if isinstance(kinetic_energy, dict) else []
        if any(not (isinstance(v, numbers.Real) and finite(float(v))) for v in values):
            problems.append("its kinetic energy series K(t) holds non-finite values")
    return problems



@dataclass
class _Record:
    run_id: str
    row: dict
    extra_types: dict
    kinetic_energy: dict
    t_stop: dict


def _record_of_result(result: dict) -> _Record:
    """Rows of the three tables for one result dict, validated."""
    if not isinstance(result, dict) or not isinstance(result.get("settings"), dict):
        raise ValueError("a result must be a dict with a 'settings' dict")
    settings = result["settings"]
    run_id = run_id_of_result(result)
    if result.get("run_id") not in (None, run_id):
        raise ValueError(f"result says run_id {result['run_id']!r} but its inputs hash to {run_id!r}")
    status = result.get("status", "ok")
    if status not in STATUSES:
        raise ValueError(f"result status {status!r} is not one of {STATUSES}")

    row = {"run_id": run_id}
    for name in _SETTING_NAMES:
        row[name] = _coerce(name, settings.get(name))
    for name in _RESULT_NAMES:
        row[name] = _coerce(name, result.get(name))
    row["status"] = status
    row["error"] = None if result.get("error") is None else str(result["error"])
    final = final_of(row.get("ended_by"), status)
    if row.get("final") is None:
        row["final"] = final  # a result of a scene from before the flag: its rule
    elif row["final"] != final:
        raise ValueError(f"run {run_id} says final = {row['final']!r}, but a run with status {status!r} that ended "
                         f"by {row.get('ended_by')!r} is {'final' if final else 'not final'} "
                         f"(dem.scenes.slit_dam.FINAL_ENDINGS)")
    if status == "ok":
        problems = problems_of_successful_run(row, result.get("kinetic_energy"))
        if problems:
            raise ValueError(f"run {run_id} is marked ok but " + "; ".join(problems) + ": store it as failed "
                             "(status 'failed' with its error) or not at all")
    row["recorded_utc"] = utc_now_datetime()
    row["settings_json"] = json.dumps(_plain(settings), sort_keys=True)

    extra_types, extra_json = {}, {}
    fixed_lower = {n.lower() for n in _FIXED}

    def add_generic(key, value, origin):
        value = _plain(value)
        kind = arrow_type_of_value(value)
        if kind is None:
            return False
        if key.lower() in fixed_lower or key.lower() in {k.lower() for k in extra_types}:
            raise ValueError(f"{origin} entry {key!r} clashes with a column of the runs table (names are "
                             f"compared ignoring case); rename it in the scene")
        row[key], extra_types[key] = value, kind
        return True

    for key, value in settings.items():
        if key not in _FIXED:
            add_generic(key, value, "setting")  # non-scalar settings stay in settings_json only
    for key, value in result.items():
        if key in _STRUCTURED_KEYS or key in _FIXED:
            continue
        if not add_generic(key, value, "result"):
            extra_json[key] = _plain(value)
    row["extra_json"] = json.dumps(extra_json, sort_keys=True) if extra_json else None

    ke = result.get("kinetic_energy") or {}
    t, k = list(ke.get("t", [])), list(ke.get("K", []))
    if len(t) != len(k):
        raise ValueError(f"kinetic_energy has {len(t)} times but {len(k)} values")
    t_stop, z = list(result.get("t_stop") or []), list(result.get("t_stop_z") or [])
    if z and len(z) != len(t_stop):
        raise ValueError(f"t_stop has {len(t_stop)} layers but t_stop_z has {len(z)}")
    if t_stop and not z:
        z = [None] * len(t_stop)
    return _Record(
        run_id=run_id, row=row, extra_types=extra_types,
        kinetic_energy={"run_id": [run_id] * len(t), "t": [_float(v) for v in t], "K": [_float(v) for v in k]},
        t_stop={"run_id": [run_id] * len(t_stop), "layer": list(range(len(t_stop))),
                "z": [_float(v) for v in z], "t_stop": [_float(v) for v in t_stop]},
    )


def _coerce(name: str, value):
    """``value`` as the documented type of fixed column ``name`` (None stays None)."""
    value = _plain(value)
    if value is None:
        return None
    kind = _FIXED[name].type
    try:
        if pa.types.is_boolean(kind):
            if not isinstance(value, (bool, int)):
                raise TypeError
            return bool(value)
        if pa.types.is_integer(kind):
            if isinstance(value, float) and not value.is_integer():
                raise TypeError
            if not -2**63 <= int(value) < 2**63:  # the integer columns are int64
                raise OverflowError
            return int(value)
        if pa.types.is_floating(kind):
            return float(value)
        if pa.types.is_timestamp(kind):
            return parse_utc(value)
        return str(value)
    except (TypeError, ValueError, OverflowError):
        raise ValueError(f"{name}={value!r:.80} cannot be stored as {kind}") from None


def _plain(value):
    """Numpy scalars and arrays, tuples and paths as plain Python values; floats keep their spelling."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if hasattr(value, "tolist") and not isinstance(value, (str, bytes)):
        return _plain(value.tolist())
    if isinstance(value, Path):
        return str(value)
    return value


def _float(value) -> float | None:
    value = _plain(value)
    return None if value is None else float(value)


def _runs_table(records: list[_Record]) -> pa.Table:
    extra: dict[str, pa.DataType] = {}
    for record in records:
        for key, kind in record.extra_types.items():
            if key not in extra or extra[key].equals(kind):
                extra[key] = kind
            elif {str(extra[key]), str(kind)} == {"int64", "double"}:
                extra[key] = pa.float64()  # an integral value in one run, fractional in another
            else:
                raise ValueError(f"column {key!r} is {extra[key]} in one result and {kind} in another")
    schema = runs_arrow_schema(extra)
    columns = {f.name: [r.row.get(f.name) for r in records] for f in schema}
    return pa.table({name: pa.array(values, schema.field(name).type) for name, values in columns.items()},
                    schema=schema)


def _long_table(table: str, pieces: list[dict]) -> pa.Table:
    columns = KINETIC_ENERGY_COLUMNS if table == "kinetic_energy" else T_STOP_COLUMNS
    schema = pa.schema([pa.field(c.name, c.type) for c in columns])
    data = {c.name: [v for piece in pieces for v in piece[c.name]] for c in columns}
    return pa.table({name: pa.array(values, schema.field(name).type) for name, values in data.items()},
                    schema=schema)


def _empty_runs_table(with_part: bool = False) -> pa.Table:
    table = runs_arrow_schema().empty_table()
    return table.append_column("part", pa.array([], pa.string())) if with_part else table


def _empty_runs_frame(with_part: bool = False) -> pd.DataFrame:
    return _empty_runs_table(with_part).to_pandas()


# -- DuckDB ------------------------------------------------------------------------------------------------------


def _sql(sql: str, params: list, **tables: pa.Table) -> pa.Table:
    """Run one query on a fresh in-memory DuckDB connection, with ``tables`` registered by name."""
    import duckdb

    con = duckdb.connect()
    try:
        for name, table in tables.items():
            con.register(name, table)
        relation = con.sql(sql, params=params)
        fetch = getattr(relation, "to_arrow_table", None) or relation.arrow
        result = fetch()
        return result.read_all() if isinstance(result, pa.RecordBatchReader) else result
    finally:
        con.close()


# -- committing parts ---------------------------------------------------------------------------------------------


def _safe_host(host: str) -> str:
    return re.sub(r"[^A-Za-z0-9.-]", "_", host) or "host"


def _new_part_name() -> str:
    """Unique part name: UTC stamp (so names sort by time), host, process id, random suffix."""
    stamp = utc_now_datetime().strftime("%Y%m%dT%H%M%S%fZ")
    return f"{stamp}-{_safe_host(socket.gethostname())}-{os.getpid()}-{uuid.uuid4().hex[:8]}"


def _part_owner(name: str) -> tuple[str, int] | None:
    """(host, pid) encoded in a part or temporary name, or None if it is not one."""
    try:
        _, rest = name.split("-", 1)
        host, pid, _ = rest.rsplit("-", 2)
        return host, int(pid)
    except ValueError:
        return None


_REMOVING = ".removing-"  # prefix of a tmp/ entry being removed by remove_stale_temporaries
_PART_VERDICTS: dict[tuple, str | None] = {}


def _part_problem(folder: Path) -> str | None:
    """What is wrong with the part in ``folder`` against its own part.json (see Store.part_problem)."""
    try:
        meta = json.loads((folder / "part.json").read_bytes().decode("utf-8"))
    except FileNotFoundError:
        return "its part.json is missing"
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        return f"its part.json cannot be read ({exc})"
    recorded = meta.get("files") if isinstance(meta, dict) else None
    if not isinstance(recorded, dict):
        return "its part.json records no checksums"
    for file_name in PART_FILES:
        try:
            digest = _release.file_digest(folder / file_name)
        except FileNotFoundError:
            return f"{file_name} is missing"
        except OSError as exc:
            return f"{file_name} cannot be read ({exc})"
        if digest != recorded.get(file_name):
            return f"{file_name} does not have the sha256 its part.json records (changed or damaged)"
    return None


def _stamp_time(name: str) -> float | None:
    """POSIX time [s] of the UTC stamp a part or temporary name starts with, or None."""
    try:
        stamp = _dt.datetime.strptime(name.split("-", 1)[0], "%Y%m%dT%H%M%S%fZ")
    except ValueError:
        return None
    return stamp.replace(tzinfo=_dt.timezone.utc).timestamp()


def _process_start_time(pid: int) -> float | None:
    """POSIX time [s] at which process ``pid`` started (Linux, to about a second), or None if unknown."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
        ticks = int(stat.rsplit(")", 1)[1].split()[19])  # field 22, counted after the command name
        boot = next(int(line.split()[1]) for line in Path("/proc/stat").read_text().splitlines()
                    if line.startswith("btime "))
        return boot + ticks / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError, StopIteration):
        return None


def _process_alive(pid: int) -> bool:
    """Whether process ``pid`` of this host runs (a zombie, ended but not yet reaped, does not)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return True  # no /proc here: the signal test alone


def _publish(tmp: Path, final: Path) -> None:
    """Make a finished part visible: one atomic rename of its folder from tmp/ into parts/."""
    os.rename(tmp, final)


def _fsync_file(path: Path) -> None:
    with open(path, "rb") as handle:
        os.fsync(handle.fileno())


def _fsync_dir(path: Path) -> None:
    # Persists the rename itself; some file systems cannot open folders, which only weakens power-loss safety.
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)

