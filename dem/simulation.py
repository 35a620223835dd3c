"""The scripting interface of the engine: :class:`Simulation`.

A simulation holds spheres, fixed walls (infinite planes and axis-aligned boxes, each removable at a given
time) and one contact law; ``run`` advances it in chunks of steps executed entirely in numba
(:func:`dem.kernels.advance`), handing control back to Python between chunks for progress reports,
observables, stop rules and the energy check.

Units are SI: metres, seconds, kilograms, newtons; angles in radians inside the engine.
"""
from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable

import numba
import numpy as np

from . import kernels
from .contact import (clamped_damping_ratio, contact_duration, damping_ratio, stability_bound)
from .errors import SimulationError
from .neighbours import build_half_list, carry_history

CHECKPOINT_FORMAT = 1


@dataclass(frozen=True)
class ContactParameters:
    """Contact law of SPEC §1 (see :mod:`dem.kernels` for the equations).

    k_n : normal stiffness [N/m]; k_t : tangential stiffness [N/m] (default 2/7 k_n);
    restitution : normal restitution coefficient c in (0, 1] particle–particle;
    mu_s : sliding friction coefficient [-]; mu_r : rolling coefficient [-] (Eq. 1);
    alpha_t : tangential damping as a fraction of the normal dashpot, γ_t = α_t γ_n [-];
    wall_restitution, wall_mu_s, wall_mu_r : particle–wall values (defaults: c, μ_s and 2 μ_r, Table 3);
    normal_clamp : clamp F_n ≥ 0 (no attraction) with a recalibrated damping ratio (see :mod:`dem.contact`);
    max_overlap_fraction : a run stops when an overlap exceeds this fraction of the smaller radius [-].
    """

    k_n: float = 1.0e6
    k_t: float | None = None
    restitution: float = 0.8
    mu_s: float = 0.58
    mu_r: float = 0.068
    alpha_t: float = 0.0
    wall_restitution: float | None = None
    wall_mu_s: float | None = None
    wall_mu_r: float | None = None
    normal_clamp: bool = False
    max_overlap_fraction: float = 0.5

    def resolved(self) -> "ContactParameters":
        """The same parameters with every default filled in and every value checked."""
        k_t = 2.0 / 7.0 * self.k_n if self.k_t is None else self.k_t
        c_w = self.restitution if self.wall_restitution is None else self.wall_restitution
        mu_s_w = self.mu_s if self.wall_mu_s is None else self.wall_mu_s
        mu_r_w = 2.0 * self.mu_r if self.wall_mu_r is None else self.wall_mu_r
        out = ContactParameters(self.k_n, k_t, self.restitution, self.mu_s, self.mu_r, self.alpha_t, c_w,
                                mu_s_w, mu_r_w, bool(self.normal_clamp), self.max_overlap_fraction)
        _positive("k_n", out.k_n)
        _positive("k_t", out.k_t)
        for name in ("restitution", "wall_restitution"):
            value = getattr(out, name)
            if not (_finite(value) and 0.0 < value <= 1.0):
                raise ValueError(f"{name} must lie in (0, 1], got {value!r}")
        for name in ("mu_s", "mu_r", "alpha_t", "wall_mu_s", "wall_mu_r"):
            value = getattr(out, name)
            if not (_finite(value) and value >= 0.0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        if not (_finite(out.max_overlap_fraction) and 0.0 < out.max_overlap_fraction <= 1.0):
            raise ValueError(f"max_overlap_fraction must lie in (0, 1], got {out.max_overlap_fraction!r}")
        return out

    def zeta(self, restitution: float) -> float:
        return clamped_damping_ratio(restitution) if self.normal_clamp else damping_ratio(restitution)

    def as_array(self) -> np.ndarray:
        p = self.resolved()
        cp = np.zeros(kernels.N_CONTACT_PARAMS)
        cp[kernels.K_N] = p.k_n
        cp[kernels.K_T] = p.k_t
        cp[kernels.ZETA_PP] = p.zeta(p.restitution)
        cp[kernels.ZETA_PW] = p.zeta(p.wall_restitution)
        cp[kernels.MU_S] = p.mu_s
        cp[kernels.MU_R] = p.mu_r
        cp[kernels.MU_S_W] = p.wall_mu_s
        cp[kernels.MU_R_W] = p.wall_mu_r
        cp[kernels.ALPHA_T] = p.alpha_t
        cp[kernels.CLAMP] = 1.0 if p.normal_clamp else 0.0
        cp[kernels.MAX_OVERLAP] = p.max_overlap_fraction
        return cp


def _finite(value) -> bool:
    return isinstance(value, (int, float, np.floating, np.integer)) and math.isfinite(value)


def _positive(name: str, value) -> None:
    if not (_finite(value) and value > 0.0):
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")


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
        Walls do no work (they do not move), so no physical process here can add energy.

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
                 threads: int | None = None, parallel_threshold: int = 2000):
        g = np.asarray(gravity, dtype=float)
        if g.shape != (3,) or not np.all(np.isfinite(g)):
            raise ValueError(f"gravity must be three finite numbers [m/s²], got {gravity!r}")
        if skin is not None:
            _positive("skin", skin)
        if not (_finite(time_step_fraction) and 0.0 < time_step_fraction <= 0.5):
            raise ValueError(f"time_step_fraction must lie in (0, 0.5], got {time_step_fraction!r}")
        self.gravity = g
        self.skin = skin
        self.time_step_fraction = float(time_step_fraction)
        self.initial_overlap_tolerance = float(initial_overlap_tolerance)
        self.energy_tolerance = float(energy_tolerance)
        self.threads = threads
        self.parallel_threshold = int(parallel_threshold)
        self.contact = ContactParameters().resolved()
        self._x = np.zeros((0, 3))
        self._v = np.zeros((0, 3))
        self._w = np.zeros((0, 3))
        self._f = np.zeros((0, 3))
        self._tq = np.zeros((0, 3))
        self._radius = np.zeros(0)
        self._mass = np.zeros(0)
        self._ids = np.zeros(0, dtype=np.int64)
        self._next_id = 0
        self._wall_type = np.zeros(0, dtype=np.int64)
        self._wall_geom = np.zeros((0, 6))
        self._wall_remove_at = np.zeros(0)
        self._wxi = np.zeros((0, 0, 3))
        self._wdelta = np.zeros((0, 0))
        self._row_start = np.zeros(1, dtype=np.int64)
        self._nbr = np.zeros(0, dtype=np.int64)
        self._xi = np.zeros((0, 3))
        self._x_ref = np.zeros((0, 3))
        self._list_valid = False
        self._started = False
        self._n_checked = 0
        self._energy_checked_at = -(10**18)
        self.energy_check_steps = 500
        self.time = 0.0
        self.step_count = 0
        self.dt: float | None = None
        self.rebuilds = 0
        self.removed_mass = 0.0
        self.removed_count = 0
        self._removed_energy = 0.0
        self._energy_floor = math.inf
        self._kinetic_peak = 0.0
        self._wall_overlaps_stale = True
        self._elastic_start = 0.0

    # ------------------------------------------------------------------ setup
    def set_contact(self, **params) -> ContactParameters:
        """Set the contact law; keywords as :class:`ContactParameters` (unknown names are refused)."""
        known = set(ContactParameters.__dataclass_fields__)
        unknown = set(params) - known
        if unknown:
            raise TypeError(f"unknown contact parameter(s) {sorted(unknown)}; allowed: {sorted(known)}")
        self.contact = ContactParameters(**params).resolved()
        return self.contact

    def add_spheres(self, positions, radii, density, velocities=None, angular_velocities=None) -> np.ndarray:
        """Add spheres; returns their ids.

        positions : (n, 3) [m]; radii : scalar or (n,) [m] > 0; density : scalar or (n,) [kg/m³] > 0;
        velocities, angular_velocities : (n, 3) [m/s], [rad/s], default zero.
        """
        x = np.array(positions, dtype=float, ndmin=2)
        if x.ndim != 2 or x.shape[1] != 3:
            raise ValueError(f"positions must have shape (n, 3), got {np.shape(positions)}")
        n = x.shape[0]

        def per_sphere(name, value, shape):
            arr = np.asarray(value, dtype=float)
            try:
                return np.broadcast_to(arr, shape).copy()
            except ValueError:
                raise ValueError(f"{name} must be a scalar or have shape {shape} for {n} spheres, "
                                 f"got shape {arr.shape}") from None

        r = per_sphere("radii", radii, (n,))
        rho = per_sphere("density", density, (n,))
        v = np.zeros((n, 3)) if velocities is None else per_sphere("velocities", velocities, (n, 3))
        w = np.zeros((n, 3)) if angular_velocities is None else per_sphere("angular_velocities", angular_velocities,
                                                                             (n, 3))
        for name, arr in (("positions", x), ("velocities", v), ("angular_velocities", w)):
            if not np.all(np.isfinite(arr)):
                bad = int(np.argwhere(~np.isfinite(arr))[0, 0])
                raise ValueError(f"{name} must be finite; NaN or inf at sphere {bad}")
        if not np.all(np.isfinite(r)) or np.any(r <= 0.0):
            bad = int(np.argmax(~np.isfinite(r) | (r <= 0.0)))
            raise ValueError(f"radii must be finite and > 0 [m], got {r[bad]!r} at sphere {bad}")
        if not np.all(np.isfinite(rho)) or np.any(rho <= 0.0):
            bad = int(np.argmax(~np.isfinite(rho) | (rho <= 0.0)))
            raise ValueError(f"density must be finite and > 0 [kg/m³], got {rho[bad]!r} at sphere {bad}")
        mass = rho * 4.0 / 3.0 * math.pi * r**3
        ids = np.arange(self._next_id, self._next_id + n, dtype=np.int64)
        self._next_id += n
        self._x = np.vstack([self._x, x])
        self._v = np.vstack([self._v, v])
        self._w = np.vstack([self._w, w])
        self._f = np.vstack([self._f, mass[:, None] * self.gravity[None, :]])
        self._tq = np.vstack([self._tq, np.zeros((n, 3))])
        self._radius = np.concatenate([self._radius, r])
        self._mass = np.concatenate([self._mass, mass])
        self._ids = np.concatenate([self._ids, ids])
        nw = self._wall_type.shape[0]
        self._wxi = np.concatenate([self._wxi, np.zeros((n, nw, 3))])
        self._wdelta = np.concatenate([self._wdelta, np.zeros((n, nw))])
        self._x_ref = np.vstack([self._x_ref, x])
        self._list_valid = False
        self._energy_floor = math.inf  # new grains bring their own energy: the check takes a new reference
        self._wall_overlaps_stale = True
        if self.skin is None:
            self.skin = 0.25 * 2.0 * float(np.mean(r))
        return ids

    def add_plane(self, point, normal, *, remove_at: float | None = None) -> int:
        """Add an infinite one-sided plane through ``point`` [m]; grains live on the side ``normal`` points to.

        remove_at : time [s] after which the wall no longer acts (a gate); None keeps it.
        Returns the wall index.
        """
        p = np.asarray(point, dtype=float)
        nrm = np.asarray(normal, dtype=float)
        if p.shape != (3,) or nrm.shape != (3,) or not (np.all(np.isfinite(p)) and np.all(np.isfinite(nrm))):
            raise ValueError("point and normal must be three finite numbers each")
        length = float(np.linalg.norm(nrm))
        if length == 0.0:
            raise ValueError("normal must not be the zero vector")
        return self._add_wall(kernels.PLANE, np.concatenate([p, nrm / length]), remove_at)

    def add_box(self, lower, upper, *, remove_at: float | None = None) -> int:
        """Add a fixed axis-aligned box from corner ``lower`` to corner ``upper`` [m]; returns the wall index.

        Grains are repelled from its faces, edges and corners along the line from the closest point.
        """
        lo = np.asarray(lower, dtype=float)
        hi = np.asarray(upper, dtype=float)
        if lo.shape != (3,) or hi.shape != (3,) or not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            raise ValueError("lower and upper must be three finite numbers each")
        if np.any(hi <= lo):
            raise ValueError(f"upper must exceed lower on every axis, got lower={lo}, upper={hi}")
        return self._add_wall(kernels.BOX, np.concatenate([lo, hi]), remove_at)

    def _add_wall(self, kind: int, geom: np.ndarray, remove_at) -> int:
        if remove_at is not None and not _finite(remove_at):
            raise ValueError(f"remove_at must be a finite time [s] or None, got {remove_at!r}")
        self._wall_type = np.append(self._wall_type, kind).astype(np.int64)
        self._wall_geom = np.vstack([self._wall_geom, geom[None, :]])
        self._wall_remove_at = np.append(self._wall_remove_at, math.inf if remove_at is None else float(remove_at))
        n = self.n_particles
        self._wxi = np.concatenate([self._wxi, np.zeros((n, 1, 3))], axis=1)
        self._wdelta = np.concatenate([self._wdelta, np.zeros((n, 1))], axis=1)
        self._wall_overlaps_stale = True
        self._energy_floor = math.inf  # a wall added on grains stores energy: the check takes a new reference
        return int(self._wall_type.shape[0] - 1)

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
        self._removed_energy += self._energy_of(mask)
        self.removed_mass += float(self._mass[mask].sum())
        self.removed_count += count
        if not self._list_valid and self._started:
            self._rebuild_list()  # index the history by the current grain order before it is compacted
        keep = np.flatnonzero(~mask)
        self._n_checked = int(np.sum(keep < self._n_checked))
        old_row_start, old_nbr, old_xi = self._row_start, self._nbr, self._xi
        for name in ("_x", "_v", "_w", "_f", "_tq", "_radius", "_mass", "_ids", "_wxi", "_wdelta",
                     "_x_ref"):
            setattr(self, name, np.ascontiguousarray(getattr(self, name)[keep]))
        if self._list_valid:
            row_start, nbr = build_half_list(self._x, self._radius, self.skin)
            self._xi = carry_history(row_start, nbr, old_row_start, old_nbr, old_xi, keep.astype(np.int64))
            self._row_start, self._nbr = row_start, nbr
            self._x_ref[:] = self._x
        return count

    # ------------------------------------------------------------------ time step
    @property
    def contact_duration(self) -> float:
        """Damped duration t_c [s] of the shortest contact (lightest particle–particle pair, or particle–wall)."""
        self._require_particles()
        p = self.contact
        m = float(self._mass.min())
        t_pp = contact_duration(p.k_n, m / 2.0, 2.0 * p.zeta(p.restitution) * math.sqrt(p.k_n * m / 2.0))
        t_pw = contact_duration(p.k_n, m, 2.0 * p.zeta(p.wall_restitution) * math.sqrt(p.k_n * m))
        return min(t_pp, t_pw)

    @property
    def time_step_bound(self) -> float:
        """Stability bound 2 sqrt(m_eff,min / k) [s] of the explicit scheme (lightest pair, stiffest spring)."""
        self._require_particles()
        p = self.contact
        return stability_bound(max(p.k_n, p.k_t), float(self._mass.min()) / 2.0)

    def default_time_step(self) -> float:
        """dt = time_step_fraction · t_c [s]; for an overdamped contact (the clamped law below c ≈ 0.135 has
        ζ > 1 and no finite t_c) the undamped half-period π/ω0 of the lightest pair stands for t_c."""
        t_c = self.contact_duration
        if not math.isfinite(t_c):
            m = float(self._mass.min())
            t_c = math.pi / math.sqrt(self.contact.k_n / (m / 2.0))  # the lightest pair: the shorter one
        return self.time_step_fraction * t_c

    def _require_particles(self):
        if self.n_particles == 0:
            raise ValueError("the simulation holds no spheres: add_spheres first")

    def _check_dt(self, dt: float) -> float:
        bound = self.time_step_bound
        if not (_finite(dt) and 0.0 < dt <= bound):
            raise ValueError(f"dt must lie in (0, {bound:.4g}] s (stability bound 2 sqrt(m_eff/k_n) of the "
                             f"lightest pair), got {dt!r}")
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
        if not (_finite(duration) and duration >= 0.0):
            raise ValueError(f"duration must be a finite time >= 0 [s], got {duration!r}")
        if not (isinstance(chunk_steps, (int, np.integer)) and chunk_steps >= 1):
            raise ValueError(f"chunk_steps must be an integer >= 1, got {chunk_steps!r}")
        if self.n_particles == 0:
            self.time += duration
            return 0
        dt = self._check_dt(self.default_time_step() if dt is None else dt)
        self.dt = dt
        if self.threads is not None:
            numba.set_num_threads(int(self.threads))
        if not self._list_valid:
            self._rebuild_list()
        if self._n_checked < self.n_particles:
            self._check_initial_overlaps(self._n_checked)
        self._n_checked = self.n_particles
        self._started = True
        if not math.isfinite(self._energy_floor):
            # the reference of the energy check is the state at the start, so that a gain in the first
            # energy_check_steps steps is seen too
            self._energy_floor = self.total_energy() + self._removed_energy
            # the elastic energy stored at the start belongs to the scale too (a grain released from an overlap)
            self._elastic_start = self._energy_floor - self._removed_energy - self._energy_of(
                np.ones(self.n_particles, dtype=bool))
        total = int(round(duration / dt))
        cp = self.contact.as_array()
        err = np.zeros(4, dtype=np.int64)
        errval = np.zeros(1)
        done_total = 0
        threaded = self._use_threads()
        n_chunks = numba.get_num_threads() if threaded else 1
        while done_total < total:
            k = min(chunk_steps, total - done_total)
            done, self._row_start, self._nbr, self._xi, rebuilds = kernels.advance(
                self._x, self._v, self._w, self._f, self._tq, self._radius, self._mass, 1.0 / self._mass,
                1.0 / self.inertia, self.gravity, cp, self._wall_type, self._wall_geom, self._wall_remove_at,
                self._wxi, self._wdelta, self._row_start, self._nbr, self._xi, self._x_ref,
                float(self.skin), self.time, dt, k, self.step_count, threaded, n_chunks, err, errval)
            self.rebuilds += rebuilds
            self._wall_overlaps_stale = False
            self.step_count += done
            self.time += done * dt
            done_total += done
            if err[0] != 0:
                self._raise_kernel_error(err, errval)
            self._check_energy()
            if callback is not None and callback(self):
                break
        return done_total

    def _use_threads(self) -> bool:
        """Threaded kernels only pay off for enough grains; both paths give bitwise the same result."""
        return numba.get_num_threads() > 1 and self.n_particles >= self.parallel_threshold

    def _rebuild_list(self):
        # spheres added since the last build are appended, so the old indices still name the old spheres
        n_old = self._row_start.shape[0] - 1
        new_to_old = np.arange(self.n_particles, dtype=np.int64)
        new_to_old[n_old:] = -1
        row_start, nbr = build_half_list(self._x, self._radius, float(self.skin))
        self._xi = carry_history(row_start, nbr, self._row_start, self._nbr, self._xi, new_to_old)
        self._row_start, self._nbr = row_start, nbr
        self._x_ref = self._x.copy()
        self._list_valid = True

    def _check_initial_overlaps(self, first: int = 0):
        """Refuse spheres from index ``first`` on (those added since the last run) that overlap beyond the
        tolerance; contacts among the older ones are the run's own business."""
        owner = np.repeat(np.arange(self.n_particles), np.diff(self._row_start))
        new = (owner >= first) | (self._nbr >= first)
        i, j = owner[new], self._nbr[new]
        if i.size:
            gap = np.linalg.norm(self._x[i] - self._x[j], axis=1) - self._radius[i] - self._radius[j]
            ratio = -gap / np.minimum(self._radius[i], self._radius[j])
            k = int(np.argmax(ratio))
            if ratio[k] > self.initial_overlap_tolerance:
                raise ValueError(f"positions: spheres {int(self._ids[i[k]])} and {int(self._ids[j[k]])} overlap by "
                                 f"{ratio[k]:.3g} of the smaller radius, beyond initial_overlap_tolerance="
                                 f"{self.initial_overlap_tolerance}")
        if self._wall_type.shape[0] and first < self.n_particles:
            ov = kernels.wall_overlaps(self._x, self._radius, self._wall_type, self._wall_geom) / self._radius[:, None]
            ov[:first] = -np.inf
            if ov.max() > self.initial_overlap_tolerance:
                i, wi = np.unravel_index(int(np.argmax(ov)), ov.shape)
                raise ValueError(f"positions: sphere {int(self._ids[i])} overlaps wall {int(wi)} by {ov[i, wi]:.3g} "
                                 f"of its radius at the start, beyond initial_overlap_tolerance="
                                 f"{self.initial_overlap_tolerance}")

    def _raise_kernel_error(self, err, errval):
        code, step, i, other = (int(e) for e in err)
        pid = int(self._ids[i]) if 0 <= i < self.n_particles else None
        if code == kernels.ERR_NAN:
            raise SimulationError(f"non-finite velocity of sphere {pid} at step {step} (t = {self.time:.6g} s)",
                                  kind="nan", step=step, particle=pid, value=float(errval[0]))
        what = f"sphere {int(self._ids[other])}" if code == kernels.ERR_OVERLAP_PAIR else f"wall {other}"
        raise SimulationError(
            f"overlap of sphere {pid} with {what} reached {errval[0]:.3g} of the radius at step {step} "
            f"(t = {self.time:.6g} s), beyond max_overlap_fraction={self.contact.max_overlap_fraction}: "
            f"dt too large or impact too fast for k_n={self.contact.k_n:g} N/m",
            kind="overlap", step=step, particle=pid, value=float(errval[0]))

    @property
    def dissipative(self) -> bool:
        p = self.contact
        return p.restitution < 1.0 or p.wall_restitution < 1.0 or p.mu_s > 0 or p.wall_mu_s > 0 or p.mu_r > 0 \
            or p.wall_mu_r > 0

    def _energy_of(self, mask) -> float:
        m = self._mass[mask]
        kin = 0.5 * np.sum(m * np.sum(self._v[mask] ** 2, axis=1)) \
            + 0.5 * np.sum(self.inertia[mask] * np.sum(self._w[mask] ** 2, axis=1))
        return float(kin - np.sum(m * (self._x[mask] @ self.gravity)))

    def _current_wall_overlaps(self) -> np.ndarray:
        wdelta = self._wdelta
        if self._wall_overlaps_stale and self._wall_type.shape[0]:
            # grains or walls added since the last step have no stored wall overlap yet: take it from the geometry
            wdelta = np.maximum(kernels.wall_overlaps(self._x, self._radius, self._wall_type, self._wall_geom), 0.0)
            wdelta[:, self._wall_remove_at <= self.time] = 0.0
        return wdelta

    def total_energy(self) -> float:
        """Kinetic + gravitational + elastic energy of the grains present [J] (gravity's zero at the origin)."""
        if not self._list_valid:
            self._rebuild_list()
        elastic, _, _ = kernels.contact_state(self._x, self._radius, self._row_start, self._nbr, self._xi,
                                              self._current_wall_overlaps(), self._wxi, self.contact.as_array())
        return self._energy_of(np.ones(self.n_particles, dtype=bool)) + float(elastic)

    def overlap_ratios(self) -> tuple[float, float]:
        """(largest, mean) overlap δ/r [-] over the open contacts now, grain pairs (r of the smaller grain) and
        walls together; (0, 0) when nothing touches. The rigid-limit check of a scene: the mean should stay
        well under 1 %, so that the results do not depend on the stiffness."""
        if not self._list_valid:
            self._rebuild_list()
        _, worst, mean = kernels.contact_state(self._x, self._radius, self._row_start, self._nbr, self._xi,
                                               self._current_wall_overlaps(), self._wxi, self.contact.as_array())
        return float(worst), float(mean)

    def _check_energy(self):
        # a blow-up grows exponentially, so checking every energy_check_steps steps catches it in time; the
        # check holds for a conservative system too, where no physical process can add energy either
        if self.step_count - self._energy_checked_at < self.energy_check_steps:
            return
        self._energy_checked_at = self.step_count
        energy = self.total_energy() + self._removed_energy
        kinetic = self.kinetic_energy
        self._kinetic_peak = max(self._kinetic_peak, kinetic)
        scale = self._kinetic_peak + max(self._elastic_start, 0.0) + float(np.sum(self._mass)) * float(
            np.linalg.norm(self.gravity)) * float(np.mean(self._radius)) if self.n_particles else 1.0
        if energy > self._energy_floor + self.energy_tolerance * max(scale, 1e-300):
            raise SimulationError(
                f"total energy rose from {self._energy_floor:.6g} J to {energy:.6g} J by step {self.step_count} "
                f"(t = {self.time:.6g} s): numerical instability (dt too large for the impacts?)",
                kind="energy", step=self.step_count, value=energy)
        self._energy_floor = min(self._energy_floor, energy)

    # ------------------------------------------------------------------ state
    @property
    def n_particles(self) -> int:
        return int(self._x.shape[0])

    @property
    def positions(self) -> np.ndarray:
        """(n, 3) centres [m] (a copy)."""
        return self._x.copy()

    @property
    def velocities(self) -> np.ndarray:
        """(n, 3) velocities [m/s] (a copy)."""
        return self._v.copy()

    @property
    def angular_velocities(self) -> np.ndarray:
        """(n, 3) angular velocities [rad/s] (a copy)."""
        return self._w.copy()

    @property
    def forces(self) -> np.ndarray:
        """(n, 3) total force on each grain at the last step, gravity included [N] (a copy)."""
        return self._f.copy()

    @property
    def radii(self) -> np.ndarray:
        return self._radius.copy()

    @property
    def masses(self) -> np.ndarray:
        return self._mass.copy()

    @property
    def inertia(self) -> np.ndarray:
        """Moments of inertia 2/5 m r² [kg m²]."""
        return 0.4 * self._mass * self._radius**2

    @property
    def ids(self) -> np.ndarray:
        return self._ids.copy()

    @property
    def kinetic_energy_translational(self) -> float:
        """Σ ½ m v² [J]."""
        return float(0.5 * np.sum(self._mass * np.sum(self._v**2, axis=1)))

    @property
    def kinetic_energy_rotational(self) -> float:
        """Σ ½ I ω² [J]."""
        return float(0.5 * np.sum(self.inertia * np.sum(self._w**2, axis=1)))

    @property
    def kinetic_energy(self) -> float:
        return self.kinetic_energy_translational + self.kinetic_energy_rotational

    @property
    def n_contacts(self) -> int:
        """Particle–particle contacts (δ > 0) in the current configuration."""
        if not self._list_valid:
            self._rebuild_list()
        d = self._x[np.repeat(np.arange(self.n_particles), np.diff(self._row_start))] - self._x[self._nbr]
        rs = self._radius[np.repeat(np.arange(self.n_particles), np.diff(self._row_start))] + self._radius[self._nbr]
        return int(np.sum(np.linalg.norm(d, axis=1) < rs))

    @property
    def walls(self) -> list[dict]:
        """Description of every wall: kind, geometry and removal time."""
        out = []
        for kind, g, t in zip(self._wall_type, self._wall_geom, self._wall_remove_at):
            d = {"kind": "plane", "point": g[:3].tolist(), "normal": g[3:].tolist()} if kind == kernels.PLANE \
                else {"kind": "box", "lower": g[:3].tolist(), "upper": g[3:].tolist()}
            d["remove_at"] = None if math.isinf(t) else float(t)
            out.append(d)
        return out

    # ------------------------------------------------------------------ checkpoint and output
    _STATE = ("_x", "_v", "_w", "_f", "_tq", "_radius", "_mass", "_ids", "_wall_type", "_wall_geom",
              "_wall_remove_at", "_wxi", "_wdelta", "_row_start", "_nbr", "_xi", "_x_ref", "gravity")
    _SCALARS = ("skin", "time_step_fraction", "initial_overlap_tolerance", "energy_tolerance", "threads",
                "parallel_threshold", "_next_id", "_list_valid", "_started", "_n_checked", "time", "step_count",
                "dt", "rebuilds", "removed_mass", "_energy_checked_at", "energy_check_steps",
                "removed_count", "_removed_energy", "_energy_floor", "_kinetic_peak")

    def save_checkpoint(self, path) -> Path:
        """Write the full state, contact history included, to ``path`` (.npz); a resumed run is bitwise
        identical to an uninterrupted one. The file is written beside and renamed, so a crash never leaves
        a half-written checkpoint."""
        path = Path(path)
        meta = {"format": CHECKPOINT_FORMAT, "contact": asdict(self.contact),
                "scalars": {k: getattr(self, k) for k in self._SCALARS}}
        tmp = path.with_name(path.name + ".tmp")
        with open(tmp, "wb") as fh:
            np.savez(fh, meta=np.array(json.dumps(meta)), **{k.lstrip("_"): getattr(self, k) for k in self._STATE})
        tmp.replace(path)
        return path

    @classmethod
    def load_checkpoint(cls, path) -> "Simulation":
        """Rebuild a simulation from :meth:`save_checkpoint`'s file."""
        with np.load(Path(path), allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
            if meta.get("format") != CHECKPOINT_FORMAT:
                raise ValueError(f"checkpoint format {meta.get('format')} is not {CHECKPOINT_FORMAT}")
            sim = cls(gravity=data["gravity"])
            for k in cls._STATE:
                setattr(sim, k, np.array(data[k.lstrip("_")]))
        sim.contact = ContactParameters(**meta["contact"]).resolved()
        for k, value in meta["scalars"].items():
            setattr(sim, k, value)
        return sim

    def write_vtk(self, path) -> list[str]:
        """Write the grains (and the walls) for ParaView: ``path``.vtu with radius, velocity, angular velocity
        and id per grain, and ``path``_walls.vtu with the boxes as hexahedra and the planes as squares."""
        from .vtk import write_particles, write_walls
        files = [write_particles(str(path), self._x, self._radius, self._v, self._w, self._ids)]
        if self._wall_type.shape[0]:
            files.append(write_walls(str(path) + "_walls", self._wall_type, self._wall_geom, self._x))
        return files
