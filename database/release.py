"""Named releases of the store: a frozen, checksummed list of runs that queries read by default.

A release is a JSON manifest ``<root>/releases/<name>.json``::

    {
      "name": "v1",
      "sequence": 1,                    # 0 for the first release of the store, then +1
      "created_utc": "2025-01-01T12:00:00+00:00",
      "schema_version": 1,
      "physics_version": 1,             # every run of a release has this physics version
      "engine_versions": ["0.1.0"],
      "note": "development release",
      "n_runs": 120,
      "runs": [{"run_id": "...", "part": "..."}, ...],
      "superseded": [{"run_id": "...", "by": ["..."]}, ...],
      "left_out": [{"run_id": "...", "part": "..."}, ...],
      "not_final": ["...", ...],        # listed runs whose outcomes are not final
      "fidelities": {"quick": 120},     # runs per fidelity preset
      "git_commits": {"<sha>": 120},    # runs per commit of the code that made them
      "points": [{"theta": 35.0, "phi": 30.0, "s_over_r": 4.0, "fidelity": "quick", "n_runs": 3,
                  "n_final": 3, "seeds": [1, 2, 3]}, ...],   # s_over_r null: undisturbed runs
      "files": {"parts/<part>/runs.parquet": "<sha256>", ...}
    }

``files`` holds the sha256 of the three files of every part a listed run is in. ``superseded`` (see below) and
``left_out`` (successful runs of the release's physics version that share a part with a released run but were
not asked for, with ``run_ids``) say why a run stored in one of those parts is not released; releases made
before ``left_out`` existed lack it (and may lack ``superseded``), which reads as empty. ``not_final`` lists,
sorted, the released runs whose ``final`` flag is false (:mod:`database.schema`: cut by max_time while the slit
still drained, so their E_m and mechanism may change with a longer run); releases made before it existed lack
it, and their not-final runs are those of their rows (:func:`not_final_runs`, :func:`final_runs`).

A release holds every successful run stored when it was made (of one physics version), except runs
superseded by a rerun with a longer time limit (:func:`drop_superseded`), or exactly the runs it was given
(``run_ids``: an earlier release and fresh runs, as ``designkit.recommend_slit`` makes them), so a newer
release normally contains an older one. The part files it lists are never rewritten or removed, which keeps every
older release readable. ``load()`` reads the release with the highest sequence unless told otherwise.

Runs of different physics versions answer different equations and must not be pooled: making a release
from a store that holds more than one physics version requires naming the one to release.

Integrity: a manifest that cannot be read (not JSON, or lacking a field) is *damaged*; one whose run list
contradicts itself (``n_runs`` is not the number of runs listed, a run listed twice, a part with a listed run
but no checksums or checksums of a part none of whose runs is listed) is *inconsistent*. Either way
:func:`read_manifest` raises :class:`IntegrityError` naming the file, :func:`list_releases` leaves a damaged
manifest out (with a :class:`DamagedReleaseWarning`), and ``python -m database verify`` reports it. The other
releases stay readable. The checks of the part files themselves are in :meth:`database.store.Store.select`
and :mod:`database.verify`.
"""

from __future__ import annotations

import json
import math
import os
import re
import time
import warnings
from collections import Counter
from pathlib import Path

import pandas as pd

from .provenance import utc_now_datetime
from .schema import SCHEMA_VERSION

__all__ = [
    "WORKING",
    "ReleaseError",
    "MixedPhysicsError",
    "IntegrityError",
    "DamagedReleaseWarning",
    "create_release",
    "list_releases",
    "scan_releases",
    "read_manifest",
    "read_manifest_file",
    "manifest_problems",
    "newest_release",
    "sha256_file",
    "file_digest",
    "verify_command",
    "store_root",
    "check_physics_version",
    "final_runs",
    "not_final_runs",
]

# Name under which queries read every stored run rather than a release.
WORKING = "working"

_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*$")
_SHA256 = re.compile(r"^[0-9a-f]{64}$")
# The three files of a part (database.store.PART_FILES; repeated here, which store imports).
_PART_FILES = ("runs.parquet", "kinetic_energy.parquet", "t_stop.parquet")
_DEFAULT_ROOT = Path(__file__).resolve().parent / "store"  # database.store.DEFAULT_ROOT


