"""The one scene runner: resume, the observation loop, progress, checkpoints, failure records and outputs.

A scene is an object with the hooks of :class:`Scene`: it builds its :class:`dem.Simulation` and its state
(a JSON-ready dict), gives the runner what to record at every observation and when to stop, and turns the
end state into its result. :func:`run_scene` does everything else once for every scene — resuming from a
checkpoint (refused when the settings differ), chunked stepping (:func:`observe`), the progress bar,
periodic and Ctrl-C checkpoints, ParaView output, turning a :class:`dem.SimulationError` into a failed
result, and writing ``result.json`` — so adding a scene is one module.
"""
from __future__ import annotations

import bisect
import json
import math
import os
import signal
import threading
import time
from pathlib import Path
from dataclasses import dataclass
from typing import Callable, Protocol

import numpy as np

from .. import Simulation, SimulationError, kernel_cache_warm
from ..simulation import check_threads
from .parameters import jsonable_settings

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


def track_rest(state: dict, time: float, kinetic: float, level: float) -> None:
    """Record in ``state["below_since"]`` since when ``kinetic`` [J] has stayed below ``level`` [J]."""
    if kinetic < level:
        if state["below_since"] is None:
            state["below_since"] = time
    else:
        state["below_since"] = None


def rest_rule_end(t, K, level: float, below_since: float | None, rest_duration: float, *, earliest: float = 0.0,
                  latest: float = math.inf, fit_span: float = 2.0, min_samples: int = 5) -> float | None:
    """When the rest rule is expected to end a run [s of simulated time], for the progress bar's time left.

    t, K: the observation times [s] (rising) and kinetic energies [J] so far; level: the rest level [J] now;
    below_since: since when K has stayed below it (None: it is above). Below the level, the end is
    ``below_since + rest_duration``; above it, if ln K fell over the last ``fit_span`` [s] of observations (at
    least ``min_samples``; a least-squares line), the time K reaches ``level`` at that rate plus
    ``rest_duration``. Clipped to [``earliest``, ``latest``] (the stop rule's window, the time limit); None while
    K does not fall or has too few samples: the end cannot be foreseen yet.
    """
    if below_since is not None:
        return min(max(below_since + rest_duration, earliest), latest)
    if len(t) < min_samples or not (level > 0.0):
        return None
    first = bisect.bisect_left(t, t[-1] - fit_span)  # t rises: only the fit's window is read
    t = np.asarray(t[first:], dtype=float)
    K = np.asarray(K[first:], dtype=float)
    keep = np.isfinite(K) & (K > 0.0)
    if keep.sum() < min_samples:
        return None
    slope = np.polyfit(t[keep], np.log(K[keep]), 1)[0]
    if not (slope < 0.0):
        return None
    t_below = t[-1] + math.log(K[-1] / level) / -slope if K[-1] > level else t[-1]
    return min(max(t_below + rest_duration, earliest), latest)


def drain_rule_end(t, n_upstream, *, earliest: float = 0.0, latest: float = math.inf, fit_span: float = 2.0,
                   min_samples: int = 5) -> float | None:
    """When the drained rule (no grain left upstream) is expected to end a run [s of simulated time], for the
    progress bar's time left.

    t, n_upstream: the observation times [s] (rising) and the grains upstream of the barrier so far. If they fell
    by a grain or more over the last ``fit_span`` [s] of observations (at least ``min_samples``; a least-squares
    line), the time the line reaches zero; clipped to [``earliest``, ``latest``]; ``t[-1]`` when none is left; None
    while they do not fall or there are too few samples."""
    if len(t) and n_upstream[-1] == 0:
        return min(max(float(t[-1]), earliest), latest)
    if len(t) < min_samples:
        return None
    first = bisect.bisect_left(t, t[-1] - fit_span)
    t = np.asarray(t[first:], dtype=float)
    n = np.asarray(n_upstream[first:], dtype=float)
    if len(t) < min_samples:
        return None
    slope = np.polyfit(t, n, 1)[0]
    if not (slope * (t[-1] - t[0]) <= -1.0):  # less than one grain over the window: not draining (or rounding)
        return None
    return min(max(t[-1] + n[-1] / -slope, earliest), latest)


def at_rest(state: dict, time: float, duration: float) -> bool:
    """True once the kinetic energy has stayed below its rest level for ``duration`` [s]."""
    return state["below_since"] is not None and time - state["below_since"] >= duration


class Interrupted(Exception):
    """Raised after Ctrl-C once the checkpoint is written; ``--resume`` continues the run."""


class RunSetupError(ValueError):
    """A run could not start as asked (its output folder, its checkpoint); nothing was run or overwritten."""


