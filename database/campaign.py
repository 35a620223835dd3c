"""Campaign runner: run every point of a sweep that the store lacks, with its undisturbed reference.

``run_campaign("sweep.toml")`` plans the runs of a sweep (database.sweep), skips those whose run_id is already
stored, runs the undisturbed reference of each barrier point first and each barrier run once its reference is
stored, line by line in the sweep's order (:class:`RunQueue`), and writes each run to the store the moment it
ends. Interrupting it at any time loses at most the runs in flight; running it again resumes. A run that
raises, or that the scene reports as failed, is stored with status "failed" and its error text; later
campaigns skip it unless asked to retry failed runs (``retry_failed=True``, ``--retry-failed``). A barrier run
whose reference failed is stored as failed too, naming the reference.

Executors
---------
- default: a local pool of ``workers`` processes (default: one per CPU), each running one engine thread.
  Processes are spawned rather than forked, because forking a parent that already runs DuckDB or numba
  threads can deadlock the child. A worker ends the moment the campaign's process ends, even if it is killed
  with SIGKILL (on Linux the kernel kills it, elsewhere a watchdog thread notices within half a second), and a
  worker whose campaign has ended never stores its run: the next campaign runs it again.
- ``workers=0``: every run in this process, one after the other (debugging).
- Dask: pass ``client=`` (a ``distributed.Client``) or ``scheduler="tcp://host:8786"``. Each Dask worker
  thread runs one run with one engine thread; workers write to the store themselves, so the store root must
  be on a file system every worker sees. ``database/README.md`` has a recipe for a SLURM cluster with
  ``dask_jobqueue.SLURMCluster``, and for workers started by hand.
"""

from __future__ import annotations

import concurrent.futures as cf
import dataclasses
import heapq
import multiprocessing
import os
import signal
import sys
import tempfile
import threading
import time
import traceback
import uuid
import warnings
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

from .provenance import compute_run_id, current_provenance, host_name, utc_now_datetime
from .store import Store
from .sweep import Sweep, SweepError, load_sweep

__all__ = ["PlannedRun", "RunQueue", "RunTask", "CampaignReport", "plan_runs", "run_task", "run_campaign",
           "failed_result"]


@dataclass(frozen=True)
class PlannedRun:
    """One run a sweep asks for.

    params: the scene's parameters object (e.g. SlitDamParameters).
    settings (dict): ``dataclasses.asdict(params)``, the resolved settings.
    run_id (str): id the run will have if the scene reports the provenance known now.
    reference (str | None): run_id of the undisturbed run a barrier run needs, None for references.
    """

    params: object
    settings: dict
    run_id: str
    reference: str | None


@dataclass(frozen=True)
class RunTask:
    """What a worker needs to run one planned run and store it (picklable)."""

    root: str
    params: object
    expected_run_id: str
    undisturbed_run_id: str | None
    provenance: dict
    scene_fn: object = None
    work_dir: str | None = None
    threads: int = 1


@dataclass
class CampaignReport:
    """What a campaign did.

    planned (int): runs the sweep asks for, references included.
    skipped (int): of those, already stored (successfully, or failed and not retried).
    succeeded (list of str), failed (dict run_id -> error): runs made by this campaign.
    unexpected_ids (dict expected -> stored): runs whose stored id differs from the planned one.
    ok_run_ids (list of str): the stored ids of the planned runs stored successfully once the campaign ends
        (run now or before), sorted.
    """

    planned: int = 0
    skipped: int = 0
    succeeded: list = field(default_factory=list)
    failed: dict = field(default_factory=dict)
    unexpected_ids: dict = field(default_factory=dict)
    ok_run_ids: list = field(default_factory=list)

    def summary(self) -> str:
        return (f"{self.planned} runs planned, {self.skipped} already stored, {len(self.succeeded)} run now, "
                f"{len(self.failed)} failed")


