"""Scene parameters declared once: each field of a scene's parameters dataclass carries its unit, its bounds
and a one-line description, and everything else is derived from that declaration — the validation here,
the keys a sweep file may set (:mod:`database.sweep`), the units of the store's columns
(:mod:`database.schema`) and the command line's flags (:mod:`dem.scenes.cli`).

>>> from dataclasses import dataclass
>>> @dataclass(frozen=True)
... class P:
...     theta: float = setting(35.0, "deg", 0.0, 90.0, high_open=True, doc="channel slope")
>>> declared(P)["theta"].describe("theta")
'number with 0.0 <= theta < 90.0 [deg]'

Bounds that depend on other fields (a slit no wider than the channel, dt under the stability bound) stay in
the scene's ``__post_init__``.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Setting:
    """How one parameter is declared.

    unit (str): SI unit, "deg" for angles, "-" for dimensionless numbers and labels.
    low, high (float | None): bounds (None: unbounded); low_open, high_open (bool): bound excluded.
    kind (type): float, int, bool or str; choices (tuple | None): the allowed values of a label.
    doc (str): what the value is, in a few words. sweep (bool): a sweep file may set it.
    default_doc (str): how a default of None is filled, in a few words (e.g. "2/7 k_n"); empty: from the
    fidelity preset.
    """

    unit: str
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    kind: type = float
    choices: tuple | None = None
    doc: str = ""
    sweep: bool = False
    default_doc: str = ""

    def describe(self, name: str) -> str:
        """The allowed values in words, e.g. "number with 0.0 <= theta < 90.0 [deg]"."""
        unit = f" [{self.unit}]" if self.unit not in ("", "-") else ""
        if self.choices is not None:
            return f"one of {', '.join(map(str, self.choices))}"
        if self.kind is bool:
            return "true or false"
        low = f"{self.low} {'<' if self.low_open else '<='} " if self.low is not None else ""
        high = f" {'<' if self.high_open else '<='} {self.high}" if self.high is not None else ""
        kind = "integer" if self.kind is int else "number"
        return f"{kind} with {low}{name}{high}{unit}" if (low or high) else f"{kind}{unit}"

    def interval(self) -> str:
        """The bounds as an interval, e.g. "[0.0, 90.0)"."""
        lo = "-inf" if self.low is None else self.low
        hi = "inf" if self.high is None else self.high
        return f"{'(' if self.low_open or self.low is None else '['}{lo}, {hi}{')' if self.high_open or self.high is None else ']'}"

    def check(self, name: str, value) -> None:
        """Raise ValueError naming ``name`` and the allowed values unless ``value`` is one of them."""
        if self.choices is not None:
            if value not in self.choices:
                raise ValueError(f"{name} must be one of {sorted(self.choices)}, got {value!r}")
            return
        if self.kind is bool:
            if not isinstance(value, (bool, np.bool_)):
                raise ValueError(f"{name} must be true or false, got {value!r}")
            return
        if self.kind is int and (isinstance(value, bool) or not isinstance(value, (int, np.integer))):
            raise ValueError(f"{name} must be an integer in {self.interval()}, got {value!r}")
        check_range(name, value, -math.inf if self.low is None else self.low,
                    math.inf if self.high is None else self.high, self.low_open, self.high_open)


def setting(default, unit: str, low: float | None = None, high: float | None = None, *, low_open: bool = False,
            high_open: bool = False, kind: type = float, choices: tuple | None = None, doc: str = "",
            sweep: bool = False, default_doc: str = ""):
    """A dataclass field declared with its unit, bounds and description (see :class:`Setting`).

    A default of None means "filled in by the scene" (from a preset or other fields, as ``default_doc`` says)
    and is checked once filled.
    """
    return dataclasses.field(default=default, metadata={"setting": Setting(unit, low, high, low_open, high_open,
                                                                           kind, choices, doc, sweep,
                                                                           default_doc)})


def declared(cls) -> dict[str, Setting]:
    """The declared parameters of a scene's parameters class (or instance), by name, in field order."""
    return {f.name: f.metadata["setting"] for f in dataclasses.fields(cls) if "setting" in f.metadata}


def validate(params, names=None, *, allow_none: bool = True) -> None:
    """Check every declared field of ``params`` (or those in ``names``), in field order.

    A value of None passes (a field not filled yet, or one for which None means "none") unless ``allow_none``
    is false, for fields that must hold a value by the time they are checked.
    """
    specs = declared(params)
    if names is not None:
        names = (names,) if isinstance(names, str) else tuple(names)
        unknown = [name for name in names if name not in specs]
        if unknown:  # a misspelt name would otherwise go unchecked
            raise TypeError(f"not declared in {type(params).__name__}: {', '.join(unknown)}")
    for name, spec in specs.items():
        if names is not None and name not in names:
            continue
        value = getattr(params, name)
        if value is not None or not allow_none:
            spec.check(name, value)


def jsonable_settings(params) -> dict:
    """``dataclasses.asdict(params)`` as it reads back from JSON (tuples as lists, floats as floats)."""
    import json
    return json.loads(json.dumps(dataclasses.asdict(params)))


def check_range(name, value, lo, hi, lower_open=False, upper_open=False):
    """Raise ValueError naming ``name`` unless ``value`` is a finite number in the given interval."""
    # integers are finite (and a huge one would overflow math.isfinite)
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool) \
        and (isinstance(value, (int, np.integer)) or math.isfinite(value))
    if ok:
        ok = (value > lo if lower_open else value >= lo) and (value < hi if upper_open else value <= hi)
    if not ok:
        lb = "(" if lower_open else "["
        ub = ")" if upper_open else "]"
        raise ValueError(f"{name} must lie in {lb}{lo}, {hi}{ub}, got {value!r}")
