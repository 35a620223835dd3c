"""Time to the answer: a whole design run of this engine, from release to its own end, against LIGGGHTS
simulating the same physical duration.

What limits the design database is what a whole run costs, not the rate of its first 15,000 steps
(``benchmarks/slit_dam_vs_liggghts.py``). At each point (φ = 30°, seed 1; default θ = 35° at S/r 4 and 6 and
θ = 20° at S/r 10) this script runs, interleaved:

* this engine's design preset (``--fidelity``, default ``quick``; ``--sleep SPEED,DURATION`` adds sleeping
  grains) through the scene runner, from release to the end its stop rule or time limit gives, one thread:
  wall seconds of the barrier run (everything ``run_slit_dam`` does: stepping, observations, measurements,
  outputs); its undisturbed reference run is timed apart (one per θ and seed, shared by every S/r);
* LIGGGHTS 3.8 (``../shared/peers/liggghts_slit_dam.py``, same contact law, dt = 1e-4 s, one core) for the
  same simulated duration t_end, as steps = t_end / dt: its loop seconds.

It prints the wall seconds of each, the ratio LIGGGHTS / engine (target: at least 3 at every point) and the
medians over ``--repeats``. With ``--throughput`` it also runs the first point twice side by side with one
thread each and once with two threads, and prints runs per hour for both ways of using this 2-core machine.

Times depend on the machine and on what else runs on it: run it on a quiet machine and quote the machine.

Every timed run is written as it finishes (``--work``, default ``benchmarks/results/time_to_answer_runs``, one JSON
per run, named by preset, point, engine and repeat) with the machine and the commit; a later invocation reads the
runs whose commit has the same timed code (the tree of ``dem/``, the engine run's script, the LIGGGHTS call and
the throughput pair: :func:`timed_code_key`) instead of repeating them, and also reads a point's further recorded
runs beyond ``--repeats``, so a benchmark stopped part-way resumes with the next run and a point measured more
often keeps all its runs. The summary (``--out``) is rewritten after every run. Runs made while ``dem/`` or this
script had uncommitted changes are never reused.

    python -m benchmarks.time_to_answer_vs_liggghts [--points 35:4,35:6,20:10] [--repeats 1|3,1,1] [--fidelity quick]
                                                    [--sleep 0.001,0.5] [--throughput] [--no-liggghts]
                                                    [--work benchmarks/results/time_to_answer_runs]
                                                    [--out benchmarks/results/time_to_answer_vs_liggghts.json]

LIGGGHTS: ``apt-get install liggghts``.
"""
from __future__ import annotations

import argparse
import functools
import hashlib
import itertools
import json
import platform
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
DEFAULT_PEER = ROOT.parent / "shared" / "peers" / "liggghts_slit_dam.py"
DEFAULT_OUT = HERE / "results" / "time_to_answer_vs_liggghts.json"
DEFAULT_WORK = HERE / "results" / "time_to_answer_runs"
POINTS = ((35.0, 4.0), (35.0, 6.0), (20.0, 10.0))  # (θ [deg], S/r)
PHI = 30.0  # [deg]
SEED = 1
PEER_DT = 1e-4  # [s]: the peer's step (t_c/25)
TARGET_RATIO = 3.0

ENGINE_RUN = """
import json, sys, time
from pathlib import Path
from dem.scenes.slit_dam import SlitDamParameters, run_slit_dam
theta, s_over_r, fidelity, sleep, threads, out = json.loads(sys.argv[1])
extra = {} if sleep is None else {"sleep_speed": sleep[0], "sleep_duration": sleep[1]}
ref = SlitDamParameters(theta=theta, phi=%(phi)r, seed=%(seed)r, fidelity=fidelity, no_barrier=True)
tic = time.perf_counter()
undisturbed = run_slit_dam(ref, Path(out) / "undisturbed", threads=threads)
ref_wall = time.perf_counter() - tic
params = SlitDamParameters(theta=theta, phi=%(phi)r, s_over_r=s_over_r, seed=%(seed)r, fidelity=fidelity, **extra)
tic = time.perf_counter()
result = run_slit_dam(params, Path(out) / "barrier", threads=threads, undisturbed=undisturbed)
wall = time.perf_counter() - tic
print(json.dumps({"wall_seconds": wall, "undisturbed_wall_seconds": ref_wall, "t_end": result["t_end"],
                  "ended_by": result["ended_by"], "E_m": result["E_m"], "mechanism": result["mechanism"],
                  "stepping_seconds": result["wall_seconds"], "particle_steps": result["particle_steps"],
                  "awake_share": result.get("awake_share")}))
""" % {"phi": PHI, "seed": SEED}


