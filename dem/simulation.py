"""The scripting interface of the engine: :class:`Simulation`.

A simulation holds spheres, walls (infinite planes and axis-aligned boxes, each removable at a given time and
movable between runs) and one contact law; ``run`` advances it in chunks of steps executed entirely in numba
(:func:`dem.kernels.advance`), handing control back to Python between chunks for progress reports,
observables, stop rules and the energy check. Its whole state is one :class:`dem.state.SimulationState`
(``sim.state``), which a checkpoint saves and restores whole.

Units are SI: metres, seconds, kilograms, newtons; angles in radians inside the engine.
"""
from __future__ import annotations

import json
import math
import zipfile
from dataclasses import asdict
from pathlib import Path
from typing import Callable

import numba
import numpy as np

from . import kernels
from .contact import ContactParameters, _finite, _positive
from .errors import SimulationError
from .kernels import build_cells, build_half_list, carry_history
from .state import SimulationState

CHECKPOINT_FORMAT = 2
MIN_MASS = 1e-100  # [kg]: the lightest grain whose contact frequencies stay inside double precision


def _number(value) -> bool:
    """A real number (not a bool), NaN excluded, infinities allowed."""
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool) \
        and not math.isnan(value)


def _vector3(value) -> np.ndarray | None:
    """``value`` as three finite floats, or None if it is not that."""
    try:
        v = np.asarray(value, dtype=float)
    except (TypeError, ValueError, OverflowError):
        return None
    return v if v.shape == (3,) and np.all(np.isfinite(v)) else None


def _cube(radius: float) -> float:
    """radius³ by the C library's pow (Python's float power), inf where it overflows, as numpy's would be."""
    try:
        return radius**3
    except OverflowError:
        return math.inf


def check_threads(threads) -> None:
    """Refuse a thread count that numba cannot run: None (numba's setting) or an integer in [1, cores]."""
    if threads is None:
        return
    limit = numba.config.NUMBA_NUM_THREADS
    if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) or not 1 <= threads <= limit:
        raise ValueError(f"threads must be an integer in [1, {limit}] (this machine's cores) or None, "
                         f"got {threads!r}")
#: the constructor's settings, saved with every checkpoint beside the state
SETTINGS = ("skin", "time_step_fraction", "initial_overlap_tolerance", "energy_tolerance", "threads",
            "parallel_threshold", "energy_check_steps", "sleep_speed", "sleep_duration", "sort_interval")


