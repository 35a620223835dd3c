"""Where the time of a step goes: the engine's phases timed one by one on the slit-dam scene.

Builds the benchmark scene of ``slit_dam_vs_liggghts.py`` (θ = 35°, S/r = 6, the peer's lattice, dt = 1e-4 s,
skin 0.25 D), advances it ``--warm`` steps with the engine's own loop (``kernels.advance``), then repeats
the same step ``--steps`` times from Python, calling the kernels in the order of ``kernels.advance`` with a
timer around each phase: drift (first half kick and drift), neighbour list rebuild (list, history, transposed
list, near walls), pair forces, gather and walls, rolling shares, kick (pair rolling torques and second half
kick). The phase loop reproduces ``advance`` exactly (a check at the end compares its state with a copy run
through ``advance``), so the shares are those of a real run; Python adds a few µs per phase call.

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

from dem import kernels as K
from dem.neighbours import build_half_list, carry_history, transpose_list
from dem.scenes.slit_dam import SlitDamParameters, build

HERE = Path(__file__).resolve().parent
PHASES = ("drift", "rebuild", "pair_forces", "gather_and_walls", "rolling_shares", "kick")


def profile(sim, steps: int, parallel: bool) -> dict:
    """Run ``steps`` steps phase by phase on ``sim``'s arrays (in place); seconds per phase."""
    x, v, w, f, tq = sim._x, sim._v, sim._w, sim._f, sim._tq
    radius, mass = sim._radius, sim._mass
    inv_m, inv_I = 1.0 / mass, 1.0 / sim.inertia
    cp, dt, skin = sim.contact.as_array(), sim.dt, float(sim.skin)
    wall_type, wall_geom, wxi, wdelta = sim._wall_type, sim._wall_geom, sim._wxi, sim._wdelta
    row_start, nbr, xi, x_ref = sim._row_start, sim._nbr, sim._xi, sim._x_ref
    n, nw = x.shape[0], wall_type.shape[0]
    n_chunks = numba.get_num_threads() if parallel else 1
    v_ = "threads" if parallel else "serial"
    drift, pairs, gather = (getattr(K, f"{name}_{v_}") for name in ("drift", "pair_contacts", "gather_and_walls"))
    shares, kick, near, owner_of = (getattr(K, f"{name}_{v_}")
                                    for name in ("rolling_shares", "kick", "near_wall_list", "pair_owner"))
    err, errval = np.zeros(4, dtype=np.int64), np.zeros(1)
    tq_other, tq_wall_roll, wstar = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3))
    qsum, n_pair_contacts = np.zeros(n), np.zeros(n, dtype=np.int64)
    f_own, tq_own, n_own = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros(n, dtype=np.int64)
    near_walls, n_near = np.empty((n, nw), dtype=np.int64), np.zeros(n, dtype=np.int64)
    wall_active = np.ones(nw, dtype=np.bool_)
    rolling = cp[K.MU_R] > 0.0 or cp[K.MU_R_W] > 0.0
    identity = np.arange(n)
    seconds = dict.fromkeys(PHASES, 0.0)
    clock = time.perf_counter

    def per_list(row_start, nbr):
        m = nbr.shape[0]
        trow_start, tpair = transpose_list(n, row_start, nbr, parallel, n_chunks)
        near(x_ref, radius, wall_type, wall_geom, skin, near_walls, n_near)
        return (np.empty((m, 3)), np.empty((m, 3)), np.full(m, -1.0), trow_start, tpair, owner_of(row_start),
                row_start + trow_start, np.empty(2 * m, dtype=np.int64), np.empty(2 * m, dtype=np.int64))

    t0 = clock()
    pf, pnxf, pdelta, trow_start, tpair, owner, cstart, cpair, cother = per_list(row_start, nbr)
    seconds["rebuild"] += clock() - t0
    rebuilds = 0
    for s in range(steps):
        step = sim.step_count + s
        t_new = sim.time + (s + 1) * dt
        wall_active[:] = t_new <= sim._wall_remove_at
        t0 = clock()
        moved = drift(x, v, w, f, tq, inv_m, inv_I, dt, x_ref, 0.5 * skin)
        t1 = clock()
        seconds["drift"] += t1 - t0
        if moved:
            new_row_start, new_nbr = build_half_list(x, radius, skin, parallel, n_chunks)
            xi = carry_history(new_row_start, new_nbr, row_start, nbr, xi, identity, parallel)
            row_start, nbr = new_row_start, new_nbr
            x_ref[:] = x
            pf, pnxf, pdelta, trow_start, tpair, owner, cstart, cpair, cother = per_list(row_start, nbr)
            rebuilds += 1
            t2 = clock()
            seconds["rebuild"] += t2 - t1
            t1 = t2
        pairs(x, v, w, f, tq, radius, mass, inv_m, inv_I, sim.gravity, row_start, nbr, xi, cp, dt, step, pf, pnxf,
              pdelta, f_own, tq_own, cstart, cpair, cother, n_own, err, errval)
        t2 = clock()
        gather(x, v, w, tq, radius, mass, inv_I, trow_start, tpair, owner, pf, pnxf, pdelta, f_own, tq_own, n_own,
               wall_type, wall_geom, wall_active, near_walls, n_near, wxi, wdelta, cp, dt, step, f, tq_other, wstar,
               cstart, cpair, cother, n_pair_contacts, err, errval)
        t3 = clock()
        if rolling:
            shares(wstar, radius, inv_I, cstart, cother, n_pair_contacts, near_walls, n_near, wdelta, cp, dt, qsum,
                   tq_wall_roll)
        t4 = clock()
        kick(v, w, f, tq, tq_other, tq_wall_roll, wstar, qsum, radius, inv_m, inv_I, cstart, cpair, cother,
             n_pair_contacts, pdelta, cp, dt, step, err, errval)
        t5 = clock()
        seconds["pair_forces"] += t2 - t1
        seconds["gather_and_walls"] += t3 - t2
        seconds["rolling_shares"] += t4 - t3
        seconds["kick"] += t5 - t4
        if err[0]:
            raise RuntimeError(f"kernel error {err} at step {step}")
    sim._row_start, sim._nbr, sim._xi = row_start, nbr, xi
    sim.step_count += steps
    sim.time += steps * dt
    return {"seconds": seconds, "rebuilds": rebuilds, "pairs": int(nbr.shape[0]),
            "contacts": int((pdelta > 0).sum())}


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
    parallel = sim._use_threads()
    profile(copy.deepcopy(sim), 50, parallel)  # compile the phase loop's own calls first
    prof = profile(sim, args.steps, parallel)
    tic = time.perf_counter()
    twin.run(args.steps * p.dt, dt=p.dt, chunk_steps=args.steps)
    advance_seconds = time.perf_counter() - tic
    same = bool(np.array_equal(sim._x, twin._x) and np.array_equal(sim._v, twin._v) and np.array_equal(sim._w, twin._w))
    n = sim.n_particles
    total = sum(prof["seconds"].values())
    print(f"slit-dam scene, {n} grains, {prof['pairs']} listed pairs, {prof['contacts']} contacts, "
          f"{args.threads} thread(s), steps {args.warm}-{args.warm + args.steps}, {prof['rebuilds']} rebuilds")
    for name in PHASES:
        sec = prof["seconds"][name]
        print(f"  {name:17s} {1e6 * sec / args.steps:8.1f} µs/step  {100 * sec / total:5.1f} %")
    print(f"  {'sum of phases':17s} {1e6 * total / args.steps:8.1f} µs/step  -> {n * args.steps / total:.3g} "
          f"particle-steps/s")
    print(f"  kernels.advance on the same steps: {1e6 * advance_seconds / args.steps:.1f} µs/step -> "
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
