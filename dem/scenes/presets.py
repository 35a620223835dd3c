"""Every scene's named fidelity presets, in one place: each a documented set of numerical choices.

Slit dam (:data:`SLIT_DAM_PRESETS`). Each field can be overridden one by one in
:class:`dem.scenes.slit_dam.SlitDamParameters`. The presets are
judged by the speed-versus-accuracy study (``benchmarks/fidelity_study.py``, book chapter "Speed versus
accuracy"): ``quick`` passed its decision rule at all six points and so builds the design database (the variant
``quick_dt6``'s seeds widened the study's pooled scatter at θ/φ = 1.17, S/r = 10 and left ``quick`` undecided
there, bound 0.054; ``quick_dt8``'s narrowed it again, bound 0.0497: equivalent by the letter of the rule, at a
thin margin; see the chapter). Neither coarser step stood in, so release v1 is run at ``quick`` too. Its removal
of the grains 2 m past the barrier could act on the flow upstream only through a grain coming back against the
slope, and none was seen to: in checkpoints of the study's runs that keep them, no grain beyond 2 m moved back
or lay at rest, the slowest moving away at 0.7 m/s (``benchmarks/downstream_grains.py``). The time limit is the
study's first outcome:

* ``paper``: as close to the article as its text allows: the full 7,640 grains and 20 m channel, dt = t_c/50,
  K(t) every 0.01 s.
* ``standard``: dt = t_c/25 (≈ 1e-4 s, the LIGGGHTS peer's step), otherwise as ``paper``.
* ``quick``: dt = t_c/12 (≈ 2.0e-4 s, under the damped stability bound of the lightest pair, 1.30 ms, by a factor 6.6), grains removed 2 m
  past the barrier (nothing downstream can push back through the slit), K(t) every 0.02 s, a rest of 1 s
  (2 s in the others) to stop.
* ``smoke``: 300 grains, 0.2 s — only to check that the scene runs end to end.
* ``tiny``: 300 grains released 0.3 m from the barrier, 4.5 s at most (the E_K window
  ends 0.3 + 10 sqrt(H/g) = 4.0 s after release) — the cheapest run in which the flow
  reaches the barrier, so that every measurement (t0, E_K, E_m, mechanism) is defined; for tests of the
  pipeline, meaningless as physics.

The three full presets stop at 150 s of simulated time at most. The time limit is not a numerical choice but
part of what E_m and the mechanism mean: a run cut off while the slit still drains reads a late arch as no
clogging. ``quick`` used to stop at 60 s and ``standard`` at 120 s; at θ/φ = 1.17, S/r = 6 two of three
``quick`` runs of the study were still draining at 60 s (E_m 0.37 and 0.39, read as ineffective) while the
third clogged before it (a bidimensional arch, E_m 0.43); run on to 150 s, the other two clogged too, at
111 s and 80 s (E_m 0.22 and 0.34). At θ/φ = 0.67, S/r = 10 an arch forms late or not at all: ``paper``
(seed 1) clogged at 91 s, ``quick`` seed 2 at 113 s, while ``quick`` seeds 1 and 3 still drained at 150 s,
where E_m keeps falling with the limit (seed 1: 0.54 at 60 s, 0.35 at 150 s). What a run costs is what it
costs; the study's
``quick_60s`` variant keeps the old limit on record.

Every preset but ``tiny`` releases the block 3.4 m upstream of the barrier (Table 3).

``rest_energy_per_grain`` is the article's negligible energy of a control-volume layer (1e-5 J) per grain
upstream; ``rest_duration`` is how long the upstream mass must stay below it.

Heap (:data:`HEAP_PRESETS`, :class:`dem.scenes.heap.HeapParameters`): ``paper`` is Table 1 (10,640 grains, up
to 400 τ after the gates open, τ = sqrt(D/g)); ``smoke`` only checks that the scene runs.
:data:`HEAP_PRODUCTION_GRAINS` is not a resolution but a material: the slit-dam scene's grains (Table 3 and
SPEC §2c: D = 0.1 m, radii ±5 %, ρ = 2500 kg/m³, k_n = 1e6 N/m, k_t = 2/7 k_n, c = 0.8, no tangential
dashpot) in the number of Table 2's heap-formation tests (7,640), for the map φ(μ_s, μ_r)
(:func:`dem.scenes.heap.production_heap_parameters`, ``benchmarks/material_map.py``).

Triaxial (:data:`TRIAXIAL_PRESETS`, :class:`dem.scenes.triaxial.TriaxialParameters`): ``paper`` is the
article's sample size (8,000 grains); ``smoke`` (216 grains) only checks the plumbing.
"""
from __future__ import annotations

