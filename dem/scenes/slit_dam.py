"""Slit-check dam scene (SPEC §2c; Marchelli et al. 2020, Table 3 and Fig. 9) and its undisturbed reference.

Geometry (x downslope, y across 0..W, z normal to the floor): a flat channel floor z = 0, side walls y = 0
and y = W, a back wall x = 0, all frictional planes; no end wall — grains past the channel end are removed
and count as passed. The barrier is two wings of thickness ``barrier_thickness`` and height H from
x = x_barrier, leaving a central slit of width S = s_over_r · r; S/r = 0 closes the channel. ``barrier``
says what the wings are: two analytic boxes ("boxes", smooth faces and sharp slit edges), or fixed spheres of
diameter ``barrier_sphere_diameter`` ("spheres"; the article's "assembly of compacted spheres" whose motion
is prevented): a simple cubic packing inside each wing's volume, the rows along each axis stretched to span it
(the first and last sphere touch its faces, neighbours touch or stand apart by less than a diameter over the
row's count), so that the innermost column's surfaces lie on the slit edges (the slit between sphere surfaces
is S) and the slit edges are the rough faces of spheres, which can hold arches a smooth edge lets go. A wing
too narrow for one sphere is left out. ``no_barrier`` builds the same scene without the wings (the
undisturbed run of Eq. 8 and 9).

The mass is a cubic lattice of spacing 1.05 D, 18 sites across, 12 high, 36 long, filled x-major
(x slowest, then z, then y, as ``shared/peers/liggghts_slit_dam.py``) up to ``n_grains`` and centred across
the channel, back against x = 0; radii uniform in r (1 ± dispersion) from ``numpy.random.default_rng(seed)``,
the same draw as the LIGGGHTS peer. A perfect lattice is a trap: its columns 1.05 D apart never touch
sideways, the grains of each y-column slide down the channel in their own lane, and slits that differ by
less than a column spacing (S/r = 5 and 6) give bitwise the same run. So each centre is moved by a seeded
uniform offset of up to ``lattice_jitter`` times its free room (spacing/2 − r_i, ≈ 2.5 mm) along each axis,
which breaks the lanes without any overlap or injected energy; ``lattice_jitter = 0`` gives the peer's exact
lattice (used by the side-by-side benchmark). The barrier face is
``release_gap`` downstream of the front of the block.

Measurements (``dem.measurements``): K(t) upstream of the barrier face every observation interval (and, for
the record, K_all(t) of every grain in the channel: ``kinetic_energy.csv``); t0, the
first observation with a grain touching the barrier (``t0_from = "observation"``) or the engine's first
barrier contact, exact to the step (``t0_from = "contact"``); v_f, h_f, Fr at the last observation before t0 (for the
undisturbed run, before the front passes the barrier plane); E_K over t0 … t0 + 10 sqrt(H/g) against the
undisturbed K(t); m_stop (mass at rest upstream at the end), m_base from the undisturbed run, E_m (Eq. 9);
the ten-layer clogging times t_stop(z); the mechanism by rule v1 (``measurements.classify_mechanism``) and v2
(``measurements.classify_mechanism_v2``, on the whole clogged history), ``mechanism_rule`` saying whose letter
is ``mechanism``; ``ended_by``.
Rigid-limit check: ``overlap_max`` and ``overlap_mean_max``, the largest and the mean contact overlap δ/r
over the open contacts, each the highest of the observations; a result warns when the mean passes
``RIGID_MEAN_OVERLAP`` (1 %), beyond which E_m and E_K may depend on the stiffness.

Stop rule: the run ends ("rest") once the E_K window is past and the upstream kinetic energy has stayed below
``rest_energy_per_grain`` × (grains upstream) for ``rest_duration``; ("drained") once no grain is left
upstream after the window; with ``settle_fraction`` and ``settle_duration`` set (off by default), ("settled")
once, after the window, the mass upstream of the barrier face has fallen by less than ``settle_fraction`` ·
m_tot per second over the last ``settle_duration`` seconds (:func:`dem.measurements.retention_settled`): the
slit passes almost nothing any more although grains upstream still move; or at ``max_time`` ("max_time"),
which the result says. The undisturbed run keeps going until the window of a barrier run at the same
settings would be covered.

A result is ``final`` when the run ended by one of :data:`FINAL_ENDINGS` ("rest", "drained", "settled"): its
E_m and mechanism would not change with a longer run. A run cut by ``max_time`` or ``max_steps`` while still
moving, or a failed run, is not final, and its result warns that E_m and the mechanism may change.
"""
from __future__ import annotations

import csv
import dataclasses
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import Simulation, SimulationError, constitutive, measurements
from ..constitutive import friction_from_repose_angle
from ..contact import pair_contact_duration, pair_time_step_bound
from ..provenance import provenance, utc_now
from .parameters import check_range, jsonable_settings, setting, validate
from .presets import SLIT_DAM_PRESETS, fidelity_settings
from .runner import (CHECKPOINT, RESULT, CheckpointExists, Observer, at_rest, check_out_dir, check_run_options,
                     drain_rule_end, rest_rule_end, run_scene, track_rest, write_outputs)

G = 9.81
N_LAYERS = 10
MIN_WING = 1e-6  # [m]: a wing narrower than this is left out (a slit as wide as the channel, within rounding)
RIGID_MEAN_OVERLAP = 0.01  # [-]: the mean δ/r above which a run warns that it is not in the rigid limit
BARRIER_KINDS = ("boxes", "spheres")  # what the wings are built of (SlitDamParameters.barrier)
BARRIER_PACKING = "simple cubic"  # the packing of a barrier of spheres, recorded in the geometry
T0_SOURCES = ("observation", "contact")  # how t0 is found (SlitDamParameters.t0_from)
MECHANISM_RULES = ("v1", "v2")  # the mechanism rules (SlitDamParameters.mechanism_rule)
#: the measurement settings of physics version 2 (dem.PHYSICS_VERSION): SlitDamParameters(**PHYSICS2_MEASUREMENTS)
#: reads a run as version 2 did (the flow itself is the same in versions 2 and 3)
PHYSICS2_MEASUREMENTS = {"t0_from": "observation", "front_velocity": "mean", "front_height_quantile": 0.95,
                         "mechanism_rule": "v1"}
#: the measurement settings of each physics version a run of this engine can make (SlitDamParameters.physics_version)
MEASUREMENTS_OF_PHYSICS = {2: PHYSICS2_MEASUREMENTS, 3: {}, 4: {}}
#: the material map (dem.constitutive.MATERIAL_MAPS) from which each physics version's runs take their friction
#: for their φ; a run of a version whose map is not the default one is given that friction explicitly
#: (:func:`friction_of_physics`)
MATERIAL_MAP_OF_PHYSICS = {2: "eq6", 3: "eq6", 4: "heaps"}
#: the endings of a run whose outcomes are final: at rest, nothing left upstream, or no more outflow through
#: the slit (settled); "max_time" and "max_steps" cut a run still moving, "error" is a failed run
FINAL_ENDINGS = ("rest", "drained", "settled")
#: steps between two sorts of the grains into cell order (``dem.Simulation(sort_interval=...)``; None: never). A
#: numerical choice, not a setting: it changes only the order of the sums. ``benchmarks/sort_study.py`` measured
#: 1.09 times the particle-step rate over a whole run (θ = 35°, S/r 4) with outcomes equivalent at S/r 4 and 10,
#: and its rule made it the default
SORT_INTERVAL: int | None = 1000