class ReleaseError(RuntimeError):
    """A release cannot be made, found or read as asked."""


class MixedPhysicsError(ReleaseError, ValueError):
    """Runs of more than one physics version would be pooled."""


class IntegrityError(ReleaseError):
    """What the store holds contradicts what was recorded when it was written: a part file changed, damaged or
    missing, or a release manifest that is damaged or disagrees with the parts it names. The message names the
    file and the command that re-verifies the store."""


class DamagedReleaseWarning(UserWarning):
    """A release manifest cannot be read and is left out of the list of releases."""


def store_root(root: str | Path | None) -> Path:
    """``root`` as a Path, None meaning the repository's store (``database.DEFAULT_ROOT``).

    Raises TypeError naming ``root`` unless it is None, a str or an os.PathLike of a str, and ValueError unless
    it is a non-empty path without NUL characters (an empty path would silently be the current folder).
    """
    if root is None:
        return _DEFAULT_ROOT
    text = os.fspath(root) if isinstance(root, (str, os.PathLike)) else None
    if not isinstance(text, str):
        raise TypeError(f"root must be a store folder, a str or os.PathLike path (or None for the repository's "
                        f"store {_DEFAULT_ROOT}), got {type(root).__name__} {root!r:.80}")
    if not text or "\0" in text:
        raise ValueError(f"root must name a store folder (a non-empty path without NUL characters), got "
                         f"{root!r:.80}")
    return Path(text)


def check_physics_version(physics_version) -> int | None:
    """``physics_version`` as an int (None stays None); TypeError naming it unless it is None or an integer
    (a bool, a float such as 1.5 or a string such as "1" is refused, never rounded or parsed)."""
    import numbers

    if physics_version is None:
        return None
    if isinstance(physics_version, bool) or not isinstance(physics_version, numbers.Integral):
        raise TypeError(f"physics_version must be an integer (the physics version of the runs, see "
                        f"dem.PHYSICS_VERSION) or None, got {physics_version!r:.80}")
    return int(physics_version)


def verify_command(root: str | Path | None) -> str:
    """The command line that checks the store at ``root`` (``--root`` only when it is not the shipped store)."""
    if root is None or Path(root).resolve() == _DEFAULT_ROOT:
        return "python -m database verify"
    return f"python -m database verify --root {Path(root)}"


def sha256_file(path: str | Path, chunk: int = 1 << 20) -> str:
    """Hex sha256 of a file's bytes, read in ``chunk``-byte pieces [bytes]."""
    import hashlib

    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        while block := handle.read(chunk):
            digest.update(block)
    return digest.hexdigest()


_DIGESTS: dict[tuple, str] = {}
# a file changed less than this long before it was read is not cached by its stamps: a rewrite within one tick of
# the file system's clock (milliseconds on ext4 and most local file systems) keeps them, so only a file whose stamps
# are older than a tick or two can be known unchanged by them (as git treats "racily clean" files) [ns]. The stamps
# are compared with this machine's clock: on a shared file system whose server's clock runs more than this behind
# the reader's, fresh files would count as settled
RACY_NS = 2_000_000_000


def stamps_settled(*stats: os.stat_result) -> bool:
    """Whether every file of ``stats`` last changed (content or metadata) more than :data:`RACY_NS` ago, so that
    its stamps may stand for its content in a cache."""
    now = time.time_ns()
    return all(now - max(st.st_mtime_ns, st.st_ctime_ns) > RACY_NS for st in stats)


def file_digest(path: str | Path) -> str:
    """:func:`sha256_file` of ``path``, computed once per process while the file keeps its size, modification
    and change times and inode (a rewritten or replaced file is hashed again); a file changed in the last
    :data:`RACY_NS` is hashed at every call."""
    path = os.path.abspath(path)

    def key():
        st = os.stat(path)
        return (path, st.st_size, st.st_mtime_ns, st.st_ctime_ns, st.st_ino), st

    before, st = key()
    digest = _DIGESTS.get(before)
    if digest is None:
        settled = stamps_settled(st)  # judged before the read: a long read must not make fresh stamps look old
        digest = sha256_file(path)
        if key()[0] == before and settled:  # not changed while it was read, nor just before
            _DIGESTS[before] = digest
    return digest


