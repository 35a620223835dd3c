"""Sweep files: which slit-dam runs a campaign should hold, written as TOML.

A sweep names a fidelity and either a grid or a list of points::

    name = "theta-series"          # optional label, shown on the progress bar
    fidelity = "standard"          # required: smoke | tiny | quick | standard | paper
    reference_s_over_r = 4.0       # optional, see below
    physics_version = 2            # optional: read every run as that version did (see below)

    [grid]                         # every combination of the listed values
    theta = [10.0, 20.0, 30.0]     # channel inclination [deg]
    phi = 30.0                     # material friction angle [deg]; a scalar is a one-value list
    s_over_r = [4, 5, 6, 10]       # slit opening over grain radius [-]
    seed = [0, 1, 2]               # grain-size dispersion seed
    max_time = 120.0               # optional overrides: dt [s], max_time [s], n_grains,
                                   # channel_length [m], mu_s, mu_r, k_n [N/m]

or, instead of ``[grid]``, one table per point::

    [[points]]
    theta = 35.0
    phi = 30.0
    s_over_r = 6.0
    seed = 0

Every barrier point needs an undisturbed run (no barrier) with the same settings except the slit; the
campaign runs it once and shares it among all openings. The reference has no slit (its ``s_over_r`` is
None), so its identity does not depend on the openings of the sweep; ``reference_s_over_r`` is still read
for older sweep files but changes nothing.

``physics_version`` (optional) gives every run the measurement settings of an earlier physics version that
this engine can make (``dem.scenes.slit_dam.MEASUREMENTS_OF_PHYSICS``: 2 or 3), so that the runs can join a
release of that version; left out, the runs are of the engine's own version (``dem.PHYSICS_VERSION``).

The point keys, their kinds, bounds and units are the slit-dam scene's parameters declared for sweeps
(:class:`dem.scenes.slit_dam.SlitDamParameters`, :mod:`dem.scenes.parameters`).

:class:`Sweep` itself holds these rules: one built in Python, ``Sweep(name=..., fidelity=..., points=[...])``,
is refused with the same SweepError as the file that says the same; :func:`parse_sweep` only decodes the
TOML and expands the grid (checking its axes, so that an error names the ``[grid]`` key).
"""

from __future__ import annotations

import itertools
import math
import numbers
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from dem.scenes.parameters import declared as _declared
from dem.scenes.presets import SLIT_DAM_PRESETS as _PRESETS
from dem.scenes.slit_dam import MEASUREMENTS_OF_PHYSICS as _MEASUREMENTS_OF_PHYSICS
from dem.scenes.slit_dam import SlitDamParameters as _SlitDamParameters

__all__ = ["FIDELITIES", "POINT_KEYS", "REQUIRED_KEYS", "Sweep", "SweepError", "parse_sweep", "load_sweep"]

#: the slit-dam scene's presets (:mod:`dem.scenes.presets`)
FIDELITIES = tuple(_PRESETS)


@dataclass(frozen=True)
class _Key:
    kind: type  # float or int
    low: float
    high: float
    low_open: bool
    unit: str
    high_open: bool = True

    def describe(self, name: str) -> str:
        low = f"{self.low} {'<' if self.low_open else '<='} " if math.isfinite(self.low) else ""
        high = f" {'<' if self.high_open else '<='} {self.high}" if math.isfinite(self.high) else ""
        kind = "integer" if self.kind is int else "number"
        return f"{kind} with {low}{name}{high}{' [' + self.unit + ']' if self.unit else ''}"


_INF = math.inf
#: the largest integer setting the store keeps (its integer columns are int64)
INT64_MAX = 2**63 - 1