def friction_of_physics(version: int, phi: float) -> dict:
    """The friction settings ``{"mu_s", "mu_r"}`` [-] a run of physics version ``version`` takes for its angle of
    repose ``phi`` [deg] when that version's material map (:data:`MATERIAL_MAP_OF_PHYSICS`) is not the default
    one (``dem.constitutive.DEFAULT_MATERIAL_MAP``); empty when it is, for the scene then derives the same friction
    itself, so the settings (and the run ids) are those of a run given nothing. ValueError for a version this
    engine cannot make, or a ``phi`` outside that version's map."""
    if version not in MATERIAL_MAP_OF_PHYSICS:
        raise ValueError(f"physics version must be one of {', '.join(map(str, sorted(MATERIAL_MAP_OF_PHYSICS)))} "
                         f"(the versions this engine's runs can be made as), got {version!r}")
    name = MATERIAL_MAP_OF_PHYSICS[version]
    if name == constitutive.DEFAULT_MATERIAL_MAP:
        return {}
    mu_s, mu_r = friction_from_repose_angle(phi, name)
    return {"mu_s": mu_s, "mu_r": mu_r}


@dataclass(frozen=True)
class SlitDamParameters:
    """Settings of one slit-dam run; ``None`` fields are filled from ``phi`` and the ``fidelity`` preset.

    theta : channel slope [deg], 0 <= theta < 90; phi : angle of repose [deg] turned into (mu_s, mu_r) by
    :func:`dem.constitutive.friction_from_repose_angle` unless mu_s and mu_r are given; s_over_r : slit width
    over the mean grain radius [-] (0: closed barrier); seed : lattice radii draw; fidelity : preset name
    (:mod:`dem.scenes.presets`); no_barrier : the undisturbed reference run.
    r [m], radius_dispersion [-], density [kg/m³], n_grains, channel_length [m], W [m], H [m],
    barrier_thickness [m], release_gap [m] (from the preset: 3.4 m, Table 3): geometry (barrier thickness is
    not in the article).
    barrier : "boxes" (two analytic boxes) or "spheres" (fixed spheres, see the module docstring);
    barrier_sphere_diameter [m] : diameter of the barrier's spheres, default 2 r, in [r, min(3 r,
    barrier_thickness, H)] (at 3 r the widest pore of the face still stops the smallest grain); None for
    boxes and without barrier, which do not use it.
    k_n [N/m], restitution [-], mu_s, mu_r, wall_mu_s, wall_mu_r [-]: contact law (wall: mu_s, 2 mu_r).
    dt [s], max_time [s], observe_interval [s], keep_downstream [m] (grains further than this past the
    barrier's back face are removed; None keeps the whole channel), rest_energy_per_grain [J],
    rest_duration [s]: numerics, from the fidelity preset unless given.
    settle_fraction [1/s], settle_duration [s]: the settled stop rule, off unless both are given (module
    docstring; :func:`dem.measurements.retention_settled`): after the E_K window the run ends "settled" once
    the upstream mass has fallen by less than settle_fraction · m_tot per second over the last
    settle_duration (at least observe_interval). E.g. 1e-3 /s over 10 s: less than 1 % of the released mass
    (≈ 76 of 7,640 grains) left upstream in the last 10 s.
    sleep_speed [m/s], sleep_duration [s]: sleeping grains, off unless both are given (``dem.Simulation``'s
    rule, checked at every observation): an island of grains whose speeds and r |ω| have stayed below
    sleep_speed for sleep_duration is no longer integrated until an awake grain touches it.
    t0_from : "contact" (default: t0 is the engine's first barrier contact, :func:`first_barrier_contact`,
    exact to the time step) or "observation" (the first observation instant with a grain touching the
    barrier, the measurement of physics version 2, which misses a contact shorter than the interval).
    front_velocity, front_height_quantile : how v_f and h_f are read off the section 1 m behind the foremost
    grain (:func:`dem.measurements.flow_front`'s ``velocity`` and ``height_quantile``): by default the
    fastest grain and the 90 % quantile, the readings closest to Table 4 in ``benchmarks/flow_front_study.py``
    (physics 2: "mean", 0.95).
    mechanism_rule : "v2" (default) or "v1", the rule whose letter is ``mechanism``; the result records both
    (``mechanism_v1``, ``mechanism_v2``, with ``mechanism_features`` and ``mechanism_features_v2``).
    :data:`PHYSICS2_MEASUREMENTS` gives back physics version 2's readings of the same flow.
    """

    theta: float = setting(35.0, "deg", 0.0, 90.0, high_open=True, doc="channel inclination θ", sweep=True)
    phi: float = setting(30.0, "deg", 0.0, 90.0, low_open=True, high_open=True,
                         doc="angle of repose φ of the granular material, turned into (mu_s, mu_r) by the "
                             "material map unless both are given (the default map, this engine's heaps, reaches "
                             "13.7-37.0; Eq. 6 up to 35.95)", sweep=True)
    s_over_r: float | None = setting(6.0, "-", 0.0, 1e6, doc="slit opening S over mean grain radius r (0: closed; "
                                     "None without barrier)", sweep=True)
    seed: int = setting(1, "-", 0, None, kind=int, doc="seed of the lattice radii and jitter", sweep=True)
    fidelity: str = setting("standard", "-", choices=tuple(SLIT_DAM_PRESETS),
                            doc="resolution preset of the scene (dem.scenes.presets)")
    no_barrier: bool = setting(False, "-", kind=bool, doc="the undisturbed reference run without barrier")
    r: float = setting(0.05, "m", 0.0, 10.0, low_open=True, doc="mean grain radius")
    radius_dispersion: float = setting(0.05, "-", 0.0, 0.5, doc="radii uniform in r (1 ± this)")
    density: float = setting(2500.0, "kg/m³", 0.0, 1e5, low_open=True, doc="grain density")
    n_grains: int | None = setting(None, "-", 1, 36 * 18 * 12, kind=int, doc="number of grains released",
                                   sweep=True)
    channel_length: float = setting(20.0, "m", 0.0, 1e4, low_open=True, doc="channel length", sweep=True)
    W: float = setting(1.9, "m", 0.0, 100.0, low_open=True, doc="channel width")
    H: float = setting(1.35, "m", 0.0, 100.0, low_open=True, doc="height of the barrier and channel walls")
    barrier_thickness: float = setting(0.2, "m", 0.0, 100.0, low_open=True, doc="barrier thickness along the flow")
    barrier: str = setting("boxes", "-", kind=str, choices=BARRIER_KINDS,
                           doc="what the wings are: 'boxes' (two analytic boxes) or 'spheres' (fixed spheres in a "
                               "simple cubic packing, rough slit edges)")
    barrier_sphere_diameter: float | None = setting(None, "m", 0.0, 100.0, low_open=True,
                                                    doc="diameter of the barrier's fixed spheres (barrier='spheres')",
                                                    default_doc="2 r; in [r, min(3 r, barrier_thickness, H)]")
    release_gap: float | None = setting(None, "m", 0.0, 1e3, doc="from the block's front to the barrier face")
    lattice_spacing: float = setting(1.05, "-", 1.0, 3.0, doc="lattice spacing over the mean diameter")
    lattice_jitter: float = setting(1.0, "-", 0.0, 1.0, doc="jitter as a fraction of each grain's free room")
    k_n: float = setting(1.0e6, "N/m", 0.0, 1e12, low_open=True, doc="normal contact stiffness", sweep=True)
    restitution: float = setting(0.8, "-", 0.0, 1.0, low_open=True, doc="restitution coefficient c")
    mu_s: float | None = setting(None, "-", 0.0, 2.0, doc="sliding friction coefficient μ_s", sweep=True)
    mu_r: float | None = setting(None, "-", 0.0, 1.0, doc="rolling resistance coefficient μ_r", sweep=True)
    wall_mu_s: float | None = setting(None, "-", 0.0, 2.0, doc="particle-wall sliding friction")
    wall_mu_r: float | None = setting(None, "-", 0.0, 2.0, doc="particle-wall rolling coefficient")
    dt: float | None = setting(None, "s", 0.0, None, low_open=True, doc="integration time step", sweep=True)
    max_time: float | None = setting(None, "s", 0.0, 1e5, low_open=True,
                                     doc="simulated time after which a run is stopped", sweep=True)
    observe_interval: float | None = setting(None, "s", 0.0, 10.0, low_open=True, doc="time between observations")
    keep_downstream: float | None = setting(None, "m", 0.0, 1e4, doc="grains further past the barrier are removed")
    rest_energy_per_grain: float | None = setting(None, "J", 0.0, None, low_open=True,
                                                  doc="rest threshold of the upstream kinetic energy per grain")
    rest_duration: float | None = setting(None, "s", 0.0, 1e5, doc="how long the upstream mass must stay at rest")
    settle_fraction: float | None = setting(None, "1/s", 0.0, 1.0, low_open=True,
                                            doc="settled stop rule: outflow rate from upstream of the barrier, as a "
                                                "fraction of the released mass per second, below which the run "
                                                "ends 'settled' (None: rule off)", default_doc="off")
    settle_duration: float | None = setting(None, "s", 0.0, 1e5, low_open=True,
                                            doc="settled stop rule: how long the outflow must stay below "
                                                "settle_fraction (None: rule off)", default_doc="off")
    sleep_speed: float | None = setting(None, "m/s", 0.0, 1.0, low_open=True,
                                        doc="sleeping grains: speed (and r |omega|) below which a grain is calm "
                                            "(None: no sleep)", default_doc="off")
    sleep_duration: float | None = setting(None, "s", 0.0, 1e5,
                                           doc="sleeping grains: how long every grain of an island must stay "
                                               "calm before it sleeps (None: no sleep)", default_doc="off")
    t0_from: str = setting("contact", "-", kind=str, choices=T0_SOURCES,
                           doc="how t0 is found: 'observation' (the first observation with a grain touching the "
                               "barrier; physics 2) or 'contact' (the engine's first barrier contact, to the step)")
    front_velocity: str = setting("max", "-", kind=str, choices=measurements.FRONT_VELOCITIES,
                                  doc="how v_f is read off the section 1 m behind the front: the slab's mean, "
                                      "its upper half or its fastest grain (measurements.flow_front)")
    front_height_quantile: float = setting(0.9, "-", 0.0, 1.0,
                                           doc="quantile of the grain tops in the section read as h_f")
    mechanism_rule: str = setting("v2", "-", kind=str, choices=MECHANISM_RULES,
                                  doc="the rule whose letter is the run's mechanism: 'v1' "
                                      "(measurements.classify_mechanism; physics 2) or 'v2' (the timed rule, "
                                      "measurements.classify_mechanism_v2, on the run's whole clogged history); "
                                      "both letters are recorded")

    def __post_init__(self):
        validate(self, ("fidelity", "theta", "s_over_r", "r", "radius_dispersion", "H", "W", "barrier_thickness",
                        "barrier", "barrier_sphere_diameter", "seed", "no_barrier", "density", "t0_from",
                        "front_velocity", "front_height_quantile", "mechanism_rule"))
        if self.no_barrier:
            # the undisturbed run has no slit and no barrier: its settings (and so its run id) must depend on
            # neither
            object.__setattr__(self, "s_over_r", None)
            object.__setattr__(self, "barrier", "boxes")
        elif self.s_over_r is None:
            raise ValueError("s_over_r must be given for a run with a barrier (only no_barrier=True has none)")
        if self.barrier != "spheres":
            object.__setattr__(self, "barrier_sphere_diameter", None)  # boxes have no spheres: one run id
        elif self.barrier_sphere_diameter is None:
            object.__setattr__(self, "barrier_sphere_diameter", 2.0 * self.r)
        preset = fidelity_settings(self.fidelity)
        for name, value in preset.items():
            if getattr(self, name) is None:
                object.__setattr__(self, name, value)
        if self.mu_s is None or self.mu_r is None:
            # version 2's readings make a run of version 2, whose friction is its own map's; else the default map
            version2 = self.reads_as_version_2()
            mu_s, mu_r = friction_from_repose_angle(self.phi, MATERIAL_MAP_OF_PHYSICS[2] if version2 else None)
            object.__setattr__(self, "mu_s", mu_s if self.mu_s is None else self.mu_s)
            object.__setattr__(self, "mu_r", mu_r if self.mu_r is None else self.mu_r)
        # overrides (a frictionless check, say) are contact parameters, not a material: phi then only labels
        # the run, and designkit leaves such runs out of its training table
        if self.wall_mu_s is None:
            object.__setattr__(self, "wall_mu_s", self.mu_s)
        if self.wall_mu_r is None:
            object.__setattr__(self, "wall_mu_r", 2.0 * self.mu_r)
        validate(self, ("mu_s", "mu_r", "wall_mu_s", "wall_mu_r", "n_grains"))
        if self.reads_as_version_2():
            maps = self.material_maps_of_friction()
            if maps and MATERIAL_MAP_OF_PHYSICS[2] not in maps:
                raise ValueError(f"mu_s, mu_r = {self.mu_s!r}, {self.mu_r!r} are the {maps[0]} map's friction for "
                                 f"phi = {self.phi!r}, but the measurement settings are physics version 2's, whose "
                                 f"runs take the {MATERIAL_MAP_OF_PHYSICS[2]} map's: give that friction "
                                 f"(friction_of_physics(2, phi)) or none")
        # the lattice's 18 columns must fit between the side walls: 18 spacings of 2 r within W
        check_range("lattice_spacing", self.lattice_spacing, 1.0 + self.radius_dispersion,
                    min(3.0, self.W / (18 * 2.0 * self.r)))
        validate(self, ("lattice_jitter",))
        # the barrier stands release_gap past the block's front (barrier_position), which lies at most `rows`
        # lattice spacings down the channel (the lattice fills 18 × 12 grains per row across the channel)
        rows = (int(self.n_grains) - 1) // (18 * 12) + 1
        x_face = (rows * self.lattice_spacing * 2.0 * self.r + self.r + self.release_gap + self.barrier_thickness)
        validate(self, ("channel_length",))
        if self.channel_length <= x_face:
            raise ValueError(f"channel_length must exceed {x_face:.3f} m, where the barrier's downstream face may "
                             f"stand ({rows} lattice rows of grains, release_gap = {self.release_gap:g} m and "
                             f"barrier_thickness = {self.barrier_thickness:g} m), got {self.channel_length!r}")
        if self.slit_width > self.W * (1.0 + 1e-9):
            raise ValueError(f"s_over_r must be at most W/r = {self.W / self.r:g} (slit wider than the channel), "
                             f"got {self.s_over_r}")
        if self.barrier == "spheres":
            d_b = self.barrier_sphere_diameter
            check_range("barrier_sphere_diameter", d_b, self.r, min(3.0 * self.r, self.barrier_thickness, self.H))
            r_pass = largest_passing_radius(self)
            r_small = self.r * (1.0 - self.radius_dispersion)
            if r_pass >= r_small:
                raise ValueError(f"barrier_sphere_diameter = {d_b:g} m at s_over_r = {self.s_over_r:g} leaves pores "
                                 f"in the barrier's face through which a grain of radius {r_pass:.4g} m passes (the "
                                 f"smallest grain has {r_small:.4g} m): give another barrier_sphere_diameter in "
                                 f"[{self.r:g}, {min(3.0 * self.r, self.barrier_thickness, self.H):g}] m or another "
                                 f"s_over_r")
        validate(self, ("max_time", "k_n", "restitution", "phi", "release_gap", "keep_downstream",
                        "rest_energy_per_grain", "rest_duration", "settle_fraction", "settle_duration", "sleep_speed",
                        "sleep_duration"))
        if (self.sleep_speed is None) != (self.sleep_duration is None):
            raise ValueError(f"sleep_speed and sleep_duration must be given together (both None: no sleep), got "
                             f"sleep_speed = {self.sleep_speed!r}, sleep_duration = {self.sleep_duration!r}")
        if (self.settle_fraction is None) != (self.settle_duration is None):
            raise ValueError(f"settle_fraction and settle_duration must be given together (both None: the settled "
                             f"stop rule is off), got settle_fraction = {self.settle_fraction!r}, "
                             f"settle_duration = {self.settle_duration!r}")
        if self.dt is None:
            object.__setattr__(self, "dt",
                               SLIT_DAM_PRESETS[self.fidelity]["time_step_fraction"] * self.contact_duration)
        check_range("dt", self.dt, 0.0, pair_time_step_bound(self.k_n, self.lightest_mass, self.restitution), lower_open=True)
        validate(self, ("observe_interval",))
        if self.settle_duration is not None and self.settle_duration < self.observe_interval:
            raise ValueError(f"settle_duration must be at least observe_interval = {self.observe_interval:g} s (the "
                             f"outflow is measured between observations), got {self.settle_duration!r}")

    @property
    def physics_version(self) -> int:
        """The physics version whose measurements and friction these settings make [-]: 2 when every setting of
        :data:`PHYSICS2_MEASUREMENTS` has its version-2 value (the friction is then version 2's map's, or set by
        hand: any other map's is refused); ``dem.PHYSICS_VERSION`` when the friction is the default map's for φ
        or set by hand (:meth:`material_maps_of_friction` empty); else the newest earlier version with today's
        measurements (:data:`MEASUREMENTS_OF_PHYSICS` empty) whose material map gives this friction.

        Versions 2 and 3 step the same flow and differ only in how it is read, so a run made now with version
        2's readings is a version-2 run: it can join a release of version 2 (a fresh run that answers a query
        outside such a release's region, :func:`designkit.recommend_slit`). Its result and run id say so. A
        version whose material map differs from today's is made by giving its friction
        (:func:`friction_of_physics`), which the campaign runner does for a sweep of that version.
        """
        from .. import PHYSICS_VERSION
        if self.reads_as_version_2():
            return 2
        maps = self.material_maps_of_friction()
        if not maps or constitutive.DEFAULT_MATERIAL_MAP in maps:  # set by hand, or today's map
            return PHYSICS_VERSION
        # an earlier version with today's measurements but another material map: known by its friction
        for version in sorted(MEASUREMENTS_OF_PHYSICS, reverse=True):
            if version != PHYSICS_VERSION and not MEASUREMENTS_OF_PHYSICS[version] and \
                    MATERIAL_MAP_OF_PHYSICS[version] in maps:
                return version
        return PHYSICS_VERSION

    def reads_as_version_2(self) -> bool:
        """Whether every setting of :data:`PHYSICS2_MEASUREMENTS` has its version-2 value."""
        return all(getattr(self, name) == value for name, value in PHYSICS2_MEASUREMENTS.items())

    def material_maps_of_friction(self) -> tuple[str, ...]:
        """The material maps (``dem.constitutive.MATERIAL_MAPS``) whose friction for φ is this run's (μ_s, μ_r)
        (relative 1e-12); empty for friction set by hand, as in a frictionless check."""
        out = []
        for name in constitutive.MATERIAL_MAPS:
            try:
                mu_s, mu_r = friction_from_repose_angle(self.phi, name)
            except ValueError:  # φ outside that map
                continue
            if math.isclose(self.mu_s, mu_s, rel_tol=1e-12) and math.isclose(self.mu_r, mu_r, rel_tol=1e-12):
                out.append(name)
        return tuple(out)

    @property
    def lightest_mass(self) -> float:
        """Mass of the smallest grain the radius dispersion allows [kg]."""
        return self.density * 4.0 / 3.0 * math.pi * (self.r * (1.0 - self.radius_dispersion)) ** 3

    @property
    def contact_duration(self) -> float:
        """Damped duration t_c [s] of a contact between the two lightest grains."""
        return pair_contact_duration(self.k_n, self.lightest_mass, self.restitution)

    @property
    def slit_width(self) -> float:
        """S [m] (0 without barrier)."""
        return 0.0 if self.s_over_r is None else self.s_over_r * self.r

    @property
    def time_scale(self) -> float:
        """sqrt(H/g) [s], the article's time unit."""
        return math.sqrt(self.H / G)


