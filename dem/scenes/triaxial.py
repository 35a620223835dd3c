"""Triaxial test: the internal friction angle of the grains (SPEC §2b; Marchelli et al. 2020, Table 2, Figs. 6-7).

A cubic sample of monodisperse spheres (D = 0.1 m, ρ = 2500 kg/m³, ~8000 grains) between six frictionless
planes, x, y and z each bounded by a pair, without gravity (at 100 kPa a 2 m sample under gravity would carry
a 30 kPa stress gradient the article's test does not have). Following Zhao et al. (2015) as the article does:

1. Isotropic compression with μ_s = μ_r = 0 (a dense packing): every wall pair is servo-controlled to
   σ0 = 100 kPa, starting from a jittered simple cubic lattice of spacing 1.2 D (a loose gas without
   contacts). Phase 1 ends ("settled") once every σ_i lies within ``stress_tolerance`` of σ0 and the grains'
   rms speed is below ``settle_velocity_number`` · sqrt(σ0/ρ), both for ``settle_updates`` consecutive servo
   updates; or at ``isotropic_max_time`` (the result then warns).
2. Axial compression with the test's (μ_s, μ_r): the z walls approach each other at a constant engineering
   strain rate ε̇ (each moves at ε̇ L_z0 / 2) while the x and y pairs keep σ_x = σ_y = σ0. The test ends at
   the axial strain ``max_axial_strain``.

Strain rate: the article's 2e-4 /s is too slow to run here; ε̇ is set by the inertial number
I = ε̇ D sqrt(ρ/σ0) (``inertial_number``, quasi-static for I ≲ 1e-3), and the result records both the target
I and the one met, ε̇ D sqrt(ρ/p̄) with p̄ the mean stress of phase 2. ψ must be checked to be independent of
it by runs at two rates.

Walls and stresses. The engine's walls are fixed while a run lasts; the servo moves them between chunks of
``servo_interval_steps`` steps with :meth:`dem.Simulation.move_plane` (each chunk is one call of
:func:`dem.kernels.advance`, which reads the geometry afresh and re-selects the walls within r + skin of each
grain at its start, and no neighbour-list rebuild is needed since the list holds grain pairs only). Walls
therefore move only between chunks, never inside one. A wall carries no velocity, so its
dashpot sees a moving wall as fixed; the error is the dashpot force at the wall speed, under 2 % of the wall
force at the rates used here. The stress on a wall is Σ k_n δ_iw over the grains touching it (δ from
``Simulation.wall_overlaps``, damping ignored) over the face area, the product of the other two wall spacings; σ_i
is the mean of the pair. p, q = :func:`dem.measurements.stress_invariants` (q = σ_z − σ_x, Eq. 2).

Servo (both phases, per axis, the two walls moving symmetrically): each update moves each wall of a pair by
u = g (σ_target − σ_i) A / (k_n max(N_c, 1)), g = ``servo_gain``, N_c the mean number of grains touching the
pair's walls, so that the instantaneous wall-contact stiffness k_n N_c would close the fraction g of the
error in one update; |u| is capped at the speed ``isotropic_inertial_number`` · sqrt(σ0/ρ) / D · L / 2 (the
compression rate of phase 1 while the gas has no contacts). The grains behind the first layer are softer
than k_n N_c, so the correction undershoots and the loop is stable for g ≤ 1. Undershooting also means that a
proportional law alone lags a dilating sample: in phase 2 the lateral walls add an integral term
w ← w + g_i (σ0 − σ_i) A / (k_n N_c) (``servo_integral_gain``, accumulated only while grains touch the walls
and capped like u), which learns the outward drift the dilation needs. With g = 0.5 and no integral term a
1000-grain sample dilating at I = 1e-3 runs 4-5 % above σ0 laterally; with it, within 0.5 %.

Recording: every ``record_strain`` of axial strain (and at the start), the stresses averaged over the servo
updates since the previous record, the axial strain ε_z = (L_z0 − L_z)/L_z0 and volumetric strain
ε_v = (V0 − V)/V0 (compression positive) go to ``triaxial_stress_strain.csv``. ψ_peak and ψ_res come from
:func:`dem.measurements.peak_and_residual_friction` over the rows with p > 0, with q/p clipped at 0 (the
first rows hover around q = 0 with noise of either sign).
"""
from __future__ import annotations

