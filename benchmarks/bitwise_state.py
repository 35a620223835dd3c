"""Bitwise fingerprint of the benchmark scene's state after a number of steps, for behaviour-preserving changes.

Builds the scene of ``slit_dam_vs_liggghts.py`` (θ = 35°, S/r = 6, the peer's exact lattice, dt = 1e-4 s, skin
0.25 D) and the default jittered lattice of the same point, advances each by ``--steps`` steps with 1 and with 2
threads, each in a fresh process, and prints the SHA-256 of the positions, velocities, angular velocities and
forces (and their largest difference between the thread counts). A refactoring of the engine must leave every
digest unchanged on one machine. The scene's sort into cell order (``dem.scenes.slit_dam.SORT_INTERVAL``) is
switched off here, so that the digests stay comparable with those written before the scenes sorted. The digests
are not comparable across CPUs of other instruction sets (numba compiles for the host).

    python benchmarks/bitwise_state.py [--steps 3000] [--out FILE] [--compare FILE]

``--compare FILE`` checks the digests against a file written earlier by ``--out`` and exits 1 on a difference.
"""
from __future__ import annotations

import argparse
import json
import platform
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent

CASES = {
    "peer_lattice": "lattice_jitter=0.0",
    "jittered": "lattice_jitter=1.0",
}


def fingerprint(case: str, steps: int, threads: int) -> dict:
    """Digests of the state after ``steps`` steps, computed in a fresh process with ``threads`` threads."""
    code = f"""
import hashlib, json
import numpy as np
from dem.scenes.slit_dam import SlitDamParameters, build
p = SlitDamParameters(theta=35.0, s_over_r=6.0, dt=1e-4, seed=1, {CASES[case]})
sim, geo = build(p, threads={threads})
sim.skin = 0.25 * 2 * p.r
sim.sort_interval = None
sim.parallel_threshold = 0 if {threads} > 1 else 10**9
sim.run({steps} * 1e-4, dt=1e-4)
out = {{"steps": sim.step_count, "n": sim.n_particles, "rebuilds": sim.rebuilds}}
for name in ("positions", "velocities", "angular_velocities", "forces"):
    a = np.ascontiguousarray(getattr(sim, name))
    out[name] = hashlib.sha256(a.tobytes()).hexdigest()
    np.save("/tmp/bitwise_{case}_{threads}_" + name + ".npy", a)
print(json.dumps(out))
"""
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return json.loads(run.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--out", type=Path)
    parser.add_argument("--compare", type=Path)
    args = parser.parse_args(argv)
    import numpy as np

    from dem.provenance import cpu_name
    results = {"steps": args.steps, "machine": f"{platform.processor() or platform.machine()} ({cpu_name()})",
               "cases": {}}
    for case in CASES:
        one = fingerprint(case, args.steps, 1)
        two = fingerprint(case, args.steps, 2)
        diff = max(float(np.max(np.abs(np.load(f"/tmp/bitwise_{case}_1_{name}.npy")
                                       - np.load(f"/tmp/bitwise_{case}_2_{name}.npy"))))
                   for name in ("positions", "velocities", "angular_velocities", "forces"))
        results["cases"][case] = {"threads_1": one, "threads_2": two, "max_abs_difference_1_vs_2": diff}
        same = all(one[k] == two[k] for k in one)
        print(f"{case}: {one['steps']} steps, {one['rebuilds']} rebuilds, 1 vs 2 threads "
              f"{'bitwise identical' if same else f'differ (max {diff:.3g})'}; positions {one['positions'][:16]}")
    if args.out:
        args.out.write_text(json.dumps(results, indent=1) + "\n")
    if args.compare:
        before = json.loads(args.compare.read_text())
        if before["steps"] != args.steps:
            print(f"--compare: {args.compare} holds {before['steps']} steps, not {args.steps}")
            return 2
        bad = [f"{case}/{t}/{k}" for case, entry in results["cases"].items() for t in ("threads_1", "threads_2")
               for k, v in entry[t].items() if before["cases"][case][t][k] != v]
        print("identical to " + str(args.compare) if not bad else "DIFFERENT: " + ", ".join(bad))
        return 1 if bad else 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
