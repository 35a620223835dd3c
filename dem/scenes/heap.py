"""Heap formation after Zhou et al. (2002): the validation scene of SPEC §2a (Marchelli et al. 2020, Table 1, Fig. 4).

Geometry (x across the plate, y through the container's thickness, z up; the plate's top face is z = 0):

* a horizontal plate, a box of width L_x = ``width_in_D`` · D along x (centred on x = 0) and 2 D thick;
* the reservoir above it: L_x wide, L_y = ``height_in_D`` · D high, between a front and a back wall (planes
  y = ±T/2) of thickness T = ``thickness_in_D`` · D. The article reads "a reservoir with dimensions L_x = 20D and
  L_y = 40D placed over a horizontal plate"; following its Fig. 4 (x across, y up) L_x is the plate's width and
  L_y the reservoir's height. The third dimension is not in the article: the default T = 12 D is the thickness
  at which Table 1's 10,640 grains, at the packing fraction of a poured random packing (≈ 0.6), fill the
  20 D × 40 D reservoir (T = N π/6 / (0.6 · 800) D ≈ 11.6 D). Zhou et al. (2001) found φ falls as T grows,
  so T is recorded with every result;
* two side gates of height L_g = ``gate_in_D`` · D at the plate's edges x = ±L_x/2. Before ``t_open`` each
  side of the reservoir is closed by a plane x = ±L_x/2 (removed at ``t_open``, ``remove_at``); above the
  gate a permanent box (the rest of the side wall) starts at z = L_g. Its inner face is set back by
  0.01 D from the gate plane, so that before the opening a grain against the side is pushed by one wall,
  not two (the grains' overlap with the gate plane is orders of magnitude below 0.01 D at these pressures);
* the collecting surface, a plane 20 D (``drop_in_D``) below the plate. Grains whose centre falls more than
  2 D below the plate's top have left the plate for good (a grain bouncing off the collecting surface with
  c = 0.2 rises at most c² · 20 D = 0.8 D) and are removed; their mass is ``removed_mass``.

Every wall uses the particle–wall values of Table 1 (μ_s,w = 1.5 μ_s, μ_r,w = 2 μ_r); the engine has one
set of wall coefficients. The grains start on a simple cubic lattice of spacing ``lattice_spacing`` · D,
filled layer by layer from the plate up, each centre jittered by up to ±(spacing − D)/2 per axis (no two
grains can overlap), so that the column collapses into a random packing while it settles; the gates open
at ``t_open`` (default: the free-fall time of the lattice's height plus 5 sqrt(D/g)).

Stop rule ("ended_by"): after the gates are open, the run ends ("rest") once the kinetic energy of the
grains left on the plate has stayed below ``rest_energy_ratio`` · n_plate · m g D for ``rest_duration``
(the default 1e-5 is about the slit-dam scene's 1e-5 J per 0.1 m grain as a fraction of that grain's m g D);
"drained" when no grain is left on the plate; or at ``max_time`` ("max_time", the result then warns).
The kinetic energy never reaches zero exactly: the contact law has no twisting resistance, so a grain
spinning about its contact normal keeps spinning (one such grain can carry ~2e-4 m g D on a settled heap),
and the threshold sits above such a floor.
A grain is on the plate when its centre lies above z = −r/2 and within |x| ≤ L_x/2.

Angle of repose (:func:`heap_repose_angle`): the heap on the plate is a ridge across the thickness with
two flanks. Each flank is the set of grains on one side of the plate's centre x = 0 (the geometry is
symmetric, and a fixed split keeps a noisy crest from moving the segments); the horizontal coordinate is
|x|, the distance from the centre, and :func:`dem.measurements.angle_of_repose` splits it into the
article's ten segments from the innermost to the outermost grain, takes the highest grain of each (over
the whole thickness) and fits a line. φ is the mean of the two flanks' angles. The flank ends where the
plate ends, so its outer segments hold the heap's toe (one or two grain layers left at the plate's edge): on a
2,000-grain heap, dropping the outer 2 D of each flank raised φ by about 1°. The article's method keeps them,
and so does this one.
The fixed split has a cost when the crest is off the centre: the steeper flank's half then holds part of the
other flank (on a synthetic ridge of 25° and 35° flanks, crest 2 D off the centre of the 20 D plate, it reads
29° for the 35° flank and the mean 3° low). So the result also carries the ridge fit
(:func:`dem.measurements.ridge_repose_angles`): the same highest grains in 20 segments across the plate, one
continuous two-flank line fitted with its crest, ``phi_ridge_deg`` (on synthetic packed ridges of 20-40° flanks,
symmetric or not: no bias beyond 0.2°, 0.4-1° of scatter per flank, 3° at worst; ``tests/dem/test_measurements_flank.py``).

Production grains (:func:`production_heap_parameters`): the same test made of the slit-dam scene's grains, for
the map φ(μ_s, μ_r) (``benchmarks/material_map.py``). The article's Table 2 runs its heap-formation tests with
those grains (7,640 of D = 0.1 m) and "the heap-formation procedure described in the previous section", so
the geometry is the one above scaled with D, every length in grain diameters: at D = 0.1 m the plate is
L_x = 2 m wide, the reservoir L_y = 4 m high and T = 1.2 m thick, the gates L_g = 0.5 m high and the collecting
surface 2 m below. Radii are uniform in D/2 (1 ± 0.05) (``radius_dispersion``, drawn after the jitter, which
shrinks to ±(s − D_max)/2 with D_max = 1.05 D); 7,640 grains fill a lattice of 16 × 10 sites by 48 layers
(spacing 1.2 D, 5.8 m high), which settles to a column about 28 D high before the gates open. The stiffness
number k_n D / (m g) is then 7.8e3, that of the Table 1 runs of ``benchmarks/heap_validation.py`` at 10 mm.

Time step: the contact law returns c = 0.2 within 1 % for dt ≤ t_c/50, so ``time_step_fraction`` = 1/50; t_c
is the damped contact time of the two lightest grains the dispersion allows.
Stiffness: Zhou et al. (2001) found φ insensitive to stiffness and damping, so ``k_n`` may be softened to
speed a run up (dt grows as 1/sqrt(k_n)); the value used is part of ``settings``, and whether φ stays put
is a measurement to make, not an assumption.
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
from .presets import HEAP_PRESETS, HEAP_PRODUCTION_GRAINS
from .runner import Observer, at_rest, run_scene, track_rest

#: the parts of the model (``dem.PHYSICS_CHANGES``) a heap run depends on: it is given its friction, so the
#: material map is not among them
PHYSICS_PARTS = frozenset({"engine", "heap"})

G = 9.81
#: Table 1 of the article: particle-particle rolling coefficient for each grain diameter D [m].
TABLE1_MU_R = {0.002: 0.05, 0.005: 0.04, 0.010: 0.02}
REMOVE_BELOW_IN_D = 2.0       # grains whose centre is this far below the plate top have left it [D]
SIDE_WALL_SETBACK_IN_D = 0.01  # set-back of the upper side walls from the gate planes [D]
PLATE_THICKNESS_IN_D = 2.0
#: steps between two sorts of the grains into cell order (``dem.Simulation(sort_interval=...)``; None: never), as
#: in the slit-dam scene (:data:`dem.scenes.slit_dam.SORT_INTERVAL`)
SORT_INTERVAL: int | None = 1000


def table1_mu_r(D: float) -> float | None:
    """μ_r of Table 1 for a grain diameter D [m] (2, 5 or 10 mm), or None for any other D."""
    for d, mu_r in TABLE1_MU_R.items():
        if math.isclose(D, d, rel_tol=1e-9):
            return mu_r
    return None


@dataclass(frozen=True)
class HeapParameters:
    """Settings of one heap-formation run; ``None`` fields are filled from Table 1, D and the ``fidelity``.

    D (float): grain diameter [m], > 0 (Table 1: 0.002, 0.005, 0.01); density (float): [kg/m³].
    mu_s (float): particle–particle sliding friction [-] (0.4); mu_s_w (float): particle–wall [-] (1.5 μ_s).
    mu_r (float): particle–particle rolling coefficient [-]; default from Table 1 by D (0.05/0.04/0.02 for
        D = 2/5/10 mm), required for any other D. mu_r_w (float): particle–wall [-] (2 μ_r).
    k_n (float): normal stiffness [N/m] (1e6; may be softened, see the module docstring); k_t (float):
        tangential stiffness [N/m] (2/7 k_n); restitution (float): c [-] (0.2); alpha_t (float): tangential
        dashpot as a fraction of the normal one [-] (1.0).
    n_grains (int): grains in the reservoir (Table 1: 10,640; fewer allowed).
    width_in_D, height_in_D, thickness_in_D, gate_in_D, drop_in_D (float): L_x, L_y, container thickness T,
        gate height L_g and depth of the collecting surface below the plate, in grain diameters [-].
    lattice_spacing (float): initial lattice spacing [D], > 1; seed (int): jitter draw.
    t_open (float): time at which the gates open [s]; default: free fall over the lattice height + 5 τ,
        τ = sqrt(D/g).
    time_step_fraction (float): dt = f · t_c [-] (1/50); dt (float): time step [s], default f · t_c.
    max_time (float): simulated time limit [s]; default t_open + (400 τ, "smoke": 2 τ); 2,000-grain heaps of
        D = 5 mm come to rest 80-120 τ after the opening.
    observe_interval (float): time between observations [s] (0.25 τ).
    rest_energy_ratio (float): rest threshold, kinetic energy per grain on the plate over m g D [-] (1e-5).
    rest_duration (float): how long the heap must stay below it [s] (5 τ).
    fidelity (str): "paper" or "smoke".
    """

    D: float = setting(0.005, "m", 0.0, 10.0, low_open=True,
                       doc="grain diameter (Table 1: 0.002, 0.005, 0.01; any other needs mu_r)")
    mu_s: float = setting(0.4, "-", 0.0, 10.0, doc="particle-particle sliding friction μ_s")
    mu_s_w: float | None = setting(None, "-", 0.0, 10.0, doc="particle-wall sliding friction",
                                   default_doc="1.5 mu_s")
    mu_r: float | None = setting(None, "-", 0.0, 10.0, doc="particle-particle rolling coefficient μ_r",
                                 default_doc="Table 1 by D: 0.05, 0.04, 0.02 for D = 2, 5, 10 mm")
    mu_r_w: float | None = setting(None, "-", 0.0, 10.0, doc="particle-wall rolling coefficient",
                                   default_doc="2 mu_r")
    k_n: float = setting(1.0e6, "N/m", 0.0, 1e12, low_open=True,
                         doc="normal contact stiffness (may be softened: dt grows as 1/sqrt(k_n))")
    k_t: float | None = setting(None, "N/m", 0.0, 1e12, low_open=True, doc="tangential contact stiffness",
                                default_doc="2/7 k_n")
    restitution: float = setting(0.2, "-", 0.0, 1.0, low_open=True, doc="restitution coefficient c")
    alpha_t: float = setting(1.0, "-", 0.0, 100.0, doc="tangential dashpot as a fraction of the normal one")
    density: float = setting(2500.0, "kg/m³", 0.0, 1e5, low_open=True, doc="grain density")
    radius_dispersion: float = setting(0.0, "-", 0.0, 0.5, doc="radii uniform in D/2 (1 ± this)")
    n_grains: int | None = setting(None, "-", 2, 10**6, kind=int,
                                   doc="grains in the reservoir (Table 1: 10,640; fewer allowed)",
                                   default_doc="from the fidelity preset: " + ", ".join(
                                       f"{name} {preset['n_grains']}" for name, preset in HEAP_PRESETS.items()))
    width_in_D: float = setting(20.0, "-", 3.0, 1e4, doc="plate and reservoir width L_x in grain diameters")
    height_in_D: float = setting(40.0, "-", 1.0, 1e4, doc="reservoir height L_y in grain diameters")
    thickness_in_D: float = setting(12.0, "-", 1.0, 1e4, doc="container thickness T in grain diameters")
    gate_in_D: float = setting(5.0, "-", 1.0, doc="gate height L_g in grain diameters, at most height_in_D")
    drop_in_D: float = setting(20.0, "-", None, 1e4,
                               doc="depth of the collecting surface below the plate in grain diameters, at "
                                   f"least {REMOVE_BELOW_IN_D + 1.0} (the removal level + 1)")
    lattice_spacing: float = setting(1.2, "-", 1.0, 3.0, low_open=True, doc="initial lattice spacing over D")
    seed: int = setting(1, "-", 0, None, kind=int, doc="seed of the lattice jitter")
    t_open: float | None = setting(None, "s", 0.0, 1e5, doc="time at which the gates open",
                                   default_doc="free fall over the lattice height + 5 τ, τ = sqrt(D/g)")
    time_step_fraction: float = setting(1.0 / 50.0, "-", 0.0, 0.5, low_open=True,
                                        doc="time step over the contact duration t_c")
    dt: float | None = setting(None, "s", 0.0, None, low_open=True,
                               doc="time step, under the stability bound",
                               default_doc="time_step_fraction · t_c, t_c/50 by default")
    max_time: float | None = setting(None, "s", 0.0, 1e5, low_open=True, doc="simulated time limit",
                                     default_doc="t_open + " + ", ".join(
                                         f"{preset['max_time_after_open_in_tau']:g} τ ({name})"
                                         for name, preset in HEAP_PRESETS.items()))
    observe_interval: float | None = setting(None, "s", None, 1e3, doc="time between observations, at least dt",
                                             default_doc="0.25 τ")
    rest_energy_ratio: float = setting(1e-5, "-", 0.0, 1.0, low_open=True,
                                       doc="rest threshold: kinetic energy per grain on the plate over m g D")
    rest_duration: float | None = setting(None, "s", 0.0, 1e5, doc="how long the heap must stay below it to rest",
                                          default_doc="5 τ")
    fidelity: str = setting("paper", "-", choices=tuple(HEAP_PRESETS),
                            doc="resolution preset of the scene (dem.scenes.presets)")

    def __post_init__(self):
        validate(self, ("fidelity",), allow_none=False)
        preset = HEAP_PRESETS[self.fidelity]
        validate(self, ("D", "mu_s", "density", "radius_dispersion", "k_n", "restitution", "alpha_t"),
                 allow_none=False)
        if self.mu_r is None:
            mu_r = table1_mu_r(self.D)
            if mu_r is None:
                raise ValueError(f"mu_r must be given for D = {self.D!r} m: Table 1 gives it only for D in "
                                 f"{sorted(TABLE1_MU_R)} m")
            self._set("mu_r", mu_r)
        validate(self, ("mu_r",), allow_none=False)
        if self.mu_s_w is None:
            self._set("mu_s_w", 1.5 * self.mu_s)
        if self.mu_r_w is None:
            self._set("mu_r_w", 2.0 * self.mu_r)
        if self.k_t is None:
            self._set("k_t", 2.0 / 7.0 * self.k_n)
        validate(self, ("mu_s_w", "mu_r_w", "k_t"), allow_none=False)
        if self.n_grains is None:
            self._set("n_grains", preset["n_grains"])
        validate(self, ("n_grains", "seed", "width_in_D", "height_in_D", "thickness_in_D"), allow_none=False)
        check_range("gate_in_D", self.gate_in_D, 1.0, self.height_in_D)
        check_range("drop_in_D", self.drop_in_D, REMOVE_BELOW_IN_D + 1.0, 1e4)
        validate(self, ("lattice_spacing", "time_step_fraction", "rest_energy_ratio"), allow_none=False)
        check_range("lattice_spacing", self.lattice_spacing, 1.0 + self.radius_dispersion, 3.0, lower_open=True)
        if self.t_open is None:
            self._set("t_open", math.sqrt(2.0 * self.lattice_height / G) + 5.0 * self.time_scale)
        validate(self, ("t_open",), allow_none=False)
        if self.dt is None:
            self._set("dt", self.time_step_fraction * self.contact_duration)
        check_range("dt", self.dt, 0.0, pair_time_step_bound(max(self.k_n, self.k_t), self.lightest_mass,
                                                             self.restitution), lower_open=True)
        if self.max_time is None:
            self._set("max_time", self.t_open + preset["max_time_after_open_in_tau"] * self.time_scale)
        validate(self, ("max_time",), allow_none=False)
        if self.observe_interval is None:
            self._set("observe_interval", 0.25 * self.time_scale)
        check_range("observe_interval", self.observe_interval, self.dt, 1e3)
        if self.rest_duration is None:
            self._set("rest_duration", 5.0 * self.time_scale)
        validate(self, ("rest_duration",), allow_none=False)

    def _set(self, name, value):
        object.__setattr__(self, name, value)

    @property
    def radius(self) -> float:
        """Grain radius [m]."""
        return 0.5 * self.D

    @property
    def mass(self) -> float:
        """Mass of a grain of the mean diameter D [kg] (the rest threshold's m)."""
        return self.density * math.pi / 6.0 * self.D**3

    @property
    def lightest_mass(self) -> float:
        """Mass of the smallest grain the radius dispersion allows [kg] (the time step's m)."""
        return self.mass * (1.0 - self.radius_dispersion) ** 3

    @property
    def time_scale(self) -> float:
        """τ = sqrt(D/g) [s], the time a grain takes to fall about its own size."""
        return math.sqrt(self.D / G)

    @property
    def contact_duration(self) -> float:
        """Damped duration t_c [s] of a contact between the two lightest grains (m_eff = m_min/2)."""
        return pair_contact_duration(self.k_n, self.lightest_mass, self.restitution)

    @property
    def lattice_shape(self) -> tuple[int, int, int]:
        """Sites of the initial lattice along x and y, and the number of layers."""
        s = self.lattice_spacing
        d_max = 1.0 + self.radius_dispersion  # the largest grain's diameter [D]
        jitter = 0.5 * (s - d_max)
        nx = int(math.floor((self.width_in_D - d_max - 2.0 * jitter) / s + 1e-9)) + 1
        ny = int(math.floor((self.thickness_in_D - d_max - 2.0 * jitter) / s + 1e-9)) + 1
        if nx < 1 or ny < 1:
            raise ValueError("the reservoir is too narrow for one grain: raise width_in_D or thickness_in_D")
        return nx, ny, int(math.ceil(self.n_grains / (nx * ny)))

    @property
    def lattice_height(self) -> float:
        """Height of the top of the initial lattice above the plate [m]."""
        # centres from D/2 + jitter up, jitter = (s − D)/2: the top layer's tops reach nz · s
        return self.lattice_shape[2] * self.lattice_spacing * self.D


def grains(params: HeapParameters) -> tuple[np.ndarray, np.ndarray]:
    """Initial centres (n_grains, 3) [m] and radii (n_grains,) [m] of the grains in the reservoir.

    Centres: a jittered simple cubic lattice filled layer by layer from the plate, each centre moved by up to
    ±(s − D_max)/2 per axis, D_max = D (1 + radius_dispersion) the largest diameter, so that no two grains
    and no grain and wall overlap. Radii: D/2 (1 + u), u uniform in ±radius_dispersion, drawn from the same
    generator after the jitter (so that without dispersion the centres are those of earlier versions).
    """
    D = params.D
    s = params.lattice_spacing * D
    d_max = (1.0 + params.radius_dispersion) * D
    jitter = 0.5 * (params.lattice_spacing - (1.0 + params.radius_dispersion)) * D
    nx, ny, nz = params.lattice_shape
    k, j, i = np.meshgrid(np.arange(nz), np.arange(ny), np.arange(nx), indexing="ij")
    pts = np.stack([(i.ravel() - 0.5 * (nx - 1)) * s,
                    (j.ravel() - 0.5 * (ny - 1)) * s,
                    0.5 * d_max + jitter + k.ravel() * s], axis=1)[:params.n_grains]
    rng = np.random.default_rng(params.seed)
    # the jitter stays strictly inside ±(s − D_max)/2 so that no two grains and no grain and wall overlap
    pts = pts + rng.uniform(-0.999 * jitter, 0.999 * jitter, pts.shape)
    if params.radius_dispersion > 0.0:
        radii = 0.5 * D * (1.0 + rng.uniform(-params.radius_dispersion, params.radius_dispersion, pts.shape[0]))
    else:
        radii = np.full(pts.shape[0], params.radius)
    return pts, radii


def production_heap_parameters(mu_s: float, mu_r: float, *, seed: int = 1, **overrides) -> HeapParameters:
    """A heap of the slit-dam scene's grains (:data:`dem.scenes.presets.HEAP_PRODUCTION_GRAINS`) for (μ_s, μ_r).

    D = 0.1 m with radii uniform in ±5 %, ρ = 2500 kg/m³, k_n = 1e6 N/m, k_t = 2/7 k_n, c = 0.8, α_t = 0,
    7,640 grains (Table 2); the walls take μ_s,w = 1.5 μ_s and μ_r,w = 2 μ_r (Table 1's rule). The geometry
    is the heap test's, in grain diameters (see the module docstring). ``overrides``: any other
    :class:`HeapParameters` field (k_n for the stiffness check, thickness_in_D for the container check, ...).
    """
    fields = {**HEAP_PRODUCTION_GRAINS, "mu_s": mu_s, "mu_r": mu_r, "seed": seed, **overrides}
    return HeapParameters(**fields)


def lattice(params: HeapParameters) -> np.ndarray:
    """Initial centres (n_grains, 3) [m] (:func:`grains`)."""
    return grains(params)[0]


def build(params: HeapParameters, threads: int | None = None) -> tuple[Simulation, dict]:
    """The simulation of the scene and its geometry (half width, plate top, removal level, wall indices)."""
    D = params.D
    half_w = 0.5 * params.width_in_D * D
    half_t = 0.5 * params.thickness_in_D * D
    gate = params.gate_in_D * D
    sim = Simulation(gravity=(0.0, 0.0, -G), threads=threads, time_step_fraction=params.time_step_fraction,
                     sort_interval=SORT_INTERVAL)
    sim.set_contact(k_n=params.k_n, k_t=params.k_t, restitution=params.restitution, mu_s=params.mu_s,
                    mu_r=params.mu_r, alpha_t=params.alpha_t, wall_mu_s=params.mu_s_w, wall_mu_r=params.mu_r_w)
    points, radii = grains(params)
    top = max(params.height_in_D * D, params.lattice_height) + 2.0 * D
    walls = {}
    walls["plate"] = sim.add_box((-half_w, -half_t - D, -PLATE_THICKNESS_IN_D * D), (half_w, half_t + D, 0.0))
    walls["front"] = sim.add_plane((0.0, -half_t, 0.0), (0.0, 1.0, 0.0))
    walls["back"] = sim.add_plane((0.0, half_t, 0.0), (0.0, -1.0, 0.0))
    walls["gate_left"] = sim.add_plane((-half_w, 0.0, 0.0), (1.0, 0.0, 0.0), remove_at=params.t_open)
    walls["gate_right"] = sim.add_plane((half_w, 0.0, 0.0), (-1.0, 0.0, 0.0), remove_at=params.t_open)
    setback = SIDE_WALL_SETBACK_IN_D * D
    walls["side_left"] = sim.add_box((-half_w - setback - D, -half_t - D, gate), (-half_w - setback, half_t + D, top))
    walls["side_right"] = sim.add_box((half_w + setback, -half_t - D, gate), (half_w + setback + D, half_t + D, top))
    walls["collector"] = sim.add_plane((0.0, 0.0, -params.drop_in_D * D), (0.0, 0.0, 1.0))
    sim.add_spheres(points, radii, params.density)
    geometry = {"half_width": half_w, "half_thickness": half_t, "gate_height": gate, "plate_top": 0.0,
                "remove_below": -REMOVE_BELOW_IN_D * D, "collector_z": -params.drop_in_D * D,
                "side_wall_top": top, "lattice_shape": list(params.lattice_shape), "walls": walls}
    return sim, geometry


def on_plate(positions: np.ndarray, radii: np.ndarray, half_width: float, plate_top: float = 0.0) -> np.ndarray:
    """Mask (n,) of the grains on the plate or the heap: centre above plate_top − r/2 [m], |x| ≤ half_width [m]."""
    x = np.asarray(positions, dtype=float)
    return (x[:, 2] > plate_top - 0.5 * np.asarray(radii)) & (np.abs(x[:, 0]) <= half_width)


def heap_repose_angle(positions, radii, *, half_width: float, plate_top: float = 0.0, n_segments: int = 10) -> dict:
    """Angle of repose of the heap on the plate: the ten-segment method on each flank, φ their mean.

    positions (n, 3) [m] (x across the plate, centred on x = 0; z up); radii (n,) [m]; half_width: L_x/2 [m];
    plate_top: z of the plate's top [m]. Only grains on the plate (:func:`on_plate`) count. The left flank
    holds those with x < 0, the right flank those with x > 0; each is passed to
    :func:`dem.measurements.angle_of_repose` with the horizontal distance |x| from the centre and the height
    z − plate_top.

    Returns ``phi_deg`` [deg] (mean of the flanks; NaN if neither could be fitted), ``phi_left_deg``,
    ``phi_right_deg`` [deg] (NaN for a flank that could not be fitted), ``n_left`` (grains on the plate),
    ``crest_x`` and ``crest_height`` [m] (centre of the highest grain) and per flank the fitted line and points.
    Also the ridge fit of the same heap (:func:`dem.measurements.ridge_repose_angles`, 2 n_segments segments
    across the plate, the crest found by the fit rather than fixed at x = 0): ``phi_ridge_deg``,
    ``phi_ridge_left_deg``, ``phi_ridge_right_deg`` [deg] (NaN if it could not be fitted) and ``ridge``, the
    fit's crest, residual and points.
    """
    x = np.asarray(positions, dtype=float).reshape(-1, 3)
    r = np.broadcast_to(np.asarray(radii, dtype=float), (x.shape[0],))
    mask = on_plate(x, r, half_width, plate_top)
    xs, zs, rs = x[mask, 0], x[mask, 2] - plate_top, r[mask]
    out = {"n_left": int(mask.sum()), "crest_x": math.nan, "crest_height": math.nan, "flanks": {}}
    if xs.size:
        top = int(np.argmax(zs + rs))
        out["crest_x"], out["crest_height"] = float(xs[top]), float(zs[top])
    angles = []
    for name, side in (("left", xs < 0.0), ("right", xs > 0.0)):
        try:
            fit = measurements.angle_of_repose(np.abs(xs[side]), zs[side], rs[side], n_segments=n_segments)
        except ValueError as exc:
            out["flanks"][name] = {"phi_deg": math.nan, "error": str(exc)}
            out[f"phi_{name}_deg"] = math.nan
            continue
        out["flanks"][name] = {"phi_deg": fit["phi_deg"], "slope": fit["slope"], "intercept": fit["intercept"],
                               "points": fit["points"].tolist(), "n_grains": int(side.sum())}
        out[f"phi_{name}_deg"] = fit["phi_deg"]
        angles.append(fit["phi_deg"])
    out["phi_deg"] = float(np.mean(angles)) if angles else math.nan
    out["phi_ridge_deg"] = out["phi_ridge_left_deg"] = out["phi_ridge_right_deg"] = math.nan
    try:
        ridge = measurements.ridge_repose_angles(xs, zs, rs, lo=-half_width, hi=half_width,
                                                 n_segments=2 * n_segments)
    except ValueError as exc:
        out["ridge"] = {"error": str(exc)}
        return out
    out["phi_ridge_deg"], out["phi_ridge_left_deg"] = ridge["phi_deg"], ridge["phi_left_deg"]
    out["phi_ridge_right_deg"] = ridge["phi_right_deg"]
    out["ridge"] = {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in ridge.items()}
    return out


class HeapScene:
    """The heap scene's hooks for :func:`dem.scenes.runner.run_scene` (use :func:`run_heap`)."""

    name = "heap"

    def build(self, params, threads):
        return build(params, threads)

    def fresh_state(self, params, sim, geometry) -> dict:
        return {"settings": jsonable_settings(params), "geometry": geometry, "n_start": sim.n_particles,
                "t": [], "K_plate": [], "n_plate": [], "n_total": [], "below_since": None, "K_before_open": None,
                "wall_seconds": 0.0, "particle_steps": 0, "start_utc": utc_now()}

    def observer(self, params, sim, state) -> Observer:
        geometry = state["geometry"]
        rest_level_per_grain = params.rest_energy_ratio * params.mass * G * params.D

        def record(s: Simulation):
            if s.n_particles:
                s.remove_particles(s.state.x[:, 2] < geometry["remove_below"])
            st = s.state
            mask = on_plate(st.x, st.radius, geometry["half_width"]) if s.n_particles else np.zeros(0, bool)
            K = measurements.kinetic_energy(st.v, st.w, st.mass, s.inertia, mask=mask) if s.n_particles else 0.0
            state["t"].append(s.time)
            state["K_plate"].append(K)
            state["n_plate"].append(int(mask.sum()))
            state["n_total"].append(s.n_particles)
            if s.time <= params.t_open:
                state["K_before_open"] = K  # the reservoir's settling, judged at the last look before the gates go
                return
            track_rest(state, s.time, K, rest_level_per_grain * max(int(mask.sum()), 1))

        def should_stop(s: Simulation):
            if s.time < params.t_open:
                return None
            if state["n_plate"] and state["n_plate"][-1] == 0:
                return "drained"
            if at_rest(state, s.time, params.rest_duration):
                return "rest"
            return None

        def describe(s: Simulation):
            return {"on plate": state["n_plate"][-1] if state["n_plate"] else s.n_particles,
                    "K": f"{state['K_plate'][-1]:.3g} J" if state["K_plate"] else "-"}

        return Observer(record=record, should_stop=should_stop, describe=describe,
                        interval=params.observe_interval, max_time=params.max_time, dt=params.dt)

    def result(self, params, sim, state, ended_by, error) -> dict:
        return _result(params, sim, state, ended_by, error)

    def write_outputs(self, out: Path, sim, result: dict, state: dict) -> None:
        _write_outputs(out, sim, state)


def run_heap(params: HeapParameters, out_dir, *, threads: int | None = 1, progress: bool = False,
             max_steps: int | None = None, resume: bool = False, checkpoint_every: float = 300.0) -> dict:
    """Run one heap formation into ``out_dir``; returns the result dict, also written to ``result.json``.

    Also writes ``heap_final.csv`` (id, x, y, z, radius, on_plate of every grain at the end) and
    ``heap_kinetic_energy.csv`` (t, kinetic energy of the grains on the plate, grains on the plate and in
    all). Numerical failure (:class:`dem.SimulationError`) gives ``status = "failed"`` and no angle. Ctrl-C
    writes a checkpoint that ``resume=True`` continues (:func:`dem.scenes.runner.run_scene`).
    """
    return run_scene(HeapScene(), params, out_dir, threads=threads, progress=progress, resume=resume,
                     max_steps=max_steps, checkpoint_every=checkpoint_every)


def _result(params, sim, state, ended_by, error) -> dict:
    geometry = state["geometry"]
    base = {"scene": "heap", "settings": dataclasses.asdict(params), **provenance(), "start_utc": state["start_utc"],
            "end_utc": utc_now(), "wall_seconds": state["wall_seconds"], "particle_steps": state["particle_steps"],
            "dt": params.dt, "contact_duration": params.contact_duration, "sort_interval": sim.sort_interval,
            "ended_by": ended_by, "t_end": sim.time,
            "geometry": geometry, "n_grains": state["n_start"], "removed_count": sim.removed_count,
            "removed_mass": sim.removed_mass,
            "kinetic_energy_before_open": state["K_before_open"],
            "kinetic_energy": {"t": state["t"], "K_plate": state["K_plate"], "n_plate": state["n_plate"]}}
    nan = float("nan")
    outcome = {"phi_deg": nan, "phi_left_deg": nan, "phi_right_deg": nan, "n_left": 0, "crest_x": nan,
               "crest_height": nan, "flanks": {}, "phi_ridge_deg": nan, "phi_ridge_left_deg": nan,
               "phi_ridge_right_deg": nan, "ridge": {}}
    if error is not None:
        return {**base, **outcome, "warnings": [], "status": "failed", "error": f"{error.kind}: {error}"}
    warnings = []
    if sim.n_particles:
        outcome.update(heap_repose_angle(sim.positions, sim.radii, half_width=geometry["half_width"]))
    for name in ("left", "right"):
        flank = outcome["flanks"].get(name, {})
        if "error" in flank:
            warnings.append(f"{name} flank not fitted: {flank['error']}")
    if ended_by == "max_time":
        warnings.append("stopped by the time limit before the heap came to rest: phi may still change")
    elif ended_by == "max_steps":
        warnings.append("stopped by the step limit: the heap is not at rest and phi is not its angle of repose")
    if sim.time < params.t_open:
        warnings.append("the gates had not opened yet")
    elif state["K_before_open"] is not None and state["n_start"]:
        settled = state["K_before_open"] / (state["n_start"] * params.mass * G * params.D)
        if settled > 100.0 * params.rest_energy_ratio:
            warnings.append(f"the reservoir was still moving when the gates opened (K/(n m g D) = {settled:.2g}): "
                            "raise t_open")
    return {**base, **outcome, "warnings": warnings, "status": "ok", "error": None}


def _write_outputs(out: Path, sim: Simulation, state: dict) -> None:
    mask = on_plate(sim.state.x, sim.state.radius, state["geometry"]["half_width"]) if sim.n_particles else []
    with open(out / "heap_final.csv", "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["id", "x", "y", "z", "radius", "on_plate"])
        for pid, p, r, m in zip(sim.state.ids, sim.state.x, sim.state.radius, mask):
            writer.writerow([int(pid), repr(float(p[0])), repr(float(p[1])), repr(float(p[2])), repr(float(r)), int(m)])
    with open(out / "heap_kinetic_energy.csv", "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["t", "K_plate", "n_plate", "n_total"])
        writer.writerows(zip(state["t"], state["K_plate"], state["n_plate"], state["n_total"]))
