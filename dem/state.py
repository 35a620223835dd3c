"""The state of a simulation: every array and counter a run's continuation depends on, in one object.

:class:`SimulationState` is what :meth:`dem.Simulation.save_checkpoint` writes and
:meth:`dem.Simulation.load_checkpoint` restores, field by field over :func:`dataclasses.fields`, so a field
added here is checkpointed without further edits. Arrays are float64 unless noted; n grains, n_w walls,
m listed pairs. Read it (``sim.state``) for measurements without copies; change it only through
:class:`dem.Simulation`'s methods.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np


def _empty(*shape, dtype=float):
    return field(default_factory=lambda: np.zeros(shape, dtype=dtype))


@dataclass
class SimulationState:
    """Grains, walls, contact history, clock and the energy check's reference.

    Grains: x (n, 3) centres [m]; v (n, 3) velocities [m/s]; w (n, 3) angular velocities [rad/s];
    f (n, 3) total force at the last step [N]; tq (n, 3) torque at the last step [N m]; radius (n,) [m];
    mass (n,) [kg]; ids (n,) int64, never reused; next_id, the id of the next grain added; fixed (n,) bool,
    True for a fixed sphere (never moved; infinite mass in its contacts, which take the wall values);
    fixed_first_contact (n,) the time of the first force evaluation at which a free grain overlapped each fixed
    sphere [s] (inf: never, and for every free grain; kept when the grain is removed).
    Sleep (:meth:`dem.Simulation.update_sleep`): asleep (n,) bool, True for a grain that is not integrated;
    island (n,) int64, the label of a sleeping grain's island (−1 when awake); calm_since (n,) the time since
    which a grain has been below the sleep thresholds at every check [s] (inf: not calm at the last check).
    Walls: wall_type (n_w,) int64 (:data:`dem.kernels.PLANE`, :data:`dem.kernels.BOX`); wall_geom (n_w, 6)
    point and unit normal, or lower and upper corner [m]; wall_remove_at (n_w,) [s] (inf: kept);
    wxi (n, n_w, 3) tangential springs of the wall contacts [m]; wdelta (n, n_w) their overlaps at the last
    force evaluation [m] (0: no contact); wall_first_contact (n_w,) the time of the first force evaluation at
    which a grain overlapped the wall [s] (inf: never; kept when the grain is removed).
    Neighbour list: row_start (n+1,) int64 and nbr (m,) int64 (Verlet half list in CSR form); xi (m, 3)
    tangential springs of the pairs [m]; x_ref (n, 3) centres at the last list build [m]; list_valid, False
    once grains were added or removed.
    Clock: time [s]; step_count; dt, the last time step [s] (None before a run); rebuilds of the list;
    sorted_at, the step of the last sort of the grains into cell order (:meth:`dem.Simulation.sort_particles`);
    grain_steps, free grains times steps summed over the run, and awake_grain_steps, the part of them not
    asleep (their ratio is the share of the integration that sleep left).
    Removed grains: removed_mass [kg], removed_count, removed_energy (their kinetic + gravitational energy
    when removed) [J].
    Checks: started, True after the first run; n_checked, grains whose initial overlaps were checked;
    energy_floor, the lowest total energy seen (inf: no reference yet) [J]; kinetic_peak [J];
    elastic_start, elastic energy stored at the reference [J]; energy_checked_at, step of the last energy
    check; wall_overlaps_stale, True while grains or walls were added since the last step (wdelta then
    does not describe them).
    """

    x: np.ndarray = _empty(0, 3)
    v: np.ndarray = _empty(0, 3)
    w: np.ndarray = _empty(0, 3)
    f: np.ndarray = _empty(0, 3)
    tq: np.ndarray = _empty(0, 3)
    radius: np.ndarray = _empty(0)
    mass: np.ndarray = _empty(0)
    ids: np.ndarray = _empty(0, dtype=np.int64)
    fixed: np.ndarray = _empty(0, dtype=bool)
    fixed_first_contact: np.ndarray = _empty(0)
    asleep: np.ndarray = _empty(0, dtype=bool)
    island: np.ndarray = _empty(0, dtype=np.int64)
    calm_since: np.ndarray = _empty(0)
    next_id: int = 0
    wall_type: np.ndarray = _empty(0, dtype=np.int64)
    wall_geom: np.ndarray = _empty(0, 6)
    wall_remove_at: np.ndarray = _empty(0)
    wxi: np.ndarray = _empty(0, 0, 3)
    wdelta: np.ndarray = _empty(0, 0)
    wall_first_contact: np.ndarray = _empty(0)
    row_start: np.ndarray = _empty(1, dtype=np.int64)
    nbr: np.ndarray = _empty(0, dtype=np.int64)
    xi: np.ndarray = _empty(0, 3)
    x_ref: np.ndarray = _empty(0, 3)
    list_valid: bool = False
    time: float = 0.0
    step_count: int = 0
    dt: float | None = None
    rebuilds: int = 0
    sorted_at: int = 0
    grain_steps: int = 0
    awake_grain_steps: int = 0
    removed_mass: float = 0.0
    removed_count: int = 0
    removed_energy: float = 0.0
    started: bool = False
    n_checked: int = 0
    energy_floor: float = math.inf
    kinetic_peak: float = 0.0
    elastic_start: float = 0.0
    energy_checked_at: int = -(10**18)
    wall_overlaps_stale: bool = True

    @property
    def n_particles(self) -> int:
        return int(self.x.shape[0])

    def arrays(self) -> dict[str, np.ndarray]:
        """The array fields by name."""
        return {f.name: getattr(self, f.name) for f in fields(self) if isinstance(getattr(self, f.name), np.ndarray)}

    def scalars(self) -> dict:
        """The non-array fields by name (JSON-ready: int, float, bool or None)."""
        return {f.name: getattr(self, f.name) for f in fields(self)
                if not isinstance(getattr(self, f.name), np.ndarray)}

    @classmethod
    def from_parts(cls, arrays: dict, scalars: dict) -> "SimulationState":
        """The state from :meth:`arrays` and :meth:`scalars` as saved; refuses a missing or unknown field."""
        names = {f.name for f in fields(cls)}
        arrays, scalars = dict(arrays), dict(scalars)
        n = np.asarray(arrays["x"]).shape[0] if "x" in arrays else 0
        for name, make in _ADDED_LATER.items():  # fields a checkpoint of an earlier engine does not hold
            if name not in arrays and name not in scalars:
                value = make(n)
                (arrays if isinstance(value, np.ndarray) else scalars)[name] = value
        given = set(arrays) | set(scalars)
        if given != names:
            missing, unknown = sorted(names - given), sorted(given - names)
            raise ValueError(f"checkpoint state does not match this engine: missing {missing}, unknown {unknown}")
        return cls(**{k: np.array(v) for k, v in arrays.items()}, **scalars)


# fields added after checkpoints were first written, with the value that reproduces the earlier engine's run
_ADDED_LATER = {
    "asleep": lambda n: np.zeros(n, dtype=bool),
    "island": lambda n: np.full(n, -1, dtype=np.int64),
    "calm_since": lambda n: np.full(n, math.inf),
    "grain_steps": lambda n: 0,
    "awake_grain_steps": lambda n: 0,
    "sorted_at": lambda n: 0,
}
