"""Machinery every scene shares: the observation loop, progress, checkpoints, and result files.

A scene supplies its parameters, builds a :class:`dem.Simulation`, and gives :func:`observe` two hooks:
``record(sim)`` takes its measurements every observation interval and ``should_stop(sim)`` returns the reason
to stop (or None). Everything else — chunked stepping, the progress bar, periodic and Ctrl-C checkpoints,
resuming — lives here once.
"""
from __future__ import annotations

import json
import math
import os
import signal
import threading
import time
from pathlib import Path
from typing import Callable

import numpy as np

from ..simulation import Simulation

CHECKPOINT = "checkpoint.npz"
SCENE_STATE = "scene_state.json"
RESULT = "result.json"


def write_json_atomic(path: Path, obj) -> None:
    """Write JSON beside ``path`` and rename it into place: a crash never leaves half a file."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w") as fh:
        json.dump(_jsonable(obj), fh, indent=1, allow_nan=True)
        fh.flush()
        os.fsync(fh.fileno())
    tmp.replace(path)


def _jsonable(value):
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, (np.floating, np.integer, np.bool_)):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    return value


def check_range(name, value, lo, hi, lower_open=False, upper_open=False):
    """Raise ValueError naming ``name`` unless ``value`` is a finite number in the given interval."""
    ok = isinstance(value, (int, float, np.integer, np.floating)) and math.isfinite(value)
    if ok:
        ok = (value > lo if lower_open else value >= lo) and (value < hi if upper_open else value <= hi)
    if not ok:
        lb = "(" if lower_open else "["
        ub = ")" if upper_open else "]"
        raise ValueError(f"{name} must lie in {lb}{lo}, {hi}{ub}, got {value!r}")


def track_rest(state: dict, time: float, kinetic: float, level: float) -> None:
    """Record in ``state["below_since"]`` since when ``kinetic`` [J] has stayed below ``level`` [J]."""
    if kinetic < level:
        if state["below_since"] is None:
            state["below_since"] = time
    else:
        state["below_since"] = None


def at_rest(state: dict, time: float, duration: float) -> bool:
    """True once the kinetic energy has stayed below its rest level for ``duration`` [s]."""
    return state["below_since"] is not None and time - state["below_since"] >= duration


class Interrupted(Exception):
    """Raised after Ctrl-C once the checkpoint is written; ``--resume`` continues the run."""


class CheckpointMismatch(ValueError):
    """``resume`` found a checkpoint written with other settings; nothing was run or overwritten."""


def save_state(out_dir: Path, sim: Simulation, state: dict, wall_seconds: float = 0.0,
               particle_steps: int = 0) -> None:
    """Write the checkpoint and the scene state; ``wall_seconds`` [s] and ``particle_steps`` of the stepping
    since ``state`` was last brought up to date are added to the saved state's counters (not to ``state``), so
    that a resumed run reports the cost of the whole run, not of its last part."""
    sim.save_checkpoint(out_dir / CHECKPOINT)
    saved = dict(state)
    saved["wall_seconds"] = state["wall_seconds"] + wall_seconds
    saved["particle_steps"] = state["particle_steps"] + particle_steps
    write_json_atomic(out_dir / SCENE_STATE, saved)


def load_state(out_dir: Path) -> tuple[Simulation, dict] | None:
    """The simulation and scene state saved in ``out_dir``, or None when there is no checkpoint."""
    if not (out_dir / CHECKPOINT).exists() or not (out_dir / SCENE_STATE).exists():
        return None
    with open(out_dir / SCENE_STATE) as fh:
        state = json.load(fh)
    return Simulation.load_checkpoint(out_dir / CHECKPOINT), state


def observe(sim: Simulation, *, interval: float, max_time: float, record: Callable[[Simulation], None],
            should_stop: Callable[[Simulation], str | None], dt: float, max_steps: int | None = None,
            progress: bool = False, describe: Callable[[Simulation], dict] | None = None,
            checkpoint: Callable[[float, int], None] | None = None, checkpoint_every: float = 300.0,
            vtk: Callable[[Simulation], None] | None = None, vtk_every: float | None = None) -> dict:
    """Step ``sim`` in chunks of ``interval`` [s] until ``should_stop`` says why, ``max_time`` [s] of simulated
    time or ``max_steps`` steps; returns ``{"ended_by", "wall_seconds", "particle_steps", "steps"}``.

    ``wall_seconds`` is the time spent stepping (measurements excluded); ``particle_steps`` is the sum over
    steps of the grains present. ``checkpoint(wall_seconds, particle_steps)``, given the cost of this call's
    stepping so far, is called every ``checkpoint_every`` wall seconds and on Ctrl-C, after which
    :class:`Interrupted` is raised. In the main thread Ctrl-C (SIGINT) is held until the chunk in progress is
    stepped and recorded, so that its checkpoint sits between two observations, as the periodic ones do,
    and the resumed run is the uninterrupted one.
    """
    steps_per_chunk = max(1, int(round(interval / dt)))
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=round(max_time, 3), unit="s", desc="simulated", dynamic_ncols=True,
                   bar_format="{l_bar}{bar}| {n:.2f}/{total:.2f} s [{elapsed}<{remaining}{postfix}]")
        bar.update(round(sim.time, 3))
    wall = 0.0
    particle_steps = 0
    steps = 0
    last_checkpoint = time.monotonic()
    next_vtk = sim.time
    ended_by = None
    held = []  # SIGINTs received while a chunk was being stepped and recorded
    holding = threading.current_thread() is threading.main_thread()
    if holding:
        previous_handler = signal.signal(signal.SIGINT, lambda signum, frame: held.append(signum))
    try:
        while True:
            if held:
                raise KeyboardInterrupt
            if vtk is not None and vtk_every and sim.time >= next_vtk - 0.5 * dt:
                vtk(sim)
                next_vtk += vtk_every
            ended_by = should_stop(sim)
            if ended_by is not None:
                break
            if sim.time >= max_time - 0.5 * dt:
                ended_by = "max_time"
                break
            if max_steps is not None and steps >= max_steps:
                ended_by = "max_steps"
                break
            n_chunk = min(steps_per_chunk, int(math.ceil((max_time - sim.time) / dt - 1e-9)))
            if max_steps is not None:
                n_chunk = min(n_chunk, max_steps - steps)
            n_before = sim.n_particles
            t_start = sim.time
            tic = time.perf_counter()
            done = sim.run(n_chunk * dt, dt=dt, chunk_steps=n_chunk)
            wall += time.perf_counter() - tic
            particle_steps += done * n_before
            steps += done
            record(sim)
            if bar is not None:
                bar.update(round(sim.time - t_start, 3))
                if describe is not None:
                    bar.set_postfix(describe(sim), refresh=False)
            if checkpoint is not None and time.monotonic() - last_checkpoint > checkpoint_every:
                checkpoint(wall, particle_steps)
                last_checkpoint = time.monotonic()
    except KeyboardInterrupt:
        if checkpoint is not None:
            checkpoint(wall, particle_steps)
        raise Interrupted(f"interrupted at t = {sim.time:.3f} s; checkpoint written, continue with --resume")
    finally:
        if holding:
            # a handler installed from C is reported as None: give back Python's default then
            restore = previous_handler if previous_handler is not None else signal.default_int_handler
            signal.signal(signal.SIGINT, restore)
        if bar is not None:
            bar.close()
    return {"ended_by": ended_by, "wall_seconds": wall, "particle_steps": particle_steps, "steps": steps}