def engine_run(theta, s_over_r, fidelity, sleep, threads=1) -> dict:
    """One design run (and its undisturbed reference) in a fresh interpreter whose kernels are compiled: the
    numba cache is warmed by a first run of the script (``warm_up``)."""
    with tempfile.TemporaryDirectory() as tmp:
        args = json.dumps([theta, s_over_r, fidelity, sleep, threads, tmp])
        out = subprocess.run([sys.executable, "-c", ENGINE_RUN, args], capture_output=True, text=True, check=True,
                             cwd=str(ROOT))
    return json.loads(out.stdout.strip().splitlines()[-1])


# engine_run started in the background (the throughput pair): its JSON line comes on its stdout
def start_engine(theta, s_over_r, fidelity, sleep, threads, tmp) -> subprocess.Popen:
    args = json.dumps([theta, s_over_r, fidelity, sleep, threads, tmp])
    return subprocess.Popen([sys.executable, "-c", ENGINE_RUN, args], stdout=subprocess.PIPE, text=True,
                            cwd=str(ROOT))


def liggghts_run(peer, theta, s_over_r, duration) -> dict:
    """LIGGGHTS simulating ``duration`` [s] of the same scene at dt = 1e-4 s: its loop seconds."""
    steps = int(round(duration / PEER_DT))
    with tempfile.TemporaryDirectory() as tmp:
        out = subprocess.run([sys.executable, str(peer), "--theta", str(theta), "--s-over-r", str(s_over_r),
                              "--steps", str(steps), "--dt", str(PEER_DT), "--seed", str(SEED), "--out", tmp,
                              "--run"], capture_output=True, text=True, check=True)
    result = json.loads(out.stdout.strip().splitlines()[-1])
    result["steps"] = steps
    return result


def peer_seconds(result: dict) -> float:
    """The peer's wall seconds: its loop time (the peer script reports it as ``loop_seconds``)."""
    return float(result["loop_seconds"])


def throughput(theta, s_over_r, fidelity, sleep) -> dict:
    """Runs per hour at one point: two one-thread runs side by side, and one two-thread run."""
    with tempfile.TemporaryDirectory() as a, tempfile.TemporaryDirectory() as b:
        tic = time.perf_counter()
        procs = [start_engine(theta, s_over_r, fidelity, sleep, 1, d) for d in (a, b)]
        for p in procs:
            p.communicate()
            if p.returncode != 0:
                raise RuntimeError("an engine run failed")
        pair = time.perf_counter() - tic
    tic = time.perf_counter()
    engine_run(theta, s_over_r, fidelity, sleep, threads=2)
    single = time.perf_counter() - tic
    return {"two_one_thread_runs_wall": pair, "one_two_thread_run_wall": single,
            "runs_per_hour_two_one_thread": 2 * 3600.0 / pair, "runs_per_hour_one_two_thread": 3600.0 / single}


SCRIPT = "benchmarks/time_to_answer_vs_liggghts.py"
# the timed code: three constants, the engine run's script, and four functions (each to the next unindented line)
TIMED_CODE = re.compile(r'^(?:PHI|SEED|PEER_DT) = [^\n]*|^ENGINE_RUN = """.*?"""[^\n]*'
                        r'|^def (?:engine_run|start_engine|liggghts_run|throughput)\(.*?(?=^\S)', re.S | re.M)


def _git(*args: str) -> str:
    return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True, check=True).stdout.strip()


def engine_commit() -> str | None:
    """The commit the runs are timed at (HEAD), or None when ``dem/`` or this script has uncommitted changes
    (such runs are timed but never reused)."""
    try:
        return None if _git("status", "--porcelain", "--", "dem", SCRIPT) else _git("rev-parse", "HEAD")
    except (OSError, subprocess.CalledProcessError):
        return None


def key_of(dem_tree: str, script_text: str) -> str:
    """The hash of the timed code: ``dem_tree`` (a git tree id) and the :data:`TIMED_CODE` pieces of
    ``script_text``; the rest of the script does not enter it."""
    code = "\n".join(m.group(0) for m in TIMED_CODE.finditer(script_text))
    return hashlib.sha256(f"{dem_tree}\n{code}".encode()).hexdigest()


