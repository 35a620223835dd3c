"""Where a whole slit-dam run's time goes, phase by phase: release, impact, deposit.

Runs one barrier run of the slit-dam scene exactly as ``run_slit_dam`` does (the scene's observer and stop rule,
the runner's observation loop :func:`dem.scenes.runner.observe`), with timers around what the loop calls: the
stepping between two observations, the observation itself (measurements, removal of passed grains), the stop
rule. Every ``--sample-every`` seconds of simulated time a copy of the simulation is advanced ``--sample-steps``
steps with :meth:`dem.Simulation.profile` (the run itself is not disturbed), giving each kernel's share, and
the grains, contacts per grain and list rebuilds are counted. One checkpoint write is timed at the end.

Phases: ``release`` (before the first impact t0), ``impact`` (t0 … t0 + 10 sqrt(H/g), the E_K window) and
``deposit`` (after it). Per phase: simulated and wall seconds, particle-steps per second of stepping, steps per
list rebuild, mean contacts per grain, the observations' share of the wall time and the kernels' shares.

    python benchmarks/run_phase_profile.py [--theta 35] [--s-over-r 4] [--fidelity quick] [--seed 1] [--threads 1]
                                           [--sample-every 0.5] [--sample-steps 50] [--max-time S] [--out FILE]

Times depend on the machine and on what else runs on it: quote them with the machine and its load; the shares
and the rates of one phase against another are what this script is for.
"""
from __future__ import annotations

import argparse
import copy
import json
import math
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from benchmarks import step_profile  # noqa: E402
from benchmarks.step_profile import PHASES as KERNEL_PHASES  # noqa: E402
from dem.provenance import provenance, utc_now  # noqa: E402
from dem.scenes import runner  # noqa: E402
from dem.scenes.slit_dam import SlitDamParameters, SlitDamScene  # noqa: E402

HERE = Path(__file__).resolve().parent
RUN_PHASES = ("release", "impact", "deposit")


def contacts_per_grain(sim) -> float:
    """Pair contacts (δ > 0) per grain [-], each contact counted for both grains."""
    return 2.0 * sim.n_contacts / max(sim.n_particles, 1)


def sample(sim, steps: int) -> dict:
    """Kernel seconds per phase of ``steps`` steps of a copy of ``sim`` (:func:`benchmarks.step_profile.profile`),
    its grains, contacts per grain and rebuilds."""
    profiled = step_profile.profile(copy.deepcopy(sim), steps)
    return {"t": sim.time, "n": sim.n_particles, "contacts_per_grain": contacts_per_grain(sim),
            "rebuilds": profiled["rebuilds"], "steps": steps, "kernel_seconds": profiled["seconds"]}


def profile_run(params: SlitDamParameters, threads: int, sample_every: float, sample_steps: int) -> dict:
    scene = SlitDamScene(undisturbed=None)
    sim, geometry = scene.build(params, threads)
    state = scene.fresh_state(params, sim, geometry)
    obs = scene.observer(params, sim, state)
    log, samples = [], []
    clock = {"last": None, "next_sample": 0.0, "rebuilds": sim.rebuilds, "n": sim.n_particles}

    def record(s):
        now = time.perf_counter()
        stepping = now - clock["last"] if clock["last"] is not None else 0.0
        obs.record(s)
        spent = time.perf_counter() - now
        log.append({"t": s.time, "n": clock["n"], "stepping": stepping, "record": spent,
                    "rebuilds": s.rebuilds - clock["rebuilds"]})
        clock["rebuilds"], clock["n"] = s.rebuilds, s.n_particles
        if s.time >= clock["next_sample"]:
            samples.append(sample(s, sample_steps))
            clock["next_sample"] += sample_every
        clock["last"] = time.perf_counter()

    def should_stop(s):
        tic = time.perf_counter()
        out = obs.should_stop(s)
        if log:  # the first call comes before any chunk is stepped
            log[-1]["stop_rule"] = time.perf_counter() - tic
        return out

    obs.record(sim)
    clock["last"] = time.perf_counter()
    tic = time.perf_counter()
    loop = runner.observe(sim, interval=obs.interval, max_time=obs.max_time, record=record, should_stop=should_stop,
                          dt=obs.dt)
    wall = time.perf_counter() - tic
    with tempfile.TemporaryDirectory() as tmp:
        t_ck = time.perf_counter()
        runner.save_state(Path(tmp), sim, state)
        checkpoint_seconds = time.perf_counter() - t_ck
    t0 = state["t0"] if state["t0"] is not None else math.inf
    window = 10.0 * params.time_scale
    return {"log": log, "samples": samples, "loop": loop, "wall_seconds": wall, "t0": t0, "window": window,
            "checkpoint_seconds": checkpoint_seconds, "ended_by": loop["ended_by"], "t_end": sim.time,
            "dt": params.dt, "steps_per_observation": int(round(params.observe_interval / params.dt))}