# -- planning ------------------------------------------------------------------------------------------------


def _default_parameters_cls():
    from dem.scenes.slit_dam import SlitDamParameters

    return SlitDamParameters


def _default_scene_fn():
    from dem.scenes.slit_dam import run_slit_dam

    return run_slit_dam


def reference_s_over_r(sweep: Sweep, parameters_cls) -> float:
    """Slit opening given to the undisturbed runs (see database.sweep)."""
    if sweep.reference_s_over_r is not None:
        return sweep.reference_s_over_r
    for f in dataclasses.fields(parameters_cls):
        if f.name == "s_over_r" and f.default is not dataclasses.MISSING:
            return float(f.default)
    return min(p["s_over_r"] for p in sweep.points)


class RunQueue:
    """The runs ready to start, in the order a campaign starts them: line by line in the order of ``plan``
    (:func:`plan_runs`), a line being one undisturbed reference and the barrier runs that take it, the
    reference first. A barrier run of an earlier line starts before anything of a later one, so with several
    workers the lines still finish in order, at most one per worker open at a time, and a campaign resumed
    after a cut finishes the lines it cut before it starts new ones. A campaign cut part-way therefore holds
    whole lines in the sweep's order rather than every reference and few barrier runs."""

    def __init__(self, plan: list[PlannedRun]):
        line = {p.run_id: k for k, p in enumerate(plan) if p.reference is None}
        self._key = {p.run_id: (line.get(p.reference if p.reference is not None else p.run_id, -1), k)
                     for k, p in enumerate(plan)}
        self._heap: list = []

    def push(self, planned_run: PlannedRun) -> None:
        heapq.heappush(self._heap, (self._key[planned_run.run_id], planned_run.run_id, planned_run))

    def pop(self) -> PlannedRun:
        return heapq.heappop(self._heap)[2]

    def __len__(self) -> int:
        return len(self._heap)


def run_provenance(provenance: dict, params) -> dict:
    """``provenance`` with the physics version the run's own settings make, where the scene states one
    (``params.physics_version``, e.g. :attr:`dem.scenes.slit_dam.SlitDamParameters.physics_version`: a run with an
    earlier version's measurement settings is a run of that version)."""
    version = getattr(params, "physics_version", None)
    return provenance if version is None else {**provenance, "physics_version": int(version)}


def plan_runs(sweep: Sweep, parameters_cls=None, provenance: dict | None = None) -> list[PlannedRun]:
    """Every run of ``sweep``: the undisturbed references first, then the barrier runs, without duplicates.

    parameters_cls: the scene's frozen parameters dataclass (default SlitDamParameters), built with
        keywords theta, phi, s_over_r, seed, fidelity, no_barrier and the sweep's overrides.
    provenance (dict | None): engine_version, physics_version, git_commit, git_dirty; default: this
        installation's (database.provenance.current_provenance), with each run's physics version that of its
        settings (:func:`run_provenance`). A given one is used as it is.
    """
    parameters_cls = parameters_cls or _default_parameters_cls()
    own = provenance is None
    provenance = provenance or current_provenance()
    ref_opening = reference_s_over_r(sweep, parameters_cls)

    def planned(point, no_barrier, reference, of=None):
        kwargs = dict(point, fidelity=sweep.fidelity, no_barrier=no_barrier)
        if sweep.physics_version is not None:
            from dem.scenes.slit_dam import MEASUREMENTS_OF_PHYSICS, friction_of_physics
            kwargs.update(MEASUREMENTS_OF_PHYSICS[sweep.physics_version])
            if "phi" in point:  # that version's friction for φ, unless the point sets its own (a frictionless check)
                try:
                    friction = friction_of_physics(sweep.physics_version, point["phi"])
                except ValueError as exc:
                    what = f"point {point}" if of is None else f"the undisturbed reference run of point {of}"
                    raise SweepError(f"{sweep.source}: {what} has no friction of physics version "
                                     f"{sweep.physics_version}: {exc}") from exc
                for name, value in friction.items():
                    kwargs.setdefault(name, value)
        try:
            params = parameters_cls(**kwargs)
        except (TypeError, ValueError) as exc:
            what = f"point {point}" if of is None else f"the undisturbed reference run of point {of}"
            raise SweepError(f"{sweep.source}: {what} is rejected by {parameters_cls.__name__}: {exc}") from exc
        settings = dataclasses.asdict(params)
        prov = run_provenance(provenance, params) if own else provenance
        return PlannedRun(params, settings, compute_run_id(settings, **prov), reference)

    references, barriers = {}, {}
    for point in sweep.points:
        ref = planned(dict(point, s_over_r=ref_opening), True, None, of=point)
        references.setdefault(ref.run_id, ref)
        run = planned(point, False, ref.run_id)
        barriers.setdefault(run.run_id, run)
    return list(references.values()) + list(barriers.values())


