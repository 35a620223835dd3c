"""Does LIGGGHTS' slit-dam result depend on how its barrier is cut into triangles?

The benchmark scene (θ = 35°, S/r = 6, dt = 1e-4 s, the peer's lattice) agrees between LIGGGHTS and this
engine until the grains jam at the slit, then the kinetic energies drift apart (about +16 % here at step
15,000), and they agree again without the barrier. LIGGGHTS' barrier is a triangle mesh (12 triangles per
wing, from ``shared/peers/liggghts_slit_dam.py``), this engine's an analytic box. A mesh contact keeps its
tangential history per triangle and treats the triangles' edges and corners as possible contact features;
the physics of a flat face does not depend on how it is cut. So this script reruns the LIGGGHTS scene with each
rectangular face of the barrier split into K × K quads (2 K² triangles), same everything else, and prints the
kinetic energy at steps 10,000 and 15,000 for each K next to this engine's: a trend with K means the mesh, not
the contact law, moves the result.

    python benchmarks/barrier_mesh_sensitivity.py [--refine 1 2 4 8] [--seeds 1 2] [--steps 15000] [--no-engine]

Results: ``benchmarks/results/barrier_mesh_sensitivity.json`` (written after every run; rerunning skips the
runs already there).
"""
from __future__ import annotations

import argparse
import importlib.util
import json
import platform
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
DEFAULT_PEER = HERE.parent.parent / "shared" / "peers" / "liggghts_slit_dam.py"
OUT = HERE / "results" / "barrier_mesh_sensitivity.json"
STEPS_REPORTED = (5000, 10000, 13000, 15000)


