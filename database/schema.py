"""Schema of the run store: three tables, their columns, units and the schema version.

The store holds one row per DEM run in ``runs`` and two long tables keyed by ``run_id``:
``kinetic_energy`` (K(t) upstream of the barrier, article Eq. 7) and ``t_stop`` (clogging time of each of
the ten control-volume layers, article Fig. 14).

``runs`` has a fixed part, listed in :data:`RUNS_COLUMNS`, and an open part: every scalar setting or scalar
outcome that a scene reports and this module does not name becomes a column of its own, typed from its
Python value (bool, int, float or str). Such extra columns may be absent from older part files; readers
fill them with nulls. Non-scalar extras are kept as JSON in ``extra_json`` so that nothing a scene
reports is lost.

``SCHEMA_VERSION`` changes whenever a fixed column is added, removed, renamed or changes type or meaning.
A store refuses part files of another schema version (see :mod:`database.verify`). The one exception is a
*derived* column (``Column.derived`` non-empty): a fixed column that is a function of columns every part file
has, added without a new version. Part files written before it lack it and stay valid; readers fill it by its
rule (:mod:`database.store`), so every row read has it. ``final`` is one: part files from before it was added
(the shipped releases') get it from ``ended_by`` and ``status``.

Run ``python -m database schema`` for this table as Markdown.
"""

from __future__ import annotations

from dataclasses import dataclass

import pyarrow as pa

from dem.scenes.parameters import declared as _declared
from dem.scenes.slit_dam import SlitDamParameters as _SlitDamParameters

__all__ = [
    "SCHEMA_VERSION",
    "Column",
    "RUNS_COLUMNS",
    "KINETIC_ENERGY_COLUMNS",
    "T_STOP_COLUMNS",
    "TABLES",
    "SETTING_COLUMNS",
    "OUTCOME_COLUMNS",
    "PROVENANCE_COLUMNS",
    "DERIVED_COLUMNS",
    "arrow_type_of_value",
    "runs_arrow_schema",
    "check_arrow_schema",
    "schema_markdown",
]

SCHEMA_VERSION = 1


@dataclass(frozen=True)
class Column:
    """One documented column.

    name (str): column name, as in the scene's settings or result dict.
    type (pyarrow.DataType): stored type.
    unit (str): SI unit, "deg" for angles, "-" for dimensionless numbers and labels.
    description (str): what the value is.
    group (str): "identity", "setting", "outcome", "provenance" or "record".
    derived (str): for a column added after part files of this schema version were written, the rule by which
        readers fill it where a part file lacks it, in words; empty for a column every part file has.
    """

    name: str
    type: pa.DataType
    unit: str
    description: str
    group: str
    derived: str = ""


_F64 = pa.float64()
_I64 = pa.int64()
_STR = pa.string()
_BOOL = pa.bool_()
_UTC = pa.timestamp("us", tz="UTC")

def _setting_column(name: str, type_: pa.DataType) -> Column:
    """A settings column with the unit and description the scene declares (:mod:`dem.scenes.parameters`)."""
    spec = _declared(_SlitDamParameters)[name]
    return Column(name, type_, spec.unit, spec.doc, "setting")


SETTING_COLUMNS: tuple[Column, ...] = tuple(_setting_column(name, type_) for name, type_ in (
    ("theta", _F64), ("phi", _F64), ("s_over_r", _F64), ("seed", _I64), ("fidelity", _STR), ("no_barrier", _BOOL),
    ("mu_s", _F64), ("mu_r", _F64), ("r", _F64), ("W", _F64), ("H", _F64), ("barrier_thickness", _F64),
    ("dt", _F64), ("max_time", _F64), ("n_grains", _I64), ("channel_length", _F64), ("k_n", _F64)))