# -- one run, in a worker ---------------------------------------------------------------------------------------


def failed_result(params, provenance: dict, error: str, start_utc=None, wall_seconds: float = 0.0) -> dict:
    """A result dict recording that a run failed, with the settings and provenance it was planned with."""
    end = utc_now_datetime()
    return {
        "settings": dataclasses.asdict(params),
        **provenance,
        "host": host_name(),
        "start_utc": (start_utc or end).isoformat(),
        "end_utc": end.isoformat(),
        "wall_seconds": float(wall_seconds),
        "particle_steps": None,
        "ended_by": None,
        "status": "failed",
        "error": error,
    }


def run_task(task: RunTask) -> dict:
    """Run one planned run, store it, and return a summary {run_id, expected_run_id, status, error}.

    The scene's own exceptions are stored as a failed run; an exception from the store itself propagates,
    and the campaign records the run as failed in its stead. An interruption (Ctrl-C, the scene's
    :class:`dem.scenes.runner.Interrupted` once its checkpoint is written) is not a failure: nothing is
    stored and it propagates, so that the next campaign continues the run.
    """
    from dem.scenes.runner import Interrupted

    scene_fn = task.scene_fn or _default_scene_fn()
    store = Store(task.root)
    start, clock = utc_now_datetime(), time.perf_counter()
    try:
        undisturbed = store.get_result(task.undisturbed_run_id) if task.undisturbed_run_id else None
        if task.work_dir:
            out_dir = Path(task.work_dir) / task.expected_run_id
            out_dir.mkdir(parents=True, exist_ok=True)
            # a run stopped part-way (its process ended) continues from its last checkpoint
            from dem.scenes.runner import CHECKPOINT

            resume = {"resume": True} if (out_dir / CHECKPOINT).exists() else {}
            result = scene_fn(task.params, out_dir, threads=task.threads, progress=False, undisturbed=undisturbed,
                              **resume)
        else:
            with tempfile.TemporaryDirectory(prefix="slitdam-run-") as out_dir:
                result = scene_fn(task.params, Path(out_dir), threads=task.threads, progress=False,
                                  undisturbed=undisturbed)
        if not isinstance(result, dict):
            raise TypeError(f"scene returned {type(result).__name__}, expected the result dict")
    except Interrupted:
        raise
    except Exception:
        result = failed_result(task.params, task.provenance, traceback.format_exc(), start,
                               time.perf_counter() - clock)
    outcome = store.append(result, before_commit=_exit_if_orphaned)
    status = result.get("status", "ok")
    return {"run_id": outcome.run_id, "expected_run_id": task.expected_run_id, "status": status,
            "error": result.get("error")}


# -- pool workers that end with their campaign ---------------------------------------------------------------------

_PARENT_PID: int | None = None  # in a pool worker: the campaign process that started it