def load_peer(path: Path):
    spec = importlib.util.spec_from_file_location("liggghts_slit_dam", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def refined_box_triangles(x0, x1, y0, y1, z0, z1, k: int):
    """The peer's box faces, each split into k × k quads with the peer's vertex order (two triangles each)."""
    v = [np.array((x, y, z)) for x in (x0, x1) for y in (y0, y1) for z in (z0, z1)]
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    tris = []
    for q in quads:
        a, b, c, d = (v[i] for i in q)  # a→b and a→d span the face
        for i in range(k):
            for j in range(k):
                def at(s, t):
                    return tuple(a + (b - a) * s + (d - a) * t)
                p0, p1 = at(i / k, j / k), at((i + 1) / k, j / k)
                p2, p3 = at((i + 1) / k, (j + 1) / k), at(i / k, (j + 1) / k)
                tris += [(p0, p1, p2), (p0, p2, p3)]
    return tris


def write_stl(path: Path, triangles) -> None:
    """An ASCII STL file of ``triangles`` (each three (x, y, z) vertices [m]), as the peer writes its barrier."""
    with open(path, "w") as f:
        f.write("solid barrier\n")
        for tri in triangles:
            f.write(" facet normal 0 0 0\n  outer loop\n")
            for p in tri:
                f.write("   vertex %.6f %.6f %.6f\n" % tuple(p))
            f.write("  endloop\n endfacet\n")
        f.write("endsolid barrier\n")


def liggghts_run(peer, theta, s_over_r, steps, dt, seed, skin, k):
    """One LIGGGHTS run with each barrier face split k × k; the kinetic energy every 1000 steps."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        x_barrier = peer.write_scene(out, theta, s_over_r, steps, dt, skin, seed, 0)
        slit = s_over_r * peer.D / 2
        t = peer.BARRIER_THICKNESS
        tris = (refined_box_triangles(x_barrier, x_barrier + t, 0.0, (peer.W - slit) / 2, 0.0, peer.H, k)
                + refined_box_triangles(x_barrier, x_barrier + t, (peer.W + slit) / 2, peer.W, 0.0, peer.H, k))
        write_stl(out / "barrier.stl", tris)
        tic = time.perf_counter()
        result = peer.run(out)
        wall = time.perf_counter() - tic
        log = (out / "log.slit").read_text().splitlines()
    rows = []
    for line in log:
        parts = line.split()
        if len(parts) == 4 and parts[0].isdigit() and parts[1].isdigit():
            try:
                rows.append([int(parts[0]), int(parts[1]), float(parts[2]), float(parts[3])])
            except ValueError:
                continue
    return {"triangles": len(tris), "loop_seconds": result["loop_seconds"], "wall_seconds": wall,
            "kinetic": {str(r[0]): r[2] + r[3] for r in rows}, "grains": {str(r[0]): r[1] for r in rows}}


def engine_run(theta, s_over_r, steps, dt, seed, skin):
    """This engine on the peer's lattice (as in slit_dam_vs_liggghts.py): kinetic energy every 1000 steps."""
    import numba

    from dem.scenes.slit_dam import SlitDamParameters, build

    numba.set_num_threads(1)
    p = SlitDamParameters(theta=theta, s_over_r=s_over_r, dt=dt, seed=seed, lattice_jitter=0.0)
    sim, _ = build(p, threads=1)
    sim.skin = skin
    kinetic = {}
    for _ in range(steps // 1000):
        sim.run(1000 * dt, dt=dt, chunk_steps=1000)
        kinetic[str(sim.step_count)] = sim.kinetic_energy_translational + sim.kinetic_energy_rotational
    return {"kinetic": kinetic}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--refine", type=int, nargs="+", default=[1, 2, 4, 8])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--theta", type=float, default=35.0)
    ap.add_argument("--s-over-r", type=float, default=6.0)
    ap.add_argument("--steps", type=int, default=15000)
    ap.add_argument("--dt", type=float, default=1e-4)
    ap.add_argument("--skin", type=float, default=0.025)
    ap.add_argument("--peer", type=Path, default=DEFAULT_PEER)
    ap.add_argument("--no-engine", action="store_true")
    ap.add_argument("--out", type=Path, default=OUT)
    a = ap.parse_args()
    for k in a.refine:
        if k < 1:
            raise SystemExit(f"--refine: each K must be >= 1, got {k}")
    peer = load_peer(a.peer)
    report = json.loads(a.out.read_text()) if a.out.exists() else {}
    report.update({"machine": platform.machine(), "scene": {"theta": a.theta, "s_over_r": a.s_over_r,
                                                           "steps": a.steps, "dt": a.dt, "skin": a.skin}})
    runs = report.setdefault("runs", {})

    def save():
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(json.dumps(report, indent=1))

    for seed in a.seeds:
        if not a.no_engine and f"engine_seed{seed}" not in runs:
            runs[f"engine_seed{seed}"] = {"seed": seed, **engine_run(a.theta, a.s_over_r, a.steps, a.dt, seed, a.skin)}
            save()
        for k in a.refine:
            key = f"liggghts_k{k}_seed{seed}"
            if key not in runs:
                runs[key] = {"seed": seed, "refine": k, **liggghts_run(peer, a.theta, a.s_over_r, a.steps, a.dt,
                                                                      seed, a.skin, k)}
                save()
    print(f"kinetic energy [J], θ = {a.theta:g}°, S/r = {a.s_over_r:g}, dt = {a.dt:g} s")
    header = "run".ljust(22) + "".join(f"step {s:>6d}".rjust(14) for s in STEPS_REPORTED)
    print(header)
    for seed in a.seeds:
        base = runs.get(f"engine_seed{seed}")
        for key in [f"engine_seed{seed}"] + [f"liggghts_k{k}_seed{seed}" for k in a.refine]:
            if key not in runs:
                continue
            ke = runs[key]["kinetic"]
            cells = []
            for s in STEPS_REPORTED:
                value = ke.get(str(s), float("nan"))
                rel = "" if base is None or key.startswith("engine") else \
                    f" ({100 * (base['kinetic'].get(str(s), float('nan')) / value - 1):+.0f}%)"
                cells.append(f"{value:8.1f}{rel}".rjust(14))
            print(key.ljust(22) + "".join(cells))
    print("(percent: engine over that LIGGGHTS run)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