class Simulation:
    """Frictional spheres with rolling resistance between fixed walls, under gravity.

    Parameters
    ----------
    gravity : (gx, gy, gz) [m/s²]; for a channel inclined by θ: (g sin θ, 0, −g cos θ).
    skin : Verlet skin [m]; default a quarter of the mean diameter of the first spheres added.
    time_step_fraction : f in dt = f · t_c when ``run`` is called without ``dt`` [-].
    initial_overlap_tolerance : largest overlap at the start of a run, as a fraction of the radius [-].
    threads : numba threads for this run (default: numba's setting); parallel_threshold : fewest grains for
        which the threaded kernels are used [-].
    energy_tolerance : the run stops when the total energy (kinetic, gravitational and elastic, with the
        energy of removed grains) rises above its value at the start, or its lowest value since, by more
        than this fraction of its scale (peak kinetic energy + elastic energy at the start + M g r) [-].
        Walls do no work while a run lasts (they move only between runs), so no physical process here can add
        energy; a scene that moves walls to load the grains switches the check off (``math.inf``).
    sleep_speed [m/s], sleep_duration [s] : sleeping grains, off unless both are given. After every chunk of
        steps (:meth:`update_sleep`), a free grain whose speed and whose r |ω| have stayed below
        ``sleep_speed`` at every check for at least ``sleep_duration`` is calm; an island of grains (grains
        linked by contacts; walls and fixed spheres do not link) falls asleep when every grain in it is calm.
        A sleeping grain is not integrated (v = ω = 0, force and torque zeroed) and its contacts with sleeping
        grains, fixed spheres and walls are not evaluated (their history is kept as it was); a contact with an
        awake grain wakes its whole island at the end of that step, and moving or removing a wall wakes every
        grain. Nothing sleeps before the last wall removal. Off, a run is bitwise that of an engine without
        sleep.
    sort_interval : steps between two sorts of the grains into the neighbour search's cell order
        (:meth:`sort_particles`), checked at the start of every chunk of steps; None (default) never sorts. Grains
        that touch lie close in memory once sorted, which makes a dense deposit cheaper per step. It changes
        the order of the sums, so a sorted run is not bitwise the unsorted one (it is bitwise reproducible,
        for any thread count, and across a checkpoint).

    Examples
    --------
    >>> sim = Simulation(gravity=(0.0, 0.0, -9.81))
    >>> sim.set_contact(k_n=1e6, restitution=0.5, mu_s=0.5, mu_r=0.05)
    >>> sim.add_plane(point=(0, 0, 0), normal=(0, 0, 1))
    >>> sim.add_spheres([[0.0, 0.0, 0.2]], radii=0.05, density=2500.0)
    >>> sim.run(0.5)
    """

    def __init__(self, gravity=(0.0, 0.0, -9.81), *, skin: float | None = None, time_step_fraction: float = 0.05,
                 initial_overlap_tolerance: float = 0.01, energy_tolerance: float = 0.05,
                 threads: int | None = None, parallel_threshold: int = 2000,
                 sleep_speed: float | None = None, sleep_duration: float | None = None,
                 sort_interval: int | None = None):
        try:
            g = np.asarray(gravity, dtype=float)
        except (TypeError, ValueError):
            g = np.zeros(0)
        if g.shape != (3,) or not np.all(np.isfinite(g)):
            raise ValueError(f"gravity must be three finite numbers [m/s²], got {gravity!r}")
        if skin is not None:
            _positive("skin", skin)
        if not (_finite(time_step_fraction) and 0.0 < time_step_fraction <= 0.5):
            raise ValueError(f"time_step_fraction must lie in (0, 0.5], got {time_step_fraction!r}")
        if not (_finite(initial_overlap_tolerance) and 0.0 <= initial_overlap_tolerance <= 1.0):
            raise ValueError(f"initial_overlap_tolerance must lie in [0, 1] (a fraction of the radius), got "
                             f"{initial_overlap_tolerance!r}")
        if not (_number(energy_tolerance) and energy_tolerance > 0.0):
            raise ValueError(f"energy_tolerance must be a number > 0 (math.inf switches the energy check off), "
                             f"got {energy_tolerance!r}")
        check_threads(threads)
        if isinstance(parallel_threshold, bool) or not isinstance(parallel_threshold, (int, np.integer)) \
                or parallel_threshold < 0:
            raise ValueError(f"parallel_threshold must be an integer >= 0 (grains), got {parallel_threshold!r}")
        if (sleep_speed is None) != (sleep_duration is None):
            raise ValueError(f"sleep_speed and sleep_duration must be given together (both None: no sleep), got "
                             f"sleep_speed = {sleep_speed!r}, sleep_duration = {sleep_duration!r}")
        if sleep_speed is not None:
            _positive("sleep_speed", sleep_speed)
            if not (_finite(sleep_duration) and sleep_duration >= 0.0):
                raise ValueError(f"sleep_duration must be a finite time >= 0 [s], got {sleep_duration!r}")
        if sort_interval is not None and (isinstance(sort_interval, bool) or not isinstance(
                sort_interval, (int, np.integer)) or sort_interval < 1):
            raise ValueError(f"sort_interval must be an integer >= 1 (steps) or None (never sort), "
                             f"got {sort_interval!r}")
        self.gravity = g
        self.skin = skin
        self.time_step_fraction = float(time_step_fraction)
        self.initial_overlap_tolerance = float(initial_overlap_tolerance)
        self.energy_tolerance = float(energy_tolerance)
        self.threads = threads
        self.parallel_threshold = int(parallel_threshold)
        self.sleep_speed = None if sleep_speed is None else float(sleep_speed)
        self.sleep_duration = None if sleep_duration is None else float(sleep_duration)
        self.sort_interval = None if sort_interval is None else int(sort_interval)
        self.contact = ContactParameters().resolved()
        self.energy_check_steps = 500
        self.state = SimulationState()

    # ------------------------------------------------------------------ setup
    def set_contact(self, **params) -> ContactParameters:
        """Set the contact law; keywords as :class:`ContactParameters` (unknown names are refused)."""
        known = set(ContactParameters.__dataclass_fields__)
        unknown = set(params) - known
        if unknown:
            raise TypeError(f"unknown contact parameter(s) {sorted(unknown)}; allowed: {sorted(known)}")
        self.contact = ContactParameters(**params).resolved()
        return self.contact

    def add_spheres(self, positions, radii, density, velocities=None, angular_velocities=None, *,
                    fixed=False) -> np.ndarray:
        """Add spheres; returns their ids.

        positions : (n, 3) [m]; radii : scalar or (n,) [m] > 0; density : scalar or (n,) [kg/m³] > 0;
        velocities, angular_velocities : (n, 3) [m/s], [rad/s], default zero.
        fixed : bool, scalar or (n,): fixed spheres never move (a barrier built of spheres). Their contacts with
        grains act as wall contacts do (m_eff = the grain's mass, the wall values of restitution, μ_s,w and
        μ_r,w); two fixed spheres never interact, and a fixed sphere touches no wall, so it costs nothing per
        step beyond its contacts with grains. Their force (``forces``) is their weight plus what the grains exert
        on them. They must be given at rest (no velocities).
        """
        try:
            x = np.array(positions, dtype=float, ndmin=2)
        except (TypeError, ValueError):
            raise ValueError(f"positions must be numbers of shape (n, 3) [m], got {positions!r:.80}") from None
        if x.size == 0:
            return np.zeros(0, dtype=np.int64)  # nothing to add: the state (and the skin) stay as they are
        if x.ndim != 2 or x.shape[1] != 3:
            raise ValueError(f"positions must have shape (n, 3), got {np.shape(positions)}")
        n = x.shape[0]

        def per_sphere(name, value, shape):
            try:
                arr = np.asarray(value, dtype=float)
            except (TypeError, ValueError):
                raise ValueError(f"{name} must be numbers, a scalar or of shape {shape}, got {value!r:.80}") from None
            try:
                return np.broadcast_to(arr, shape).copy()
            except ValueError:
                raise ValueError(f"{name} must be a scalar or have shape {shape} for {n} spheres, "
                                 f"got shape {arr.shape}") from None

        if isinstance(fixed, (bool, np.bool_)):
            fix = np.full(n, bool(fixed))
        else:
            fix = np.asarray(fixed)
            if fix.dtype != bool or fix.shape != (n,):
                raise ValueError(f"fixed must be True, False or a bool array of shape ({n},), got {fixed!r:.80}")
            fix = fix.copy()
        r = per_sphere("radii", radii, (n,))
        rho = per_sphere("density", density, (n,))
        v = np.zeros((n, 3)) if velocities is None else per_sphere("velocities", velocities, (n, 3))
        w = np.zeros((n, 3)) if angular_velocities is None else per_sphere("angular_velocities", angular_velocities,
                                                                             (n, 3))
        for name, arr in (("positions", x), ("velocities", v), ("angular_velocities", w)):
            if not np.all(np.isfinite(arr)):
                bad = int(np.argwhere(~np.isfinite(arr))[0, 0])
                raise ValueError(f"{name} must be finite; NaN or inf at sphere {bad}")
        for name, arr in (("velocities", v), ("angular_velocities", w)):
            if np.any(arr[fix] != 0.0):
                bad = int(np.flatnonzero(fix & np.any(arr != 0.0, axis=1))[0])
                raise ValueError(f"{name} of a fixed sphere must be zero, got {arr[bad]} at sphere {bad}")
        if not np.all(np.isfinite(r)) or np.any(r <= 0.0):
            bad = int(np.argmax(~np.isfinite(r) | (r <= 0.0)))
            raise ValueError(f"radii must be finite and > 0 [m], got {r[bad]!r} at sphere {bad}")
        if not np.all(np.isfinite(rho)) or np.any(rho <= 0.0):
            bad = int(np.argmax(~np.isfinite(rho) | (rho <= 0.0)))
            raise ValueError(f"density must be finite and > 0 [kg/m³], got {rho[bad]!r} at sphere {bad}")
        with np.errstate(over="ignore", under="ignore"):
            # r³ by the C library's pow, one radius at a time, as numpy's own loop computes it on CPUs without
            # AVX-512: with AVX-512 numpy takes a vectorised pow that can differ in the last bit, and a mass one
            # bit off makes a chaotic flow another realization. glibc's pow has CPU variants of its own (another
            # on CPUs without FMA and AVX2), so masses agree across CPUs with FMA and AVX2 and one glibc
            cubes = np.fromiter((_cube(radius) for radius in r.tolist()), dtype=float, count=len(r))
            mass = rho * 4.0 / 3.0 * math.pi * cubes
        # below 1e-100 kg the contact's frequencies overflow double precision: no grain is that light
        ok = np.isfinite(mass) & (mass >= MIN_MASS)
        if not np.all(ok):
            bad = int(np.argmax(~ok))
            raise ValueError(f"radii and density must give a finite mass >= {MIN_MASS:g} kg: radius {r[bad]!r} m "
                             f"and density {rho[bad]!r} kg/m³ give {mass[bad]!r} at sphere {bad}")
        ids = np.arange(self.state.next_id, self.state.next_id + n, dtype=np.int64)
        self.state.next_id += n
        self.state.x = np.vstack([self.state.x, x])
        self.state.v = np.vstack([self.state.v, v])
        self.state.w = np.vstack([self.state.w, w])
        self.state.f = np.vstack([self.state.f, mass[:, None] * self.gravity[None, :]])
        self.state.tq = np.vstack([self.state.tq, np.zeros((n, 3))])
        self.state.radius = np.concatenate([self.state.radius, r])
        self.state.mass = np.concatenate([self.state.mass, mass])
        self.state.ids = np.concatenate([self.state.ids, ids])
        self.state.fixed = np.concatenate([self.state.fixed, fix])
        self.state.fixed_first_contact = np.concatenate([self.state.fixed_first_contact, np.full(n, math.inf)])
        self.state.asleep = np.concatenate([self.state.asleep, np.zeros(n, dtype=bool)])
        self.state.island = np.concatenate([self.state.island, np.full(n, -1, dtype=np.int64)])
        self.state.calm_since = np.concatenate([self.state.calm_since, np.full(n, math.inf)])
        nw = self.state.wall_type.shape[0]
        self.state.wxi = np.concatenate([self.state.wxi, np.zeros((n, nw, 3))])
        self.state.wdelta = np.concatenate([self.state.wdelta, np.zeros((n, nw))])
        self.state.x_ref = np.vstack([self.state.x_ref, x])
        self.state.list_valid = False
        self.state.energy_floor = math.inf  # new grains bring their own energy: the check takes a new reference
        self.state.wall_overlaps_stale = True
        if self.skin is None:
            self.skin = 0.25 * 2.0 * float(np.mean(r))
        return ids

    def add_plane(self, point, normal, *, remove_at: float | None = None) -> int:
        """Add an infinite one-sided plane through ``point`` [m]; grains live on the side ``normal`` points to.

        remove_at : time [s] after which the wall no longer acts (a gate); None keeps it.
        Returns the wall index.
        """
        p, nrm = _vector3(point), _vector3(normal)
        if p is None or nrm is None:
            raise ValueError(f"point and normal must be three finite numbers each [m], got {point!r:.60}, "
                             f"{normal!r:.60}")
        length = float(np.linalg.norm(nrm))
        if length == 0.0:
            raise ValueError("normal must not be the zero vector")
        return self._add_wall(kernels.PLANE, np.concatenate([p, nrm / length]), remove_at)

    def add_box(self, lower, upper, *, remove_at: float | None = None) -> int:
        """Add a fixed axis-aligned box from corner ``lower`` to corner ``upper`` [m]; returns the wall index.

        Grains are repelled from its faces, edges and corners along the line from the closest point.
        """
        lo, hi = _vector3(lower), _vector3(upper)
        if lo is None or hi is None:
            raise ValueError(f"lower and upper must be three finite numbers each [m], got {lower!r:.60}, "
                             f"{upper!r:.60}")
        if np.any(hi <= lo):
            raise ValueError(f"upper must exceed lower on every axis, got lower={lo}, upper={hi}")
        return self._add_wall(kernels.BOX, np.concatenate([lo, hi]), remove_at)

    def _add_wall(self, kind: int, geom: np.ndarray, remove_at) -> int:
        if remove_at is not None and not _finite(remove_at):
            raise ValueError(f"remove_at must be a finite time [s] or None, got {remove_at!r}")
        self.state.wall_type = np.append(self.state.wall_type, kind).astype(np.int64)
        self.state.wall_geom = np.vstack([self.state.wall_geom, geom[None, :]])
        removal = math.inf if remove_at is None else float(remove_at)
        self.state.wall_remove_at = np.append(self.state.wall_remove_at, removal)
        self.state.wall_first_contact = np.append(self.state.wall_first_contact, math.inf)
        n = self.n_particles
        self.state.wxi = np.concatenate([self.state.wxi, np.zeros((n, 1, 3))], axis=1)
        self.state.wdelta = np.concatenate([self.state.wdelta, np.zeros((n, 1))], axis=1)
        self.state.wall_overlaps_stale = True
        self.state.energy_floor = math.inf  # a wall added on grains stores energy: the check takes a new reference
        return int(self.state.wall_type.shape[0] - 1)

    def move_plane(self, index: int, point) -> None:
        """Move plane ``index`` (its normal kept) to pass through ``point`` [m], between runs.

        A wall moves only between calls of :meth:`run`, never inside one: it carries no velocity, so its
        dashpot sees it as fixed, and the energy check (which assumes fixed walls) must be off
        (``energy_tolerance=math.inf``) when moving walls load the grains.
        """
        self._check_wall(index, kernels.PLANE, "move_plane")
        p = _vector3(point)
        if p is None:
            raise ValueError(f"point must be three finite numbers [m], got {point!r}")
        self.state.wall_geom[index, :3] = p
        self.wake_all()

    def move_box(self, index: int, lower, upper) -> None:
        """Move box ``index`` to span corner ``lower`` to corner ``upper`` [m], between runs (see
        :meth:`move_plane`)."""
        self._check_wall(index, kernels.BOX, "move_box")
        lo, hi = _vector3(lower), _vector3(upper)
        if lo is None or hi is None:
            raise ValueError("lower and upper must be three finite numbers each [m]")
        if np.any(hi <= lo):
            raise ValueError(f"upper must exceed lower on every axis, got lower={lo}, upper={hi}")
        self.state.wall_geom[index, :3] = lo
        self.state.wall_geom[index, 3:] = hi
        self.wake_all()

    def _check_wall(self, index, kind: int, method: str) -> None:
        n_walls = self.state.wall_type.shape[0]
        if isinstance(index, bool) or not isinstance(index, (int, np.integer)) or not 0 <= index < n_walls:
            raise ValueError(f"index must be a wall index in [0, {n_walls - 1}], got {index!r}")
        if self.state.wall_type[index] != kind:
            raise ValueError(f"{method}: wall {index} is a {self.walls[index]['kind']}")

    def remove_particles(self, mask) -> int:
        """Remove the grains where ``mask`` is True (e.g. those past the channel end); returns how many.

        Their mass is added to ``removed_mass``; contact history of the remaining grains is kept.
        """
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != (self.n_particles,):
            raise ValueError(f"mask must have shape ({self.n_particles},), got {mask.shape}")
        count = int(mask.sum())
        if count == 0:
            return 0
        self.state.removed_energy += self._energy_of(mask)
        self.state.removed_mass += float(self.state.mass[mask].sum())
        self.state.removed_count += count
        self._reorder(np.flatnonzero(~mask))
        return count

    def sort_particles(self) -> None:
        """Put the grains in the cell order of the neighbour search (cells 2 r_max + skin wide, ordered along x,
        then y, then z; within a cell by index): free grains first, then the fixed spheres, and the grains
        added since the last run, whose overlaps are not checked yet, last in their order. Every per-grain
        array, the contact history and the wall contacts follow their grain; ids do not change."""
        st = self.state
        if self.n_particles < 2 or self.skin is None:
            return
        checked = st.n_checked
        x = st.x[:checked]
        cell_list = build_cells(x, 2.0 * float(st.radius[:checked].max()) + float(self.skin), 1)[4] \
            if checked else np.zeros(0, dtype=np.int64)
        fixed = st.fixed[cell_list]
        order = np.concatenate([cell_list[~fixed], cell_list[fixed], np.arange(checked, self.n_particles)])
        self._reorder(order.astype(np.int64))
        st.sorted_at = st.step_count

    def _reorder(self, keep: np.ndarray) -> None:
        """Keep the grains ``keep`` (old indices, int64), in that order, with their state and contact history."""
        if not self.state.list_valid and self.state.started:
            self._rebuild_list()  # index the history by the current grain order before it is compacted
        self.state.n_checked = int(np.sum(keep < self.state.n_checked))
        old_row_start, old_nbr, old_xi = self.state.row_start, self.state.nbr, self.state.xi
        for name in ("x", "v", "w", "f", "tq", "radius", "mass", "ids", "fixed", "fixed_first_contact", "asleep",
                     "island", "calm_since", "wxi", "wdelta", "x_ref"):
            setattr(self.state, name, np.ascontiguousarray(getattr(self.state, name)[keep]))
        asleep = self.state.asleep
        if asleep.any():  # island labels index a per-grain array: keep them below the new grain count
            self.state.island[asleep] = np.unique(self.state.island[asleep], return_inverse=True)[1]
        if self.state.list_valid:
            row_start, nbr = build_half_list(self.state.x, self.state.radius, self.state.fixed, self.skin)
            self.state.xi = carry_history(row_start, nbr, old_row_start, old_nbr, old_xi, keep.astype(np.int64))
            self.state.row_start, self.state.nbr = row_start, nbr
            self.state.x_ref[:] = self.state.x

    # ------------------------------------------------------------------ time step
    @property
    def contact_duration(self) -> float:
        """Damped duration t_c [s] of the shortest contact (lightest particle–particle pair, or particle–wall)."""
        return self.contact.contact_duration(self._lightest_mass())

    @property
    def time_step_bound(self) -> float:
        """Stability bound [s] of the explicit scheme with damping (:meth:`ContactParameters.time_step_bound`)."""
        return self.contact.time_step_bound(self._lightest_mass())

    def _lightest_mass(self) -> float:
        """Mass [kg] of the lightest free grain, which sets the shortest contact: a fixed sphere's own mass enters
        no contact (its contacts take the grain's mass), so it counts only when every sphere is fixed."""
        self._require_particles()
        free = ~self.state.fixed
        mass = self.state.mass[free] if free.any() else self.state.mass
        return float(mass.min())

    def default_time_step(self) -> float:
        """dt = time_step_fraction · t_c [s]; for an overdamped contact (the clamped law below c ≈ 0.135 has
        ζ > 1 and no finite t_c) the undamped half-period π/ω0 of the lightest pair stands for t_c."""
        t_c = self.contact_duration
        if not math.isfinite(t_c):
            m = self._lightest_mass()
            t_c = math.pi / math.sqrt(self.contact.k_n / (m / 2.0))  # the lightest pair: the shorter one
        return self.time_step_fraction * t_c

    def _require_particles(self):
        if self.n_particles == 0:
            raise ValueError("the simulation holds no spheres: add_spheres first")

    def _check_dt(self, dt: float) -> float:
        bound = self.time_step_bound
        if not (_finite(dt) and 0.0 < dt <= bound):
            raise ValueError(f"dt must lie in (0, {bound:.4g}] s (stability bound 2 (sqrt(1 + 4ζ²) − 2ζ)/ω of the "
                             f"lightest pair's damped spring), got {dt!r}")
        return float(dt)

    # ------------------------------------------------------------------ running
    def run(self, duration: float, dt: float | None = None, *, chunk_steps: int = 500,
            callback: Callable[["Simulation"], bool | None] | None = None) -> int:
        """Advance by ``duration`` [s] in steps of ``dt`` [s] (default ``default_time_step()``).

        The steps run in chunks of ``chunk_steps``; after each chunk ``callback(sim)`` is called, and a true
        return value stops the run. Returns the number of steps done. Raises :class:`SimulationError` (with
        the step, grain and value) on NaN, on an overlap beyond ``max_overlap_fraction`` or on energy growth
        (:attr:`energy_tolerance`); the state is then left as it was at the end of the failing step.
        """
        return self._run(duration, dt, chunk_steps, callback, None)

    def profile(self, duration: float, dt: float | None = None) -> dict[str, float]:
        """Advance by ``duration`` [s] as :meth:`run` does, timing each kernel the stepping loop calls.

        The loop :func:`dem.kernels.advance` runs as Python over the same compiled kernels
        (:func:`dem.profiling.timed_driver`), so the state it reaches is bitwise that of :meth:`run`; Python
        adds a few µs per kernel call. Returns wall seconds per kernel name, summed over the steps.
        """
        from .profiling import timed_driver
        seconds: dict[str, float] = {}
        self._run(duration, dt, 10**9, None,
                  lambda threaded, sleeping: timed_driver(kernels.advance.pick(threaded, sleeping), seconds))
        return seconds

    def _run(self, duration, dt, chunk_steps, callback, make_driver) -> int:
        if not (_finite(duration) and duration >= 0.0):
            raise ValueError(f"duration must be a finite time >= 0 [s], got {duration!r}")
        if not (isinstance(chunk_steps, (int, np.integer)) and chunk_steps >= 1):
            raise ValueError(f"chunk_steps must be an integer >= 1, got {chunk_steps!r}")
        if self.n_particles == 0:
            self.state.time += duration
            return 0
        dt = self._check_dt(self.default_time_step() if dt is None else dt)
        st = self.state
        st.dt = dt
        if self.threads is not None:
            check_threads(self.threads)
            numba.set_num_threads(int(self.threads))
        if not st.list_valid:
            self._rebuild_list()
        if st.n_checked < self.n_particles:
            self._check_initial_overlaps(st.n_checked)
        st.n_checked = self.n_particles
        st.started = True
        if not math.isfinite(st.energy_floor):
            # the reference of the energy check is the state at the start, so that a gain in the first
            # energy_check_steps steps is seen too
            st.energy_floor = self.total_energy() + st.removed_energy
            # the elastic energy stored at the start belongs to the scale too (a grain released from an overlap)
            st.elastic_start = st.energy_floor - st.removed_energy - self._energy_of(
                np.ones(self.n_particles, dtype=bool))
        total = int(round(duration / dt))
        cp = self.contact.as_array()
        err = np.zeros(4, dtype=np.int64)
        errval = np.zeros(1)
        done_total = 0
        threaded = self._use_threads()
        n_chunks = numba.get_num_threads() if threaded else 1
        sleeping = self.sleep_speed is not None
        advance = kernels.advance.pick(threaded, sleeping) if make_driver is None else make_driver(threaded, sleeping)
        while done_total < total:
            k = min(chunk_steps, total - done_total)
            if self.sort_interval is not None and st.step_count - st.sorted_at >= self.sort_interval:
                self.sort_particles()
            inv_m, inv_I = self._inverse_masses()  # per chunk: a callback (or the sort) may have moved grains
            done, st.row_start, st.nbr, st.xi, rebuilds, awake_steps = advance(
                st.x, st.v, st.w, st.f, st.tq, st.radius, st.mass, inv_m, inv_I, st.asleep, st.island,
                st.calm_since, self.gravity, cp, st.wall_type, st.wall_geom, st.wall_remove_at, st.wxi,
                st.wdelta, st.wall_first_contact, st.fixed_first_contact, st.row_start, st.nbr, st.xi,
                st.x_ref, float(self.skin), st.time, dt, k, st.step_count, n_chunks, err, errval)
            st.rebuilds += rebuilds
            st.grain_steps += done * int(np.count_nonzero(~st.fixed))
            st.awake_grain_steps += int(awake_steps)
            st.wall_overlaps_stale = False
            st.step_count += done
            st.time += done * dt
            done_total += done
            if err[0] != 0:
                self._raise_kernel_error(err, errval)
            self._check_energy()
            if sleeping:
                self.update_sleep()
            if callback is not None and callback(self):
                break
        return done_total

    def update_sleep(self) -> int:
        """Put calm islands to sleep (the rule in the class docstring); returns how many grains sleep after it.

        Called by :meth:`run` after every chunk of steps when sleep is on. A grain is calm at this check when its
        speed and r |ω| are below ``sleep_speed`` [m/s] (a sleeping grain is calm); ``calm_since`` keeps the
        time since which it has been calm at every check. Islands are the connected groups of the contact graph
        of the free grains (pairs of the neighbour list whose spheres overlap). An island sleeps when each of
        its grains has been calm for at least ``sleep_duration`` [s]; its grains get one label (``island``),
        and those falling asleep now lose their velocity, spin, force and torque (kinetic energy below that of
        ``sleep_speed`` per grain, removed, never added). A sleeping grain in an island that is no longer
        wholly calm is woken (the stepping loop wakes islands on contact first, so this is a safeguard).
        """
        if self.sleep_speed is None:
            raise ValueError("sleep is off: give Simulation(sleep_speed=..., sleep_duration=...) to use it")
        st = self.state
        n = self.n_particles
        removals = st.wall_remove_at[np.isfinite(st.wall_remove_at)]
        if n == 0 or not st.list_valid or (removals.size and st.time <= removals.max()):
            return int(st.asleep.sum())
        free = ~st.fixed
        speed2 = np.einsum("ij,ij->i", st.v, st.v)
        spin2 = np.einsum("ij,ij->i", st.w, st.w) * st.radius ** 2
        limit2 = self.sleep_speed ** 2
        calm = free & (st.asleep | ((speed2 < limit2) & (spin2 < limit2)))
        st.calm_since = np.where(calm, np.minimum(st.calm_since, st.time), math.inf)
        tolerance = 1e-9 * max(1.0, abs(st.time))  # a clock that sums steps
        ready = calm & (st.time - st.calm_since >= self.sleep_duration - tolerance)
        labels = self._islands()
        unready = np.zeros(n, dtype=bool)
        unready[labels[free & ~ready]] = True
        sleeps = free & ~unready[labels]
        falls = sleeps & ~st.asleep
        for name in ("v", "w", "f", "tq"):
            getattr(st, name)[falls] = 0.0
        st.asleep[:] = sleeps
        st.island[:] = np.where(sleeps, labels, -1)
        return int(sleeps.sum())

    def _islands(self) -> np.ndarray:
        """(n,) int64 label of each grain's island: connected groups of free grains in contact (fixed spheres
        and walls link nothing; a fixed sphere is an island of its own)."""
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import connected_components
        st = self.state
        n = self.n_particles
        first = np.repeat(np.arange(n), np.diff(st.row_start))
        second = st.nbr
        gap = np.einsum("ij,ij->i", st.x[first] - st.x[second], st.x[first] - st.x[second])
        touching = (gap < (st.radius[first] + st.radius[second]) ** 2) & ~st.fixed[first] & ~st.fixed[second]
        graph = coo_matrix((np.ones(int(touching.sum()), dtype=np.int8), (first[touching], second[touching])),
                           shape=(n, n))
        return connected_components(graph, directed=False)[1].astype(np.int64)

    def wake_all(self) -> None:
        """Wake every sleeping grain (a wall moved, or a caller wants the full dynamics back); they start from
        rest and their calm time starts again."""
        self.state.asleep[:] = False
        self.state.island[:] = -1
        self.state.calm_since[:] = math.inf

    @property
    def asleep(self) -> np.ndarray:
        """(n,) bool, True for the sleeping grains (a copy)."""
        return self.state.asleep.copy()

    @property
    def awake_share(self) -> float:
        """Awake free grain-steps over all free grain-steps since the simulation began [-] (1 without sleep;
        nan before any step): the share of the integration that sleep left."""
        st = self.state
        return st.awake_grain_steps / st.grain_steps if st.grain_steps else math.nan

    def _inverse_masses(self) -> tuple[np.ndarray, np.ndarray]:
        """1/m [1/kg] and 1/I [1/(kg m²)] of every grain, 0 for a fixed sphere (the kernels' mark of one)."""
        inv_m = 1.0 / self.state.mass
        inv_I = 1.0 / self.inertia
        if self.state.fixed.any():
            inv_m[self.state.fixed] = 0.0
            inv_I[self.state.fixed] = 0.0
        return inv_m, inv_I

    def _use_threads(self) -> bool:
        """Threaded kernels only pay off for enough grains; both paths give bitwise the same result."""
        return numba.get_num_threads() > 1 and self.n_particles >= self.parallel_threshold

    def _rebuild_list(self):
        # spheres added since the last build are appended, so the old indices still name the old spheres
        n_old = self.state.row_start.shape[0] - 1
        new_to_old = np.arange(self.n_particles, dtype=np.int64)
        new_to_old[n_old:] = -1
        row_start, nbr = build_half_list(self.state.x, self.state.radius, self.state.fixed, float(self.skin))
        self.state.xi = carry_history(row_start, nbr, self.state.row_start, self.state.nbr, self.state.xi, new_to_old)
        self.state.row_start, self.state.nbr = row_start, nbr
        self.state.x_ref = self.state.x.copy()
        self.state.list_valid = True

    def _check_initial_overlaps(self, first: int = 0):
        """Refuse spheres from index ``first`` on (those added since the last run) that overlap beyond the
        tolerance; contacts among the older ones are the run's own business."""
        st = self.state
        owner = np.repeat(np.arange(self.n_particles), np.diff(st.row_start))
        new = (owner >= first) | (st.nbr >= first)
        i, j = owner[new], st.nbr[new]
        if i.size:
            gap = np.linalg.norm(st.x[i] - st.x[j], axis=1) - st.radius[i] - st.radius[j]
            ratio = -gap / np.minimum(st.radius[i], st.radius[j])
            k = int(np.argmax(ratio))
            if ratio[k] > self.initial_overlap_tolerance:
                raise ValueError(f"positions: spheres {int(st.ids[i[k]])} and {int(st.ids[j[k]])} overlap by "
                                 f"{ratio[k]:.3g} of the smaller radius, beyond initial_overlap_tolerance="
                                 f"{self.initial_overlap_tolerance}")
        if st.wall_type.shape[0] and first < self.n_particles:
            ov = kernels.wall_overlaps(st.x, st.radius, st.wall_type, st.wall_geom) / st.radius[:, None]
            ov[:first] = -np.inf
            ov[st.fixed] = -np.inf  # a fixed sphere touches no wall
            if ov.max() > self.initial_overlap_tolerance:
                i, wi = np.unravel_index(int(np.argmax(ov)), ov.shape)
                raise ValueError(f"positions: sphere {int(st.ids[i])} overlaps wall {int(wi)} by {ov[i, wi]:.3g} "
                                 f"of its radius at the start, beyond initial_overlap_tolerance="
                                 f"{self.initial_overlap_tolerance}")

    def _raise_kernel_error(self, err, errval):
        code, step, i, other = (int(e) for e in err)
        pid = int(self.state.ids[i]) if 0 <= i < self.n_particles else None
        if code == kernels.ERR_NAN:
            raise SimulationError(f"non-finite velocity of sphere {pid} at step {step} (t = {self.state.time:.6g} s)",
                                  kind="nan", step=step, particle=pid, value=float(errval[0]))
        what = f"sphere {int(self.state.ids[other])}" if code == kernels.ERR_OVERLAP_PAIR else f"wall {other}"
        raise SimulationError(
            f"overlap of sphere {pid} with {what} reached {errval[0]:.3g} of the radius at step {step} "
            f"(t = {self.state.time:.6g} s), beyond max_overlap_fraction={self.contact.max_overlap_fraction}: "
            f"dt too large or impact too fast for k_n={self.contact.k_n:g} N/m",
            kind="overlap", step=step, particle=pid, value=float(errval[0]))

    @property
    def dissipative(self) -> bool:
        p = self.contact
        return p.restitution < 1.0 or p.wall_restitution < 1.0 or p.mu_s > 0 or p.wall_mu_s > 0 or p.mu_r > 0 \
            or p.wall_mu_r > 0

    def _energy_of(self, mask) -> float:
        m = self.state.mass[mask]
        kin = 0.5 * np.sum(m * np.sum(self.state.v[mask] ** 2, axis=1)) \
            + 0.5 * np.sum(self.inertia[mask] * np.sum(self.state.w[mask] ** 2, axis=1))
        return float(kin - np.sum(m * (self.state.x[mask] @ self.gravity)))

    def _current_wall_overlaps(self) -> np.ndarray:
        wdelta = self.state.wdelta
        if self.state.wall_overlaps_stale and self.state.wall_type.shape[0]:
            # grains or walls added since the last step have no stored wall overlap yet: take it from the geometry
            st = self.state
            wdelta = np.maximum(kernels.wall_overlaps(st.x, st.radius, st.wall_type, st.wall_geom), 0.0)
            wdelta[:, self.state.wall_remove_at <= self.state.time] = 0.0
            wdelta[st.fixed] = 0.0  # a fixed sphere touches no wall
        return wdelta

    def total_energy(self) -> float:
        """Kinetic + gravitational + elastic energy of the grains present [J] (gravity's zero at the origin)."""
        if not self.state.list_valid:
            self._rebuild_list()
        st = self.state
        elastic, _, _ = kernels.contact_state(st.x, st.radius, st.row_start, st.nbr, st.xi,
                                              self._current_wall_overlaps(), st.wxi, self.contact.as_array())
        return self._energy_of(np.ones(self.n_particles, dtype=bool)) + float(elastic)

    def overlap_ratios(self) -> tuple[float, float]:
        """(largest, mean) overlap δ/r [-] over the open contacts now, grain pairs (r of the smaller grain) and
        walls together; (0, 0) when nothing touches. The rigid-limit check of a scene: the mean should stay
        well under 1 %, so that the results do not depend on the stiffness."""
        if not self.state.list_valid:
            self._rebuild_list()
        st = self.state
        _, worst, mean = kernels.contact_state(st.x, st.radius, st.row_start, st.nbr, st.xi,
                                               self._current_wall_overlaps(), st.wxi, self.contact.as_array())
        return float(worst), float(mean)

    def _check_energy(self):
        # a blow-up grows exponentially, so checking every energy_check_steps steps catches it in time; the
        # check holds for a conservative system too, where no physical process can add energy either
        st = self.state
        if st.step_count - st.energy_checked_at < self.energy_check_steps:
            return
        st.energy_checked_at = st.step_count
        energy = self.total_energy() + st.removed_energy
        kinetic = self.kinetic_energy
        st.kinetic_peak = max(st.kinetic_peak, kinetic)
        scale = st.kinetic_peak + max(st.elastic_start, 0.0) + float(np.sum(st.mass)) * float(
            np.linalg.norm(self.gravity)) * float(np.mean(st.radius)) if self.n_particles else 1.0
        if energy > st.energy_floor + self.energy_tolerance * max(scale, 1e-300):
            raise SimulationError(
                f"total energy rose from {st.energy_floor:.6g} J to {energy:.6g} J by step {st.step_count} "
                f"(t = {st.time:.6g} s): numerical instability (dt too large for the impacts?)",
                kind="energy", step=st.step_count, value=energy)
        st.energy_floor = min(st.energy_floor, energy)

    # ------------------------------------------------------------------ state
    @property
    def n_particles(self) -> int:
        return int(self.state.x.shape[0])

    @property
    def time(self) -> float:
        """Simulated time [s]."""
        return self.state.time

    @property
    def step_count(self) -> int:
        """Steps done since the start."""
        return self.state.step_count

    @property
    def dt(self) -> float | None:
        """Time step of the last run [s] (None before the first)."""
        return self.state.dt

    @property
    def rebuilds(self) -> int:
        """Neighbour-list rebuilds inside the runs so far."""
        return self.state.rebuilds

    @property
    def removed_mass(self) -> float:
        """Mass of the grains removed by :meth:`remove_particles` [kg]."""
        return self.state.removed_mass

    @property
    def removed_count(self) -> int:
        """Number of grains removed by :meth:`remove_particles`."""
        return self.state.removed_count

    @property
    def wall_overlaps(self) -> np.ndarray:
        """(n, n_walls) overlap δ [m] of every grain with every wall at the last force evaluation (0: no
        contact; a copy). Grains or walls added since the last step are measured from the geometry, and a
        wall past its ``remove_at`` time touches nothing. Moving a wall does not update it before the next
        step."""
        return np.array(self._current_wall_overlaps())

    @property
    def wall_first_contacts(self) -> np.ndarray:
        """(n_walls,) time [s] of the first force evaluation at which a grain overlapped each wall (inf: never; a
        copy). Every step evaluates the forces, so a contact shorter than any observation interval is found, at
        the step it began; overlaps present when the wall or the grain was added count at the first step."""
        return self.state.wall_first_contact.copy()

    @property
    def fixed_first_contacts(self) -> np.ndarray:
        """(n,) time [s] of the first force evaluation at which a free grain overlapped each fixed sphere (inf:
        never, and inf for every free grain; a copy, in the order of the other per-grain arrays). Every step
        evaluates the forces, so a contact shorter than any observation interval is found, at the step it began;
        overlaps present when the sphere or the grain was added count at the first step."""
        return self.state.fixed_first_contact.copy()

    @property
    def positions(self) -> np.ndarray:
        """(n, 3) centres [m] (a copy)."""
        return self.state.x.copy()

    @property
    def velocities(self) -> np.ndarray:
        """(n, 3) velocities [m/s] (a copy)."""
        return self.state.v.copy()

    @property
    def angular_velocities(self) -> np.ndarray:
        """(n, 3) angular velocities [rad/s] (a copy)."""
        return self.state.w.copy()

    @property
    def forces(self) -> np.ndarray:
        """(n, 3) total force on each grain at the last step, gravity included [N] (a copy)."""
        return self.state.f.copy()

    @property
    def radii(self) -> np.ndarray:
        return self.state.radius.copy()

    @property
    def masses(self) -> np.ndarray:
        return self.state.mass.copy()

    @property
    def fixed(self) -> np.ndarray:
        """(n,) bool, True for the fixed spheres (a copy)."""
        return self.state.fixed.copy()

    @property
    def inertia(self) -> np.ndarray:
        """Moments of inertia 2/5 m r² [kg m²]."""
        return 0.4 * self.state.mass * self.state.radius**2

    @property
    def ids(self) -> np.ndarray:
        return self.state.ids.copy()

    @property
    def kinetic_energy_translational(self) -> float:
        """Σ ½ m v² [J]."""
        return float(0.5 * np.sum(self.state.mass * np.sum(self.state.v**2, axis=1)))

    @property
    def kinetic_energy_rotational(self) -> float:
        """Σ ½ I ω² [J]."""
        return float(0.5 * np.sum(self.inertia * np.sum(self.state.w**2, axis=1)))

    @property
    def kinetic_energy(self) -> float:
        return self.kinetic_energy_translational + self.kinetic_energy_rotational

    @property
    def n_contacts(self) -> int:
        """Particle–particle contacts (δ > 0) in the current configuration."""
        if not self.state.list_valid:
            self._rebuild_list()
        st = self.state
        owner = np.repeat(np.arange(self.n_particles), np.diff(st.row_start))
        d = st.x[owner] - st.x[st.nbr]
        rs = st.radius[owner] + st.radius[st.nbr]
        return int(np.sum(np.linalg.norm(d, axis=1) < rs))

    @property
    def walls(self) -> list[dict]:
        """Description of every wall: kind, geometry and removal time."""
        out = []
        for kind, g, t in zip(self.state.wall_type, self.state.wall_geom, self.state.wall_remove_at):
            d = {"kind": "plane", "point": g[:3].tolist(), "normal": g[3:].tolist()} if kind == kernels.PLANE \
                else {"kind": "box", "lower": g[:3].tolist(), "upper": g[3:].tolist()}
            d["remove_at"] = None if math.isinf(t) else float(t)
            out.append(d)
        return out

    # ------------------------------------------------------------------ checkpoint and output
    def save_checkpoint(self, path) -> Path:
        """Write the whole state (:class:`dem.state.SimulationState`, contact history included), the settings
        and the contact law to ``path`` (.npz); a resumed run is bitwise identical to an uninterrupted one. The
        file is written beside and renamed, so a crash never leaves a half-written checkpoint."""
        path = Path(path)
        meta = {"format": CHECKPOINT_FORMAT, "contact": asdict(self.contact),
                "settings": {k: getattr(self, k) for k in SETTINGS}, "gravity": self.gravity.tolist(),
                "state": self.state.scalars()}
        tmp = path.with_name(path.name + ".tmp")
        with open(tmp, "wb") as fh:
            np.savez(fh, meta=np.array(json.dumps(meta)), **self.state.arrays())
        tmp.replace(path)
        return path

    @classmethod
    def load_checkpoint(cls, path) -> "Simulation":
        """Rebuild a simulation from :meth:`save_checkpoint`'s file."""
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as data:
                meta = json.loads(str(data["meta"]))
                arrays = {k: np.array(data[k]) for k in data.files if k != "meta"}
        except FileNotFoundError:
            raise
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
            raise ValueError(f"{path} is not a readable checkpoint of this engine (damaged, cut short or another "
                             f"kind of file; {type(exc).__name__})") from None
        if not isinstance(meta, dict) or meta.get("format") != CHECKPOINT_FORMAT:
            found = meta.get("format") if isinstance(meta, dict) else None
            raise ValueError(f"{path}: checkpoint format {found} is not {CHECKPOINT_FORMAT} (written by another "
                             f"version of the engine)")
        sim = cls(gravity=meta["gravity"])
        for k, value in meta["settings"].items():
            setattr(sim, k, value)
        sim.contact = ContactParameters(**meta["contact"]).resolved()
        sim.state = SimulationState.from_parts(arrays, meta["state"])
        return sim

    def write_vtk(self, path) -> list[str]:
        """Write the grains (and the walls) for ParaView: ``path``.vtu with radius, velocity, angular velocity
        and id per grain, and ``path``_walls.vtu with the boxes as hexahedra and the planes as squares."""
        from .vtk import write_particles, write_walls
        st = self.state
        files = [write_particles(str(path), st.x, st.radius, st.v, st.w, st.ids)]
        if self.state.wall_type.shape[0]:
            files.append(write_walls(str(path) + "_walls", self.state.wall_type, self.state.wall_geom, self.state.x))
        return files
