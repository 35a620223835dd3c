"""Side-by-side speed and physics check of this engine against LIGGGHTS on the slit-dam scene.

Runs the scene of SPEC §2c (θ = 35°, S/r = 6, dt = 1e-4 s, first 15,000 steps from release, neighbour skin
0.25 D) in LIGGGHTS 3.8 through ``shared/peers/liggghts_slit_dam.py`` and in this engine with 1 and 2
threads, from the same initial lattice and radii, and prints particle-steps per second of the stepping loop
(median of ``--repeats`` runs), their ratios, and both engines' kinetic energies at steps 10,000 (the front
reaches the barrier) and 15,000 (grains jam at the slit).

    python benchmarks/slit_dam_vs_liggghts.py [--repeats 3] [--steps 15000] [--peer PATH] [--no-liggghts]
                                              [--baseline-tree DIR]

``--baseline-tree DIR`` also runs the engine of another source tree (a work tree of an earlier commit),
interleaved with the others, and prints this tree's rates over the baseline's: the check that a change of
the engine made nothing slower.

LIGGGHTS: ``apt-get install liggghts``. Results are printed and written to ``benchmarks/results/``.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
DEFAULT_PEER = HERE.parent.parent / "shared" / "peers" / "liggghts_slit_dam.py"


def engine_run(theta, s_over_r, steps, dt, threads, seed, skin, tree=None):
    """One run of this engine (or of the engine in source tree ``tree``): loop seconds and kinetic energies at
    every 1000 steps."""
    code = f"""
import json, resource, time
from dem.scenes.slit_dam import SlitDamParameters, build
p = SlitDamParameters(theta={theta}, s_over_r={s_over_r}, dt={dt}, seed={seed}, no_barrier={s_over_r == 0},
                      lattice_jitter=0.0)  # the peer's exact lattice
sim, geo = build(p, threads={threads})
sim.skin = {skin}
sim.run({dt}, dt={dt})  # compile and warm up outside the timed loop
rows, loop = [], 0.0
start = sim.step_count
while sim.step_count - start < {steps} - 1:
    n = min(1000 - (sim.step_count % 1000), {steps} - 1 - (sim.step_count - start))
    tic = time.perf_counter()
    sim.run(n * {dt}, dt={dt}, chunk_steps=n)
    loop += time.perf_counter() - tic
    if sim.step_count % 1000 == 0:
        rows.append([sim.step_count, sim.n_particles, sim.kinetic_energy_translational, sim.kinetic_energy_rotational])