#: the heap test's number of grains, Table 1 of the article
TABLE1_N_GRAINS = 10640

SLIT_DAM_PRESETS: dict[str, dict] = {
    "smoke": {"release_gap": 3.4, "time_step_fraction": 1 / 12, "n_grains": 300, "max_time": 0.2, "observe_interval": 0.02,
              "keep_downstream": 2.0, "rest_energy_per_grain": 1e-5, "rest_duration": 0.1},
    "tiny": {"release_gap": 0.3, "time_step_fraction": 1 / 12, "n_grains": 300, "max_time": 4.5,
             "observe_interval": 0.02, "keep_downstream": 0.5, "rest_energy_per_grain": 1e-5, "rest_duration": 0.1},
    "quick": {"release_gap": 3.4, "time_step_fraction": 1 / 12, "n_grains": 7640, "max_time": 150.0, "observe_interval": 0.02,
              "keep_downstream": 2.0, "rest_energy_per_grain": 1e-5, "rest_duration": 1.0},
    "standard": {"release_gap": 3.4, "time_step_fraction": 1 / 25, "n_grains": 7640, "max_time": 150.0, "observe_interval": 0.01,
                 "keep_downstream": None, "rest_energy_per_grain": 1e-5, "rest_duration": 2.0},
    "paper": {"release_gap": 3.4, "time_step_fraction": 1 / 50, "n_grains": 7640, "max_time": 150.0, "observe_interval": 0.01,
              "keep_downstream": None, "rest_energy_per_grain": 1e-5, "rest_duration": 2.0},
}


HEAP_PRESETS: dict[str, dict] = {
    "paper": {"n_grains": TABLE1_N_GRAINS, "max_time_after_open_in_tau": 400.0},
    "smoke": {"n_grains": 300, "max_time_after_open_in_tau": 2.0},
}

#: Table 2 of the article: grains of the heap-formation tests behind Eq. 4-6 (those of the slit-dam runs)
TABLE2_N_GRAINS = 7640
#: the slit-dam scene's grains (dem.scenes.slit_dam defaults: r = 0.05 m ± 5 %, k_n = 1e6 N/m, c = 0.8, the
#: contact law's α_t = 0) as HeapParameters fields; μ_s and μ_r are the map's variables, the wall values follow
#: the heap test's rule (1.5 μ_s, 2 μ_r)
HEAP_PRODUCTION_GRAINS: dict[str, float | int] = {
    "D": 0.1, "radius_dispersion": 0.05, "density": 2500.0, "k_n": 1.0e6, "restitution": 0.8, "alpha_t": 0.0,
    "n_grains": TABLE2_N_GRAINS,
}

TRIAXIAL_PRESETS: dict[str, dict] = {"paper": {"n_grains": 8000}, "smoke": {"n_grains": 216}}


def fidelity_settings(name: str) -> dict:
    """The slit-dam preset's values of SlitDamParameters fields (everything but the time-step fraction)."""
    if name not in SLIT_DAM_PRESETS:
        raise ValueError(f"fidelity must be one of {sorted(SLIT_DAM_PRESETS)}, got {name!r}")
    return {k: v for k, v in SLIT_DAM_PRESETS[name].items() if k != "time_step_fraction"}