@functools.lru_cache(maxsize=None)
def timed_code_key(commit: str) -> str | None:
    """What a timed run depends on at ``commit``, as one hash (:func:`key_of`): the tree of ``dem/`` and this
    script's timed code (φ, seed and the peer's step; the engine run's script and the functions that start it,
    the LIGGGHTS call and the throughput pair); None if git cannot tell. Runs of two commits with the same key
    timed the same code. Neither in it nor in the records: the peer script (outside the repository) and the
    versions of LIGGGHTS, numba and Python."""
    try:
        tree, text = _git("rev-parse", f"{commit}:dem"), _git("show", f"{commit}:{SCRIPT}")
    except (OSError, subprocess.CalledProcessError):
        return None
    return key_of(tree, text)


def reusable(work: Path, name: str, commit: str | None, cpu: str, accept=None) -> dict | None:
    """The record of run ``name`` (its ``result``, ``engine_commit`` and ``date``) if it was timed on this CPU at
    a commit whose timed code is this commit's, and ``accept(result)`` holds when given; else None."""
    path = work / f"{name}.json"
    if commit is None or not path.exists():
        return None
    old = json.loads(path.read_text())
    key = timed_code_key(commit)
    if key is None or old.get("cpu") != cpu or timed_code_key(old.get("engine_commit") or "") != key:
        return None
    if accept is not None and not accept(old["result"]):
        return None
    return old


def recorded(work: Path, name: str, commit: str | None, cpu: str, make, accept=None) -> dict | None:
    """The result of run ``name``: read from ``work`` if :func:`reusable`, else ``make()`` timed now and written
    there (atomically; not written when ``commit`` is None, so that a record of committed code is never replaced
    by one that can never be reused); with ``make`` None, only read (None when not reusable). The result carries
    the commit and time it was timed at (``timed_at_commit``, ``timed_at``)."""
    old = reusable(work, name, commit, cpu, accept)
    if old is None:
        if make is None:
            return None
        old = {"engine_commit": commit, "cpu": cpu, "date": time.strftime("%Y-%m-%dT%H:%M:%S"), "result": make()}
        if commit is not None:
            work.mkdir(parents=True, exist_ok=True)
            path = work / f"{name}.json"
            tmp = path.with_suffix(".tmp")
            tmp.write_text(json.dumps(old, indent=1) + "\n")
            tmp.replace(path)
    return {**old["result"], "timed_at_commit": old["engine_commit"], "timed_at": old["date"]}


def parse_points(text: str) -> tuple:
    return tuple((float(a), float(b)) for a, b in (item.split(":") for item in text.split(",")))


def parse_repeats(text: str) -> list[int]:
    counts = [int(item) for item in text.split(",")]
    if min(counts) < 1:
        raise argparse.ArgumentTypeError(f"every count must be at least 1, not {text}")
    return counts


