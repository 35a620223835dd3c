"""Shared by the designkit tests: synthetic runs whose outcomes follow a known rule, stores of them, a stand-in
for the slit-dam scene that makes such runs instantly, and a private cache folder.

The test modules import these by name (``from tests.designkit.conftest import synthetic_result``).

The synthetic truth: the mechanism depends on S/r alone (R below 3.9, P from 3.9 to 5.9, B from 5.9 to 8.9, I
from 8.9), E_m = 1 − 0.08 S/r and E_K = 0.6 − 0.03 S/r, each with a noise of standard deviation 0.02.
"""

from __future__ import annotations

import dataclasses
import hashlib
from pathlib import Path

import numpy as np
import pytest

import database
import dem
from tests.conftest import synthetic_provenance

PROV = synthetic_provenance(dem.PHYSICS_VERSION)
THETAS = (10.0, 20.0, 30.0, 35.0, 40.0)
S_OVER_R = (2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 10.0, 12.0)


def rule_mechanism(s_over_r: float) -> str:
    """The synthetic truth: R below 3.9, P from 3.9 to 5.9, B from 5.9 to 8.9, I from 8.9."""
    return "R" if s_over_r < 3.9 else "P" if s_over_r < 5.9 else "B" if s_over_r < 8.9 else "I"


def _outcomes(theta: float, s_over_r: float | None, seed: int) -> dict:
    no_barrier = s_over_r is None
    rng = np.random.default_rng(int(theta * 100 + (s_over_r or 0) * 10 + seed))
    E_m = float(np.clip(1.0 - 0.08 * s_over_r + 0.02 * rng.standard_normal(), 0, 1)) if not no_barrier else None
    E_K = float(0.6 - 0.03 * s_over_r + 0.02 * rng.standard_normal()) if not no_barrier else None
    return {"host": "test-host", "start_utc": "2026-01-01T00:00:00Z", "end_utc": "2026-01-01T00:01:00Z",
            "wall_seconds": 60.0, "particle_steps": 1000, "ended_by": "rest",
            "E_m": E_m, "E_K": E_K, "mechanism": None if no_barrier else rule_mechanism(s_over_r),
            "v_f": 4.0, "h_f": 0.4, "t0": 0.7, "m_tot": 1e4, "m_stop": 5e3, "m_base": 0.0,
            "t_stop": [float("nan")] * 10, "t_stop_z": [0.0675 * (2 * k + 1) for k in range(10)],
            "kinetic_energy": {"t": [0.0, 0.1], "K": [1.0, 0.5]}, "status": "ok", "error": None}


def synthetic_result(theta: float, s_over_r: float | None, seed: int = 1, phi: float = 30.0, E_m_of=None,
                     E_K_of=None, mechanism_of=None) -> dict:
    """A stored-run result at (theta, phi, S/r, seed) following the synthetic truth (None: undisturbed run), or
    with E_m = ``E_m_of(theta, s_over_r)`` (and likewise E_K and the mechanism) when given."""
    no_barrier = s_over_r is None
    outcomes = _outcomes(theta, s_over_r, seed)
    if not no_barrier:
        if E_m_of is not None:
            outcomes["E_m"] = float(E_m_of(theta, s_over_r))
        if E_K_of is not None:
            outcomes["E_K"] = float(E_K_of(theta, s_over_r))
        if mechanism_of is not None:
            outcomes["mechanism"] = mechanism_of(theta, s_over_r)
    settings = {"theta": theta, "phi": phi, "s_over_r": 4.0 if no_barrier else s_over_r, "seed": seed,
                "fidelity": "quick", "no_barrier": no_barrier, "r": 0.05, "W": 1.9, "H": 1.35,
                "barrier_thickness": 0.2, "dt": 2e-4, "max_time": 60.0, "n_grains": 7640}
    return {"settings": settings, **PROV, **outcomes}