def lattice(params: SlitDamParameters) -> tuple[np.ndarray, np.ndarray]:
    """Initial centres (n, 3) [m] and radii (n,) [m] of the released block."""
    d = 2.0 * params.r
    spacing = params.lattice_spacing * d
    nx, ny, nz = 36, 18, 12
    i, k, j = np.meshgrid(np.arange(nx), np.arange(nz), np.arange(ny), indexing="ij")
    pts = np.stack([(i.ravel() + 0.5) * spacing,
                    (j.ravel() + 0.5) * spacing + (params.W - ny * spacing) / 2.0,
                    (k.ravel() + 0.5) * spacing], axis=1)[:params.n_grains]
    rng = np.random.default_rng(params.seed)
    radii = d * (1.0 + rng.uniform(-params.radius_dispersion, params.radius_dispersion, params.n_grains)) / 2.0
    if params.lattice_jitter > 0.0:
        # each centre moves by up to lattice_jitter x its free room (spacing/2 - r_i) along each axis, so no
        # two grains overlap; drawn after the radii so that the radii stay those of the LIGGGHTS peer
        room = (0.5 * spacing - radii) * params.lattice_jitter
        pts = pts + rng.uniform(-1.0, 1.0, (params.n_grains, 3)) * room[:, None]
    return pts, radii


