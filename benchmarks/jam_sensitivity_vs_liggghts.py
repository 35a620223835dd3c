"""Where do the two engines part in the jam? The benchmark scene with parts of the contact law changed.

The benchmark scene (θ = 35°, S/r = 6, dt = 1e-4 s, the LIGGGHTS peer's lattice and contact law) gives the
same kinetic energy in both engines until the grains jam at the slit, then this engine's is higher
(``slit_passage_vs_liggghts.py``). Tested here: two differences of the contact laws' numerics, the slit itself, and the start.

1. Rolling resistance. LIGGGHTS' ``cdt`` applies the full μ_r k_n δ r̃ along the relative rotation at every
   step (it chatters as ω_rel → 0 and drops the spin about the normal); this engine caps each contact's torque
   at its share of what would stop the grain's relative rotations within the step (``dem.kernels``, module
   docstring), so a slowly rotating contact of a grain whose other contacts rotate fast gets a small fraction
   of μ_r k_n δ r̃. Case ``no rolling``: μ_r = μ_r,w = 0 in both engines.
2. Restitution. LIGGGHTS' dashpot acts on the half-step velocity, so at dt = 1e-4 s its head-on restitution
   is not the 0.8 its damping is computed for; it is measured here with two grains in LIGGGHTS, and case
   ``matched restitution`` runs this engine (whose restitution is within 0.1 % of the set value) at it.

3. Closed barrier. The slit barrier replaced by a closed one: a primitive plane at the barrier's upstream
   face in LIGGGHTS, the full-width box here (``S/r = 0``). If the jam against it agrees, the difference is at
   the slit, not in the dense packing of grains against the barrier.

4. Jittered lattice. The exact lattice of the benchmark keeps the grains in lanes along x that do not touch
   across the channel; with the analytic boxes of this engine nothing pushes a grain out of its lane, while
   in LIGGGHTS something does (most likely the rounding of its mesh contacts). Case ``jittered lattice`` starts both engines from the scene's own start
   (``lattice_jitter = 1``: each centre moved within its free room; the same positions written into the
   peer's data file), and ``jittered lattice, nudged`` moves every centre by up to ±1 µm more in both: the
   difference between the two is each engine's own chaotic spread.

For each case both engines run the first ``--steps`` steps from the same lattice (LIGGGHTS is not rerun for
case 2: its input is that of case 0); printed: kinetic energy (translational + rotational) every 1,000 steps
from step 10,000, and the grains past the barrier at the end.

    python benchmarks/jam_sensitivity_vs_liggghts.py [--steps 15000] [--seed 1] [--peer PATH] [--cases "a;b"]

Needs ``liggghts`` (Debian package). Results: ``benchmarks/results/jam_sensitivity_vs_liggghts.json``.
"""
from __future__ import annotations

import argparse
import json
import platform
import re
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

# the benchmark scene and the peer's dumps, from slit_passage_vs_liggghts.py in this folder
if __package__:  # imported as benchmarks.jam_sensitivity_vs_liggghts
    from .slit_passage_vs_liggghts import DEFAULT_PEER, DT, S_OVER_R, THETA, read_dump, x_barrier_of_peer_lattice
else:  # run as python benchmarks/jam_sensitivity_vs_liggghts.py: this folder is on sys.path
    from slit_passage_vs_liggghts import DEFAULT_PEER, DT, S_OVER_R, THETA, read_dump, x_barrier_of_peer_lattice

HERE = Path(__file__).resolve().parent
OUT = HERE / "results" / "jam_sensitivity_vs_liggghts.json"


def set_positions(data: Path, positions: np.ndarray) -> None:
    """Replace the grain centres in the peer's data file (``id type diameter density x y z`` lines), after
    checking that its grains are those of ``positions`` in the same order (to within the jitter)."""
    lines = data.read_text().splitlines()
    start = lines.index("Atoms") + 2
    n = positions.shape[0]
    atoms = [line.split() for line in lines[start:start + n]]
    old = np.array([[float(v) for v in a[4:7]] for a in atoms])
    if old.shape != positions.shape or np.abs(old - positions).max() > 0.01:
        raise SystemExit("the peer's lattice is not this engine's: cannot move its grains")
    for k, (a, x) in enumerate(zip(atoms, positions)):
        lines[start + k] = " ".join(a[:4] + [f"{c:.9f}" for c in x])
    data.write_text("\n".join(lines) + "\n")


