"""Where the time of a step goes: the engine's phases timed one by one on the slit-dam scene.

Builds the benchmark scene of ``slit_dam_vs_liggghts.py`` (θ = 35°, S/r = 6, the peer's lattice, dt = 1e-4 s,
skin 0.25 D), advances it ``--warm`` steps with the engine's own loop, then ``--steps`` more with
:meth:`dem.Simulation.profile`, which runs the same stepping loop (:func:`dem.kernels.advance`) as Python over
the same compiled kernels with a timer around each: drift (first half kick and drift), neighbour list rebuild
(list, history, transposed list, near walls), pair forces, gather and walls, rolling shares, kick (pair rolling
torques and second half kick). A copy advanced by :meth:`dem.Simulation.run` over the same steps checks that
the profiled state is bitwise the same, so the shares are those of a real run; Python adds a few µs per call.

    python benchmarks/step_profile.py [--warm 10000] [--steps 2000] [--threads 1] [--out FILE]
"""
from __future__ import annotations

import argparse
import copy
import json
import platform
import time
from pathlib import Path

import numba
import numpy as np

from dem.scenes.slit_dam import SlitDamParameters, build

HERE = Path(__file__).resolve().parent
PHASES = ("drift", "rebuild", "pair_forces", "gather_and_walls", "rolling_shares", "kick")
#: the kernels the stepping loop calls, by phase
PHASE_OF_KERNEL = {"drift": "drift", "build_half_list": "rebuild", "carry_history": "rebuild",
                   "transpose_list": "rebuild", "pair_owner": "rebuild", "near_wall_list": "rebuild",
                   "pair_contacts": "pair_forces", "gather_and_walls": "gather_and_walls",
                   "rolling_shares": "rolling_shares", "kick": "kick"}


def profile(sim, steps: int) -> dict:
    """Run ``steps`` steps of ``sim`` (in place) with :meth:`dem.Simulation.profile`; seconds per phase."""
    rebuilds = sim.rebuilds
    by_kernel = sim.profile(steps * sim.dt, dt=sim.dt)
    seconds = dict.fromkeys(PHASES, 0.0)
    for kernel, sec in by_kernel.items():
        seconds[PHASE_OF_KERNEL[kernel]] += sec
    return {"seconds": seconds, "rebuilds": sim.rebuilds - rebuilds, "pairs": int(sim.state.nbr.shape[0]),
            "contacts": sim.n_contacts}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--warm", type=int, default=10000, help="steps run by the engine's loop first")
    ap.add_argument("--steps", type=int, default=2000, help="steps timed phase by phase")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", type=Path, default=HERE / "results" / "step_profile.json")
    args = ap.parse_args()
    numba.set_num_threads(args.threads)
    p = SlitDamParameters(theta=35.0, s_over_r=6.0, dt=1e-4, seed=1, lattice_jitter=0.0)
    sim, _ = build(p, threads=args.threads)
    sim.skin = 0.025
    sim.run(p.dt, dt=p.dt)  # compile (or load) the kernels outside the timings
    tic = time.perf_counter()
    sim.run((args.warm - 1) * p.dt, dt=p.dt, chunk_steps=1000)
    warm_seconds = time.perf_counter() - tic
    twin = copy.deepcopy(sim)
    profile(copy.deepcopy(sim), 50)  # first calls outside the timings
    prof = profile(sim, args.steps)
    tic = time.perf_counter()
    twin.run(args.steps * p.dt, dt=p.dt, chunk_steps=args.steps)
    advance_seconds = time.perf_counter() - tic
    same = bool(np.array_equal(sim.positions, twin.positions) and np.array_equal(sim.velocities, twin.velocities)
                and np.array_equal(sim.angular_velocities, twin.angular_velocities))
    n = sim.n_particles
    total = sum(prof["seconds"].values())
    print(f"slit-dam scene, {n} grains, {prof['pairs']} listed pairs, {prof['contacts']} contacts, "
          f"{args.threads} thread(s), steps {args.warm}-{args.warm + args.steps}, {prof['rebuilds']} rebuilds")
    for name in PHASES:
        sec = prof["seconds"][name]
        print(f"  {name:17s} {1e6 * sec / args.steps:8.1f} µs/step  {100 * sec / total:5.1f} %")
    print(f"  {'sum of phases':17s} {1e6 * total / args.steps:8.1f} µs/step  -> {n * args.steps / total:.3g} "
          f"particle-steps/s")
    print(f"  Simulation.run on the same steps: {1e6 * advance_seconds / args.steps:.1f} µs/step -> "
          f"{n * args.steps / advance_seconds:.3g} particle-steps/s; same state as the phase loop: {same}")
    out = {"machine": platform.machine(), "python": platform.python_version(), "numba": numba.__version__,
           "threads": args.threads, "grains": n, "warm_steps": args.warm, "steps": args.steps,
           "warm_particle_steps_per_second": n * (args.warm - 1) / warm_seconds,
           "microseconds_per_step": {k: 1e6 * s / args.steps for k, s in prof["seconds"].items()},
           "total_microseconds_per_step": 1e6 * total / args.steps,
           "advance_microseconds_per_step": 1e6 * advance_seconds / args.steps,
           "phase_loop_reproduces_advance": same, "rebuilds": prof["rebuilds"], "pairs": prof["pairs"],
           "contacts": prof["contacts"]}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=1) + "\n")
    print(f"written {args.out}")


if __name__ == "__main__":
    main()