def barrier_position(points: np.ndarray, params: SlitDamParameters) -> float:
    """x of the barrier's upstream face [m]: release_gap past the front of the block."""
    return float(points[:, 0].max()) + params.r + params.release_gap


def _row(lo: float, hi: float, d: float, anchor_high: bool) -> np.ndarray:
    """Centres [m] of a row of spheres of diameter ``d`` [m] inside [lo, hi]: as many as fit side by side, the
    first and the last touching the ends, neighbours equally spaced (touching, or apart by less than d over
    the count); a single sphere touches the end ``anchor_high`` names (hi if True)."""
    n = int(math.floor((hi - lo) / d * (1.0 + 1e-12)))
    if n <= 0:
        return np.zeros(0)
    if n == 1:
        return np.array([hi - 0.5 * d if anchor_high else lo + 0.5 * d])
    return np.linspace(lo + 0.5 * d, hi - 0.5 * d, n)


def wing_spans(params: SlitDamParameters) -> list[tuple[float, float, bool]]:
    """Across-channel spans (y_lo, y_hi [m], slit edge at y_hi) of the wings of a barrier of spheres: one span
    over the whole channel for a closed barrier (no seam), none for a wing narrower than one sphere."""
    d_b = params.barrier_sphere_diameter
    if params.slit_width == 0.0:
        return [(0.0, params.W, True)]
    slit_lo = (params.W - params.slit_width) / 2.0
    slit_hi = (params.W + params.slit_width) / 2.0
    spans = []
    if slit_lo >= d_b * (1.0 - 1e-12):
        spans.append((0.0, slit_lo, True))
    if params.W - slit_hi >= d_b * (1.0 - 1e-12):
        spans.append((slit_hi, params.W, False))
    return spans


