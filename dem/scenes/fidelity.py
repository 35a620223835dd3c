"""Named fidelity presets of the slit-dam scene: each a documented set of numerical choices.

These are provisional values, to be replaced by the outcome of the speed-versus-accuracy study; each field
can be overridden one by one in :class:`dem.scenes.slit_dam.SlitDamParameters`.

* ``paper``: as close to the article as its text allows: the full 7,640 grains and 20 m channel, dt = t_c/50,
  up to 150 s (the article reports clogging up to ~50 s on gentle slopes and a reference run here clogged at
  67 s), K(t) every 0.01 s.
* ``standard``: dt = t_c/25 (≈ 1e-4 s, the LIGGGHTS peer's step), otherwise as ``paper`` but 120 s at most.
* ``quick``: dt = t_c/12 (≈ 2.1e-4 s, under the stability bound 1.62 ms by a factor 7.6), grains removed 2 m
  past the barrier (nothing downstream can push back through the slit), 60 s at most, K(t) every 0.02 s.
* ``smoke``: 300 grains, 0.2 s — only to check that the scene runs end to end.
* ``tiny``: 300 grains released 0.3 m from the barrier, 4.5 s at most (the E_K window
  ends 0.3 + 10 sqrt(H/g) = 4.0 s after release) — the cheapest run in which the flow
  reaches the barrier, so that every measurement (t0, E_K, E_m, mechanism) is defined; for tests of the
  pipeline, meaningless as physics.

Every preset but ``tiny`` releases the block 3.4 m upstream of the barrier (Table 3).

``rest_energy_per_grain`` is the article's negligible energy of a control-volume layer (1e-5 J) per grain
upstream; ``rest_duration`` is how long the upstream mass must stay below it.
"""
from __future__ import annotations

FIDELITIES: dict[str, dict] = {
    "paper": {"release_gap": 3.4, "time_step_fraction": 1 / 50, "n_grains": 7640, "max_time": 150.0, "observe_interval": 0.01,
              "keep_downstream": None, "rest_energy_per_grain": 1e-5, "rest_duration": 2.0},
    "standard": {"release_gap": 3.4, "time_step_fraction": 1 / 25, "n_grains": 7640, "max_time": 120.0, "observe_interval": 0.01,
                 "keep_downstream": None, "rest_energy_per_grain": 1e-5, "rest_duration": 2.0},
    "quick": {"release_gap": 3.4, "time_step_fraction": 1 / 12, "n_grains": 7640, "max_time": 60.0, "observe_interval": 0.02,
              "keep_downstream": 2.0, "rest_energy_per_grain": 1e-5, "rest_duration": 1.0},
    "smoke": {"release_gap": 3.4, "time_step_fraction": 1 / 12, "n_grains": 300, "max_time": 0.2, "observe_interval": 0.02,
              "keep_downstream": 2.0, "rest_energy_per_grain": 1e-5, "rest_duration": 0.1},
    "tiny": {"release_gap": 0.3, "time_step_fraction": 1 / 12, "n_grains": 300, "max_time": 4.5,
             "observe_interval": 0.02, "keep_downstream": 0.5, "rest_energy_per_grain": 1e-5, "rest_duration": 0.1},
}


def fidelity_settings(name: str) -> dict:
    """The preset's values of SlitDamParameters fields (everything but the time-step fraction)."""
    if name not in FIDELITIES:
        raise ValueError(f"fidelity must be one of {sorted(FIDELITIES)}, got {name!r}")
    return {k: v for k, v in FIDELITIES[name].items() if k != "time_step_fraction"}
