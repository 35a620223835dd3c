"""Triaxial friction angles ψ_peak and ψ_res of five of the material map's heap pairs, at a converged strain rate.

The article shows φ (heaps) beside ψ (triaxial tests) over (μ_s, μ_r) in its Fig. 8; this study gives the book
the same pairing for this engine's material map (``benchmarks/material_map.py``). Pairs (:data:`PAIRS`): the five
grid pairs on the article's ratio line μ_r = (0.068/0.58) μ_s, μ_s = 0.2, 0.4, 0.58, 0.8, 1.0.

Each test is ``dem.scenes.triaxial`` (8,000 grains, frictionless servo walls, isotropic compression to 100 kPa,
then axial compression at the inertial number I with the lateral stress held; ψ by Mohr-Coulomb from the peak and
the residual of q/p; :mod:`dem.scenes.triaxial`). The rate (rule written before any run): each pair starts at
I = 5e-4 (:data:`FIRST_I`) and I is halved until ψ_peak and ψ_res both move by less than 0.3° (:data:`TOLERANCE`)
between the last two rates, at most down to :data:`SLOWEST_I` (6.25e-5); the pair's ψ are those of its slowest
rate, and a pair that has not converged there is reported as such. (At μ_s = 0.5, μ_r = 0.08 the triaxial
validation saw ψ_peak move 0.5° and ψ_res 0.3° per halving around I = 4e-4, so two to three halvings are
expected; each halving doubles a test's cost, 500 s at I = 5e-4 on one core.)

Runs (``--work``, default ``benchmarks/results/material_psi_runs``, one folder per pair and rate): a finished
test is read, not rerun, and an interrupted one resumes from its checkpoint; each pair's next test starts as soon
as its last one is in (``--workers`` pairs at a time); the summary
``benchmarks/results/material_psi.json`` is rewritten after every test.

    python -m benchmarks.material_psi [--pairs 0,1,2,3,4] [--workers 1] [--work DIR]
"""
from __future__ import annotations

import argparse
import json
import multiprocessing
import signal
import sys
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path

HERE = Path(__file__).resolve().parent
if str(HERE.parent) not in sys.path:
    sys.path.insert(0, str(HERE.parent))

OUT = HERE / "results" / "material_psi.json"
DEFAULT_WORK = HERE / "results" / "material_psi_runs"
PAIRS = ((0.2, 0.0234), (0.4, 0.0469), (0.58, 0.068), (0.8, 0.0938), (1.0, 0.1172))  # (μ_s, μ_r)
FIRST_I = 5.0e-4
SLOWEST_I = 6.25e-5
TOLERANCE = 0.3  # [deg]


def rates() -> list[float]:
    """The inertial numbers of the halving sequence, fastest first."""
    out, i = [], FIRST_I
    while i >= SLOWEST_I * (1.0 - 1e-9):
        out.append(i)
        i /= 2.0
    return out


def test_name(mu_s: float, mu_r: float, inertial_number: float) -> str:
    return f"mu_s{mu_s:g}_mu_r{mu_r:g}_I{inertial_number:.4g}"


def run_test(task: tuple) -> dict:
    """Run (or read, or resume) one triaxial test; ``task`` = (μ_s, μ_r, I, work). A test interrupted after its
    first checkpoint (written every 5 minutes and on Ctrl-C) resumes from it."""
    from dem.scenes.runner import CHECKPOINT
    from dem.scenes.triaxial import TriaxialParameters, run_triaxial
    mu_s, mu_r, inertial_number, work = task
    out = Path(work) / test_name(mu_s, mu_r, inertial_number)
    done = out / "result.json"
    if done.exists():
        return json.loads(done.read_text())
    return run_triaxial(TriaxialParameters(mu_s=mu_s, mu_r=mu_r, inertial_number=inertial_number), out, threads=1,
                        progress=False, resume=(out / CHECKPOINT).exists())


def converged(sequence: list[dict]) -> dict:
    """The rule over one pair's tests (fastest first, each with ``psi_peak`` and ``psi_res`` [deg]): whether the
    last halving moved both by less than the tolerance, the moves, and whether another halving is due."""
    moves = [{"peak": b["psi_peak"] - a["psi_peak"], "res": b["psi_res"] - a["psi_res"]}
             for a, b in zip(sequence, sequence[1:])]
    ok = bool(moves) and abs(moves[-1]["peak"]) < TOLERANCE and abs(moves[-1]["res"]) < TOLERANCE
    return {"converged": ok, "moves_deg": moves, "next_due": not ok and len(sequence) < len(rates())}


