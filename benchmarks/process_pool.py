"""Run a study's tasks in worker processes and hand each result back as soon as it is in.

The studies write every finished run to disk in their ``on_done`` callback, so a study stopped part-way keeps
what it has; workers are spawned (not forked), so each starts with a fresh numba runtime.
"""
from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor, as_completed


def run_tasks(run_one, tasks, workers: int, on_done) -> None:
    """Call ``on_done(task, run_one(task))`` for every task: in this process when ``workers`` <= 1, else in
    ``workers`` spawned processes, in the order they finish. ``run_one`` must be a module-level function."""
    if workers <= 1:
        for task in tasks:
            on_done(task, run_one(task))
        return
    import multiprocessing

    with ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        futures = {pool.submit(run_one, task): task for task in tasks}
        for future in as_completed(futures):
            on_done(futures[future], future.result())
