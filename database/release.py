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
      "files": {"parts/<part>/runs.parquet": "<sha256>", ...}
    }

A release holds every successful run stored when it was made (of one physics version), except runs
superseded by a rerun with a longer time limit (:func:`drop_superseded`), or exactly the runs it was given
(``run_ids``: an earlier release and fresh runs, as ``designkit.recommend_slit`` makes them), so a newer
release normally contains an older one. The part files it lists are never rewritten or removed, which keeps every
older release readable. ``load()`` reads the release with the highest sequence unless told otherwise.

Runs of different physics versions answer different equations and must not be pooled: making a release
from a store that holds more than one physics version requires naming the one to release.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path

import pandas as pd

from .provenance import utc_now_datetime
from .schema import SCHEMA_VERSION

__all__ = [
    "WORKING",
    "ReleaseError",
    "MixedPhysicsError",
    "create_release",
    "list_releases",
    "read_manifest",
    "newest_release",
    "sha256_file",
]

# Name under which queries read every stored run rather than a release.
WORKING = "working"

_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*$")


class ReleaseError(RuntimeError):
    """A release cannot be made, found or read as asked."""


class MixedPhysicsError(ReleaseError, ValueError):
    """Runs of more than one physics version would be pooled."""


def sha256_file(path: str | Path, chunk: int = 1 << 20) -> str:
    """Hex sha256 of a file's bytes, read in ``chunk``-byte pieces [bytes]."""
    import hashlib

    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        while block := handle.read(chunk):
            digest.update(block)
    return digest.hexdigest()


def releases_dir(root: str | Path) -> Path:
    """Folder of release manifests in a store root."""
    return Path(root) / "releases"


def read_manifest(root: str | Path, name: str) -> dict:
    """Manifest of release ``name``; raises ReleaseError naming the releases that exist if it is absent."""
    path = releases_dir(root) / f"{name}.json"
    if not path.is_file():
        known = [m["name"] for m in list_releases(root)]
        raise ReleaseError(f"no release {name!r} in store {Path(root)}; releases: {known or 'none'}")
    with open(path, encoding="utf-8") as handle:
        manifest = json.load(handle)
    if manifest.get("schema_version") != SCHEMA_VERSION:
        raise ReleaseError(f"release {name!r} has schema version {manifest.get('schema_version')}, this code "
                           f"reads version {SCHEMA_VERSION}")
    return manifest


def list_releases(root: str | Path) -> list[dict]:
    """Manifests of all releases in a store, oldest first (by sequence, then creation time)."""
    folder = releases_dir(root)
    if not folder.is_dir():
        return []
    manifests = []
    for path in folder.glob("*.json"):
        with open(path, encoding="utf-8") as handle:
            manifests.append(json.load(handle))
    return sorted(manifests, key=lambda m: (m.get("sequence", 0), m.get("created_utc", ""), m.get("name", "")))


def newest_release(root: str | Path) -> dict | None:
    """Manifest of the newest release, or None if the store has none."""
    manifests = list_releases(root)
    return manifests[-1] if manifests else None


def create_release(store, name: str, *, physics_version: int | None = None, note: str = "",
                   run_ids=None) -> dict:
    """Freeze the store's successful runs (or the runs ``run_ids``) as release ``name``; return its manifest.

    A run superseded by a run of the same experiment with a longer time limit is left out and listed in the
    manifest's ``superseded`` (:func:`drop_superseded`).

    store (Store): the store to release.
    name (str): new release name, e.g. "v0"; letters, digits, '.', '_' and '-'; never reused.
    physics_version (int | None): release only runs of this physics version. Required when the store
        holds more than one; otherwise the single version present.
    note (str): free text kept in the manifest, e.g. "development release".
    run_ids (iterable of str | None): release exactly these runs (an earlier release's and some new ones, say)
        instead of every successful run; each must be stored and successful, and all of one physics version.

    Raises ReleaseError if the name is taken or invalid, there is nothing to release or a run of ``run_ids``
    is not a stored successful run, and MixedPhysicsError if the runs to release are of several physics
    versions and none was named (with ``run_ids``: if they are of several versions at all).
    """
    if not _NAME.match(name) or name == WORKING:
        raise ReleaseError(f"invalid release name {name!r}: use letters, digits, '.', '_' or '-' "
                           f"(not {WORKING!r}), e.g. 'v0'")
    folder = releases_dir(store.root)
    if (folder / f"{name}.json").exists():
        raise ReleaseError(f"release {name!r} already exists; releases are never rewritten, choose a new name")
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
    physics_version = int(physics_version)
    selection = selection[selection["physics_version"] == physics_version]
    if selection.empty:
        raise ReleaseError(f"no successful run of physics version {physics_version}; stored versions: {versions}")

    selection, superseded = drop_superseded(selection)

    parts = sorted(set(selection["part"]))
    files = {}
    for part in parts:
        for path in sorted((store.parts_dir / part).glob("*.parquet")):
            files[path.relative_to(store.root).as_posix()] = sha256_file(path)
    existing = list_releases(store.root)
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
        "files": files,
    }
    folder.mkdir(parents=True, exist_ok=True)
    _write_new_file(folder / f"{name}.json", json.dumps(manifest, indent=1, sort_keys=False) + "\n")
    return manifest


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
