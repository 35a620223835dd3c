"""Where designkit reads its answers and writes its fresh runs: the shipped store and the user's stores.

The *shipped store* is the repository's own ``database/store`` (:data:`database.DEFAULT_ROOT`). designkit
reads it and never writes to it. A *user store* is any other store: the one named by ``root=`` (``--root``),
or, when none is named, the default user store under the user's cache, ``$XDG_CACHE_HOME/slitdam/user_store``
(``~/.cache/slitdam/user_store`` when ``XDG_CACHE_HOME`` is unset; :func:`user_store_root`).

Fresh DEM runs made by :func:`designkit.recommend_slit` for a query outside the sampled region go to a user
store: to ``root`` when it names one, else to the default user store, which then also receives a copy of
the part files of the release the runs join (parts are immutable, so a copy is the same data, checked
against the release's sha256 on the way). The release they make there is a *fresh-run release*, recognised
by its note (:func:`is_fresh_run_release`). It is never the default of another query: without an explicit
``release``, a query reads the newest release of its store that is not a fresh-run release
(:func:`default_release`); so without ``root`` and ``release`` every query reads the shipped store's newest
release, whatever fresh runs were made before. A fresh-run release is read when a query names it
(``release="v0-dem1"``: the shipped store is searched first, then the default user store).

:func:`locate` resolves (release, root) into the store, manifest and origin of an answer: ``"shipped"`` for
the shipped store, ``"user"`` for any other, and for a fresh-run release wherever it lies (older versions of
designkit wrote them into the shipped store).
"""

from __future__ import annotations

import os
import re
import shutil
import socket
import uuid
from dataclasses import dataclass
from pathlib import Path

import database
from database.release import list_releases, read_manifest, sha256_file

__all__ = ["Located", "user_store_root", "shipped_root", "is_shipped", "is_fresh_run_release", "FRESH_RUN_NOTE",
           "default_release", "locate", "check_release_name", "check_root", "copy_release_parts",
           "WORK_DIR"]

#: how the note of a release made by recommend_slit's fresh runs begins
FRESH_RUN_NOTE = "fresh DEM runs of designkit.recommend_slit"
# the note such releases had before they were marked with FRESH_RUN_NOTE
_OLD_FRESH_RUN_NOTE = re.compile(r" and DEM runs made by recommend_slit at theta = ")
#: folder of a user store where fresh runs keep their output and checkpoints until they are stored
WORK_DIR = "designkit-work"
_RELEASE_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*$")  # database.release's rule for release names


@dataclass(frozen=True)
class Located:
    """The store an answer comes from: ``root`` (resolved), the release ``manifest`` and ``origin``
    ("shipped" or "user")."""

    root: Path
    manifest: dict
    origin: str

    @property
    def release(self) -> str:
        return self.manifest["name"]


def user_store_root() -> Path:
    """The default user store, ``$XDG_CACHE_HOME/slitdam/user_store`` (``~/.cache`` without XDG_CACHE_HOME),
    read from the environment at each call."""
    cache = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(cache) / "slitdam" / "user_store"


def shipped_root() -> Path:
    """The repository's store, resolved."""
    return Path(database.DEFAULT_ROOT).resolve()


def is_shipped(root) -> bool:
    """Whether ``root`` (None: the default) is the shipped store."""
    return root is None or Path(root).resolve() == shipped_root()


def is_fresh_run_release(manifest: dict) -> bool:
    """Whether a release was made by recommend_slit's fresh runs (by its note)."""
    note = str(manifest.get("note", ""))
    return note.startswith(FRESH_RUN_NOTE) or bool(_OLD_FRESH_RUN_NOTE.search(note))


def check_release_name(release) -> None:
    """Raise ValueError naming ``release`` unless it is None or a valid release name."""
    if release is None:
        return
    if not isinstance(release, str) or not _RELEASE_NAME.match(release):
        raise ValueError(f"release must be a release name (letters, digits, '.', '_' and '-', e.g. 'v0') or None "
                         f"for the newest, got {release!r}")


def check_root(root) -> None:
    """Raise ValueError naming ``root`` unless it is None or a store folder path: a str or os.PathLike, non-empty
    (an empty path would be the current folder) and without NUL characters."""
    if root is None:
        return
    text = os.fspath(root) if isinstance(root, (str, os.PathLike)) else None
    if not isinstance(text, str) or not text or "\0" in text:
        raise ValueError(f"root must be a store folder (a non-empty str or os.PathLike path without NUL "
                         f"characters) or None for the shipped store, got {root!r:.80}")