OUTCOME_COLUMNS: tuple[Column, ...] = (
    Column("E_m", _F64, "-", "retention efficiency (m_stop - m_base)/(m_tot - m_base), Eq. 9; NaN without barrier",
           "outcome"),
    Column("E_K", _F64, "-", "energy-breaking efficiency, Eq. 8; NaN without barrier", "outcome"),
    Column("mechanism", _STR, "-", "clogging mechanism R, P, B or I (Fig. 15); null without barrier", "outcome"),
    Column("v_f", _F64, "m/s", "front velocity before impact", "outcome"),
    Column("h_f", _F64, "m", "front height before impact", "outcome"),
    Column("Fr", _F64, "-", "Froude number v_f / sqrt(g h_f)", "outcome"),
    Column("t0", _F64, "s", "time of the first particle-barrier contact", "outcome"),
    Column("m_tot", _F64, "kg", "total released mass", "outcome"),
    Column("m_stop", _F64, "kg", "mass at rest upstream of the barrier at the end", "outcome"),
    Column("m_base", _F64, "kg", "mass that stops upstream without the barrier", "outcome"),
    Column("final", _BOOL, "-", "true when the run ended at rest, drained or settled "
           "(dem.scenes.slit_dam.FINAL_ENDINGS), so its E_m and mechanism would not change with a longer run; "
           "false when it was cut by max_time or max_steps while still moving, or failed", "outcome",
           derived="ended_by in ('rest', 'drained', 'settled') and status = 'ok'"),
)

PROVENANCE_COLUMNS: tuple[Column, ...] = (
    Column("engine_version", _STR, "-", "version of the dem package", "provenance"),
    Column("physics_version", _I64, "-",
           "dem.PHYSICS_VERSION: changes whenever the contact law, a scene's set-up, a measurement or "
           "the material map (phi to friction) changes", "provenance"),
    Column("git_commit", _STR, "-", "commit of the code that ran", "provenance"),
    Column("git_dirty", _BOOL, "-", "true if tracked files differed from that commit", "provenance"),
    Column("host", _STR, "-", "host name of the machine that ran it, with the CPU the kernels were compiled "
           "for in brackets (runs are bitwise reproducible only on the same CPU)", "provenance"),
    Column("start_utc", _UTC, "UTC", "wall-clock start", "provenance"),
    Column("end_utc", _UTC, "UTC", "wall-clock end", "provenance"),
    Column("wall_seconds", _F64, "s", "elapsed wall-clock time", "provenance"),
    Column("particle_steps", _I64, "-", "sum over steps of the number of grains integrated", "provenance"),
    Column("ended_by", _STR, "-", "how the run ended: 'rest', 'drained', 'settled' or 'max_time' (a failed run: "
           "'error', 'max_steps' or null)", "provenance"),
)

RUNS_COLUMNS: tuple[Column, ...] = (
    (Column("run_id", _STR, "-", "first 16 hex digits of sha256 over settings, engine and physics version, "
            "git commit and dirty flag", "identity"),)
    + SETTING_COLUMNS
    + OUTCOME_COLUMNS
    + PROVENANCE_COLUMNS
    + (
        Column("status", _STR, "-", "'ok' or 'failed'", "record"),
        Column("error", _STR, "-", "error text of a failed run, else null", "record"),
        Column("recorded_utc", _UTC, "UTC", "when the row was written to the store", "record"),
        Column("settings_json", _STR, "-", "JSON of every resolved setting, keys sorted; run_id hashes it", "record"),
        Column("extra_json", _STR, "-", "JSON of non-scalar result entries not stored elsewhere, or null",
               "record"),
    )
)

KINETIC_ENERGY_COLUMNS: tuple[Column, ...] = (
    Column("run_id", _STR, "-", "run this sample belongs to", "identity"),
    Column("t", _F64, "s", "simulated time", "outcome"),
    Column("K", _F64, "J", "kinetic energy upstream of the barrier plane, Eq. 7", "outcome"),
)

T_STOP_COLUMNS: tuple[Column, ...] = (
    Column("run_id", _STR, "-", "run this layer belongs to", "identity"),
    Column("layer", _I64, "-", "index of the layer in the scene's t_stop list (0 ... 9)", "identity"),
    Column("z", _F64, "m", "mid-height of the layer above the channel floor", "outcome"),
    Column("t_stop", _F64, "s", "time from t0 until the layer clogged; NaN if it never did", "outcome"),
)

#: the runs columns that part files written before them lack, and that readers fill (see module docstring)
DERIVED_COLUMNS: tuple[str, ...] = tuple(c.name for c in RUNS_COLUMNS if c.derived)