def largest_passing_radius(params: SlitDamParameters) -> float:
    """Radius [m] of the largest sphere that passes through the upstream face of a barrier of spheres.

    A pore of the face is the rectangle of four neighbouring centres, spacings s_y and s_z: a sphere of radius
    sqrt(s_y² + s_z²)/2 − a (a the barrier spheres' radius) passes its middle. A wing of a single column leaves
    a gap L − d to the side wall (L its width): a sphere touching the wall and two neighbouring spheres of the
    column, a distance s_z apart, has radius ((L − a)² + s_z²/4 − a²) / (2 L). 0 without spheres.
    """
    d_b = params.barrier_sphere_diameter
    a = 0.5 * d_b
    z = _row(0.0, params.H, d_b, False)
    s_z = float(z[1] - z[0]) if z.size > 1 else 2.0 * params.H  # a single layer: open above (no lid)
    worst = 0.0
    for lo, hi, _ in wing_spans(params):
        y = _row(lo, hi, d_b, True)
        if y.size > 1:
            worst = max(worst, math.hypot(float(y[1] - y[0]), s_z) / 2.0 - a)
        else:
            span = hi - lo
            worst = max(worst, ((span - a) ** 2 + s_z * s_z / 4.0 - a * a) / (2.0 * span))
    return worst


def barrier_sphere_centres(params: SlitDamParameters, x_barrier: float) -> np.ndarray:
    """Centres (n, 3) [m] of the fixed spheres of a barrier of spheres: a simple cubic packing of each wing's
    volume (x_barrier … x_barrier + barrier_thickness, the wing's span across, 0 … H), rows from :func:`_row`,
    the single sphere of a short row against the upstream face, the floor and the slit edge."""
    d_b = params.barrier_sphere_diameter
    xs = _row(x_barrier, x_barrier + params.barrier_thickness, d_b, False)
    zs = _row(0.0, params.H, d_b, False)
    blocks = []
    for lo, hi, slit_at_hi in wing_spans(params):
        ys = _row(lo, hi, d_b, slit_at_hi)
        gx, gy, gz = np.meshgrid(xs, ys, zs, indexing="ij")
        blocks.append(np.stack([gx.ravel(), gy.ravel(), gz.ravel()], axis=1))
    return np.concatenate(blocks) if blocks else np.zeros((0, 3))


def build(params: SlitDamParameters, threads: int | None = None) -> tuple[Simulation, dict]:
    """The simulation of the scene and its geometry (x_barrier, slit bounds, removal plane, wall indices; for a
    barrier of spheres also their ids, count, diameter, packing and the slit width between their surfaces).

    The grains come first in the state arrays, the barrier's fixed spheres after them."""
    th = math.radians(params.theta)
    sim = Simulation(gravity=(G * math.sin(th), 0.0, -G * math.cos(th)), threads=threads,
                     sleep_speed=params.sleep_speed, sleep_duration=params.sleep_duration,
                     sort_interval=SORT_INTERVAL)
    sim.set_contact(k_n=params.k_n, restitution=params.restitution, mu_s=params.mu_s, mu_r=params.mu_r,
                    wall_mu_s=params.wall_mu_s, wall_mu_r=params.wall_mu_r)
    sim.add_plane((0, 0, 0), (0, 0, 1))
    sim.add_plane((0, 0, 0), (0, 1, 0))
    sim.add_plane((0, params.W, 0), (0, -1, 0))
    sim.add_plane((0, 0, 0), (1, 0, 0))
    points, radii = lattice(params)
    x_barrier = barrier_position(points, params)
    barrier_walls = []
    slit_lo = (params.W - params.slit_width) / 2.0
    slit_hi = (params.W + params.slit_width) / 2.0
    if not params.no_barrier and params.barrier == "boxes":
        x1 = x_barrier + params.barrier_thickness
        if params.slit_width == 0.0:
            # closed barrier: one box, since two wings meeting at a seam would both push a grain there
            barrier_walls.append(sim.add_box((x_barrier, 0.0, 0.0), (x1, params.W, params.H)))
        elif slit_lo > MIN_WING:
            barrier_walls.append(sim.add_box((x_barrier, 0.0, 0.0), (x1, slit_lo, params.H)))
            barrier_walls.append(sim.add_box((x_barrier, slit_hi, 0.0), (x1, params.W, params.H)))
        # else: the slit spans the channel (within MIN_WING of each side wall): no wings, as without barrier
    sim.add_spheres(points, radii, params.density)
    x_remove = params.channel_length
    if params.keep_downstream is not None:
        x_remove = min(x_remove, x_barrier + params.barrier_thickness + params.keep_downstream)
    geometry = {"x_barrier": x_barrier, "slit_y_min": slit_lo, "slit_y_max": slit_hi, "x_remove": x_remove,
                "barrier_walls": barrier_walls}
    if not params.no_barrier and params.barrier == "spheres":
        centres = barrier_sphere_centres(params, x_barrier)
        a = 0.5 * params.barrier_sphere_diameter
        ids = sim.add_spheres(centres, a, params.density, fixed=True)
        left = centres[:, 1] < params.W / 2.0
        if params.slit_width == 0.0:
            effective = 0.0
        else:  # between the innermost sphere surfaces (a wing left out: the channel's side wall)
            y_lo = float(centres[left, 1].max()) + a if left.any() else 0.0
            y_hi = float(centres[~left, 1].min()) - a if (~left).any() else params.W
            effective = y_hi - y_lo
        geometry.update(barrier_spheres=[int(i) for i in ids], barrier_sphere_count=int(ids.size),
                        barrier_sphere_diameter=params.barrier_sphere_diameter, barrier_packing=BARRIER_PACKING,
                        effective_slit_width=effective, barrier_passing_radius=largest_passing_radius(params))
    return sim, geometry