def parse_sleep(text: str):
    speed, duration = (float(x) for x in text.split(","))
    return [speed, duration]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=parse_points, default=POINTS, help="theta:S/r pairs (default 35:4,35:6,20:10)")
    ap.add_argument("--repeats", type=parse_repeats, default=[1],
                    help="runs of each engine per point: one count, or one per point (default 1)")
    ap.add_argument("--fidelity", default="quick", help="this engine's design preset (default quick)")
    ap.add_argument("--sleep", type=parse_sleep, default=None, help="SPEED,DURATION [m/s, s]: sleeping grains")
    ap.add_argument("--throughput", action="store_true", help="also measure runs per hour at the first point")
    ap.add_argument("--no-liggghts", action="store_true", help="run this engine only")
    ap.add_argument("--peer", type=Path, default=DEFAULT_PEER, help="the LIGGGHTS scene script")
    ap.add_argument("--work", type=Path, default=DEFAULT_WORK,
                    help="folder of the timed runs, read back while the timed code is the same (default %(default)s)")
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT, help="summary JSON (default %(default)s)")
    args = ap.parse_args(argv)
    from dem.scenes.presets import SLIT_DAM_PRESETS
    if not args.no_liggghts and SLIT_DAM_PRESETS[args.fidelity]["n_grains"] != 7640:
        ap.error(f"--fidelity {args.fidelity} releases {SLIT_DAM_PRESETS[args.fidelity]['n_grains']} grains; the "
                 f"LIGGGHTS scene releases 7,640: compare a full preset (quick, standard, paper) or give --no-liggghts")
    cpu = [line for line in Path("/proc/cpuinfo").read_text().splitlines() if line.startswith("model name")]
    commit = engine_commit()
    report = {"cpu": cpu[0].split(":", 1)[1].strip() if cpu else platform.machine(),
              "python": platform.python_version(), "date": time.strftime("%Y-%m-%d"), "fidelity": args.fidelity,
              "sleep": args.sleep, "commit": commit, "points": []}  # this invocation's; each run has its own
    tag = args.fidelity + ("" if args.sleep is None else f"_sleep{args.sleep[0]:g}_{args.sleep[1]:g}")
    warm = []

    def warm_up():
        if not warm:  # compile once, outside every timing, and only when a run is due
            engine_run(*args.points[0], args.fidelity, args.sleep)
            warm.append(True)

    def timed_engine(theta, s_over_r):
        warm_up()
        return engine_run(theta, s_over_r, args.fidelity, args.sleep)

    def timed_throughput():
        warm_up()
        return throughput(*args.points[0], args.fidelity, args.sleep)

    def same_duration(t_end):
        # a recorded LIGGGHTS run counts only if it simulated this engine run's duration
        return lambda result: result.get("steps") == int(round(t_end / PEER_DT))

    def write():
        args.out.write_text(json.dumps(report, indent=1) + "\n")

    if len(args.repeats) not in (1, len(args.points)):
        ap.error(f"--repeats gives {len(args.repeats)} counts for {len(args.points)} points: give one or one each")
    repeats = args.repeats * len(args.points) if len(args.repeats) == 1 else args.repeats
    for (theta, s_over_r), n_runs in zip(args.points, repeats):
        engine, peer = [], []
        row = {"theta": theta, "s_over_r": s_over_r, "engine": engine, "liggghts": peer}
        report["points"].append(row)
        point = f"{tag}_theta{theta:g}_sr{s_over_r:g}"
        for k in itertools.count(1):  # interleaved, so that a drift in load affects both alike
            due = k <= n_runs  # beyond the runs asked for, further runs already recorded are read, not timed
            ours = recorded(args.work, f"{point}_engine_{k}", commit, report["cpu"],
                            (lambda: timed_engine(theta, s_over_r)) if due else None)
            if ours is None:
                break
            if not args.no_liggghts:
                t_end = ours["t_end"]
                theirs = recorded(args.work, f"{point}_liggghts_{k}", commit, report["cpu"],
                                  (lambda: liggghts_run(args.peer, theta, s_over_r, t_end)) if due else None,
                                  same_duration(t_end))
                if theirs is None:
                    break
                peer.append(theirs)
            engine.append(ours)
            row["engine_wall_median"] = statistics.median(r["wall_seconds"] for r in engine)
            if peer:
                row["liggghts_wall_median"] = statistics.median(peer_seconds(r) for r in peer)
                row["ratio"] = row["liggghts_wall_median"] / row["engine_wall_median"]
            write()
        print(f"theta {theta:g}, S/r {s_over_r:g}: engine {row['engine_wall_median']:.0f} s to its end at "
              f"t = {engine[-1]['t_end']:.1f} s ({engine[-1]['ended_by']}; undisturbed run "
              f"{engine[-1]['undisturbed_wall_seconds']:.0f} s apart)"
              + (f"; LIGGGHTS {row['liggghts_wall_median']:.0f} s for the same duration; ratio {row['ratio']:.2f} "
                 f"(target {TARGET_RATIO:g})" if peer else "")
              + f"; medians of {len(engine)}", flush=True)
    if args.throughput:
        report["throughput"] = recorded(args.work, f"{tag}_throughput_theta{args.points[0][0]:g}_"
                                        f"sr{args.points[0][1]:g}", commit, report["cpu"],
                                        timed_throughput)
        t = report["throughput"]
        print(f"throughput at theta {args.points[0][0]:g}, S/r {args.points[0][1]:g}: two one-thread runs side by "
              f"side {t['runs_per_hour_two_one_thread']:.1f} runs/h, one two-thread run "
              f"{t['runs_per_hour_one_two_thread']:.1f} runs/h")
    write()
    print(f"machine: {report['cpu']}; written {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
