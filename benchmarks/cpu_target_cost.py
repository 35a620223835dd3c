"""What compiling the kernels for a generic x86-64 CPU costs against compiling them for this machine's CPU.

numba compiles for the host CPU by default (its instruction set: AVX-512 or AVX2, FMA), so the same run on a
CPU of another instruction set is another realization of the chaotic flow (book, fidelity chapter).
``NUMBA_CPU_NAME=generic`` compiles for the baseline x86-64 instead, which every such CPU runs alike. This
script times the slit-dam scene's stepping loop (θ = 35°, S/r = 6, dt = 1e-4 s, the peer's unjittered
lattice, ``--steps`` steps from release after one warm-up step, one thread) compiled both ways, in fresh
processes with a kernel cache of their own each (compiled once before the timings), interleaved
``--repeats`` times, and prints the median loop seconds of each, their ratio and whether the two final states
are bitwise equal.

Decision rule (from the issue, written before any measurement): if generic code costs less than 10 % of the
stepping rate (host/generic time ratio above 1/1.1, i.e. generic at most 1.1 times slower), cross-machine
reproducibility becomes the default. Run it on a quiet machine.

    python -m benchmarks.cpu_target_cost [--steps 3000] [--repeats 5] [--threads 1]
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
TOLERATED_SLOWDOWN = 1.10  # generic may take at most 10 % longer than host code

CHILD = """
import hashlib, json, sys, time
import numpy as np
from dem.scenes.slit_dam import SlitDamParameters, build
steps, threads = int(sys.argv[1]), int(sys.argv[2])
p = SlitDamParameters(theta=35.0, s_over_r=6.0, dt=1e-4, seed=1, lattice_jitter=0.0)
sim, geo = build(p, threads=threads)
sim.skin = 0.025
sim.run(1e-4, dt=1e-4)  # compile (or load the cache) and warm up outside the timed loop
tic = time.perf_counter()
sim.run(steps * 1e-4, dt=1e-4, chunk_steps=1000)
loop = time.perf_counter() - tic
digest = hashlib.sha256(np.ascontiguousarray(sim.state.x).tobytes() + np.ascontiguousarray(sim.state.v).tobytes())
import numba
print(json.dumps({"loop_seconds": loop, "state_sha256": digest.hexdigest(), "cpu_name": numba.config.CPU_NAME}))
"""


def child(steps: int, threads: int, target: str, cache: str) -> dict:
    env = dict(os.environ, NUMBA_CACHE_DIR=cache)
    env.pop("NUMBA_CPU_NAME", None)
    if target == "generic":
        env["NUMBA_CPU_NAME"] = "generic"
    out = subprocess.run([sys.executable, "-c", CHILD, str(steps), str(threads)], capture_output=True, text=True,
                         check=True, cwd=str(ROOT), env=env)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=3000, help="timed steps (default 3000)")
    ap.add_argument("--repeats", type=int, default=5, help="timings of each target, interleaved (default 5)")
    ap.add_argument("--threads", type=int, default=1, help="numba threads (default 1)")
    ap.add_argument("--out", type=Path, default=HERE / "results" / "cpu_target_cost.json", help="result JSON")
    args = ap.parse_args(argv)
    if args.steps < 1 or args.repeats < 1:
        ap.error("--steps and --repeats must be >= 1")
    runs = {"host": [], "generic": []}
    with tempfile.TemporaryDirectory() as host_cache, tempfile.TemporaryDirectory() as generic_cache:
        caches = {"host": host_cache, "generic": generic_cache}
        for target in runs:  # compile each into its own cache, untimed
            child(1, args.threads, target, caches[target])
        for _ in range(args.repeats):
            for target in runs:
                runs[target].append(child(args.steps, args.threads, target, caches[target]))
    median = {t: statistics.median(r["loop_seconds"] for r in rs) for t, rs in runs.items()}
    slowdown = median["generic"] / median["host"]
    equal = len({r["state_sha256"] for rs in runs.values() for r in rs}) == 1
    cpu = [line for line in Path("/proc/cpuinfo").read_text().splitlines() if line.startswith("model name")]
    report = {"cpu": cpu[0].split(":", 1)[1].strip() if cpu else "unknown", "date": time.strftime("%Y-%m-%d"),
              "steps": args.steps, "threads": args.threads, "repeats": args.repeats, "runs": runs,
              "median_loop_seconds": median, "generic_over_host": slowdown, "states_bitwise_equal": equal,
              "generic_by_default": slowdown <= TOLERATED_SLOWDOWN}
    args.out.write_text(json.dumps(report, indent=1) + "\n")
    print(f"machine: {report['cpu']}; {args.steps} steps, {args.threads} thread(s), medians of {args.repeats}")
    print(f"  host    {median['host']:.2f} s ({runs['host'][0]['cpu_name']})")
    print(f"  generic {median['generic']:.2f} s")
    print(f"  generic / host: {slowdown:.3f} (default generic if <= {TOLERATED_SLOWDOWN}); final states "
          f"{'bitwise equal' if equal else 'differ'} between the targets")
    return 0


if __name__ == "__main__":
    sys.exit(main())