def make_store(root: Path, *, note: str = "development release: synthetic runs for the tests", replicates=True,
               physics_version: int | None = None, E_m_of=None, E_K_of=None, mechanism_of=None, thetas=THETAS,
               openings=S_OVER_R) -> Path:
    """A store at ``root`` with release v0 of the synthetic grid (φ = 30°, ``thetas`` × ``openings``, default
    THETAS × S_OVER_R, their undisturbed runs, and with ``replicates`` a second seed at θ = 35°); ``E_m_of``,
    ``E_K_of``, ``mechanism_of``: other truths (:func:`synthetic_result`)."""
    store = database.Store(root)
    other = {"E_m_of": E_m_of, "E_K_of": E_K_of, "mechanism_of": mechanism_of}
    results = [synthetic_result(t, None) for t in thetas]
    results += [synthetic_result(t, s, **other) for t in thetas for s in openings]
    if replicates:
        results += [synthetic_result(35.0, s, seed=2, **other) for s in openings]
    if physics_version is not None:
        results = [{**r, "physics_version": physics_version} for r in results]
    store.append_many(results)
    database.create_release(store, "v0", note=note)
    return root


class FakeSlitDam:
    """Stands in for ``dem.scenes.slit_dam.run_slit_dam``: returns at once a result of the planned settings and
    this installation's provenance with the settings' physics version (so the run has the id the campaign planned) with the synthetic truth's
    outcomes. ``calls`` records (s_over_r, resume) of every call. ``interrupt_at`` (an S/r): the first call at
    that opening writes a checkpoint into its folder and raises the scene's Interrupted, as Ctrl-C does in a
    run; ``keyboard_interrupt_at``: the first call there raises KeyboardInterrupt without a checkpoint."""

    def __init__(self, interrupt_at: float | None = None, keyboard_interrupt_at: float | None = None):
        from database.provenance import current_provenance

        self.provenance = current_provenance()
        self.interrupt_at, self.keyboard_interrupt_at = interrupt_at, keyboard_interrupt_at
        self.calls: list[tuple] = []

    def __call__(self, params, out_dir, *, threads=1, progress=False, undisturbed=None, resume=False):
        from dem.scenes.runner import CHECKPOINT, Interrupted

        self.calls.append((params.s_over_r, resume))
        if params.s_over_r is not None and params.s_over_r == self.interrupt_at and not resume:
            self.interrupt_at = None
            (Path(out_dir) / CHECKPOINT).write_bytes(b"checkpoint of a run stopped part-way")
            raise Interrupted("interrupted at t = 1.000 s; checkpoint written, continue with --resume")
        if params.s_over_r is not None and params.s_over_r == self.keyboard_interrupt_at:
            self.keyboard_interrupt_at = None
            raise KeyboardInterrupt
        if resume:
            assert (Path(out_dir) / CHECKPOINT).read_bytes() == b"checkpoint of a run stopped part-way"
        # the physics version of the run's own settings, as the scene reports it (SlitDamParameters.physics_version)
        return {"settings": dataclasses.asdict(params), **self.provenance, "physics_version": params.physics_version,
                **_outcomes(params.theta, params.s_over_r, params.seed)}


@pytest.fixture
def fake_scene(monkeypatch):
    """Install a :class:`FakeSlitDam` as the slit-dam scene of campaigns run in this process (workers=0)."""
    import dem.scenes.slit_dam

    scene = FakeSlitDam()
    monkeypatch.setattr(dem.scenes.slit_dam, "run_slit_dam", scene)
    return scene


def tree_digest(root: Path) -> dict[str, str]:
    """sha256 of every file under ``root``, by relative path (to show that nothing was written there)."""
    return {p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(Path(root).rglob("*")) if p.is_file()}


def pytest_configure(config):
    # registered here as the tests that carry it are designkit's (pyproject.toml registers the suite's others)
    config.addinivalue_line("markers", "sklearn: scikit-learn's estimator checks too costly for the default suite "
                                       "(also marked slow); run them with python -m pytest -n 2 -m sklearn")


@pytest.fixture(autouse=True)
def private_cache(tmp_path_factory, monkeypatch):
    """Every designkit test sees its own XDG_CACHE_HOME: the calibration cache and the default user store are
    never the user's. Shared by the tests of one worker process, so that calibrations are computed once."""
    cache = tmp_path_factory.getbasetemp() / "xdg-cache"
    cache.mkdir(exist_ok=True)
    monkeypatch.setenv("XDG_CACHE_HOME", str(cache))
    return cache


@pytest.fixture(scope="module")
def synthetic_store(tmp_path_factory):
    """A store of the synthetic grid with release v0 (a development release), shared by a module's tests."""
    return make_store(tmp_path_factory.mktemp("store"))
