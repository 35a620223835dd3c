"""The training table of the surrogates: one row per barrier run of a database release.

Columns: the design coordinates of :data:`designkit.models.FEATURES` (θ/φ [-], S/r [-], φ [deg]), the
outcomes ``mechanism`` (R, P, B, I), ``E_m`` [-], ``E_K`` [-], and ``theta`` [deg], ``seed``, ``fidelity``,
``run_id`` for grouping and provenance, and ``final`` (bool). Undisturbed runs and runs without a mechanism or
efficiency are left out (they describe no barrier), and so are runs whose friction was set by hand rather than
from their φ as the slit-dam scene derives it (``dem.scenes.slit_dam.SlitDamParameters``: the material map of
the run's physics version, walls at μ_s and 2 μ_r): their φ does not describe their material.

Not-final runs (``final`` false: cut by the time limit while the slit still drained, :mod:`database.schema`)
are kept, by this rule: their E_m and mechanism are what the barrier did within the run's ``max_time``, the
time limit being part of what the outcomes mean (``dem.scenes.presets``), and they are the wide openings where
an arch forms late or never; without them the classifier would have almost no ineffective run and would
extrapolate there. They are flagged instead: :func:`designkit.recommend_slit` warns when a not-final run lies
near its answer (:func:`designkit.recommend.not_final_near`), saying which to rerun. ``final_only=True``
leaves them out.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

import database
import database.store

from .common import FEATURES

__all__ = ["training_table", "design_matrix"]

OUTCOMES = ("mechanism", "E_m", "E_K")


def training_table(release: str | None = None, *, root=None, runs: pd.DataFrame | None = None,
                   final_only: bool = False) -> pd.DataFrame:
    """Barrier runs of ``release`` in store ``root`` (None: as :func:`designkit.stores.locate` resolves them), or
    of the given ``runs`` frame (without a ``final`` column: derived from ``ended_by`` and ``status`` as the
    store does, or true where the frame has no ``ended_by``). Not-final runs are kept (module docstring) unless
    ``final_only``."""
    if not isinstance(final_only, bool):
        raise ValueError(f"final_only must be True or False, got {final_only!r:.40}")
    if runs is None:
        from .stores import locate

        located = locate(release, root)
        runs = database.load(located.release, root=located.root)
    if "final" not in runs.columns:
        # a frame not read from a store: the store's rule where it says how each run ended, else final
        statuses = runs["status"] if "status" in runs.columns else ["ok"] * len(runs)
        final = ([database.store.final_of(e, s) for e, s in zip(runs["ended_by"], statuses)]
                 if "ended_by" in runs.columns else True)
        runs = runs.assign(final=final)
    runs = runs[~runs["no_barrier"].astype(bool)]
    if final_only:
        runs = runs[runs["final"].astype(bool)]
    runs = runs.dropna(subset=list(OUTCOMES))
    runs = runs[[_friction_is_the_materials(r) for r in runs.to_dict("records")]]
    table = pd.DataFrame({
        "theta_over_phi": runs["theta"].to_numpy(float) / runs["phi"].to_numpy(float),
        "s_over_r": runs["s_over_r"].to_numpy(float),
        "phi": runs["phi"].to_numpy(float),
        "mechanism": runs["mechanism"].astype(str).to_numpy(),
        "E_m": runs["E_m"].to_numpy(float),
        "E_K": runs["E_K"].to_numpy(float),
        "theta": runs["theta"].to_numpy(float),
        "seed": runs["seed"].to_numpy(int),
        "fidelity": runs["fidelity"].astype(str).to_numpy(),
        "run_id": runs["run_id"].astype(str).to_numpy(),
        "final": runs["final"].astype(bool).to_numpy(),
    })
    return table.sort_values(list(FEATURES) + ["seed"]).reset_index(drop=True)


def _friction_is_the_materials(run: dict) -> bool:
    """Whether a stored run's friction is the one the slit-dam scene derives from its φ for the run's physics
    version (its material map: :data:`dem.scenes.slit_dam.MATERIAL_MAP_OF_PHYSICS`; True where the store does
    not say)."""
    from dem.scenes.slit_dam import MATERIAL_MAP_OF_PHYSICS, SlitDamParameters, friction_of_physics

    names = ("mu_s", "mu_r", "wall_mu_s", "wall_mu_r")
    stored = {name: run.get(name) for name in names}
    if any(v is None or not np.isfinite(v) for v in stored.values()):
        return True
    version = run.get("physics_version")
    known = version is not None and not pd.isna(version) and int(version) in MATERIAL_MAP_OF_PHYSICS
    try:
        phi = float(run["phi"])
        derived = SlitDamParameters(phi=phi, **(friction_of_physics(int(version), phi) if known else {}))
    except ValueError:  # a phi beyond its map's domain: its friction can only have been set by hand
        return False
    return all(np.isclose(stored[k], getattr(derived, k), rtol=1e-9, atol=0.0) for k in names)


def design_matrix(table: pd.DataFrame) -> np.ndarray:
    """(n, 3) array of the design coordinates, in the order of FEATURES."""
    return table[list(FEATURES)].to_numpy(float)