def releases_dir(root: str | Path | None) -> Path:
    """Folder of release manifests in a store root (None: the repository's store; :func:`store_root`)."""
    return store_root(root) / "releases"


def _is_int(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def read_manifest_file(path: str | Path) -> dict:
    """The manifest in file ``path``, unchecked but for its form; raises IntegrityError naming the file if it
    cannot be read, is not JSON or lacks a field (see :func:`manifest_problems` for the rest)."""
    path = Path(path)
    root = path.parent.parent
    repair = (f"restore it (from git, `git checkout -- {path}`, or a backup) and run `{verify_command(root)}`")
    try:
        manifest = json.loads(path.read_bytes().decode("utf-8"))
    except (UnicodeDecodeError, ValueError) as exc:
        raise IntegrityError(f"release manifest {path} is damaged: it is not valid JSON ({exc}); {repair}") from None
    except OSError as exc:
        raise IntegrityError(f"release manifest {path} cannot be read ({exc}); {repair}") from None
    if not isinstance(manifest, dict):
        raise IntegrityError(f"release manifest {path} is damaged: it holds a {type(manifest).__name__}, not an "
                             f"object; {repair}")
    fields = {"name": str, "sequence": int, "created_utc": str, "schema_version": int, "physics_version": int,
              "n_runs": int, "runs": list, "files": dict}
    kinds = {str: "a string", int: "an integer", list: "a list", dict: "an object"}
    for key, kind in fields.items():
        value = manifest.get(key)
        if not (_is_int(value) if kind is int else isinstance(value, kind)):
            raise IntegrityError(f"release manifest {path} is damaged: its {key!r} is "
                                 f"{'missing' if key not in manifest else repr(value)[:60]}, not {kinds[kind]}; "
                                 f"{repair}")
    for index, entry in enumerate(manifest["runs"]):
        if not (isinstance(entry, dict) and isinstance(entry.get("run_id"), str)
                and isinstance(entry.get("part"), str) and _NAME.match(entry["part"])):
            raise IntegrityError(f"release manifest {path} is damaged: runs[{index}] = {entry!r:.80} is not "
                                 f"{{'run_id': ..., 'part': ...}} naming a part; {repair}")
    for rel_path, digest in manifest["files"].items():
        if not (isinstance(digest, str) and _SHA256.match(digest)):
            raise IntegrityError(f"release manifest {path} is damaged: the checksum of {rel_path} is "
                                 f"{digest!r:.80}, not a sha256; {repair}")
    for key in ("superseded", "left_out"):
        entries = manifest.get(key, [])
        if not (isinstance(entries, list) and all(isinstance(e, dict) and isinstance(e.get("run_id"), str)
                                                  for e in entries)):
            raise IntegrityError(f"release manifest {path} is damaged: its {key!r} is not a list of runs; {repair}")
    not_final = manifest.get("not_final", [])
    if not (isinstance(not_final, list) and all(isinstance(e, str) for e in not_final)):
        raise IntegrityError(f"release manifest {path} is damaged: its 'not_final' is not a list of run ids; {repair}")
    for key in ("fidelities", "git_commits"):
        counts = manifest.get(key, {})
        if not (isinstance(counts, dict) and all(isinstance(k, str) and _is_int(v) for k, v in counts.items())):
            raise IntegrityError(f"release manifest {path} is damaged: its {key!r} is not an object of run counts; "
                                 f"{repair}")
    points = manifest.get("points", [])
    if not (isinstance(points, list) and all(isinstance(e, dict) and _is_int(e.get("n_runs"))
                                             and _is_int(e.get("n_final")) for e in points)):
        raise IntegrityError(f"release manifest {path} is damaged: its 'points' is not a list of points with run "
                             f"counts n_runs and n_final; {repair}")
    return manifest


def manifest_problems(manifest: dict, path: str | Path | None = None) -> list[str]:
    """What contradicts itself in a readable manifest: the name against its file's, ``n_runs`` against the runs
    listed, a run listed twice, and the parts of the listed runs against the parts ``files`` holds checksums of
    (each of the three files of each part, and no part none of whose runs is listed: what a run dropped from the
    list leaves behind). Empty when nothing does."""
    problems = []
    if path is not None and manifest["name"] != Path(path).stem:
        problems.append(f"it names release {manifest['name']!r} but its file is {Path(path).name}")
    runs = manifest["runs"]
    if manifest["n_runs"] != len(runs):
        problems.append(f"n_runs is {manifest['n_runs']} but {len(runs)} runs are listed")
    # the per-preset, per-commit and per-point counts (manifests made before them lack them)
    for key in ("fidelities", "git_commits"):
        if key in manifest and sum(manifest[key].values()) != len(runs):
            problems.append(f"its {key} count {sum(manifest[key].values())} runs but {len(runs)} runs are listed")
    if "points" in manifest:
        n_points = sum(e["n_runs"] for e in manifest["points"])
        if n_points != len(runs):
            problems.append(f"its points count {n_points} runs but {len(runs)} runs are listed")
        n_final = sum(e["n_final"] for e in manifest["points"])
        listed_not_final = set(manifest.get("not_final", [])) & {entry["run_id"] for entry in runs}
        if "not_final" in manifest and n_final != len(runs) - len(listed_not_final):
            problems.append(f"its points count {n_final} final runs but {len(runs)} runs are listed, "
                            f"{len(listed_not_final)} of them not final")
    counts = Counter(entry["run_id"] for entry in runs)
    twice = sorted(r for r, n in counts.items() if n > 1)
    if twice:
        problems.append(f"runs listed more than once: {', '.join(twice[:5])}")
    listed_parts = {entry["part"] for entry in runs}
    checksummed: dict[str, set] = {}
    for rel_path in manifest["files"]:
        pieces = rel_path.split("/")
        if len(pieces) != 3 or pieces[0] != "parts" or not _NAME.match(pieces[1]) or pieces[2] not in _PART_FILES:
            problems.append(f"files names {rel_path!r}, which is not a part file (parts/<part>/<table>.parquet)")
            continue
        checksummed.setdefault(pieces[1], set()).add(pieces[2])
    for part in sorted(listed_parts):
        absent = [f for f in _PART_FILES if f not in checksummed.get(part, set())]
        if absent:
            run = next(e["run_id"] for e in runs if e["part"] == part)
            problems.append(f"run {run} is listed in part {part}, but files holds no checksum of "
                            f"{', '.join(f'parts/{part}/{f}' for f in absent)}")
    for part in sorted(set(checksummed) - listed_parts):
        problems.append(f"files holds the checksums of part {part} but no run of it is listed (a run dropped "
                        f"from the list?)")
    unlisted = sorted(set(manifest.get("not_final", [])) - set(counts))
    if unlisted:
        problems.append(f"not_final names runs it does not list: {', '.join(unlisted[:5])}")
    return problems


def final_runs(runs: pd.DataFrame) -> pd.DataFrame:
    """The rows of ``runs`` (a frame of :func:`database.load`) whose outcomes are final: column ``final`` true,
    i.e. the run ended at rest, drained or settled (:mod:`database.schema`). Raises ValueError if ``runs`` has no
    ``final`` column (every frame the store returns has it)."""
    if not isinstance(runs, pd.DataFrame) or "final" not in runs.columns:
        raise ValueError("runs must be a frame of runs with a 'final' column, as database.load() returns")
    return runs[runs["final"].astype(bool)]


def not_final_runs(manifest: dict, runs: pd.DataFrame | None = None) -> list[str] | None:
    """Sorted run ids of a release's not-final runs: the manifest's ``not_final`` when it records them, else
    those of ``runs`` (the release's rows, :func:`database.load`) whose ``final`` is false; None when the
    manifest predates ``not_final`` and no ``runs`` are given."""
    if "not_final" in manifest:
        return sorted(manifest["not_final"])
    if runs is None:
        return None
    return sorted(runs.loc[~runs["final"].astype(bool), "run_id"].astype(str))


def _check_manifest(manifest: dict, path: Path) -> dict:
    problems = manifest_problems(manifest, path)
    if problems:
        raise IntegrityError(f"release manifest {path} contradicts itself: {'; '.join(problems)}; restore it (from "
                             f"git or a backup) and run `{verify_command(path.parent.parent)}`")
    return manifest


def read_manifest(root: str | Path, name: str) -> dict:
    """Manifest of release ``name``.

    Raises ReleaseError naming the releases that exist if it is absent, or if it has another schema version,
    and IntegrityError naming the file if it is damaged or contradicts itself (:func:`manifest_problems`).
    """
    if not isinstance(name, str) or not _NAME.match(name):
        raise ReleaseError(f"invalid release name {name!r}: release names are letters, digits, '.', '_' or '-'")
    path = releases_dir(root) / f"{name}.json"
    if not path.is_file():
        manifests, damaged = scan_releases(root)
        known = [m["name"] for m in manifests] + [f"{p.stem} (damaged)" for p in damaged]
        raise ReleaseError(f"no release {name!r} in store {Path(root)}; releases: {known or 'none'}")
    manifest = _check_manifest(read_manifest_file(path), path)
    if manifest["schema_version"] != SCHEMA_VERSION:
        raise ReleaseError(f"release {name!r} has schema version {manifest['schema_version']}, this code "
                           f"reads version {SCHEMA_VERSION}")
    return manifest


def scan_releases(root: str | Path) -> tuple[list[dict], dict[Path, str]]:
    """(manifests that can be read, oldest first by sequence then creation time; {path: what is wrong} of the
    manifests that cannot). A readable manifest may still contradict itself: see :func:`manifest_problems`."""
    folder = releases_dir(root)
    if not folder.is_dir():
        return [], {}
    manifests, damaged = [], {}
    for path in sorted(folder.glob("*.json")):
        try:
            manifests.append(read_manifest_file(path))
        except IntegrityError as exc:
            damaged[path] = str(exc)
    manifests.sort(key=lambda m: (m["sequence"], m["created_utc"], m["name"]))
    return manifests, damaged


def list_releases(root: str | Path) -> list[dict]:
    """Manifests of all releases in a store, oldest first (by sequence, then creation time). A manifest that
    cannot be read is left out with a :class:`DamagedReleaseWarning` naming it."""
    manifests, damaged = scan_releases(root)
    for message in damaged.values():
        warnings.warn(f"{message}; it is left out of the list of releases", DamagedReleaseWarning, stacklevel=2)
    return manifests


def newest_release(root: str | Path) -> dict | None:
    """Manifest of the newest release, or None if the store has none.

    When a manifest cannot be read its sequence is unknown. Sequences are numbered 0, 1, 2, ... as releases are
    made, so if the damaged manifests exactly fill the gaps in the sequences of the readable ones they are
    older and the newest readable release is the newest; otherwise IntegrityError, naming the damaged files.
    """
    manifests, damaged = scan_releases(root)
    if not damaged:
        return manifests[-1] if manifests else None
    sequences = [m["sequence"] for m in manifests]
    gaps = set(range(max(sequences) + 1)) - set(sequences) if sequences else set()
    if manifests and len(gaps) == len(damaged):
        return manifests[-1]
    files = ", ".join(str(p) for p in damaged)
    newest = f"newer than {manifests[-1]['name']!r}, the newest readable release" if manifests else "a release"
    raise IntegrityError(f"release manifest(s) {files} cannot be read, and may be {newest}, so the newest release "
                         f"is unknown: name the release to read, or restore the damaged file(s) and run "
                         f"`{verify_command(root)}` ({'; '.join(damaged.values())})")


def create_release(store, name: str, *, physics_version: int | None = None, note: str = "",
                   run_ids=None) -> dict:
    """Freeze the store's successful runs (or the runs ``run_ids``) as release ``name``; return its manifest.

    A run superseded by a run of the same experiment with a longer time limit is left out and listed in the
    manifest's ``superseded`` (:func:`drop_superseded`).
    The released runs whose ``final`` flag is false (cut by the time limit while still moving) are listed in the
    manifest's ``not_final``.

    store (Store): the store to release.
    name (str): new release name, e.g. "v0"; letters, digits, '.', '_' and '-'; never reused.
    physics_version (int | None): release only runs of this physics version. Required when the store
        holds more than one; otherwise the single version present.
    note (str): free text kept in the manifest, e.g. "development release".
    run_ids (iterable of str | None): release exactly these runs (an earlier release's and some new ones, say)
        instead of every successful run; each must be stored and successful, and all of one physics version.

    Raises ReleaseError if the name is taken or invalid, there is nothing to release or a run of ``run_ids``
    is not a stored successful run, MixedPhysicsError if the runs to release are of several physics
    versions and none was named (with ``run_ids``: if they are of several versions at all), and TypeError
    naming the argument for a ``store`` that is not a Store, a ``note`` that is not a str, ``run_ids`` that
    are not strings and a ``physics_version`` that is not an integer.
    """
    from .store import Store

    if not isinstance(store, Store):
        raise TypeError(f"store must be a database.Store (database.Store(root)), got {type(store).__name__} "
                        f"{store!r:.80}")
    if not isinstance(name, str) or not _NAME.match(name) or name == WORKING:
        raise ReleaseError(f"invalid release name {name!r:.80}: use letters, digits, '.', '_' or '-' "
                           f"(not {WORKING!r}), e.g. 'v0'")
    if not isinstance(note, str):
        raise TypeError(f"note must be a str (free text kept in the manifest), got {type(note).__name__} "
                        f"{note!r:.80}")
    physics_version = check_physics_version(physics_version)
    if run_ids is not None:
        if isinstance(run_ids, (str, bytes)) or not hasattr(run_ids, "__iter__"):
            raise TypeError(f"run_ids must be an iterable of run ids (str) or None, got {run_ids!r:.80}")
        run_ids = list(run_ids)
        odd = [r for r in run_ids if not isinstance(r, str)]
        if odd:
            raise TypeError(f"run_ids must hold run ids (str), got {odd[0]!r:.80} among them")
        if not run_ids:
            raise ReleaseError(f"run_ids is empty: a release of chosen runs needs at least one (None releases every "
                               f"successful run of store {store.root})")
    folder = releases_dir(store.root)
    if (folder / f"{name}.json").exists():
        raise ReleaseError(f"release {name!r} already exists; releases are never rewritten, choose a new name")
    existing, damaged = scan_releases(store.root)
    if damaged:
        raise IntegrityError(f"release manifest(s) {', '.join(str(p) for p in damaged)} cannot be read, so the new "
                             f"release cannot be numbered after them: restore them and run "
                             f"`{verify_command(store.root)}` first")
    selection = store.effective_runs(statuses=("ok",))
    if run_ids is not None:
        wanted = sorted(set(run_ids))
        absent = sorted(set(wanted) - set(selection["run_id"]))
        if absent:
            raise ReleaseError(f"{len(absent)} of the {len(wanted)} runs to release are not successful runs of "
                               f"store {store.root}: {', '.join(absent[:5])}{' ...' if len(absent) > 5 else ''}")
        selection = selection[selection["run_id"].isin(wanted)]
        versions = sorted({int(v) for v in selection["physics_version"]})
        if len(versions) > 1:
            raise MixedPhysicsError(f"the runs to release are of physics versions {versions}; a release holds one")
    versions = sorted({int(v) for v in selection["physics_version"]})
    if not versions:
        raise ReleaseError(f"store {store.root} holds no successful run to release")
    if physics_version is None:
        if len(versions) > 1:
            raise MixedPhysicsError(
                f"store {store.root} holds runs of physics versions {versions}; a release holds one: "
                f"name it (physics_version=..., or --physics-version on the command line)")
        physics_version = versions[0]
    selection = selection[selection["physics_version"] == physics_version]
    if selection.empty:
        raise ReleaseError(f"no successful run of physics version {physics_version}; stored versions: {versions}")

    selection, superseded = drop_superseded(selection)

    parts = sorted(set(selection["part"]))
    files = {}
    for part in parts:
        for path in sorted((store.parts_dir / part).glob("*.parquet")):
            files[path.relative_to(store.root).as_posix()] = file_digest(path)
    # successful runs in the released parts that were not asked for (run_ids) and so are not released
    released = set(selection["run_id"]) | {entry["run_id"] for entry in superseded}
    others = store.attempts()
    others = others[others["part"].isin(parts) & (others["status"] == "ok")
                    & (others["physics_version"] == physics_version) & ~others["run_id"].isin(released)]
    left_out = sorted({(r, p) for r, p in zip(others["run_id"], others["part"])})
    manifest = {
        "name": name,
        "sequence": (max(m.get("sequence", 0) for m in existing) + 1) if existing else 0,
        "created_utc": utc_now_datetime().isoformat(),
        "schema_version": SCHEMA_VERSION,
        "physics_version": physics_version,
        "engine_versions": sorted(set(map(str, selection["engine_version"]))),
        "note": note,
        "n_runs": int(len(selection)),
        "runs": [{"run_id": r, "part": p} for r, p in sorted(zip(selection["run_id"], selection["part"]))],
        "superseded": superseded,
        "left_out": [{"run_id": r, "part": p} for r, p in left_out],
        "not_final": sorted(selection.loc[~selection["final"].astype(bool), "run_id"].astype(str)),
        "fidelities": _counts(selection["fidelity"]),
        "git_commits": _counts(selection["git_commit"]),
        "points": release_points(selection),
        "files": files,
    }
    folder.mkdir(parents=True, exist_ok=True)
    _write_new_file(folder / f"{name}.json", json.dumps(manifest, indent=1, sort_keys=False) + "\n")
    return manifest


def _counts(values) -> dict:
    """{value: number of runs}, sorted by value (missing values as "unknown")."""
    counted = Counter("unknown" if v is None or (isinstance(v, float) and math.isnan(v)) else str(v) for v in values)
    return dict(sorted(counted.items()))


def release_points(runs) -> list[dict]:
    """The design points of ``runs`` (store rows): per (theta, phi, s_over_r, fidelity; s_over_r None for an
    undisturbed run) the number of runs, of final runs and the seeds, sorted."""
    points = {}
    for r in runs.itertuples(index=False):
        s_over_r = None if bool(r.no_barrier) else float(r.s_over_r)
        key = (float(r.theta), float(r.phi), s_over_r, str(r.fidelity))
        entry = points.setdefault(key, {"theta": key[0], "phi": key[1], "s_over_r": s_over_r, "fidelity": key[3],
                                        "n_runs": 0, "n_final": 0, "seeds": []})
        entry["n_runs"] += 1
        entry["n_final"] += int(bool(r.final))
        entry["seeds"].append(int(r.seed))
    for entry in points.values():
        entry["seeds"].sort()
    return [points[k] for k in sorted(points, key=lambda k: (k[0], k[1], -1.0 if k[2] is None else k[2], k[3]))]


def drop_superseded(runs):
    """``runs`` without the runs superseded by a longer run of the same experiment, and the list of those.

    Two runs are the same experiment when all their settings but the time limit ``max_time`` agree; the run
    with the longer limit supersedes the other: at one engine commit the two are the same run up to the
    shorter one's end (a run is deterministic), and past it only the longer one observed; from another commit
    it is a replicate that observed longer. Runs with equal settings (from two engine commits, say) are both
    kept, and runs of a scene without a time limit are never superseded. Returns (kept runs,
    [{"run_id", "by"}] sorted by run_id).
    """
    if runs.empty:
        return runs, []
    keys, limits = [], []
    for run_id, text in zip(runs["run_id"], runs["settings_json"]):
        settings = json.loads(text)
        limit = settings.pop("max_time", None)
        limits.append(float("inf") if limit is None else float(limit))
        # a run without a time limit is its own experiment
        keys.append(json.dumps(settings, sort_keys=True) if limit is not None else f"run {run_id}")
    key, limit = pd.Series(keys, index=runs.index), pd.Series(limits, index=runs.index)
    longest = limit.groupby(key).transform("max")
    superseded = []
    for index in runs.index[limit < longest]:
        successors = runs.loc[(key == key[index]) & (limit == longest[index]), "run_id"]
        superseded.append({"run_id": runs.at[index, "run_id"], "by": sorted(successors)})
    kept = runs[limit >= longest]
    return kept, sorted(superseded, key=lambda entry: entry["run_id"])


def _write_new_file(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` all at once, failing if ``path`` exists (even if created meanwhile)."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "w", encoding="utf-8") as handle:
        handle.write(text)
        handle.flush()
        os.fsync(handle.fileno())
    try:
        # link() refuses an existing target, so two processes releasing the same name cannot both win.
        os.link(tmp, path)
    except FileExistsError:
        raise ReleaseError(f"release {path.stem!r} already exists; choose a new name") from None
    finally:
        os.unlink(tmp)