def _point_keys() -> dict[str, _Key]:
    """The keys a sweep may set: the slit-dam parameters declared ``sweep=True``, with their declared kind,
    bounds and unit (:mod:`dem.scenes.parameters`)."""
    keys = {}
    for name, spec in _declared(_SlitDamParameters).items():
        if spec.sweep:
            if spec.kind is int and spec.high is None:  # the store keeps integer settings as int64
                high, high_open = INT64_MAX, False
            else:
                high, high_open = _INF if spec.high is None else spec.high, spec.high_open or spec.high is None
            keys[name] = _Key(spec.kind, -_INF if spec.low is None else spec.low, high, spec.low_open,
                              "" if spec.unit == "-" else spec.unit, high_open)
    return keys


POINT_KEYS: dict[str, _Key] = _point_keys()
REQUIRED_KEYS = ("theta", "phi", "s_over_r", "seed")
_TOP_KEYS = ("name", "fidelity", "reference_s_over_r", "physics_version", "grid", "points")


class SweepError(ValueError):
    """A sweep is malformed; the message names its source, the key and what is allowed."""


@dataclass(frozen=True)
class Sweep:
    """A validated sweep, whether parsed from a file or built in Python.

    name (str): label of the sweep.
    fidelity (str): one of :data:`FIDELITIES`.
    points (sequence of dict): barrier points, each a dict of :data:`POINT_KEYS` (at least the required ones);
        stored as a tuple of new dicts, floats as floats and integers as ints, without duplicates, in order.
    reference_s_over_r (float | None): slit opening given to the undisturbed reference runs.
    source (str): where the sweep came from (its file), named in every error.
    physics_version (int | None): the physics version whose measurement settings every run takes
        (:data:`dem.scenes.slit_dam.MEASUREMENTS_OF_PHYSICS`; e.g. 2 for runs that join a release of version 2);
        None: the engine's own (``dem.PHYSICS_VERSION``).

    Raises SweepError, naming the source, the key and the allowed values or range, for anything
    :func:`parse_sweep` would refuse in a file.
    """

    name: str
    fidelity: str
    points: tuple
    reference_s_over_r: float | None = None
    source: str = "<string>"
    physics_version: int | None = None

    def __post_init__(self):
        def fail(message):
            raise SweepError(f"{self.source}: {message}")

        if self.fidelity is None:
            fail(f"missing key 'fidelity'; allowed values: {', '.join(FIDELITIES)}")
        if self.fidelity not in FIDELITIES:
            fail(f"key 'fidelity' = {self.fidelity!r} is not allowed; allowed values: {', '.join(FIDELITIES)}")
        if not isinstance(self.name, str):
            fail("key 'name' must be a string")
        version = self.physics_version
        if version is not None and (isinstance(version, bool) or not isinstance(version, numbers.Integral)
                                    or int(version) not in _MEASUREMENTS_OF_PHYSICS):
            fail(f"key 'physics_version' = {version!r:.40} is not allowed; allowed values: "
                 f"{', '.join(map(str, sorted(_MEASUREMENTS_OF_PHYSICS)))} (the versions this engine's runs can be "
                 f"read as), or leave it out for the engine's own")
        object.__setattr__(self, "physics_version", None if version is None else int(version))
        reference = self.reference_s_over_r
        if reference is not None:
            reference = _number("key 'reference_s_over_r'", "reference_s_over_r", reference, POINT_KEYS["s_over_r"],
                                fail)
        points = _read_points(self.points, fail)
        unique, seen = [], set()
        for point in points:
            key = tuple(sorted(point.items()))
            if key not in seen:
                seen.add(key)
                unique.append(point)
        # frozen: the normalised values replace the given ones once, here
        object.__setattr__(self, "points", tuple(unique))
        object.__setattr__(self, "reference_s_over_r", reference)