def _die_with_parent(parent_pid: int) -> None:
    """Initializer of a pool worker: end this process as soon as the campaign process ``parent_pid`` ends.

    On Linux ``prctl(PR_SET_PDEATHSIG, SIGKILL)`` has the kernel kill the worker when its parent dies; on every
    system a daemon thread polls ``os.getppid()`` and ends the worker when it changes.
    """
    global _PARENT_PID
    _PARENT_PID = parent_pid
    if sys.platform.startswith("linux"):
        import ctypes

        try:
            libc = ctypes.CDLL(None, use_errno=True)
            PR_SET_PDEATHSIG = 1
            libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
        except (OSError, AttributeError):
            pass  # no prctl here: the watchdog alone ends the worker
    _exit_if_orphaned()  # the parent may have died before prctl took effect
    threading.Thread(target=_watch_parent, name="slitdam-watch-parent", daemon=True).start()


def _watch_parent(interval: float = 0.5) -> None:
    while True:
        time.sleep(interval)
        _exit_if_orphaned()


def _exit_if_orphaned() -> None:
    """In a pool worker whose campaign process has ended, end this process at once, storing nothing."""
    if _PARENT_PID is not None and os.getppid() != _PARENT_PID:
        os._exit(1)


# -- executors ---------------------------------------------------------------------------------------------------


class _InlineExecutor:
    """Runs each task at submission, in this process."""

    capacity = 1

    def submit(self, task):
        future = cf.Future()
        try:
            future.set_result(run_task(task))
        except Exception as exc:
            future.set_exception(exc)
        return future

    def wait(self, pending):
        return set(pending)

    def close(self, cancel=False):
        pass


class _PoolExecutor:
    """A local pool of spawned processes."""

    def __init__(self, workers: int):
        self.capacity = workers
        self._pool = self._new_pool()

    def _new_pool(self):
        return cf.ProcessPoolExecutor(max_workers=self.capacity, mp_context=multiprocessing.get_context("spawn"),
                                      initializer=_die_with_parent, initargs=(os.getpid(),))

    def submit(self, task):
        return self._pool.submit(run_task, task)

    def wait(self, pending):
        done, _ = cf.wait(pending, return_when=cf.FIRST_COMPLETED)
        return done

    def restart_if_broken(self, exc) -> bool:
        # A worker that died (killed, out of memory, segfault) breaks the whole pool; start a fresh one.
        if isinstance(exc, cf.process.BrokenProcessPool):
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = self._new_pool()
            return True
        return False

    def close(self, cancel=False):
        self._pool.shutdown(wait=not cancel, cancel_futures=cancel)


class _DaskExecutor:
    """Tasks on a dask.distributed client."""

    def __init__(self, client, owns_client: bool):
        self.client, self._owns = client, owns_client
        self.capacity = max(1, sum(client.nthreads().values()))
        self._futures = set()

    def submit(self, task):
        # pure=False: a task is an action with side effects (a store write), never to be deduplicated.
        future = self.client.submit(run_task, task, pure=False,
                                    key=f"slitdam-run-{task.expected_run_id}-{uuid.uuid4().hex[:8]}")
        self._futures.add(future)
        return future

    def wait(self, pending):
        from distributed import wait

        return set(wait(list(pending), return_when="FIRST_COMPLETED").done)

    def close(self, cancel=False):
        if cancel:
            self.client.cancel([f for f in self._futures if not f.done()])
        if self._owns:
            self.client.close()


# -- the campaign -------------------------------------------------------------------------------------------------