class CheckpointMismatch(RunSetupError):
    """``resume`` found a checkpoint written with other settings; nothing was run or overwritten."""


class CheckpointExists(RunSetupError):
    """The output folder holds the checkpoint of an interrupted run, and ``resume`` was not asked for."""


class CheckpointDamaged(RunSetupError):
    """``resume`` found a checkpoint or scene state that cannot be read."""


class OutputFolderError(RunSetupError):
    """The output folder cannot be made or written."""


def check_out_dir(out_dir) -> Path:
    """The output folder as a Path, made if needed; :class:`OutputFolderError` naming it if it cannot be."""
    if out_dir is None or str(out_dir).strip() == "":
        raise OutputFolderError(f"out_dir must name a folder, got {out_dir!r}")
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise OutputFolderError(f"out_dir {out} is an existing file, not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputFolderError(f"out_dir {out} cannot be made: {exc.strerror or exc}") from None
    if not os.access(out, os.W_OK | os.X_OK):
        raise OutputFolderError(f"out_dir {out} is not writable")
    return out


def check_run_options(max_steps, vtk_every, checkpoint_every) -> None:
    """Refuse options no run can use, naming them and their ranges."""
    if max_steps is not None and (isinstance(max_steps, bool) or not isinstance(max_steps, (int, np.integer))
                                  or max_steps < 1):
        raise RunSetupError(f"max_steps must be an integer >= 1 or None, got {max_steps!r}")
    if vtk_every is not None and not (isinstance(vtk_every, (int, float)) and math.isfinite(vtk_every)
                                      and vtk_every > 0):
        raise RunSetupError(f"vtk_every must be a finite time > 0 [s] or None, got {vtk_every!r}")
    if not (isinstance(checkpoint_every, (int, float)) and not math.isnan(checkpoint_every)
            and checkpoint_every > 0):
        raise RunSetupError(f"checkpoint_every must be a time > 0 [s], got {checkpoint_every!r}")


def save_state(out_dir: Path, sim: Simulation, state: dict, wall_seconds: float = 0.0,
               particle_steps: int = 0) -> None:
    """Write the checkpoint and the scene state; ``wall_seconds`` [s] and ``particle_steps`` of the stepping
    since ``state`` was last brought up to date are added to the saved state's counters (not to ``state``), so
    that a resumed run reports the cost of the whole run, not of its last part."""
    sim.save_checkpoint(out_dir / CHECKPOINT)
    saved = dict(state)
    saved["wall_seconds"] = state["wall_seconds"] + wall_seconds
    saved["particle_steps"] = state["particle_steps"] + particle_steps
    # the two files are written one after the other: the step stamps the pair, so that a state left from an
    # earlier checkpoint (a kill between the two writes) is not resumed with a newer simulation
    saved["checkpoint_step"] = sim.step_count
    write_json_atomic(out_dir / SCENE_STATE, saved)


def load_state(out_dir: Path) -> tuple[Simulation, dict] | None:
    """The simulation and scene state saved in ``out_dir``, or None when there is no checkpoint.

    Raises :class:`CheckpointDamaged` when one of the pair is missing or unreadable, or when the two are from
    different moments of the run."""
    have = {name: (out_dir / name).exists() for name in (CHECKPOINT, SCENE_STATE)}
    if not any(have.values()):
        return None
    remedy = "remove it and run again without resume (the run starts over)"
    if not all(have.values()):
        present, missing = (CHECKPOINT, SCENE_STATE) if have[CHECKPOINT] else (SCENE_STATE, CHECKPOINT)
        raise CheckpointDamaged(f"{out_dir / present} has no {missing} beside it (the run was stopped while "
                                f"writing its checkpoint): {remedy}")
    try:
        with open(out_dir / SCENE_STATE) as fh:
            state = json.load(fh)
    except (OSError, ValueError) as exc:
        raise CheckpointDamaged(f"{out_dir / SCENE_STATE} cannot be read ({exc}): {remedy}") from None
    if not isinstance(state, dict) or "settings" not in state:
        raise CheckpointDamaged(f"{out_dir / SCENE_STATE} is not a scene state: {remedy}")
    try:
        sim = Simulation.load_checkpoint(out_dir / CHECKPOINT)
    except ValueError as exc:
        raise CheckpointDamaged(f"{exc}: {remedy}") from None
    if state.get("checkpoint_step") != sim.step_count:
        raise CheckpointDamaged(f"{out_dir / SCENE_STATE} is of step {state.get('checkpoint_step')} but "
                                f"{out_dir / CHECKPOINT} of step {sim.step_count} (the run was stopped between "
                                f"writing the two): {remedy}")
    return sim, state


_STEPPED_IN_THIS_PROCESS = False  # whether observe() has stepped a chunk in this process (the kernels are loaded)


# [s] compiling a run's kernels into an empty cache, measured on a 2-core AMD EPYC VM (Zen 5) with both cores busy:
# a smoke run of 300 grains (serial kernels only) 32 s, one of 2,500 grains on two threads (the threaded ones too)
# 56 s; a quiet machine takes less
COMPILE_SECONDS = {"serial": 30, "threaded": 60}


def _compile_seconds(sim) -> int:
    """What compiling the kernels a run needs takes, about (:data:`COMPILE_SECONDS`): the threaded kernels are
    compiled too when the run steps on several threads, with grains enough for them."""
    import numba

    threads = sim.threads if sim.threads is not None else numba.config.NUMBA_NUM_THREADS
    threaded = threads > 1 and sim.n_particles >= sim.parallel_threshold
    return COMPILE_SECONDS["threaded" if threaded else "serial"]


def observe(sim: Simulation, *, interval: float, max_time: float, record: Callable[[Simulation], None],
            should_stop: Callable[[Simulation], str | None], dt: float, max_steps: int | None = None,
            progress: bool = False, describe: Callable[[Simulation], dict] | None = None,
            checkpoint: Callable[[float, int], None] | None = None, checkpoint_every: float = 300.0,
            vtk: Callable[[Simulation], None] | None = None, vtk_every: float | None = None,
            estimate_end: Callable[[Simulation], float | None] | None = None) -> dict:
    """Step ``sim`` in chunks of ``interval`` [s] until ``should_stop`` says why, ``max_time`` [s] of simulated
    time or ``max_steps`` steps; returns ``{"ended_by", "wall_seconds", "particle_steps", "steps"}``.

    The progress bar (``progress``) runs to the end ``estimate_end(sim)`` foresees [s of simulated time], or to
    ``max_time`` while it foresees none, and says which ("end ~" or "to the time limit"); its time left is
    tqdm's, at the wall rate so far. Until the first chunk has been stepped in this process it says that the
    numba kernels are being loaded, or compiled when this engine version's cache holds none
    (:func:`_compile_seconds`).

    ``wall_seconds`` is the time spent stepping (measurements excluded); ``particle_steps`` is the sum over
    steps of the grains present. ``checkpoint(wall_seconds, particle_steps)``, given the cost of this call's
    stepping so far, is called every ``checkpoint_every`` wall seconds and on Ctrl-C, after which
    :class:`Interrupted` is raised. In the main thread Ctrl-C (SIGINT) is held until the chunk in progress is
    stepped and recorded, so that its checkpoint sits between two observations, as the periodic ones do,
    and the resumed run is the uninterrupted one.
    """
    steps_per_chunk = max(1, int(round(interval / dt)))
    bar = None
    global _STEPPED_IN_THIS_PROCESS
    if progress:
        from tqdm import tqdm

        if _STEPPED_IN_THIS_PROCESS:
            desc = "simulated"
        elif kernel_cache_warm():
            desc = "loading the numba kernels"
        else:
            desc = f"compiling the numba kernels (once per engine version, about {_compile_seconds(sim)} s)"
        bar = tqdm(total=round(max_time, 3), unit="s", desc=desc, dynamic_ncols=True,
                   bar_format="{l_bar}{bar}| {n:.2f}/{total:.2f} s [{elapsed}<{remaining}{postfix}]")
        bar.update(round(sim.time, 3))
    foreseen = None  # whether the bar runs to a foreseen end; None until the first chunk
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
            _STEPPED_IN_THIS_PROCESS = True
            if bar is not None:
                bar.set_description_str("simulated", refresh=False)
                fields = dict(describe(sim)) if describe is not None else {}
                end = estimate_end(sim) if estimate_end is not None else None
                foreseen_now = end is not None and math.isfinite(end)
                if foreseen_now:
                    bar.total = round(max(min(end, max_time), sim.time), 3)
                    fields["end"] = f"~{end:.1f} s"
                else:
                    bar.total = round(max_time, 3)
                    fields["end"] = "to the time limit"
                bar.set_postfix(fields, refresh=False)
                bar.update(round(sim.time - t_start, 3))
                if foreseen_now != foreseen:
                    # what the bar runs to has changed: drawn now, not at tqdm's next refresh
                    foreseen = foreseen_now
                    bar.refresh()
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


@dataclass
class Observer:
    """What a scene asks of the observation loop (see :func:`observe`): ``record(sim)`` every ``interval``
    [s], ``should_stop(sim)`` → reason or None, ``describe(sim)`` → progress-bar fields, up to ``max_time``
    [s] of simulated time in steps of ``dt`` [s]; ``record_at_start``: also record the state before the
    first step."""

    record: Callable[[Simulation], None]
    should_stop: Callable[[Simulation], str | None]
    interval: float
    max_time: float
    dt: float
    describe: Callable[[Simulation], dict] | None = None
    record_at_start: bool = True
    estimate_end: Callable[[Simulation], float | None] | None = None  # the stop rule's foreseen end [s], or None


class Scene(Protocol):
    """The hooks a scene gives :func:`run_scene` (one object per scene, e.g. :data:`dem.scenes.heap.HEAP`).

    name: the scene's name on the command line and in results ("slit-dam", "heap", "triaxial").
    build(params, threads) → (sim, geometry dict); fresh_state(params, sim, geometry) → the scene's state
    dict, JSON-ready, with at least "settings" (:func:`dem.scenes.parameters.jsonable_settings`),
    "geometry", "wall_seconds", "particle_steps", "start_utc"; observer(params, sim, state) →
    :class:`Observer`; result(params, sim, state, ended_by, error) → the result dict (error: a
    :class:`dem.SimulationError` or None); write_outputs(out, sim, result, state): files beside result.json.
    """

    name: str

    def build(self, params, threads): ...

    def fresh_state(self, params, sim, geometry) -> dict: ...

    def observer(self, params, sim, state) -> Observer: ...

    def result(self, params, sim, state, ended_by, error) -> dict: ...

    def write_outputs(self, out: Path, sim, result: dict, state: dict) -> None: ...


def run_scene(scene: Scene, params, out_dir, *, threads: int | None = 1, progress: bool = False,
              resume: bool = False, max_steps: int | None = None, vtk_every: float | None = None,
              checkpoint_every: float = 300.0) -> dict:
    """Run ``scene`` with ``params`` into ``out_dir``; returns the result dict, also written to ``result.json``.

    resume: continue from the checkpoint in ``out_dir`` if there is one (:class:`CheckpointMismatch` when it
    was made with other settings; nothing is run or overwritten then). Ctrl-C writes a checkpoint and raises
    :class:`Interrupted`; a checkpoint is also written every ``checkpoint_every`` wall seconds. Numerical
    failure (:class:`dem.SimulationError`) gives a result with ``status = "failed"``. ``vtk_every`` [s]
    writes ParaView files of the grains and walls into ``out_dir/vtk``.
    """
    check_run_options(max_steps, vtk_every, checkpoint_every)
    check_threads(threads)
    out = check_out_dir(out_dir)
    if not resume and (out / CHECKPOINT).exists():
        raise CheckpointExists(f"{out} holds the checkpoint of an interrupted run: continue it with resume "
                               f"(--resume {out}), or give another folder")
    loaded = load_state(out) if resume else None
    if loaded is not None:
        sim, state = loaded
        if state["settings"] != jsonable_settings(params):
            raise CheckpointMismatch(f"resume: the checkpoint in {out} was made with other settings")
        if threads is not None:
            sim.threads = threads
    else:
        sim, geometry = scene.build(params, threads)
        state = scene.fresh_state(params, sim, geometry)
    obs = scene.observer(params, sim, state)

    def checkpoint(wall_seconds, particle_steps):
        save_state(out, sim, state, wall_seconds, particle_steps)

    def write_vtk(s: Simulation):
        (out / "vtk").mkdir(exist_ok=True)
        s.write_vtk(out / "vtk" / f"{scene.name}_{int(round(s.time * 1000)):07d}")

    if not state.get("observing"):
        if obs.record_at_start:
            obs.record(sim)  # the state at the start
        state["observing"] = True
    error = None
    try:
        loop = observe(sim, interval=obs.interval, max_time=obs.max_time, record=obs.record,
                       should_stop=obs.should_stop, dt=obs.dt, max_steps=max_steps, progress=progress,
                       describe=obs.describe, checkpoint=checkpoint, checkpoint_every=checkpoint_every,
                       vtk=write_vtk if vtk_every else None, vtk_every=vtk_every, estimate_end=obs.estimate_end)
    except SimulationError as exc:
        error = exc
        loop = {"ended_by": "error", "wall_seconds": 0.0, "particle_steps": 0, "steps": 0}
    state["wall_seconds"] += loop["wall_seconds"]
    state["particle_steps"] += loop["particle_steps"]
    result = scene.result(params, sim, state, loop["ended_by"], error)
    write_outputs(scene, out, sim, result, state)
    return result


def write_outputs(scene: Scene, out: Path, sim, result: dict, state: dict) -> None:
    """The scene's files, then ``result.json``; the checkpoint is removed once the result is written."""
    scene.write_outputs(out, sim, result, state)
    write_json_atomic(out / RESULT, result)
    for name in (CHECKPOINT, SCENE_STATE):
        (out / name).unlink(missing_ok=True)