def first_barrier_contact(sim: Simulation, geometry: dict) -> float:
    """Time [s] of the first force evaluation at which a grain touched the barrier (inf: not yet, or no barrier).

    Read from the engine's first-contact times of the barrier's walls (:attr:`dem.Simulation.wall_first_contacts`)
    and of its fixed spheres (:attr:`dem.Simulation.fixed_first_contacts`, the spheres named by their ids in
    ``geometry["barrier_spheres"]``), which every step updates: a grain that touches a wing for a few
    milliseconds between two observations is found at the step its contact began, where an observation would
    see it only if it still touched then.
    """
    first = math.inf
    walls = np.asarray(geometry["barrier_walls"], dtype=np.int64)
    if walls.size:
        first = float(sim.wall_first_contacts[walls].min())
    spheres = barrier_sphere_mask(sim, geometry)
    if spheres.any():
        first = min(first, float(sim.fixed_first_contacts[spheres].min()))
    return first


def barrier_sphere_mask(sim: Simulation, geometry: dict) -> np.ndarray:
    """(n,) bool, True for the barrier's fixed spheres (by id, ``geometry["barrier_spheres"]``; none for boxes)."""
    ids = geometry.get("barrier_spheres")
    if not ids:
        return np.zeros(sim.n_particles, dtype=bool)
    return np.isin(sim.state.ids, np.asarray(ids, dtype=np.int64))


def grain_touches_spheres(sim: Simulation, spheres: np.ndarray) -> bool:
    """True if a free grain overlaps one of the spheres where ``spheres`` (n,) bool is True, now (from the
    positions: centre distance below the sum of the radii). Only grains within reach of the spheres' bounding
    box are compared, each with every sphere."""
    x, radius = sim.state.x, sim.state.radius
    xs, rs = x[spheres], radius[spheres]
    free = ~sim.state.fixed
    if not xs.shape[0] or not free.any():
        return False
    reach = float(rs.max()) + float(radius[free].max())
    near = free & np.all((x > xs.min(axis=0) - reach) & (x < xs.max(axis=0) + reach), axis=1)
    for i in np.flatnonzero(near):
        gap = np.sqrt(np.sum((xs - x[i]) ** 2, axis=1)) - rs - radius[i]
        if np.any(gap < 0.0):
            return True
    return False


