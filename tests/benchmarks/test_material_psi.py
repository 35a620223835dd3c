"""The rate rule of the material ψ study (its docstring), on synthetic triaxial results."""
import json

from benchmarks import material_psi as mp


def result(mu_s, mu_r, i, peak, res, status="ok"):
    return {"settings": {"mu_s": mu_s, "mu_r": mu_r, "inertial_number": i}, "status": status, "psi_peak": peak,
            "psi_res": res, "inertial_number_measured": 0.9 * i, "wall_seconds": 1.0}


def test_rates_halve_from_the_first_to_the_slowest():
    assert mp.rates() == [5e-4, 2.5e-4, 1.25e-4, 6.25e-5]


def test_a_pair_halves_until_both_angles_move_less_than_the_tolerance():
    a = mp.PAIRS[2]
    seq = {}
    assert mp._next_tasks(seq, [a], "w") == [(*a, 5e-4, "w")]
    seq[mp.test_name(*a, 5e-4)] = result(*a, 5e-4, 34.8, 22.8)
    assert mp._next_tasks(seq, [a], "w") == [(*a, 2.5e-4, "w")]  # one rate says nothing yet
    seq[mp.test_name(*a, 2.5e-4)] = result(*a, 2.5e-4, 34.3, 22.6)  # peak moved 0.5: halve again
    assert mp._next_tasks(seq, [a], "w") == [(*a, 1.25e-4, "w")]
    seq[mp.test_name(*a, 1.25e-4)] = result(*a, 1.25e-4, 34.1, 22.5)  # 0.2 and 0.1: converged
    assert mp._next_tasks(seq, [a], "w") == []
    p = mp.summarize(seq)["pairs"]["0.58,0.068"]
    assert p["converged"] and p["psi_peak_deg"] == 34.1 and p["at_inertial_number"] == 1.25e-4
    assert [round(m["peak"], 6) for m in p["moves_deg"]] == [-0.5, -0.2]


def test_a_pair_that_does_not_converge_stops_at_the_slowest_rate_and_a_failure_ends_it():
    a, b = mp.PAIRS[0], mp.PAIRS[1]
    seq = {mp.test_name(*a, i): result(*a, i, 30.0 - k, 20.0) for k, i in enumerate(mp.rates())}
    assert mp._next_tasks(seq, [a], "w") == []
    p = mp.summarize(seq)["pairs"]["0.2,0.0234"]
    assert not p["converged"] and not p["next_due"] and p["at_inertial_number"] == 6.25e-5
    seq[mp.test_name(*b, 5e-4)] = result(*b, 5e-4, None, None, status="failed")
    assert mp._next_tasks(seq, [b], "w") == []
    p = mp.summarize(seq)["pairs"]["0.4,0.0469"]
    assert p["failed"] and not p["next_due"] and p["psi_peak_deg"] is None


def test_a_test_is_read_when_finished_and_resumed_when_interrupted(tmp_path, monkeypatch):
    calls = []

    def fake_run_triaxial(params, out, *, threads=1, progress=False, resume=False, **kw):
        calls.append((out.name, resume))
        return {"settings": {"mu_s": params.mu_s}, "status": "ok"}
    monkeypatch.setattr("dem.scenes.triaxial.run_triaxial", fake_run_triaxial)
    a = mp.PAIRS[2]
    folder = tmp_path / mp.test_name(*a, 5e-4)
    folder.mkdir()
    mp.run_test((*a, 5e-4, tmp_path))                     # fresh
    (folder / "checkpoint.npz").write_bytes(b"")
    mp.run_test((*a, 5e-4, tmp_path))                     # interrupted: resumed
    (folder / "result.json").write_text('{"status": "ok", "psi_peak": 34.0}')
    assert mp.run_test((*a, 5e-4, tmp_path)) == {"status": "ok", "psi_peak": 34.0}  # finished: read
    assert calls == [(folder.name, False), (folder.name, True)]


def test_each_pair_starts_its_next_test_when_its_last_is_in_and_never_more_than_the_workers():
    a, b, c = mp.PAIRS[0], mp.PAIRS[1], mp.PAIRS[2]
    seq = {mp.test_name(*a, 5e-4): result(*a, 5e-4, 25.3, 18.0)}
    running = [(*b, 5e-4, "w")]
    # a is due at 2.5e-4, b is running, c is due at 5e-4: with two workers one slot is free, a takes it
    assert mp._due_now(seq, [a, b, c], "w", running, 2) == [(*a, 2.5e-4, "w")]
    assert mp._due_now(seq, [a, b, c], "w", running, 3) == [(*a, 2.5e-4, "w"), (*c, 5e-4, "w")]
    assert mp._due_now(seq, [a, b, c], "w", running, 1) == []
    assert mp._due_now(seq, [b], "w", [], 2) == [(*b, 5e-4, "w")]  # b's own test is not running any more