def load_sweep(path: str | Path) -> Sweep:
    """Read and validate a sweep file."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise SweepError(f"{path}: cannot read the sweep file ({exc.strerror or exc})") from None
    return parse_sweep(text, source=str(path))


def parse_sweep(text: str, source: str = "<string>") -> Sweep:
    """The sweep of TOML ``text``: decoded, its grid expanded, validated by :class:`Sweep`; raise SweepError
    naming ``source`` and the offending key."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SweepError(f"{source}: not valid TOML: {exc}") from None

    def fail(message):
        raise SweepError(f"{source}: {message}")

    unknown = sorted(set(data) - set(_TOP_KEYS))
    if unknown:
        fail(f"unknown key {unknown[0]!r}; allowed top-level keys: {', '.join(_TOP_KEYS)}")
    has_grid, has_points = "grid" in data, "points" in data
    if has_grid == has_points:
        fail("give exactly one of [grid] (every combination of values) or [[points]] (a list of points)"
             + ("; both were given" if has_grid else ""))
    points = _expand_grid(data["grid"], fail) if has_grid else data["points"]
    return Sweep(name=data.get("name", Path(source).stem if source != "<string>" else "sweep"),
                 fidelity=data.get("fidelity"), points=points, reference_s_over_r=data.get("reference_s_over_r"),
                 source=source, physics_version=data.get("physics_version"))


def _expand_grid(grid, fail) -> list[dict]:
    if not isinstance(grid, dict):
        fail("[grid] must be a table of keys")
    _check_keys("[grid]", grid, fail)
    axes = {}
    for key, value in grid.items():
        values = value if isinstance(value, list) else [value]
        if not values:
            fail(f"[grid] key {key!r} is an empty list; give at least one value")
        axes[key] = [_number(f"[grid] key {key!r}", key, v, POINT_KEYS[key], fail) for v in values]
    names = list(axes)
    return [dict(zip(names, combo)) for combo in itertools.product(*(axes[n] for n in names))]


def _read_points(points, fail) -> list[dict]:
    """Each point checked by :func:`_check_keys` and :func:`_number`, as a new dict; errors name the points
    as in a sweep file, [[points]] #1, #2, ..."""
    if (not isinstance(points, Sequence) or isinstance(points, str) or not points
            or not all(isinstance(p, dict) for p in points)):
        fail("[[points]] must be a non-empty list of tables, one [[points]] header per point "
             "(points: a non-empty sequence of dicts)")
    result = []
    for number, point in enumerate(points, start=1):
        where = f"[[points]] #{number}"
        _check_keys(where, point, fail)
        result.append({k: _number(f"{where} key {k!r}", k, v, POINT_KEYS[k], fail) for k, v in point.items()})
    return result


def _check_keys(where: str, table: dict, fail) -> None:
    unknown = sorted(set(table) - set(POINT_KEYS), key=str)
    if unknown:
        fail(f"{where}: unknown key {unknown[0]!r}; allowed keys: {', '.join(POINT_KEYS)}")
    missing = [k for k in REQUIRED_KEYS if k not in table]
    if missing:
        fail(f"{where}: missing required key {missing[0]!r}; required keys: {', '.join(REQUIRED_KEYS)}")


def _number(where: str, name: str, value, spec: _Key, fail):
    """``value`` of key ``name`` checked against ``spec``, as float or int; ``where`` locates it in the file."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):  # numpy scalars too, from Python
        fail(f"{where} = {value!r} must be a {spec.describe(name)}")
    if spec.kind is int:
        if not isinstance(value, numbers.Integral) and not float(value).is_integer():
            fail(f"{where} = {value!r} must be an {spec.describe(name)}")
        value = int(value)
        finite = True
    else:
        try:
            value = float(value)
        except OverflowError:  # an integer beyond the float range
            fail(f"{where} = {value!r:.40} is out of range; allowed: {spec.describe(name)}")
        finite = math.isfinite(value)
    below = value <= spec.low if spec.low_open else value < spec.low
    above = value >= spec.high if spec.high_open else value > spec.high
    if not finite or below or above:
        fail(f"{where} = {value!r:.40} is out of range; allowed: {spec.describe(name)}")
    return value