def summarize(results: dict) -> dict:
    """Per pair: its tests in the halving sequence, the rule's verdict and ψ at the slowest rate run."""
    pairs = {}
    for mu_s, mu_r in PAIRS:
        seq = [results[n] for n in (test_name(mu_s, mu_r, i) for i in rates()) if n in results]
        ok = [r for r in seq if r.get("status") == "ok"]
        verdict = converged([{"psi_peak": r["psi_peak"], "psi_res": r["psi_res"]} for r in ok])
        failed = len(ok) < len(seq)
        if failed:  # a failed test ends its pair's sequence (reported, not retried)
            verdict["next_due"] = False
        last = ok[-1] if ok else {}
        pairs[f"{mu_s:g},{mu_r:g}"] = {
            "mu_s": mu_s, "mu_r": mu_r, **verdict, "failed": failed,
            "tests": [{"inertial_number": r["settings"]["inertial_number"],
                       "inertial_number_measured": r.get("inertial_number_measured"), "status": r.get("status"),
                       "psi_peak_deg": r.get("psi_peak"), "psi_res_deg": r.get("psi_res"),
                       "wall_seconds": r.get("wall_seconds"), "git_commit": r.get("git_commit")} for r in seq],
            "psi_peak_deg": last.get("psi_peak"), "psi_res_deg": last.get("psi_res"),
            "at_inertial_number": (last.get("settings") or {}).get("inertial_number")}
    return {"pairs": pairs, "first_inertial_number": FIRST_I, "slowest_inertial_number": SLOWEST_I,
            "tolerance_deg": TOLERANCE}


def _next_tasks(results: dict, pairs, work: str) -> list[tuple]:
    """The next test of every selected pair whose sequence is not finished."""
    tasks = []
    for mu_s, mu_r in pairs:
        seq = [results[n] for n in (test_name(mu_s, mu_r, i) for i in rates()) if n in results]
        if any(r.get("status") != "ok" for r in seq):
            continue  # a failed test ends its pair's sequence; it is reported
        state = converged([{"psi_peak": r["psi_peak"], "psi_res": r["psi_res"]} for r in seq])
        if len(seq) < 2 or state["next_due"]:
            if len(seq) < len(rates()):
                tasks.append((mu_s, mu_r, rates()[len(seq)], work))
    return tasks


def _ignore_ctrl_c() -> None:
    """Worker initializer: an idle worker ignores Ctrl-C (a worker that died of it would break the pool, which
    then ends the running tests before they write their checkpoint); a running test holds it until its chunk
    is done and then checkpoints (:func:`dem.scenes.runner.observe`)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _due_now(results: dict, pairs, work: str, running: list[tuple], workers: int) -> list[tuple]:
    """The tests to start now: the next test of each pair that has none running, in the order of the pairs (so a
    free worker goes to the first pair that is due, whose tests at slow rates are the longest), while fewer than
    ``workers`` run (never more, so that a Ctrl-C, which checkpoints the running tests, leaves none queued)."""
    busy = {task[:2] for task in running}
    free = workers - len(running)
    return [task for task in _next_tasks(results, pairs, work) if task[:2] not in busy][:max(free, 0)]


def main(argv=None) -> int:
    from dem.scenes.runner import write_json_atomic
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", default=",".join(str(i) for i in range(len(PAIRS))),
                    help=f"comma-separated indices into PAIRS, 0-{len(PAIRS) - 1} (default: all)")
    ap.add_argument("--workers", type=int, default=1, help="processes (default: %(default)s)")
    ap.add_argument("--work", default=str(DEFAULT_WORK), help="test folders (default: %(default)s)")
    args = ap.parse_args(argv)
    try:
        chosen = [PAIRS[int(i)] for i in args.pairs.split(",")]
    except (ValueError, IndexError):
        ap.error(f"--pairs takes comma-separated indices 0-{len(PAIRS) - 1}")
    if args.workers < 1:
        ap.error("--workers must be >= 1")
    results = {}
    work = Path(args.work)
    for mu_s, mu_r in PAIRS:
        for i in rates():
            path = work / test_name(mu_s, mu_r, i) / "result.json"
            if path.exists():
                results[test_name(mu_s, mu_r, i)] = json.loads(path.read_text())
    write_json_atomic(OUT, summarize(results))
    # each pair's next test is submitted as soon as its last one is in, so no worker waits for another pair
    stopped = []  # tests that raised: no test is started after the first, the running ones are let finish
    try:
        with ProcessPoolExecutor(max_workers=args.workers, mp_context=multiprocessing.get_context("spawn"),
                                 initializer=_ignore_ctrl_c) as pool:
            running = {}

            def submit_due():
                for task in _due_now(results, chosen, str(work), list(running.values()), args.workers):
                    running[pool.submit(run_test, task)] = task

            submit_due()
            while running:
                finished, _ = wait(running, return_when=FIRST_COMPLETED)
                for future in finished:
                    task = running.pop(future)
                    name = test_name(*task[:3])
                    try:
                        result = future.result()
                    except Exception as exc:  # reported; what finished is kept, and the same command goes on
                        stopped.append(name)
                        print(f"{name}: stopped by {type(exc).__name__}: {exc}", file=sys.stderr, flush=True)
                        continue
                    results[name] = result
                    write_json_atomic(OUT, summarize(results))
                    print(f"{name}: psi_peak {result.get('psi_peak')}, psi_res {result.get('psi_res')}, "
                          f"{result.get('status')}, {result.get('wall_seconds', 0):.0f} s", flush=True)
                if not stopped:
                    submit_due()
    except KeyboardInterrupt:
        print("interrupted: the running tests wrote their checkpoints; the same command resumes them",
              file=sys.stderr)
        return 130
    if stopped:
        print(f"stopped after {', '.join(stopped)}; the same command resumes", file=sys.stderr)
        return 1
    summary = summarize(results)
    for key, p in summary["pairs"].items():
        print(f"({key}): psi_peak {p['psi_peak_deg']}, psi_res {p['psi_res_deg']} at I = {p['at_inertial_number']}, "
              f"converged: {p['converged']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