import csv
import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import Simulation, measurements
from ..contact import pair_contact_duration, pair_time_step_bound
from ..provenance import provenance, utc_now
from .parameters import check_range, jsonable_settings, setting, validate
from .presets import TRIAXIAL_PRESETS
from .runner import Observer, run_scene

AXES = ("x", "y", "z")


@dataclass(frozen=True)
class TriaxialParameters:
    """Settings of one triaxial test; ``None`` fields are filled from the ``fidelity`` preset or from others.

    mu_s (float): sliding friction of phase 2 [-]; mu_r (float): rolling coefficient of phase 2 [-]
        (default: the article's slit-dam material, Table 3). Walls are frictionless in both phases.
    D (float): grain diameter [m] (0.1); density (float): [kg/m³] (2500); n_grains (int): ~8000.
    k_n (float): normal stiffness [N/m] (1e6); k_t (float): tangential stiffness [N/m] (2/7 k_n);
        restitution (float): c [-] (0.8, the slit-dam material); alpha_t (float): tangential dashpot [-] (0).
    confining_pressure (float): σ0 [Pa] (100 kPa, isotropic and lateral).
    inertial_number (float): I of phase 2 [-] (5e-4), which sets ε̇ = I sqrt(σ0/ρ) / D.
    max_axial_strain (float): end of phase 2 [-] (0.3; a 1000-grain sample at I = 1e-3 still softens at 0.25).
    lattice_spacing (float): initial lattice spacing [D]; seed (int): its jitter.
    time_step_fraction (float): dt = f · t_c [-] (1/25); dt (float): [s].
    servo_interval_steps (int): steps between servo updates (10); servo_gain (float): g [-] (0.5);
        servo_integral_gain (float): g_i of the lateral walls' integral term in phase 2 [-] (0.02).
    isotropic_inertial_number (float): wall-speed cap of phase 1 as an inertial number [-] (1e-2).
    stress_tolerance (float): |σ_i/σ0 − 1| for phase 1 to end [-] (0.01); settle_velocity_number (float):
        rms grain speed over sqrt(σ0/ρ) for phase 1 to end [-] (1e-3); settle_updates (int): how many servo
        updates both must hold (50); isotropic_max_time (float): phase 1 time limit [s] (20).
    record_strain (float): axial strain between records [-] (0.002).
    fidelity (str): "paper" (8000 grains) or "smoke" (216 grains).
    """

    mu_s: float = setting(0.58, "-", 0.0, 10.0, doc="sliding friction μ_s of phase 2 (slit-dam material)")
    mu_r: float = setting(0.068, "-", 0.0, 10.0, doc="rolling coefficient μ_r of phase 2 (slit-dam material)")
    D: float = setting(0.1, "m", 0.0, 100.0, low_open=True, doc="grain diameter")
    density: float = setting(2500.0, "kg/m³", 0.0, 1e5, low_open=True, doc="grain density")
    n_grains: int | None = setting(None, "-", 8, 10**6, kind=int, doc="number of grains",
                                   default_doc="from the fidelity preset: " + ", ".join(
                                       f"{name} {preset['n_grains']}" for name, preset in TRIAXIAL_PRESETS.items()))
    k_n: float = setting(1.0e6, "N/m", 0.0, 1e12, low_open=True, doc="normal contact stiffness")
    k_t: float | None = setting(None, "N/m", 0.0, 1e12, low_open=True, doc="tangential contact stiffness",
                                default_doc="2/7 k_n")
    restitution: float = setting(0.8, "-", 0.0, 1.0, low_open=True,
                                 doc="restitution coefficient c (slit-dam material)")
    alpha_t: float = setting(0.0, "-", 0.0, 100.0, doc="tangential dashpot as a fraction of the normal one")
    confining_pressure: float = setting(1.0e5, "Pa", 0.0, 1e9, low_open=True,
                                        doc="confining stress σ0, isotropic and lateral")
    inertial_number: float = setting(5.0e-4, "-", 0.0, 0.1, low_open=True,
                                     doc="inertial number I of phase 2, setting the strain rate I sqrt(σ0/ρ)/D "
                                         "(quasi-static below about 1e-3)")
    max_axial_strain: float = setting(0.3, "-", 0.0, 0.6, low_open=True, doc="axial strain at which phase 2 ends")
    lattice_spacing: float = setting(1.2, "-", 1.0, 3.0, low_open=True, doc="initial lattice spacing over D")
    seed: int = setting(1, "-", 0, 2**63 - 1, kind=int, doc="seed of the lattice jitter")
    time_step_fraction: float = setting(1.0 / 25.0, "-", 0.0, 0.5, low_open=True,
                                        doc="time step over the contact duration t_c")
    dt: float | None = setting(None, "s", 0.0, None, low_open=True,
                               doc="time step, under the stability bound",
                               default_doc="time_step_fraction · t_c, t_c/25 by default")
    servo_interval_steps: int = setting(10, "-", 1, 10**6, kind=int, doc="steps between servo updates")
    servo_gain: float = setting(0.5, "-", 0.0, 1.0, low_open=True, doc="servo gain g")
    servo_integral_gain: float = setting(0.02, "-", 0.0, None,
                                         doc="integral gain g_i of the lateral walls in phase 2, at most servo_gain")
    isotropic_inertial_number: float = setting(1.0e-2, "-", 0.0, 1.0, low_open=True,
                                               doc="wall-speed cap of phase 1 as an inertial number")
    stress_tolerance: float = setting(0.01, "-", 0.0, 1.0, low_open=True,
                                      doc="largest |σ_i/σ0 - 1| for phase 1 to end")
    settle_velocity_number: float = setting(1.0e-3, "-", 0.0, 1.0, low_open=True,
                                            doc="largest rms grain speed over sqrt(σ0/ρ) for phase 1 to end")
    settle_updates: int = setting(50, "-", 1, 10**7, kind=int,
                                  doc="consecutive servo updates over which both must hold")
    isotropic_max_time: float = setting(20.0, "s", 0.0, 1e5, low_open=True, doc="time limit of phase 1")
    record_strain: float = setting(0.002, "-", 0.0, None, low_open=True,
                                   doc="axial strain between records, at most max_axial_strain")
    fidelity: str = setting("paper", "-", choices=tuple(TRIAXIAL_PRESETS),
                            doc="resolution preset of the scene (dem.scenes.presets)")

    def __post_init__(self):
        validate(self, ("fidelity",), allow_none=False)
        validate(self, ("mu_s", "mu_r", "D", "density", "k_n"), allow_none=False)
        if self.k_t is None:
            object.__setattr__(self, "k_t", 2.0 / 7.0 * self.k_n)
        validate(self, ("k_t", "restitution", "alpha_t"), allow_none=False)
        if self.n_grains is None:
            object.__setattr__(self, "n_grains", TRIAXIAL_PRESETS[self.fidelity]["n_grains"])
        validate(self, ("n_grains", "seed", "servo_interval_steps", "settle_updates", "confining_pressure",
                        "inertial_number", "max_axial_strain", "lattice_spacing", "time_step_fraction"),
                 allow_none=False)
        if self.dt is None:
            object.__setattr__(self, "dt", self.time_step_fraction * self.contact_duration)
        check_range("dt", self.dt, 0.0, pair_time_step_bound(max(self.k_n, self.k_t), self.mass, self.restitution), lower_open=True)
        validate(self, ("servo_gain",), allow_none=False)
        check_range("servo_integral_gain", self.servo_integral_gain, 0.0, self.servo_gain)
        validate(self, ("isotropic_inertial_number", "stress_tolerance", "settle_velocity_number",
                        "isotropic_max_time"), allow_none=False)
        check_range("record_strain", self.record_strain, 0.0, self.max_axial_strain, lower_open=True)

    @property
    def mass(self) -> float:
        """Grain mass [kg]."""
        return self.density * math.pi / 6.0 * self.D**3

    @property
    def contact_duration(self) -> float:
        """Damped duration t_c [s] of a grain–grain contact."""
        return pair_contact_duration(self.k_n, self.mass, self.restitution)

    @property
    def strain_rate(self) -> float:
        """Axial strain rate ε̇ = I sqrt(σ0/ρ) / D of phase 2 [1/s]."""
        return self.inertial_number * math.sqrt(self.confining_pressure / self.density) / self.D

    @property
    def isotropic_strain_rate(self) -> float:
        """Largest compression rate of phase 1 [1/s]."""
        return self.isotropic_inertial_number * math.sqrt(self.confining_pressure / self.density) / self.D