def liggghts(peer: Path, steps: int, seed: int, rolling: bool = True, closed_at: float | None = None,
             positions: np.ndarray | None = None) -> dict:
    """Kinetic energy every 1,000 steps and the final x of every grain, from LIGGGHTS.

    closed_at: x [m] of a plane closing the channel (a primitive wall) instead of the slit barrier's mesh.
    positions: grain centres [m] to start from instead of the peer's exact lattice.
    """
    with tempfile.TemporaryDirectory() as tmp:
        s_over_r = 0.0 if closed_at is not None else S_OVER_R  # the peer writes no barrier for S/r = 0
        subprocess.run([sys.executable, str(peer), "--theta", str(THETA), "--s-over-r", str(s_over_r), "--steps",
                        str(steps), "--dt", str(DT), "--seed", str(seed), "--dump-every", str(steps), "--out", tmp],
                       capture_output=True, text=True, check=True)
        if positions is not None:
            set_positions(Path(tmp) / "data.slit", positions)
        script = Path(tmp) / "in.slit"
        text = script.read_text()
        if not rolling:
            text, n = re.subn(r"(coefficientRollingFriction peratomtypepair 2)( \S+){4}", r"\1 0 0 0 0", text)
            if n != 1:
                raise SystemExit("the peer's input has no coefficientRollingFriction line to set to zero")
        if closed_at is not None:
            wall = ("fix dam all wall/gran model hooke/stiffness tangential history rolling_friction cdt primitive "
                    f"type 2 xplane {closed_at!r}\n")
            text = text.replace("fix integrate all nve/sphere", wall + "fix integrate all nve/sphere")
        script.write_text(text)
        log = subprocess.run(["liggghts", "-in", "in.slit"], cwd=tmp, capture_output=True, text=True, check=True)
        rows = []
        for line in log.stdout.splitlines():
            parts = line.split()
            if len(parts) == 4 and parts[0].isdigit() and parts[1].isdigit():
                rows.append([int(parts[0]), int(parts[1]), float(parts[2]) + float(parts[3])])
        frames = read_dump(Path(tmp) / "dump.slit")
    last = frames[max(frames)]
    return {"rows": rows, "x": last["x"], "y": last["y"], "z": last["z"]}


MOVED = 1e-6  # [m]: how far each centre is moved to measure the runs' own chaotic spread


def nudge(n: int) -> np.ndarray:
    """Offsets of up to ±MOVED along each axis, the same for both engines."""
    return np.random.default_rng(12345).uniform(-MOVED, MOVED, (n, 3))


def jittered_lattice(seed: int, nudged: bool = False) -> np.ndarray:
    """The scene's own start (``lattice_jitter = 1``): each centre moved within its free room of the lattice;
    ``nudged``: then moved by up to ±MOVED more."""
    from dem.scenes.slit_dam import SlitDamParameters, lattice

    points, _ = lattice(SlitDamParameters(theta=THETA, s_over_r=S_OVER_R, dt=DT, seed=seed, lattice_jitter=1.0))
    return points + nudge(points.shape[0]) if nudged else points


def engine(steps: int, seed: int, s_over_r: float = S_OVER_R, lattice_jitter: float = 0.0, nudged: bool = False,
           **overrides) -> dict:
    """Kinetic energy every 1,000 steps and the final x of every grain, from this engine (one thread);
    ``nudged``: every centre moved by up to ±MOVED before the first step."""
    import numba

    from dem.scenes.slit_dam import SlitDamParameters, build

    numba.set_num_threads(1)
    p = SlitDamParameters(theta=THETA, s_over_r=s_over_r, dt=DT, seed=seed, lattice_jitter=lattice_jitter,
                          **overrides)
    sim, geometry = build(p, threads=1)
    sim.skin = 0.025
    if nudged:
        sim.state.x += nudge(sim.n_particles)
    rows = []
    while sim.step_count < steps:
        sim.run(1000 * DT, dt=DT, chunk_steps=1000)
        rows.append([sim.step_count, sim.n_particles, sim.kinetic_energy])
    x = sim.positions
    return {"rows": rows, "x": x[:, 0].copy(), "y": x[:, 1].copy(), "z": x[:, 2].copy(),
            "x_barrier": geometry["x_barrier"], "slit": (geometry["slit_y_min"], geometry["slit_y_max"]),
            "H": p.H, "T": p.barrier_thickness,
            "mu_r": p.mu_r, "wall_mu_r": p.wall_mu_r, "restitution": p.restitution}


TWO_GRAINS = """LIGGGHTS data

2 atoms
2 atom types

-1.0 1.0 xlo xhi
-1.0 1.0 ylo yhi
-1.0 1.0 zlo zhi

Atoms

1 1 0.1 2500.0 -0.0502 0.0 0.0
2 1 0.1 2500.0 0.0502 0.0 0.0
"""


