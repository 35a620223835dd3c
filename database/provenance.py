"""What makes a run what it is: the canonical form of its inputs, its run_id, and the code that ran it.

A run is identified by ``run_id``, the first 16 hex digits of sha256 over the canonical JSON of
``{"settings": ..., "engine_version": ..., "physics_version": ..., "git_commit": ..., "git_dirty": ...}``.
Two runs with the same id are the same computation, so the store and the campaign runner skip a run
whose id is already stored.

The canonical form makes the id independent of how a value happened to be spelled: keys are sorted,
tuples become lists, numpy scalars become Python numbers, and an integral float is written as an integer
(``30.0`` and ``30`` give the same id), while NaN and infinities are spelled as strings.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import math
from pathlib import Path

__all__ = [
    "RUN_ID_INPUTS",
    "canonical",
    "canonical_json",
    "compute_run_id",
    "run_id_of_result",
    "current_provenance",
    "git_state",
    "host_name",
    "utc_now_datetime",
    "parse_utc",
]

RUN_ID_INPUTS = ("engine_version", "physics_version", "git_commit", "git_dirty")
RUN_ID_LENGTH = 16  # hex digits: 64 bits, ample for the at most millions of runs a store will hold


def canonical(value):
    """``value`` rewritten into plain JSON types with a single spelling per number (see module docstring)."""
    if isinstance(value, dict):
        return {str(k): canonical(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [canonical(v) for v in value]
    if hasattr(value, "item") and callable(value.item) and getattr(value, "ndim", 1) == 0:
        value = value.item()  # numpy scalar
    elif hasattr(value, "tolist") and callable(value.tolist):
        return canonical(value.tolist())  # numpy array
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return value
    if isinstance(value, int):
        return value
    if isinstance(value, float):
        if math.isnan(value):
            return "NaN"
        if math.isinf(value):
            return "Infinity" if value > 0 else "-Infinity"
        if value.is_integer():
            return int(value)
        return value
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"cannot put {type(value).__name__} value {value!r} into a run's canonical inputs")


def canonical_json(value) -> str:
    """Canonical JSON text of ``value``: sorted keys, no spaces, canonical numbers."""
    return json.dumps(canonical(value), sort_keys=True, separators=(",", ":"), ensure_ascii=False, allow_nan=False)


def compute_run_id(settings: dict, engine_version: str, physics_version: int, git_commit: str,
                   git_dirty: bool) -> str:
    """run_id of a run: 16 hex digits of sha256 over its canonical inputs."""
    inputs = {
        "settings": settings,
        "engine_version": str(engine_version),
        "physics_version": int(physics_version),
        "git_commit": str(git_commit),
        "git_dirty": bool(git_dirty),
    }
    return hashlib.sha256(canonical_json(inputs).encode("utf-8")).hexdigest()[:RUN_ID_LENGTH]


def run_id_of_result(result: dict) -> str:
    """run_id of a scene result dict, from its "settings" and provenance entries."""
    missing = [k for k in ("settings",) + RUN_ID_INPUTS if k not in result]
    if missing:
        raise KeyError(f"result lacks the run_id inputs {missing}")
    return compute_run_id(result["settings"], *(result[k] for k in RUN_ID_INPUTS))


def git_state(path: str | Path | None = None) -> tuple[str, bool]:
    """(commit, dirty) of the code; the engine's own definition (:func:`dem.provenance.git_state`)."""
    from dem.provenance import git_state as engine_git_state

    return engine_git_state(path)


def current_provenance() -> dict:
    """Provenance of code run now from this installation: engine and physics version, git commit and dirty flag.

    The campaign runner uses it to know a point's run_id before running it; the scene reports its own
    values in its result and the store trusts those.
    """
    import dem

    commit, dirty = git_state()
    return {
        "engine_version": str(dem.__version__),
        "physics_version": int(dem.PHYSICS_VERSION),
        "git_commit": commit,
        "git_dirty": dirty,
    }


def host_name() -> str:
    """Host name of this machine with, in brackets, the CPU the kernels are compiled for
    (:func:`dem.provenance.host_name`)."""
    from dem.provenance import host_name as dem_host_name
    return dem_host_name()


def utc_now_datetime() -> _dt.datetime:
    """Current time, an aware datetime in UTC, to the microsecond (:func:`dem.provenance.utc_now` is the
    engine's ISO 8601 string, to the second)."""
    return _dt.datetime.now(_dt.timezone.utc)


def parse_utc(value) -> _dt.datetime | None:
    """An aware UTC datetime from an ISO 8601 string or a datetime; naive values are taken as UTC."""
    if value is None:
        return None
    if isinstance(value, str):
        value = _dt.datetime.fromisoformat(value.strip())
    if not isinstance(value, _dt.datetime):
        raise TypeError(f"expected an ISO 8601 time or datetime, got {value!r}")
    if value.tzinfo is None:
        return value.replace(tzinfo=_dt.timezone.utc)
    return value.astimezone(_dt.timezone.utc)