def lattice(params: TriaxialParameters) -> tuple[np.ndarray, float]:
    """Initial centres (n, 3) [m], a jittered cubic lattice centred on the origin, and its half side [m]."""
    side = int(math.ceil(params.n_grains ** (1.0 / 3.0) - 1e-9))
    s = params.lattice_spacing * params.D
    jitter = 0.5 * (params.lattice_spacing - 1.0) * params.D
    k, j, i = np.meshgrid(np.arange(side), np.arange(side), np.arange(side), indexing="ij")
    pts = (np.stack([i.ravel(), j.ravel(), k.ravel()], axis=1) - 0.5 * (side - 1)) * s
    pts = pts[:params.n_grains]
    rng = np.random.default_rng(params.seed)
    pts = pts + rng.uniform(-0.999 * jitter, 0.999 * jitter, pts.shape)
    return pts, 0.5 * side * s


def build(params: TriaxialParameters, threads: int | None = None) -> tuple[Simulation, np.ndarray]:
    """The sample between six planes (walls 2a: low side of axis a, 2a + 1: high side); returns it and the
    wall positions (3, 2) [m] as [[x_lo, x_hi], [y_lo, y_hi], [z_lo, z_hi]]."""
    # walls do work on the sample, so the engine's energy-growth check cannot apply: it is switched off
    sim = Simulation(gravity=(0.0, 0.0, 0.0), threads=threads, time_step_fraction=params.time_step_fraction,
                     energy_tolerance=math.inf)
    _set_phase_contact(sim, params, mu_s=0.0, mu_r=0.0)
    pts, half = lattice(params)
    for a in range(3):
        lo = np.zeros(3)
        lo[a] = -half
        nrm = np.zeros(3)
        nrm[a] = 1.0
        sim.add_plane(lo, nrm)
        sim.add_plane(-lo, -nrm)
    sim.add_spheres(pts, 0.5 * params.D, params.density)
    return sim, np.array([[-half, half]] * 3)