def phase_of(t: float, t0: float, window: float) -> str:
    return "release" if t <= t0 else ("impact" if t <= t0 + window else "deposit")


def summarise(run: dict) -> dict:
    """Per phase totals and shares (module docstring)."""
    out = {}
    spo = run["steps_per_observation"]
    for phase in RUN_PHASES:
        rows = [r for r in run["log"] if phase_of(r["t"], run["t0"], run["window"]) == phase]
        smp = [s for s in run["samples"] if phase_of(s["t"], run["t0"], run["window"]) == phase]
        if not rows:
            continue
        stepping = sum(r["stepping"] for r in rows)
        observing = sum(r["record"] + r.get("stop_rule", 0.0) for r in rows)
        steps = spo * len(rows)
        particle_steps = spo * sum(r["n"] for r in rows)
        kernel = {k: sum(s["kernel_seconds"].get(k, 0.0) for s in smp) for k in KERNEL_PHASES}
        total_kernel = sum(kernel.values()) or math.nan
        out[phase] = {
            "simulated_seconds": len(rows) * spo * run["dt"], "stepping_seconds": stepping,
            "observing_seconds": observing, "observing_share": observing / (stepping + observing),
            "particle_steps_per_second": particle_steps / stepping if stepping > 0 else math.nan,
            "steps_per_rebuild": steps / max(sum(r["rebuilds"] for r in rows), 1),
            "mean_grains": particle_steps / steps,
            "contacts_per_grain": float(np.mean([s["contacts_per_grain"] for s in smp])) if smp else math.nan,
            "kernel_shares": {k: v / total_kernel for k, v in kernel.items()}, "samples": len(smp)}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--theta", type=float, default=35.0)
    ap.add_argument("--s-over-r", type=float, default=4.0)
    ap.add_argument("--fidelity", default="quick")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--sample-every", type=float, default=0.5)
    ap.add_argument("--sample-steps", type=int, default=50)
    ap.add_argument("--max-time", type=float, default=None)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    params = SlitDamParameters(theta=args.theta, s_over_r=args.s_over_r, fidelity=args.fidelity, seed=args.seed,
                               max_time=args.max_time)
    run = profile_run(params, args.threads, args.sample_every, args.sample_steps)
    summary = summarise(run)
    record = {"settings": {"theta": args.theta, "s_over_r": args.s_over_r, "fidelity": args.fidelity,
                           "seed": args.seed, "threads": args.threads, "dt": run["dt"]},
              "machine": platform.processor() or platform.machine(), "end_utc": utc_now(), **provenance(),
              "ended_by": run["ended_by"], "t_end": run["t_end"], "t0": run["t0"], "wall_seconds": run["wall_seconds"],
              "checkpoint_seconds": run["checkpoint_seconds"], "phases": summary, "samples": run["samples"]}
    out = args.out or HERE / "results" / (f"run_phase_profile_theta{args.theta:g}_sr{args.s_over_r:g}_"
                                         f"{args.fidelity}_{args.threads}t.json")
    out.write_text(json.dumps(record, indent=1, default=float) + "\n")
    print(f"ended by {run['ended_by']} at {run['t_end']:.1f} s after {run['wall_seconds']:.0f} s; one checkpoint "
          f"{run['checkpoint_seconds']:.2f} s")
    for phase, p in summary.items():
        shares = ", ".join(f"{k} {100 * v:.0f} %" for k, v in p["kernel_shares"].items())
        print(f"{phase:8s}: {p['simulated_seconds']:.1f} s simulated, {p['stepping_seconds']:.0f} s stepping, "
              f"{p['particle_steps_per_second'] / 1e6:.2f} M particle-steps/s, {p['mean_grains']:.0f} grains, "
              f"{p['contacts_per_grain']:.1f} contacts/grain, a rebuild every {p['steps_per_rebuild']:.0f} steps, "
              f"observations {100 * p['observing_share']:.1f} %; kernels: {shares}")
    print(f"written: {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
