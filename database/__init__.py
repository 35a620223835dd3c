"""database: the store of slit-check dam DEM runs, its releases and the campaign runner that fills it.

>>> import database
>>> runs = database.load()                          # newest release, one row per run
>>> ke = database.load_series("kinetic_energy")     # long table run_id, t [s], K [J]
>>> old = database.load("v0")                       # an older release stays readable
>>> done = database.final_runs(runs)                # the runs whose E_m and mechanism are final

Modules: :mod:`database.schema` (columns, units, SCHEMA_VERSION), :mod:`database.store` (append-only
Parquet parts queried with DuckDB), :mod:`database.release` (named, checksummed releases),
:mod:`database.verify` (integrity check), :mod:`database.sweep` (sweep files), :mod:`database.campaign`
(runs a sweep on a process pool or a Dask cluster). Command line: ``python -m database --help``.
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from .release import (
    WORKING,
    DamagedReleaseWarning,
    IntegrityError,
    MixedPhysicsError,
    ReleaseError,
    create_release,
    final_runs,
    list_releases,
)
from .schema import SCHEMA_VERSION
from .store import DEFAULT_ROOT, DamagedPartWarning, SchemaVersionError, Store
from .verify import verify

__all__ = [
    "DEFAULT_ROOT",
    "SCHEMA_VERSION",
    "WORKING",
    "Store",
    "load",
    "load_series",
    "create_release",
    "list_releases",
    "final_runs",
    "verify",
    "ReleaseError",
    "MixedPhysicsError",
    "IntegrityError",
    "SchemaVersionError",
    "DamagedPartWarning",
    "DamagedReleaseWarning",
]


def load(release: str | None = None, *, root: str | Path | None = None, physics_version: int | None = None,
         include_failed: bool = False) -> pd.DataFrame:
    """One row per run, columns as documented in :mod:`database.schema`.

    release (str | None): release name, e.g. "v1"; None reads the newest release; "working" reads every
        run stored so far, released or not.
    root (str | Path | None): store folder; None for the repository's store (:data:`DEFAULT_ROOT`).
    physics_version (int | None): with "working", the physics version to read; required when the store
        holds several, because runs of different physics must not be pooled. With a release it must match
        the release's version.
    include_failed (bool): with "working", also return runs whose every attempt failed (their outcomes
        are null and ``error`` says why).

    Every file read is checked first: against the sha256 the release manifest recorded, and the parts the
    release names must hold exactly the runs it lists; with "working", each part against its own part.json
    (a damaged part that no release names is left out with a DamagedPartWarning naming it).

    Raises ReleaseError if the release does not exist or its name is invalid (or the store has none and
    ``release`` is None), IntegrityError (a ReleaseError) naming the file when what it would read is damaged
    or contradicts its manifest, MixedPhysicsError when the selection would mix physics versions, and
    TypeError or ValueError naming the argument for a ``root`` that is not a path or is empty, a
    ``physics_version`` that is not an integer and an ``include_failed`` that is not a bool.
    """
    return Store(root).load(release, physics_version=physics_version, include_failed=include_failed)


def load_series(name: str, release: str | None = None, *, root: str | Path | None = None,
                physics_version: int | None = None, include_failed: bool = False) -> pd.DataFrame:
    """A long table of the runs :func:`load` returns with the same arguments.

    name (str): "kinetic_energy" (columns run_id, t [s], K [J]) or "t_stop" (run_id, layer, z [m],
        t_stop [s]).
    """
    return Store(root).load_series(name, release, physics_version=physics_version, include_failed=include_failed)