TABLES: dict[str, tuple[Column, ...]] = {
    "runs": RUNS_COLUMNS,
    "kinetic_energy": KINETIC_ENERGY_COLUMNS,
    "t_stop": T_STOP_COLUMNS,
}

# Types an open (undocumented) runs column may take, keyed by the Python type that produced it.
_EXTRA_TYPES = (_BOOL, _I64, _F64, _STR)


def arrow_type_of_value(value) -> pa.DataType | None:
    """Arrow type for a scalar Python value, or None if the value is not a storable scalar (or is None)."""
    # bool first: it is a subclass of int.
    if isinstance(value, bool):
        return _BOOL
    if isinstance(value, int):
        return _I64
    if isinstance(value, float):
        return _F64
    if isinstance(value, str):
        return _STR
    return None


def runs_arrow_schema(extra: dict[str, pa.DataType] | None = None) -> pa.Schema:
    """Arrow schema of a runs part file: the fixed columns, then ``extra`` (name -> type) sorted by name."""
    fields = [pa.field(c.name, c.type) for c in RUNS_COLUMNS]
    for name in sorted(extra or {}):
        fields.append(pa.field(name, extra[name]))
    return pa.schema(fields)


def table_arrow_schema(table: str) -> pa.Schema:
    """Arrow schema of the fixed columns of ``table`` ("runs", "kinetic_energy" or "t_stop")."""
    return pa.schema([pa.field(c.name, c.type) for c in TABLES[table]])


def check_arrow_schema(table: str, schema: pa.Schema) -> list[str]:
    """Problems that keep ``schema`` (read from a part file) from being a valid ``table`` of this version.

    Returns a list of human-readable problems; empty when the schema is valid. Fixed columns must all be
    present with their documented type (a derived column may be absent: readers fill it); ``runs`` may carry
    extra scalar columns, the long tables may not.
    Column names must also be unique ignoring case, because DuckDB resolves names case-insensitively.
    """
    problems = []
    expected = {c.name: c.type for c in TABLES[table]}
    seen_lower: dict[str, str] = {}
    for field in schema:
        low = field.name.lower()
        if low in seen_lower:
            problems.append(f"{table}: columns {seen_lower[low]!r} and {field.name!r} differ only in case")
        seen_lower[low] = field.name
        if field.name in expected:
            if not _same_type(field.type, expected[field.name]):
                problems.append(f"{table}: column {field.name!r} has type {field.type}, expected "
                                f"{expected[field.name]}")
        elif table != "runs":
            problems.append(f"{table}: unexpected column {field.name!r}")
        elif not any(_same_type(field.type, t) for t in _EXTRA_TYPES):
            problems.append(f"{table}: extra column {field.name!r} has non-scalar type {field.type}")
    names = set(schema.names)
    derived = {c.name for c in TABLES[table] if c.derived}
    for name in expected:
        if name not in names and name not in derived:
            problems.append(f"{table}: missing column {name!r}")
    return problems


def _same_type(actual: pa.DataType, expected: pa.DataType) -> bool:
    # Parquet round trips may turn string into large_string and normalise the time-zone spelling.
    if pa.types.is_timestamp(expected):
        return (pa.types.is_timestamp(actual) and actual.unit == expected.unit
                and actual.tz is not None and actual.tz.upper() in ("UTC", "ETC/UTC", "+00:00"))
    if pa.types.is_string(expected):
        return pa.types.is_string(actual) or pa.types.is_large_string(actual)
    return actual.equals(expected)


def schema_markdown() -> str:
    """The documented columns of every table as Markdown, headed by the schema version."""
    lines = [f"# Store schema, version {SCHEMA_VERSION}", ""]
    for table, columns in TABLES.items():
        lines += [f"## {table}", "", "| column | type | unit | group | description |", "| --- | --- | --- | --- | --- |"]
        lines += [f"| `{c.name}` | {c.type} | {c.unit} | {c.group} | {c.description}"
                  f"{f' (derived where a part file lacks it: {c.derived})' if c.derived else ''} |" for c in columns]
        lines.append("")
    lines.append("Extra scalar settings and outcomes reported by a scene are stored as further `runs` columns "
                 "(bool, int64, double or string); non-scalar extras go to `extra_json`.")
    return "\n".join(lines) + "\n"
