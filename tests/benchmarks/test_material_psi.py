"""The rate rule of the material ψ study (its docstring), on synthetic triaxial results."""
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