class SlitDamScene:
    """The slit-dam scene's hooks for :func:`dem.scenes.runner.run_scene` (use :func:`run_slit_dam`)."""

    name = "slit-dam"

    def __init__(self, undisturbed: dict | None = None):
        self.undisturbed = undisturbed  # result of the matching no-barrier run (barrier runs only)

    def build(self, params, threads):
        return build(params, threads)

    def fresh_state(self, params, sim, geometry) -> dict:
        # the mass released: the grains, not the barrier's fixed spheres
        m_tot = float(sim.state.mass[~sim.state.fixed].sum())
        return {"settings": jsonable_settings(params), "geometry": geometry, "m_tot": m_tot,
                "t": [], "K": [], "K_all": [], "n_upstream": [], "m_upstream": [], "clog_t": [], "clogged": [],
                "t0": None,
                "t_front": None,
                "front": None, "below_since": None, "wall_seconds": 0.0, "particle_steps": 0,
                "start_utc": utc_now()}

    def observer(self, params, sim, state) -> Observer:
        geometry = state["geometry"]
        window = 10.0 * params.time_scale
        barrier_walls = np.asarray(geometry["barrier_walls"], dtype=np.int64)
        front_reading = {"velocity": params.front_velocity, "height_quantile": params.front_height_quantile}

        def rest_level(n_upstream: int) -> float:
            # the rest rule's level [J]: the negligible energy per grain times the grains upstream
            return params.rest_energy_per_grain * max(int(n_upstream), 1)

        def window_end():
            # when the stop rule may first end the run [s]: the E_K window after the impact (after the front's
            # arrival at the barrier's place, plus 1 s, for the undisturbed run); None before it
            reference = state["t0"] if not params.no_barrier else state["t_front"]
            return None if reference is None else reference + window + (1.0 if params.no_barrier else 0.0)

        def record(s: Simulation):
            # every measurement is of the free grains: the barrier's fixed spheres (if any) are left out
            if s.n_particles:
                s.remove_particles((s.state.x[:, 0] > geometry["x_remove"]) & ~s.state.fixed)
            free = ~s.state.fixed
            x, v, w = s.state.x[free], s.state.v[free], s.state.w[free]
            m, inertia, radius = s.state.mass[free], s.inertia[free], s.state.radius[free]
            upstream = x[:, 0] < geometry["x_barrier"]
            K = measurements.kinetic_energy(v, w, m, inertia, mask=upstream) if x.shape[0] else 0.0
            state["t"].append(s.time)
            state["K"].append(K)
            state["n_upstream"].append(int(upstream.sum()))
            state["m_upstream"].append(float(m[upstream].sum()) if x.shape[0] else 0.0)
            # K of every free grain still in the channel [J] (the E_K study's channel reading); a state saved
            # before this series existed resumes with NaN for its earlier observations
            state.setdefault("K_all", [math.nan] * (len(state["t"]) - 1))
            state["K_all"].append(measurements.kinetic_energy(v, w, m, inertia) if x.shape[0] else 0.0)
            if state["t0"] is None and not params.no_barrier:
                t_contact = first_barrier_contact(s, geometry) if params.t0_from == "contact" else math.inf
                if math.isfinite(t_contact):
                    state["t0"] = t_contact
                elif barrier_walls.size and bool(np.any(s.state.wdelta[:, barrier_walls] > 0.0)):
                    state["t0"] = s.time
                elif grain_touches_spheres(s, barrier_sphere_mask(s, geometry)):
                    state["t0"] = s.time
                elif x.shape[0]:
                    state["front"] = measurements.flow_front(x, v, radius, g=G, **front_reading)
            if params.no_barrier and state["t_front"] is None and x.shape[0]:
                if x[:, 0].max() >= geometry["x_barrier"]:
                    state["t_front"] = s.time
                else:
                    state["front"] = measurements.flow_front(x, v, radius, g=G, **front_reading)
            if state["t0"] is not None and x.shape[0] and geometry["slit_y_max"] > geometry["slit_y_min"]:
                clogged, _, _ = measurements.clogging_layer_state(
                    x, v, w, m, inertia, params.r, x_barrier=geometry["x_barrier"],
                    slit_y_min=geometry["slit_y_min"], slit_y_max=geometry["slit_y_max"], H=params.H,
                    n_layers=N_LAYERS)
                state["clog_t"].append(s.time)
                state["clogged"].append([bool(c) for c in clogged])
            track_rest(state, s.time, K, rest_level(upstream.sum()))
            if x.shape[0]:
                worst, mean = s.overlap_ratios()
                state["overlap_max"] = max(state.get("overlap_max", 0.0), worst)
                state["overlap_mean_max"] = max(state.get("overlap_mean_max", 0.0), mean)

        def should_stop(s: Simulation):
            start = window_end()
            if start is None:
                # the front has not reached the barrier: stop only when everything is at rest upstream
                if at_rest(state, s.time, params.rest_duration):
                    return "rest"
                return None
            if s.time < start:
                return None
            if state["n_upstream"] and state["n_upstream"][-1] == 0:
                return "drained"
            if at_rest(state, s.time, params.rest_duration):
                return "rest"
            if params.settle_fraction is not None and measurements.retention_settled(
                    state["t"], state["m_upstream"], state["m_tot"], params.settle_fraction, params.settle_duration,
                    t_start=start):
                return "settled"
            return None

        def describe(s: Simulation):
            return {"upstream": state["n_upstream"][-1] if state["n_upstream"] else s.n_particles,
                    "K": f"{state['K'][-1]:.3g} J" if state["K"] else "-"}

        def estimate_end(s: Simulation):
            # the earlier of the rest rule's and the drained rule's foreseen ends (dem.scenes.runner.rest_rule_end,
            # drain_rule_end), not before the stop rule's window closes; none before the front has reached the
            # barrier (or the barrier's place)
            start = window_end()
            if start is None or not state["K"]:
                return None
            ends = [rest_rule_end(state["t"], state["K"], rest_level(state["n_upstream"][-1]), state["below_since"],
                                  params.rest_duration, earliest=start, latest=params.max_time),
                    drain_rule_end(state["t"], state["n_upstream"], earliest=start, latest=params.max_time)]
            ends = [end for end in ends if end is not None]
            return min(ends) if ends else None

        return Observer(record=record, should_stop=should_stop, describe=describe, estimate_end=estimate_end,
                        interval=params.observe_interval, max_time=params.max_time, dt=params.dt)

    def result(self, params, sim, state, ended_by, error) -> dict:
        return _result(params, sim, state, ended_by, params.dt, self.undisturbed, error)

    def write_outputs(self, out: Path, sim, result: dict, state: dict) -> None:
        with open(out / "kinetic_energy.csv", "w", newline="") as fh:
            writer = csv.writer(fh)
            writer.writerow(["t", "K", "n_upstream", "m_upstream", "K_all"])
            writer.writerows(zip(state["t"], state["K"], state["n_upstream"], state["m_upstream"], state["K_all"]))
        if state["clog_t"]:
            with open(out / "clogging.csv", "w", newline="") as fh:
                writer = csv.writer(fh)
                writer.writerow(["t"] + [f"layer_{k}" for k in range(N_LAYERS)])
                for t, row in zip(state["clog_t"], state["clogged"]):
                    writer.writerow([t] + [int(c) for c in row])


def run_slit_dam(params: SlitDamParameters, out_dir, *, threads: int | None = 1, progress: bool = False,
                 undisturbed: dict | None = None, resume: bool = False, max_steps: int | None = None,
                 vtk_every: float | None = None, checkpoint_every: float = 300.0) -> dict:
    """Run one slit-dam scene into ``out_dir``; returns the result dict, also written to ``result.json``.

    For a barrier run, ``undisturbed`` is the result of the matching no-barrier run; when None it is run
    (or reused from ``out_dir/undisturbed`` if already there with the same settings). Numerical failure
    (:class:`dem.SimulationError`) gives a result with ``status = "failed"`` and no measurements; the rest is
    :func:`dem.scenes.runner.run_scene`'s.
    """
    check_run_options(max_steps, vtk_every, checkpoint_every)
    out = check_out_dir(out_dir)
    if not resume and (out / CHECKPOINT).exists():
        raise CheckpointExists(f"{out} holds the checkpoint of an interrupted run: continue it with resume "
                               f"(--resume {out}), or give another folder")
    if not params.no_barrier and undisturbed is None:
        undisturbed = _undisturbed_for(params, out / "undisturbed", threads=threads, progress=progress,
                                       max_steps=max_steps, resume=resume)
    scene = SlitDamScene(undisturbed)
    if not params.no_barrier and undisturbed is not None and undisturbed.get("status", "ok") != "ok":
        # without its reference a barrier run has no m_base and no K(t) to compare with: fail it unrun
        sim, geometry = build(params, threads)
        state = scene.fresh_state(params, sim, geometry)
        reason = SimulationError(f"its undisturbed reference run failed ({undisturbed.get('error')}), so E_m and "
                                 f"E_K cannot be measured", kind="reference", step=0)
        result = scene.result(params, sim, state, "error", reason)
        write_outputs(scene, out, sim, result, state)
        return result
    return run_scene(scene, params, out, threads=threads, progress=progress, resume=resume, max_steps=max_steps,
                     vtk_every=vtk_every, checkpoint_every=checkpoint_every)


def _undisturbed_for(params, out: Path, **kwargs) -> dict:
    reference = dataclasses.replace(params, no_barrier=True)
    existing = out / RESULT
    if existing.exists():
        with open(existing) as fh:
            previous = json.load(fh)
        # only a complete reference: one cut off by a step limit (a short look with max_steps) is run again
        if (previous.get("settings") == jsonable_settings(reference) and previous.get("status") == "ok"
                and previous.get("ended_by") in FINAL_ENDINGS + ("max_time",)):
            return previous
    return run_slit_dam(reference, out, **kwargs)


