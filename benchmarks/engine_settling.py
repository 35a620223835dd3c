"""Engine speed on a dense packing settling under gravity, and numba start-up times.

    python benchmarks/engine_settling.py [--grains 1000 8000 64000] [--steps 3000] [--repeats 3]

For each number of grains (a cubic lattice released in a box), prints particle-steps per second of the
stepping loop with 1 and 2 threads (median of ``--repeats`` runs, each in a fresh process), the cost per
particle-step [ns] (flat when the engine scales linearly) and the peak resident memory of the process; and the
start-up time of the first step in a fresh process with an empty numba cache (cold: compilation) and with
the cache filled (cached).
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

CODE = """
import resource, time
t_import = time.perf_counter()
import numpy as np
import dem
n = {grains}
side = int(np.ceil(n ** (1 / 3)))
spacing = 0.106
idx = np.arange(n)
pts = np.stack([idx % side, (idx // side) % side, idx // side ** 2], 1) * spacing + 0.053
rng = np.random.default_rng(1)
radii = 0.05 * (1 + rng.uniform(-0.05, 0.05, n))
sim = dem.Simulation(gravity=(0.0, 0.0, -9.81), threads={threads})
sim.set_contact(k_n=1e6, restitution=0.8, mu_s=0.58, mu_r=0.068)
L = side * spacing + 0.001
for axis in range(3):
    p = np.zeros(3); nrm = np.zeros(3); nrm[axis] = 1.0
    sim.add_plane(p, nrm)
    if axis < 2:
        p2 = np.zeros(3); p2[axis] = L; sim.add_plane(p2, -nrm)
sim.add_spheres(pts, radii, 2500.0)
tic = time.perf_counter()
sim.run(1e-4, dt=1e-4)
startup = time.perf_counter() - t_import
first_step = time.perf_counter() - tic
sim.run(200e-4, dt=1e-4, chunk_steps=200)
tic = time.perf_counter()
sim.run({steps} * 1e-4, dt=1e-4, chunk_steps=1000)
loop = time.perf_counter() - tic
print("RESULT", {{"startup": startup, "first_step": first_step, "loop": loop, "rate": n * {steps} / loop,
                 "contacts": sim.n_contacts, "rebuilds": sim.rebuilds,
                 "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}})
"""


def run(grains, steps, threads, cache_dir=None):
    env = dict(os.environ)
    if cache_dir is not None:
        env["NUMBA_CACHE_DIR"] = cache_dir
    out = subprocess.run([sys.executable, "-c", CODE.format(grains=grains, steps=steps, threads=threads)],
                         capture_output=True, text=True, env=env, check=True)
    line = [ln for ln in out.stdout.splitlines() if ln.startswith("RESULT")][-1]
    return eval(line[len("RESULT "):])  # a dict literal printed by the child above


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--grains", type=int, nargs="+", default=[1000, 8000, 64000])
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--no-startup", action="store_true")
    a = ap.parse_args()
    report = {}
    if not a.no_startup:
        with tempfile.TemporaryDirectory() as cache:
            cold = run(200, 10, 1, cache)
            cached = run(200, 10, 1, cache)
        report["startup_cold_s"] = cold["startup"]
        report["startup_cached_s"] = cached["startup"]
        print(f"start-up to the first step done: cold cache {cold['startup']:.1f} s, cached {cached['startup']:.1f} s")
    report["grains"] = {}
    for grains in a.grains:
        entry = {}
        for threads in (1, 2):
            results = [run(grains, a.steps, threads) for _ in range(a.repeats)]
            rates = [r["rate"] for r in results]
            rate = statistics.median(rates)
            entry[f"rate_{threads}t"] = rate
            entry[f"ns_per_particle_step_{threads}t"] = 1e9 / rate
            entry[f"peak_rss_mb_{threads}t"] = max(r["peak_rss_mb"] for r in results)
            entry["contacts_end"] = results[0]["contacts"]
            print(f"{grains} grains, {threads} thread(s): {rate / 1e6:.2f} M particle-steps/s = {1e9 / rate:.0f} ns "
                  f"per particle-step (median of {a.repeats}: {', '.join(f'{r / 1e6:.2f}' for r in rates)}); "
                  f"peak memory {entry[f'peak_rss_mb_{threads}t']:.0f} MB")
        entry["ratio_2t_1t"] = entry["rate_2t"] / entry["rate_1t"]
        print(f"{grains} grains: 2 threads / 1 thread = {entry['ratio_2t_1t']:.2f}")
        report["grains"][str(grains)] = entry
    out = Path(__file__).resolve().parent / "results"
    out.mkdir(exist_ok=True)
    (out / "engine_settling.json").write_text(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