def liggghts_restitution(peer: Path) -> float:
    """Head-on restitution of two D = 0.1 m grains at ±1 m/s in LIGGGHTS with the peer's contact law and dt."""
    with tempfile.TemporaryDirectory() as tmp:
        subprocess.run([sys.executable, str(peer), "--theta", str(THETA), "--s-over-r", str(S_OVER_R), "--steps",
                        "1", "--dt", str(DT), "--out", tmp], capture_output=True, text=True, check=True)
        keep = [line for line in (Path(tmp) / "in.slit").read_text().splitlines()
                if line.split()[:1] in (["atom_style"], ["atom_modify"], ["boundary"], ["newton"], ["communicate"],
                                        ["units"], ["neighbor"], ["neigh_modify"], ["pair_style"], ["pair_coeff"],
                                        ["timestep"])
                or line.startswith("fix m")]
        keep.insert(keep.index("units si") + 1, "read_data data.two")
        keep += ["fix integrate all nve/sphere", "set atom 1 vx 1.0", "set atom 2 vx -1.0",
                 "thermo_style custom step ke", "thermo 100", "run 200"]
        (Path(tmp) / "data.two").write_text(TWO_GRAINS)
        (Path(tmp) / "in.two").write_text("\n".join(keep) + "\n")
        log = subprocess.run(["liggghts", "-in", "in.two"], cwd=tmp, capture_output=True, text=True, check=True)
    ke = {}
    for line in log.stdout.splitlines():
        parts = line.split()
        if len(parts) == 2 and parts[0].isdigit() and re.fullmatch(r"[0-9.eE+-]+", parts[1]):
            ke[int(parts[0])] = float(parts[1])
    return (ke[200] / ke[0]) ** 0.5


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=15000)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--peer", type=Path, default=DEFAULT_PEER)
    ap.add_argument("--out", type=Path, default=OUT)
    ap.add_argument("--cases", default=None, help="semicolon-separated case names (default: all)")
    a = ap.parse_args()
    known = ("as set", "no rolling", "matched restitution", "closed barrier", "jittered lattice",
             "jittered lattice, nudged")
    names = a.cases.split(";") if a.cases else list(known)
    for name in names:
        if name not in known:
            raise SystemExit(f"--cases: {name!r} is not one of {', '.join(known)}")
    report = json.loads(a.out.read_text()) if a.out.exists() else {"cases": {}}  # other cases are kept
    report.update({"machine": platform.machine(), "steps": a.steps, "seed": a.seed})
    e_liggghts = liggghts_restitution(a.peer)
    report["liggghts_head_on_restitution"] = e_liggghts
    print(f"LIGGGHTS head-on restitution at dt = {DT:g} s: {e_liggghts:.4f}")
    base = liggghts(a.peer, a.steps, a.seed) if {"as set", "matched restitution"} & set(names) else None
    cases = {"as set": lambda: (base, {}),
             "no rolling": lambda: (liggghts(a.peer, a.steps, a.seed, rolling=False), {"mu_r": 0.0, "wall_mu_r": 0.0}),
             "matched restitution": lambda: (base, {"restitution": round(e_liggghts, 4)}),
             "closed barrier": lambda: (liggghts(a.peer, a.steps, a.seed, closed_at=x_barrier_of_peer_lattice()),
                                        {"s_over_r": 0.0}),
             "jittered lattice": lambda: (liggghts(a.peer, a.steps, a.seed, positions=jittered_lattice(a.seed)),
                                          {"lattice_jitter": 1.0}),
             "jittered lattice, nudged": lambda: (
                 liggghts(a.peer, a.steps, a.seed, positions=jittered_lattice(a.seed, nudged=True)),
                 {"lattice_jitter": 1.0, "nudged": True})}
    for name in names:
        lig, overrides = cases[name]()
        eng = engine(a.steps, a.seed, **overrides)
        x_b = eng["x_barrier"]
        print(f"{name}: engine mu_r = {eng['mu_r']:.4g}, wall {eng['wall_mu_r']:.4g}, "
              f"restitution {eng['restitution']:.4g}")
        print(f"   {'step':>6s} {'K LIGGGHTS [J]':>15s} {'K engine [J]':>13s} {'engine/LIGGGHTS':>16s}")
        lig_k = {row[0]: row[2] for row in lig["rows"]}
        case = {"engine_settings": overrides, "steps": a.steps, "seed": a.seed, "kinetic": []}
        for step, _, k in eng["rows"]:
            if step >= min(10000, a.steps) and step in lig_k:
                print(f"   {step:6d} {lig_k[step]:15.0f} {k:13.0f} {k / lig_k[step]:16.3f}")
                case["kinetic"].append([step, lig_k[step], k])
        passed = [int(np.sum(lig["x"] >= x_b)), int(np.sum(eng["x"] >= x_b))]
        print(f"   grains past the barrier at step {a.steps}: LIGGGHTS {passed[0]}, engine {passed[1]}")
        case["passed_barrier"] = passed
        # lanes: grains downstream of the barrier and below its crest, and those of them outside the slit's
        # width (they have moved across the channel since the slit)
        y_lo, y_hi = eng["slit"]
        downstream = [(r["x"] >= x_b + eng["T"]) & (r["z"] < eng["H"]) for r in (lig, eng)]
        across = [d & ((r["y"] < y_lo) | (r["y"] > y_hi)) for d, r in zip(downstream, (lig, eng))]
        lanes = [len(np.unique(np.round(r["y"][d], 6))) for d, r in zip(downstream, (lig, eng))]
        case["downstream_below_crest"] = [int(d.sum()) for d in downstream]
        case["of_which_outside_slit_width"] = [int(c.sum()) for c in across]
        case["distinct_y_of_those"] = lanes
        print(f"   downstream below the crest: LIGGGHTS {downstream[0].sum()} ({across[0].sum()} outside the slit's "
              f"width, {lanes[0]} distinct y), engine {downstream[1].sum()} ({across[1].sum()}, {lanes[1]})")
        report["cases"][name] = case
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