def run_campaign(sweep: Sweep | str | Path, *, root: str | Path | None = None, workers: int | None = None,
                 client=None, scheduler: str | None = None, retry_failed: bool = False, scene_fn=None,
                 parameters_cls=None, work_dir: str | Path | None = None, progress: bool = True,
                 provenance: dict | None = None, threads: int = 1) -> CampaignReport:
    """Run every run of ``sweep`` that the store lacks; return a :class:`CampaignReport`.

    sweep: a Sweep or the path of a sweep TOML file.
    root: store folder (default: the repository's store).
    workers (int | None): size of the local process pool (default: CPU count); 0 runs in this process.
    client: a ``distributed.Client`` to run on; or ``scheduler``, the address of a Dask scheduler.
    retry_failed (bool): run again the planned runs whose stored attempts all failed.
    scene_fn: the scene function, ``run_slit_dam`` by default (imported in the worker); any function
        with its signature ``(params, out_dir, *, threads, progress, undisturbed) -> dict``.
    parameters_cls: the scene's parameters class, ``SlitDamParameters`` by default.
    work_dir: keep each run's output folder as ``work_dir/<run_id>``; by default a temporary folder is
        used and removed once the run is stored. A run whose folder holds a checkpoint (the scene writes one
        every few minutes) continues from it, with ``resume=True`` passed to the scene function: a campaign
        stopped part-way loses at most those minutes of each run in flight.
    progress (bool): show a progress bar with the estimated time left.
    provenance (dict | None): the provenance runs are planned with (default: this installation's).
    threads (int): engine threads per run.

    Raises ValueError naming the argument, before any run, for ``workers``, ``threads``, a ``work_dir`` that
    is empty or an existing file, a ``scheduler`` that is empty, holds white space or cannot be reached;
    SweepError for a malformed sweep.
    """
    from dem.scenes.runner import Interrupted

    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 0):
        raise ValueError(f"workers must be an integer >= 0 (0 runs in this process) or None, got {workers!r}")
    if not isinstance(threads, int) or isinstance(threads, bool) or threads < 1:
        raise ValueError(f"threads must be an integer >= 1, got {threads!r}")
    if work_dir is not None:
        if not isinstance(work_dir, (str, os.PathLike)) or not os.fspath(work_dir) or "\0" in str(work_dir):
            raise ValueError(f"work_dir must be a folder path (non-empty, without NUL characters) or None, got "
                             f"{work_dir!r:.80}")
        if Path(work_dir).exists() and not Path(work_dir).is_dir():
            raise ValueError(f"work_dir {work_dir} is not a folder: each run's output goes to work_dir/<run_id>")
    if scheduler is not None and (not isinstance(scheduler, str) or not scheduler
                                  or any(c.isspace() or c == "\0" for c in scheduler)):
        raise ValueError(f"scheduler must be the address of a Dask scheduler, e.g. 'tcp://host:8786', got "
                         f"{scheduler!r:.80}")
    if not isinstance(sweep, Sweep):
        sweep = load_sweep(sweep)
    own = provenance is None
    provenance = provenance or current_provenance()
    plan = plan_runs(sweep, parameters_cls, None if own else provenance)

    def provenance_of(planned_run):
        return run_provenance(provenance, planned_run.params) if own else provenance
    store = Store(root)
    store.initialise()
    stored = store.run_status()
    report = CampaignReport(planned=len(plan))

    ok = {run_id for run_id, status in stored.items() if status == "ok"}
    to_run = [p for p in plan if p.run_id not in stored or (retry_failed and stored[p.run_id] == "failed")]
    report.skipped = len(plan) - len(to_run)
    if not to_run:
        report.ok_run_ids = sorted(p.run_id for p in plan if p.run_id in ok)
        return report

    if client is not None:
        executor = _DaskExecutor(client, owns_client=False)
    elif scheduler is not None:
        from distributed import Client

        try:
            connected = Client(scheduler)
        except (OSError, ValueError) as exc:  # no scheduler there (a timeout is an OSError), or not an address
            raise ValueError(f"scheduler {scheduler!r}: cannot connect to a Dask scheduler there ({exc})") from None
        executor = _DaskExecutor(connected, owns_client=True)
    elif workers == 0:
        executor = _InlineExecutor()
    else:
        executor = _PoolExecutor(min(workers or os.cpu_count() or 1, len(to_run)))

    from tqdm.auto import tqdm

    bar = tqdm(total=len(to_run), unit="run", desc=sweep.name, disable=not progress, smoothing=0.1)
    planned_ids = {p.run_id for p in to_run}
    failed_refs = {run_id for run_id, status in stored.items() if status == "failed"} - planned_ids
    # A barrier run waits for its reference only while that reference is still to be run.
    ready, blocked = RunQueue(plan), defaultdict(list)
    for planned_run in to_run:
        if planned_run.reference in planned_ids:
            blocked[planned_run.reference].append(planned_run)
        else:
            ready.push(planned_run)
    stored_as = {}  # planned run_id -> id the store gave it (they differ only if the scene's provenance did)
    in_flight = {}

    def record(planned_run, summary):
        run_id = planned_run.run_id
        stored_as[run_id] = summary["run_id"]
        if summary["run_id"] != run_id:
            report.unexpected_ids[run_id] = summary["run_id"]
        if summary["status"] == "ok":
            ok.add(run_id)
            report.succeeded.append(run_id)
        else:
            failed_refs.add(run_id)
            report.failed[run_id] = summary["error"]
        for waiting in blocked.pop(run_id, ()):
            ready.push(waiting)
        bar.set_postfix(ok=len(report.succeeded), failed=len(report.failed), refresh=False)
        bar.update(1)

    def record_failure_here(planned_run, error):
        # The store already holding a success means the run completed before its worker was lost.
        if store.run_status().get(planned_run.run_id) == "ok":
            record(planned_run, {"run_id": planned_run.run_id, "status": "ok", "error": None})
            return
        outcome = store.append(failed_result(planned_run.params, provenance_of(planned_run), error))
        record(planned_run, {"run_id": outcome.run_id, "status": "failed", "error": error})

    try:
        while ready or in_flight:
            while ready and len(in_flight) < executor.capacity:
                planned_run = ready.pop()
                ref = planned_run.reference
                if ref is not None and ref in failed_refs:
                    record_failure_here(planned_run, f"undisturbed reference run {ref} failed; "
                                                     f"rerun with --retry-failed")
                    continue
                task = RunTask(root=str(store.root), params=planned_run.params, expected_run_id=planned_run.run_id,
                               undisturbed_run_id=stored_as.get(ref, ref), provenance=provenance_of(planned_run),
                               scene_fn=scene_fn, work_dir=None if work_dir is None else str(work_dir),
                               threads=threads)
                in_flight[executor.submit(task)] = planned_run
            if not in_flight:
                continue
            for future in executor.wait(set(in_flight)):
                planned_run = in_flight.pop(future)
                try:
                    summary = future.result()
                except Interrupted:
                    raise  # the run's checkpoint is written; the next campaign continues it
                except Exception as exc:
                    record_failure_here(planned_run, "".join(traceback.format_exception(exc)))
                    if getattr(executor, "restart_if_broken", lambda e: False)(exc):
                        for other in list(in_flight):
                            record_failure_here(in_flight.pop(other), f"worker pool broke: {exc!r}")
                    continue
                record(planned_run, summary)
        if blocked:  # cannot happen: every reference a barrier run waits for is planned
            raise RuntimeError(f"runs left waiting for references: {sorted(blocked)[:3]}")
    except BaseException:
        executor.close(cancel=True)
        bar.close()
        raise
    executor.close()
    bar.close()
    report.ok_run_ids = sorted(stored_as.get(p.run_id, p.run_id) for p in plan if p.run_id in ok)
    if report.unexpected_ids:
        warnings.warn(
            f"{len(report.unexpected_ids)} runs were stored under another run_id than planned, so a later "
            f"campaign will not recognise them as done: the scene reports other provenance (engine or physics "
            f"version, git commit or dirty flag) than database.provenance.current_provenance()",
            RuntimeWarning, stacklevel=2)
    return report