print(json.dumps({{"loop_seconds": loop, "steps": sim.step_count - start, "rows": rows, "rebuilds": sim.rebuilds,
                  "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}}))
"""
    env = None if tree is None else dict(os.environ, PYTHONPATH=str(tree))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         cwd=None if tree is None else str(tree), env=env)
    return json.loads(out.stdout.strip().splitlines()[-1])


def liggghts_run(peer, theta, s_over_r, steps, dt, seed, skin):
    with tempfile.TemporaryDirectory() as tmp:
        out = subprocess.run([sys.executable, str(peer), "--theta", str(theta), "--s-over-r", str(s_over_r),
                              "--steps", str(steps), "--dt", str(dt), "--seed", str(seed), "--skin", str(skin),
                              "--out", tmp, "--run"], capture_output=True, text=True, check=True)
        result = json.loads(out.stdout.strip().splitlines()[-1])
        log = (Path(tmp) / "log.slit").read_text().splitlines()
    rows = []
    for line in log:
        parts = line.split()
        if len(parts) == 4 and all(p.replace(".", "", 1).replace("e", "", 1).replace("+", "").replace("-", "").isdigit()
                                   for p in parts):
            rows.append([int(parts[0]), int(parts[1]), float(parts[2]), float(parts[3])])
    result["rows"] = rows
    return result


def kinetic_at(rows, step):
    for r in rows:
        if r[0] == step:
            return r[2] + r[3]
    return float("nan")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--theta", type=float, default=35.0)
    ap.add_argument("--s-over-r", type=float, default=6.0)
    ap.add_argument("--steps", type=int, default=15000)
    ap.add_argument("--dt", type=float, default=1e-4)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--skin", type=float, default=0.025, help="neighbour skin [m] (0.25 D)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--peer", type=Path, default=DEFAULT_PEER)
    ap.add_argument("--no-liggghts", action="store_true")
    ap.add_argument("--baseline-tree", type=Path, help="source tree of the engine to compare with")
    a = ap.parse_args()
    n_grains = 7640
    report = {"machine": platform.processor() or platform.machine(), "python": platform.python_version(),
              "date": time.strftime("%Y-%m-%d"),
              "settings": vars(a) | {"peer": str(a.peer), "baseline_tree": a.baseline_tree and str(a.baseline_tree)}}
    cpu = [line for line in Path("/proc/cpuinfo").read_text().splitlines() if line.startswith("model name")]
    report["cpu"] = cpu[0].split(":", 1)[1].strip() if cpu else "unknown"
    runs = {}
    # interleave the engines so that a drift in machine load affects all alike
    for k in range(a.repeats):
        if not a.no_liggghts:
            runs.setdefault("liggghts", []).append(liggghts_run(a.peer, a.theta, a.s_over_r, a.steps, a.dt, a.seed,
                                                               a.skin))
        for threads in (1, 2):
            runs.setdefault(f"engine_{threads}t", []).append(
                engine_run(a.theta, a.s_over_r, a.steps, a.dt, threads, a.seed, a.skin))
            if a.baseline_tree is not None:
                runs.setdefault(f"baseline_{threads}t", []).append(
                    engine_run(a.theta, a.s_over_r, a.steps, a.dt, threads, a.seed, a.skin, a.baseline_tree))
    rate = {}
    for name, rs in runs.items():
        if name == "liggghts":
            rate[name] = statistics.median(r["particle_steps_per_second"] for r in rs)
        else:
            rate[name] = statistics.median(n_grains * r["steps"] / r["loop_seconds"] for r in rs)
    print(f"machine: {report['cpu']}; {a.repeats} runs each, medians; theta {a.theta}, S/r {a.s_over_r}, "
          f"dt {a.dt}, {a.steps} steps")
    for name, value in rate.items():
        print(f"  {name:12s} {value / 1e6:7.2f} M particle-steps/s")
    if "liggghts" in rate:
        print(f"  ratio engine 1 thread / LIGGGHTS 1 core : {rate['engine_1t'] / rate['liggghts']:.2f}")
    print(f"  ratio engine 2 threads / 1 thread       : {rate['engine_2t'] / rate['engine_1t']:.2f}")
    if a.baseline_tree is not None:
        for threads in (1, 2):
            print(f"  ratio engine / baseline ({a.baseline_tree}), {threads} thread(s): "
                  f"{rate[f'engine_{threads}t'] / rate[f'baseline_{threads}t']:.3f}")
        if "liggghts" in rate:
            print(f"  ratio baseline 1 thread / LIGGGHTS 1 core: {rate['baseline_1t'] / rate['liggghts']:.2f}")
    report["particle_steps_per_second"] = rate
    if "liggghts" in runs:
        for step in (10000, 15000):
            if step > a.steps:
                continue
            k_l = kinetic_at(runs["liggghts"][0]["rows"], step)
            k_e = kinetic_at(runs["engine_1t"][0]["rows"], step)
            diff = (k_e - k_l) / k_l
            print(f"  kinetic energy at step {step}: LIGGGHTS {k_l:.1f} J, engine {k_e:.1f} J ({100 * diff:+.2f} %)")
            report[f"kinetic_energy_step_{step}"] = {"liggghts": k_l, "engine": k_e, "relative_difference": diff}
    report["runs"] = runs
    (HERE / "results").mkdir(exist_ok=True)
    name = f"slit_dam_vs_liggghts_theta{a.theta:g}_sr{a.s_over_r:g}_seed{a.seed}.json"
    (HERE / "results" / name).write_text(json.dumps(report, indent=1))
    print(f"written: benchmarks/results/{name}")


if __name__ == "__main__":
    main()