class ThreadPool:
    """Stands in for the process pool in the study's loop: the same calls, threads instead of spawned processes
    (a worker initializer that sets a signal handler cannot run in a thread, so it is left out)."""

    def __init__(self, max_workers, mp_context=None, initializer=None):
        import concurrent.futures
        self._pool = concurrent.futures.ThreadPoolExecutor(max_workers=max_workers)

    def submit(self, fn, *args):
        return self._pool.submit(fn, *args)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self._pool.shutdown(wait=True)


def fake_study(monkeypatch, tmp_path, peaks, fail=(), first_together=False):
    """The study's loop on fake tests: ``peaks[(mu_s, I)]`` is ψ_peak (ψ_res = 20°); tests named in ``fail`` raise.
    Returns the tests run and the most that ran at once. ``first_together``: the first two tests wait for each
    other (at most 30 s) before they end, so that a loop which runs two at once is seen to, on any machine's speed
    (a loop that ran one at a time would leave the first waiting, and fail it)."""
    import threading
    lock, state = threading.Lock(), {"now": 0, "most": 0, "ran": []}
    together = threading.Barrier(2, timeout=30)

    def fake_run_test(task):
        mu_s, mu_r, i, _ = task
        with lock:
            state["now"] += 1
            state["most"] = max(state["most"], state["now"])
            state["ran"].append((mu_s, i))
            waits = first_together and len(state["ran"]) <= 2
        if waits:
            together.wait()
        with lock:
            state["now"] -= 1
        if (mu_s, i) in fail:
            raise RuntimeError("a test that could not be set up")
        return result(mu_s, mu_r, i, peaks[(mu_s, i)], 20.0)

    monkeypatch.setattr(mp, "ProcessPoolExecutor", ThreadPool)
    monkeypatch.setattr(mp, "run_test", fake_run_test)
    monkeypatch.setattr(mp, "OUT", tmp_path / "summary.json")
    return state


def test_the_study_runs_every_pair_to_its_end_and_never_more_tests_than_workers(monkeypatch, tmp_path, capsys):
    # pair 0 converges at its second rate (moves 0.1), pair 1 at its third (0.5 then 0.2), pair 2 at its second
    peaks = {(0.2, 5e-4): 25.0, (0.2, 2.5e-4): 25.1, (0.4, 5e-4): 31.0, (0.4, 2.5e-4): 31.5, (0.4, 1.25e-4): 31.7,
             (0.58, 5e-4): 34.0, (0.58, 2.5e-4): 34.2}
    state = fake_study(monkeypatch, tmp_path, peaks, first_together=True)
    assert mp.main(["--pairs", "0,1,2", "--workers", "2", "--work", str(tmp_path)]) == 0
    assert sorted(state["ran"]) == sorted(peaks) and state["most"] == 2
    summary = json.loads((tmp_path / "summary.json").read_text())["pairs"]
    assert summary["0.4,0.0469"]["converged"] and summary["0.4,0.0469"]["at_inertial_number"] == 1.25e-4
    assert all(summary[k]["converged"] for k in ("0.2,0.0234", "0.58,0.068"))


def test_a_test_that_raises_stops_the_study_keeping_what_finished(monkeypatch, tmp_path, capsys):
    peaks = {(0.2, 5e-4): 25.0, (0.2, 2.5e-4): 25.1}
    state = fake_study(monkeypatch, tmp_path, peaks, fail={(0.4, 5e-4)})
    assert mp.main(["--pairs", "0,1,2", "--workers", "1", "--work", str(tmp_path)]) == 1
    err = capsys.readouterr().err
    assert "mu_s0.4_mu_r0.0469_I0.0005: stopped by RuntimeError: a test that could not be set up" in err
    # one worker, pairs in order: pair 0 to its end, then pair 1's first test raised and pair 2 was never started
    assert state["ran"] == [(0.2, 5e-4), (0.2, 2.5e-4), (0.4, 5e-4)]
    summary = json.loads((tmp_path / "summary.json").read_text())["pairs"]
    assert summary["0.2,0.0234"]["tests"][0]["psi_peak_deg"] == 25.0