def _set_phase_contact(sim: Simulation, params: TriaxialParameters, *, mu_s: float, mu_r: float) -> None:
    sim.set_contact(k_n=params.k_n, k_t=params.k_t, restitution=params.restitution, mu_s=mu_s, mu_r=mu_r,
                    alpha_t=params.alpha_t, wall_mu_s=0.0, wall_mu_r=0.0)


def wall_forces(sim: Simulation) -> tuple[np.ndarray, np.ndarray]:
    """Normal force Σ k_n δ on each of the six walls [N] (damping ignored) and the grains touching each."""
    delta = sim.wall_overlaps  # overlaps at the last force evaluation, shape (n, 6)
    touching = delta > 0.0
    return sim.contact.k_n * np.where(touching, delta, 0.0).sum(axis=0), touching.sum(axis=0)


def wall_stresses(sim: Simulation, walls: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Stresses σ_x, σ_y, σ_z [Pa] (mean of each wall pair, compression positive) and grains per pair wall."""
    force, count = wall_forces(sim)
    lengths = walls[:, 1] - walls[:, 0]
    area = np.array([lengths[1] * lengths[2], lengths[0] * lengths[2], lengths[0] * lengths[1]])
    sigma = 0.5 * (force[0::2] + force[1::2]) / area
    return sigma, 0.5 * (count[0::2] + count[1::2])


def _place_walls(sim: Simulation, walls: np.ndarray) -> None:
    # the engine re-selects the walls near each grain at the start of every run call, so a move between
    # chunks needs nothing else; each plane keeps its other coordinates
    for a in range(3):
        for side in range(2):
            point = sim.walls[2 * a + side]["point"]
            point[a] = walls[a, side]
            sim.move_plane(2 * a + side, point)


def _servo_step(params, walls, sigma, n_touch, axes, interval, max_rate, integral=None) -> None:
    """Move the wall pairs of ``axes`` towards σ0 (in place); see the module docstring for the law.

    ``integral`` (3,) [m], when given, holds the integral term of each axis and is updated in place.
    """
    lengths = walls[:, 1] - walls[:, 0]
    area = np.array([lengths[1] * lengths[2], lengths[0] * lengths[2], lengths[0] * lengths[1]])
    for a in axes:
        # the wall displacement that would remove the whole error if only the touching contacts were springs
        full = (params.confining_pressure - sigma[a]) * area[a] / (params.k_n * max(n_touch[a], 1.0))
        cap = max_rate * 0.5 * lengths[a] * interval
        u = params.servo_gain * full
        if integral is not None and n_touch[a] > 0:
            integral[a] = min(max(integral[a] + params.servo_integral_gain * full, -cap), cap)
            u += integral[a]
        u = min(max(u, -cap), cap)
        walls[a, 0] += u
        walls[a, 1] -= u


class TriaxialScene:
    """The triaxial test's hooks for :func:`dem.scenes.runner.run_scene` (use :func:`run_triaxial`).

    One observation per servo update (every ``servo_interval_steps`` steps); the state holds the phase, the
    wall positions, the servo's integral term and the stress–strain rows, so a checkpoint resumes either
    phase. ``max_steps`` caps the steps of each phase.
    """

    name = "triaxial"

    def __init__(self, max_steps: int | None = None):
        self.max_steps = max_steps

    def build(self, params, threads):
        sim, walls = build(params, threads)
        return sim, {"walls0": walls.tolist()}

    def fresh_state(self, params, sim, geometry) -> dict:
        return {"settings": jsonable_settings(params), "geometry": geometry, "phase": 1,
                "walls": geometry["walls0"], "solid": sim.n_particles * math.pi / 6.0 * params.D**3,
                "iso": {"ended_by": None, "time": 0.0, "streak": 0, "updates": 0}, "phase2": None, "rows": [],
                "warnings": [], "wall_seconds": 0.0, "particle_steps": 0, "start_utc": utc_now()}

    @staticmethod
    def phase2_duration(params) -> float:
        """Time limit of phase 2 [s], generous: the strain rule ends the phase."""
        return 1.5 * params.max_axial_strain / params.strain_rate + 10 * params.servo_interval_steps * params.dt

    def observer(self, params, sim, state) -> Observer:
        max_steps = self.max_steps
        dt = params.dt
        interval = params.servo_interval_steps * dt
        v_scale = math.sqrt(params.confining_pressure / params.density)
        walls = np.array(state["walls"], dtype=float)
        iso, rows, warnings = state["iso"], state["rows"], state["warnings"]
        eps_dot = params.strain_rate

        def start_phase2(s: Simulation):
            if iso["ended_by"] == "max_time":
                warnings.append("phase 1 did not settle within isotropic_max_time")
            elif iso["ended_by"] == "max_steps":
                warnings.append("phase 1 stopped by the step limit before the sample settled")
            iso["time"] = s.time
            lengths0 = walls[:, 1] - walls[:, 0]
            iso["packing_fraction"] = state["solid"] / float(np.prod(lengths0))
            iso["lengths"] = lengths0.tolist()
            state["phase2"] = {"ended_by": None, "t_start": s.time, "steps_start": s.step_count, "acc": [],
                               "next": 0.0, "integral": [0.0, 0.0, 0.0]}
            state["phase"] = 2
            _set_phase_contact(s, params, mu_s=params.mu_s, mu_r=params.mu_r)

        def isotropic(s: Simulation):
            """One servo update of phase 1; True once the phase ends."""
            sigma, n_touch = wall_stresses(s, walls)
            iso["updates"] += 1
            v_rms = math.sqrt(np.mean(np.sum(s.state.v**2, axis=1)))
            ok = np.all(np.abs(sigma / params.confining_pressure - 1.0) < params.stress_tolerance) and \
                v_rms < params.settle_velocity_number * v_scale
            iso["streak"] = iso["streak"] + 1 if ok else 0
            iso["sigma"], iso["v_rms"] = sigma.tolist(), v_rms
            if iso["streak"] >= params.settle_updates:
                iso["ended_by"] = "settled"
                return True
            if max_steps is not None and s.step_count >= max_steps:
                iso["ended_by"] = "max_steps"
                return True
            _servo_step(params, walls, sigma, n_touch, (0, 1, 2), interval, params.isotropic_strain_rate)
            _place_walls(s, walls)
            if s.time >= params.isotropic_max_time - 0.5 * dt:
                iso["ended_by"] = "max_time"
                return True
            return False

        def strain_state():
            lengths0 = np.asarray(iso["lengths"])
            lengths = walls[:, 1] - walls[:, 0]
            return (lengths0[2] - lengths[2]) / lengths0[2], 1.0 - float(np.prod(lengths)) / float(np.prod(lengths0))

        def add_row(s: Simulation):
            phase2 = state["phase2"]
            acc = np.array(phase2["acc"])
            sigma = acc[:, :3].mean(axis=0)
            eps_z, eps_v = strain_state()
            p, q = measurements.stress_invariants(*sigma)
            rows.append({"t": s.time, "eps_z": eps_z, "eps_v": eps_v, "sigma_x": sigma[0], "sigma_y": sigma[1],
                         "sigma_z": sigma[2], "p": p, "q": q, "q_over_p": q / p if p > 0.0 else math.nan,
                         "n_contacts_walls": float(acc[:, 3].mean())})
            phase2["acc"] = []

        def axial(s: Simulation):
            """One servo update of phase 2; sets ``phase2["ended_by"]`` when the test ends."""
            phase2 = state["phase2"]
            lengths0 = np.asarray(iso["lengths"])
            sigma, n_touch = wall_stresses(s, walls)
            phase2["acc"].append([*sigma, float(n_touch.sum())])
            eps_z, _ = strain_state()
            if not rows or eps_z >= phase2["next"] - 1e-12:
                add_row(s)
                phase2["next"] = (math.floor(eps_z / params.record_strain + 1e-9) + 1) * params.record_strain
            if eps_z >= params.max_axial_strain - 1e-12:
                phase2["ended_by"] = "strain"
                return
            if max_steps is not None and s.step_count - phase2["steps_start"] >= max_steps:
                if phase2["acc"]:
                    add_row(s)
                phase2["ended_by"] = "max_steps"
                return
            integral = np.array(phase2["integral"])
            _servo_step(params, walls, sigma, n_touch, (0, 1), interval, params.isotropic_strain_rate, integral)
            phase2["integral"] = integral.tolist()
            du = min(0.5 * eps_dot * lengths0[2] * interval, 0.5 * (params.max_axial_strain - eps_z) * lengths0[2])
            walls[2, 0] += du
            walls[2, 1] -= du
            _place_walls(s, walls)
            if s.time - phase2["t_start"] >= self.phase2_duration(params) - 0.5 * dt:
                phase2["ended_by"] = "max_time"

        def record(s: Simulation):
            if state["phase"] == 1:
                if isotropic(s):
                    start_phase2(s)
            else:
                axial(s)
            state["walls"] = walls.tolist()

        def should_stop(s: Simulation):
            return state["phase2"]["ended_by"] if state["phase"] == 2 else None

        def describe(s: Simulation):
            if state["phase"] == 1:
                sigma = iso.get("sigma", [0.0, 0.0, 0.0])
                return {"phase": "isotropic", "sigma/sigma0": np.round(np.asarray(sigma) / params.confining_pressure,
                                                                        3).tolist()}
            return {"phase": "axial", "eps_z": f"{strain_state()[0]:.4f}",
                    "q/p": f"{rows[-1]['q_over_p']:.3f}" if rows else "-"}

        return Observer(record=record, should_stop=should_stop, describe=describe, interval=interval,
                        max_time=params.isotropic_max_time + self.phase2_duration(params) + 2 * interval, dt=dt,
                        record_at_start=False)

    def result(self, params, sim, state, ended_by, error) -> dict:
        phase2 = state["phase2"] or {"ended_by": None}
        if phase2["ended_by"] is None and error is None:
            phase2["ended_by"] = "max_time"
        return _result(params, sim, state["rows"], state["iso"], phase2,
                       {"wall": state["wall_seconds"], "particle_steps": state["particle_steps"]},
                       list(state["warnings"]), error, state["start_utc"], params.strain_rate)

    def write_outputs(self, out: Path, sim, result: dict, state: dict) -> None:
        _write_outputs(out, state["rows"])


def run_triaxial(params: TriaxialParameters, out_dir, *, threads: int | None = 1, progress: bool = False,
                 max_steps: int | None = None, resume: bool = False, checkpoint_every: float = 300.0) -> dict:
    """Run one triaxial test into ``out_dir``; returns the result dict, also written to ``result.json``.

    The stress–strain record goes to ``triaxial_stress_strain.csv``. ``max_steps`` caps the steps of each
    phase (for smoke runs: phase 1 then ends unsettled, with a warning). Numerical failure
    (:class:`dem.SimulationError`) gives ``status = "failed"``. Ctrl-C writes a checkpoint that
    ``resume=True`` continues (:func:`dem.scenes.runner.run_scene`).
    """
    return run_scene(TriaxialScene(max_steps), params, out_dir, threads=threads, progress=progress, resume=resume,
                     checkpoint_every=checkpoint_every)


def _result(params, sim, rows, iso, phase2, clock, warnings, error, start_utc, eps_dot) -> dict:
    nan = float("nan")
    ended_by = "error" if error is not None else phase2["ended_by"]
    base = {"scene": "triaxial", "settings": dataclasses.asdict(params), **provenance(), "start_utc": start_utc,
            "end_utc": utc_now(), "wall_seconds": clock["wall"], "particle_steps": clock["particle_steps"],
            "dt": params.dt, "contact_duration": params.contact_duration, "ended_by": ended_by, "t_end": sim.time,
            "n_grains": sim.n_particles, "strain_rate": eps_dot, "inertial_number": params.inertial_number,
            "isotropic": {k: iso.get(k) for k in ("ended_by", "time", "packing_fraction", "lengths", "sigma",
                                                   "v_rms")}}
    outcome = {"psi_peak": nan, "psi_res": nan, "eta_peak": nan, "eta_res": nan, "eps_peak": nan,
               "inertial_number_measured": nan, "p_mean": nan, "max_axial_strain_reached": nan,
               "series": {k: [r[k] for r in rows] for k in ("eps_z", "eps_v", "p", "q", "q_over_p")}}
    if error is not None:
        return {**base, **outcome, "warnings": warnings, "status": "failed", "error": f"{error.kind}: {error}"}
    good = [r for r in rows if r["p"] > 0.0 and math.isfinite(r["q_over_p"])]
    if rows:
        outcome["max_axial_strain_reached"] = rows[-1]["eps_z"]
    if len(good) >= 2 and max(r["eps_z"] for r in good) > 0.0:
        eps = np.array([r["eps_z"] for r in good])
        eta = np.clip(np.array([r["q_over_p"] for r in good]), 0.0, 3.0)
        outcome.update(measurements.peak_and_residual_friction(eps, eta))
        outcome["eps_peak"] = float(eps[int(np.argmax(eta))])
        p_mean = float(np.mean([r["p"] for r in good]))
        outcome["p_mean"] = p_mean
        outcome["inertial_number_measured"] = eps_dot * params.D * math.sqrt(params.density / p_mean)
    else:
        warnings.append("too few loaded records for a friction angle")
    if phase2["ended_by"] != "strain":
        warnings.append(f"phase 2 ended by {phase2['ended_by']} before max_axial_strain: the residual is not reached")
    return {**base, **outcome, "warnings": warnings, "status": "ok", "error": None}


def _write_outputs(out: Path, rows: list[dict]) -> None:
    columns = ["t", "eps_z", "eps_v", "sigma_x", "sigma_y", "sigma_z", "p", "q", "q_over_p", "n_contacts_walls"]
    with open(out / "triaxial_stress_strain.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=columns)
        writer.writeheader()
        writer.writerows(rows)
