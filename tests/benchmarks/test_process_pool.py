"""The studies' shared process pool: every task's result reaches on_done, in this process or in workers."""
import math

from benchmarks.process_pool import run_tasks


def test_serial_run_hands_back_each_result_in_order():
    seen = []
    run_tasks(math.sqrt, [9.0, 4.0, 1.0], 1, lambda task, result: seen.append((task, result)))
    assert seen == [(9.0, 3.0), (4.0, 2.0), (1.0, 1.0)]


def test_worker_processes_hand_back_every_result_once():
    seen = []
    run_tasks(math.sqrt, [9.0, 4.0, 1.0, 16.0], 2, lambda task, result: seen.append((task, result)))
    assert sorted(seen) == [(1.0, 1.0), (4.0, 2.0), (9.0, 3.0), (16.0, 4.0)]