def energy_breaking_against(t_barrier, K_barrier, undisturbed: dict, t0: float, window: float) -> float:
    """E_K of a barrier run's K(t) (t [s], K [J]) against its undisturbed run's result (``kinetic_energy``
    with ``t`` and ``K``, and ``ended_by``) over t0 … t0 + window [s] (:func:`measurements.energy_breaking_efficiency`).
    An undisturbed run that ended at rest or drained before the window closed keeps its last K."""
    t_u = np.asarray(undisturbed["kinetic_energy"]["t"], dtype=float)
    K_u = np.asarray(undisturbed["kinetic_energy"]["K"], dtype=float)
    if undisturbed.get("ended_by") in ("rest", "drained") and t_u[-1] < t0 + window:
        # the undisturbed mass had stopped or left: its K stays at its last value
        t_u = np.append(t_u, t0 + window)
        K_u = np.append(K_u, K_u[-1])
    return measurements.energy_breaking_efficiency(np.asarray(t_barrier), np.asarray(K_barrier), t_u, K_u, t0,
                                                   window)


def is_final(ended_by: str | None, status: str = "ok") -> bool:
    """Whether a run's outcomes are final: it succeeded and ended by one of :data:`FINAL_ENDINGS` ("rest",
    "drained", "settled"). False for a run cut by "max_time" or "max_steps" (still moving) and a failed run."""
    return status == "ok" and ended_by in FINAL_ENDINGS


def _result(params, sim, state, ended_by, dt, undisturbed, error) -> dict:
    """The result dict; ``final`` is :func:`is_final` of the run's ending (False for a failed run)."""
    base = {"scene": "slit-dam", "settings": dataclasses.asdict(params), **provenance(),
            "physics_version": params.physics_version,
            "start_utc": state["start_utc"],
            "end_utc": utc_now(), "wall_seconds": state["wall_seconds"], "particle_steps": state["particle_steps"],
            "awake_share": sim.awake_share, "sort_interval": sim.sort_interval, "dt": dt,
            "ended_by": ended_by, "final": is_final(ended_by, "ok" if error is None else "failed"),
            "t_end": sim.time, "geometry": state["geometry"]}
    nan = float("nan")
    outcome = {"E_m": nan, "E_K": nan, "mechanism": None, "v_f": nan, "h_f": nan, "Fr": nan, "t0": nan,
               "m_tot": state["m_tot"], "m_stop": nan, "m_base": nan, "t_stop": [nan] * N_LAYERS,
               "t_stop_z": [(k + 0.5) * params.H / N_LAYERS for k in range(N_LAYERS)],
               "kinetic_energy": {"t": state["t"], "K": state["K"]}, "mechanism_features": None,
               "mechanism_v1": None, "mechanism_v2": None, "mechanism_features_v2": None,
               "removed_mass": sim.removed_mass, "overlap_max": state.get("overlap_max", nan),
               "overlap_mean_max": state.get("overlap_mean_max", nan)}
    if error is not None:
        return {**base, **outcome, "status": "failed", "error": f"{error.kind}: {error}"}
    front = state["front"] or {}
    outcome.update(v_f=front.get("v_f", nan), h_f=front.get("h_f", nan), Fr=front.get("Fr", nan))
    x_b = state["geometry"]["x_barrier"]
    free = ~sim.state.fixed  # the grains, not the barrier's fixed spheres
    m_stop = measurements.mass_at_rest_upstream(sim.state.x[free], sim.state.v[free], sim.state.mass[free], x_b) \
        if free.any() else 0.0
    outcome["m_stop"] = m_stop
    warnings = []
    if params.no_barrier:
        outcome["m_base"] = m_stop
        outcome["t0"] = state["t_front"] if state["t_front"] is not None else nan
    elif state["t0"] is None and ended_by in ("max_time", "max_steps"):
        # cut off before the front reached the barrier: nothing of the barrier's effect was seen
        outcome["m_base"] = float(undisturbed["m_stop"]) if undisturbed is not None else nan
        warnings.append(f"stopped by {ended_by} at t = {sim.time:.3g} s before the flow front reached the barrier: "
                        f"E_m, E_K and the mechanism are not measured")
    else:
        t0 = state["t0"]
        outcome["t0"] = t0 if t0 is not None else nan
        m_base = float(undisturbed["m_stop"]) if undisturbed is not None else nan
        outcome["m_base"] = m_base
        try:
            outcome["E_m"] = measurements.retention_efficiency(m_stop, m_base, state["m_tot"])
        except ValueError as exc:
            warnings.append(f"E_m undefined: {exc}")
        if t0 is not None and undisturbed is not None:
            try:
                outcome["E_K"] = energy_breaking_against(state["t"], state["K"], undisturbed, t0,
                                                         10.0 * params.time_scale)
            except ValueError as exc:
                warnings.append(f"E_K undefined: {exc}")
            if state["clog_t"]:
                t_stop = measurements.clogging_times(np.asarray(state["clog_t"]), np.asarray(state["clogged"]), t0)
                outcome["t_stop"] = [float(v) for v in t_stop]
        e_m = outcome["E_m"] if math.isfinite(outcome["E_m"]) else 0.0
        if params.slit_width > 0.0:
            outcome["mechanism_features"] = measurements.mechanism_features(np.asarray(outcome["t_stop"]), e_m,
                                                                           H=params.H, g=G)
            t_stop = np.asarray(outcome["t_stop"])
            history = ({"times": np.asarray(state["clog_t"]), "clogged_history": np.asarray(state["clogged"])}
                       if state["clog_t"] else {})
            outcome["mechanism_v1"] = measurements.classify_mechanism(t_stop, e_m, H=params.H, g=G)
            outcome["mechanism_v2"] = measurements.classify_mechanism_v2(t_stop, e_m, H=params.H, g=G, **history)
            outcome["mechanism_features_v2"] = measurements.mechanism_features_v2(t_stop, e_m, H=params.H, g=G,
                                                                                 **history)
            outcome["mechanism"] = outcome[f"mechanism_{params.mechanism_rule}"]
        else:
            warnings.append("closed barrier (S/r = 0): no slit, so no clogging times and no mechanism")
    if ended_by == "max_time":
        warnings.append("stopped by the time limit: late clogging may be read as ineffective")
    if not base["final"] and (params.no_barrier or state["t0"] is not None):
        rule = ("" if params.settle_fraction is not None else
                ", or end the run when the slit passes almost nothing (settle_fraction, settle_duration)")
        warnings.append(f"not final: stopped by {ended_by} at t = {sim.time:.3g} s while the flow still moved, so "
                        f"{'m_base' if params.no_barrier else 'E_m and the mechanism'} may change with a longer run; "
                        f"run it again with a longer max_time{rule}")
    if outcome["overlap_mean_max"] > RIGID_MEAN_OVERLAP:
        warnings.append(f"mean contact overlap reached {100 * outcome['overlap_mean_max']:.2g} % of the radius "
                        f"(rigid limit: under {100 * RIGID_MEAN_OVERLAP:g} %): results may depend on k_n")
    return {**base, **outcome, "warnings": warnings, "status": "ok", "error": None}