def default_release(root) -> dict:
    """Manifest of the newest release of the store at ``root`` that fresh runs did not make.

    Raises ReleaseError naming the store when it has no such release (and the fresh-run releases it has,
    which a query may name).
    """
    manifests = list_releases(root)
    usable = [m for m in manifests if not is_fresh_run_release(m)]
    if usable:
        return usable[-1]
    fresh = [m["name"] for m in manifests]
    if fresh:
        raise database.ReleaseError(f"store {root} holds only releases made by recommend_slit's fresh runs "
                                    f"({', '.join(fresh)}), which are never read by default: name one "
                                    f"(release=..., --release)")
    raise database.ReleaseError(f"store {root} has no release; make one with `python -m database release NAME`"
                                f"{'' if Path(root).is_dir() else ' (the folder does not exist)'}")


def locate(release: str | None = None, root=None) -> Located:
    """The store, manifest and origin of ``release`` (None: the default release, :func:`default_release`)
    in ``root`` (None: the shipped store; an explicit release name absent from it is looked for in the
    default user store too). Raises ValueError naming an invalid ``release`` or ``root``."""
    check_release_name(release)
    check_root(root)
    if root is None:
        shipped = shipped_root()
        if release is None:
            return _located(shipped, default_release(shipped))
        if (shipped / "releases" / f"{release}.json").is_file():
            return _located(shipped, read_manifest(shipped, release))
        user = user_store_root().resolve()
        if (user / "releases" / f"{release}.json").is_file():
            return _located(user, read_manifest(user, release))
        known = [m["name"] for m in list_releases(shipped)]
        mine = [m["name"] for m in list_releases(user)]
        raise database.ReleaseError(f"no release {release!r} in the shipped store {shipped} (releases: "
                                    f"{', '.join(known) or 'none'}) nor in the user store {user} (releases: "
                                    f"{', '.join(mine) or 'none'})")
    root = Path(root).resolve()
    return _located(root, default_release(root) if release is None else read_manifest(root, release))


def _located(root: Path, manifest: dict) -> Located:
    # a fresh-run release is the user's own runs wherever it lies: the shipped store of a checkout where an older
    # designkit wrote its fresh runs holds some
    shipped = root == shipped_root() and not is_fresh_run_release(manifest)
    return Located(root, manifest, "shipped" if shipped else "user")


def copy_release_parts(manifest: dict, source_root, target_root) -> int:
    """Copy the part folders that release ``manifest`` of ``source_root`` uses into the store at
    ``target_root``, checking every Parquet file against the sha256 the release recorded; return how many
    parts were copied (parts already there are checked, not copied again).

    Each part is copied into the target's ``tmp/`` and renamed into ``parts/`` at once, as the store writes
    its own parts. Raises ReleaseError naming the file when a source file or a part already in the target
    does not match the release's checksum.
    """
    source_root, target = Path(source_root), database.Store(target_root)
    target.initialise()
    files = manifest.get("files", {})
    parts = sorted({r["part"] for r in manifest["runs"]})
    host = re.sub(r"[^A-Za-z0-9.-]", "_", socket.gethostname()) or "host"
    copied = 0
    for part in parts:
        listed = {name: digest for name, digest in files.items() if name.startswith(f"parts/{part}/")}
        final = target.parts_dir / part
        if final.is_dir():
            _check_part(final, listed, target.root, manifest["name"])
            continue
        tmp = target.tmp_dir / f"copy{uuid.uuid4().hex[:8]}-{host}-{os.getpid()}-{uuid.uuid4().hex[:8]}"
        shutil.copytree(source_root / "parts" / part, tmp)
        try:
            _check_part(tmp, listed, source_root, manifest["name"], shown=source_root / "parts" / part)
            os.rename(tmp, final)
            copied += 1
        except OSError:
            if not final.is_dir():  # not another process copying the same part meanwhile
                raise
            _check_part(final, listed, target.root, manifest["name"])
        finally:
            if tmp.exists():
                shutil.rmtree(tmp)
    return copied


def _check_part(folder: Path, listed: dict, root: Path, release: str, shown: Path | None = None) -> None:
    for name, digest in listed.items():
        path = folder / Path(name).name
        if not path.is_file() or sha256_file(path) != digest:
            where = (shown or folder) / Path(name).name
            raise database.ReleaseError(f"{where} does not match the sha256 that release {release!r} recorded for "
                                        f"it; check the store with `python -m database verify --root {root}`")
