"""Where the two engines part on the slit-dam scene: one grain against a wing, then the flow through the slit.

The benchmark scene (θ = 35°, S/r = 6, dt = 1e-4 s, the LIGGGHTS peer's lattice and contact law) gives the
same kinetic energy in both engines until the grains jam at the slit, then this engine's is higher (about
+16 % at step 15,000). Two checks narrow down where:

1. ``contacts``: one grain against one wing (LIGGGHTS: the peer's 12-triangle box mesh, from its own
   ``box_triangles``; here: the analytic box), no other grain: rolling down the slit's side face under gravity, hitting the slit's upstream vertical
   edge off-centre and grazing, and an oblique impact on the upstream face. Prints position, velocity and
   spin of both after the contact. If these agree, the contact law at faces and edges is not the cause.
2. ``flow``: the whole scene in both engines with the state written every 1,000 steps; the grains are sorted
   into regions along the channel (upstream, the metre in front of the barrier, in the slit, downstream) and
   each region's grain count, translational kinetic energy and mean downslope velocity printed side by side.

    python benchmarks/slit_passage_vs_liggghts.py [contacts] [flow] [--steps 15000] [--seed 1]

Needs ``liggghts`` (Debian package). Results: ``benchmarks/results/slit_passage_vs_liggghts.json``.
"""
from __future__ import annotations

import argparse
import json
import math
import platform
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

# the peer's mesh and its STL, from barrier_mesh_sensitivity.py in this folder
if __package__:  # imported as benchmarks.slit_passage_vs_liggghts
    from .barrier_mesh_sensitivity import load_peer, write_stl
else:  # run as python benchmarks/slit_passage_vs_liggghts.py: this folder is on sys.path
    from barrier_mesh_sensitivity import load_peer, write_stl

HERE = Path(__file__).resolve().parent
DEFAULT_PEER = HERE.parent.parent / "shared" / "peers" / "liggghts_slit_dam.py"
OUT = HERE / "results" / "slit_passage_vs_liggghts.json"
THETA, S_OVER_R, DT = 35.0, 6.0, 1e-4
R, RHO, W, H, T = 0.05, 2500.0, 1.9, 1.35, 0.2


def contact_law():
    from dem.scenes.slit_dam import SlitDamParameters

    p = SlitDamParameters(theta=THETA, s_over_r=S_OVER_R, dt=DT, seed=1)
    return p.k_n, p.restitution, p.mu_s, p.mu_r


def x_barrier_of_peer_lattice() -> float:
    from dem.scenes.slit_dam import SlitDamParameters, barrier_position, lattice

    p = SlitDamParameters(theta=THETA, s_over_r=S_OVER_R, dt=DT, seed=1, lattice_jitter=0.0)
    points, _ = lattice(p)
    return barrier_position(points, p)


# ------------------------------------------------------------------------------------------- 1. one grain
def liggghts_one_grain(peer, pos, vel, gravity, steps, every, x_b, y_lo):
    k_n, e, mu_s, mu_r = contact_law()
    m = RHO * math.pi / 6 * (2 * R) ** 3
    ln = math.log(e)
    zeta = -ln / math.sqrt(math.pi ** 2 + ln ** 2)
    g_pp, g_pw = 2 * zeta * math.sqrt(k_n / (m / 2)), 2 * zeta * math.sqrt(k_n / m)  # per unit m_eff, as the peer
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        write_stl(out / "wing.stl", peer.box_triangles(x_b, x_b + T, 0.0, y_lo, 0.0, H))
        grav = "" if gravity is None else (f"fix gravity all gravity {np.linalg.norm(gravity)} vector "
                                           f"{gravity[0]} {gravity[1]} {gravity[2]}\n")
        kt = 2 / 7 * k_n
        (out / "in.grain").write_text(f"""atom_style granular
atom_modify map array
boundary f f f
newton off
communicate single vel yes
units si
region domain block -0.5 20 -0.1 2.0 -0.1 3.0 units box
create_box 2 domain
neighbor 0.025 bin
neigh_modify delay 0
fix m1 all property/global kn peratomtypepair 2 {k_n} {k_n} {k_n} {k_n}
fix m2 all property/global kt peratomtypepair 2 {kt} {kt} {kt} {kt}
fix m3 all property/global gamman peratomtypepair 2 {g_pp} {g_pw} {g_pw} {g_pw}
fix m4 all property/global gammat peratomtypepair 2 0 0 0 0
fix m5 all property/global coefficientFriction peratomtypepair 2 {mu_s} {mu_s} {mu_s} {mu_s}
fix m6 all property/global coefficientRollingFriction peratomtypepair 2 {mu_r} {2 * mu_r} {2 * mu_r} {2 * mu_r}
pair_style gran model hooke/stiffness tangential history rolling_friction cdt
pair_coeff * *
timestep {DT}
{grav}fix cad all mesh/surface file wing.stl type 2
fix wing all wall/gran model hooke/stiffness tangential history rolling_friction cdt mesh n_meshes 1 meshes cad
create_atoms 1 single {pos[0]} {pos[1]} {pos[2]} units box
set atom 1 diameter {2 * R} density {RHO}
velocity all set {vel[0]} {vel[1]} {vel[2]} units box
fix integrate all nve/sphere
dump d1 all custom {every} dump.grain id x y z vx vy vz omegax omegay omegaz
run {steps}
""")
        done = subprocess.run(["liggghts", "-in", "in.grain"], cwd=out, capture_output=True, text=True)
        if "Loop time" not in done.stdout:
            raise SystemExit("liggghts failed:\n" + done.stdout[-2000:])
        lines = (out / "dump.grain").read_text().splitlines()
    rows = {}
    for i, line in enumerate(lines):
        if line.startswith("ITEM: TIMESTEP"):
            rows[int(lines[i + 1])] = [float(v) for v in lines[i + 9].split()][1:]
    return rows


def engine_one_grain(pos, vel, gravity, steps, every, x_b, y_lo):
    import dem

    k_n, e, mu_s, mu_r = contact_law()
    sim = dem.Simulation(gravity=(0.0, 0.0, 0.0) if gravity is None else tuple(gravity), threads=1)
    sim.set_contact(k_n=k_n, restitution=e, mu_s=mu_s, mu_r=mu_r, wall_mu_s=mu_s, wall_mu_r=2 * mu_r)
    sim.add_box((x_b, 0.0, 0.0), (x_b + T, y_lo, H))
    sim.add_spheres([pos], R, RHO, velocities=[vel])
    sim.skin = 0.025
    rows = {}
    for _ in range(steps // every):
        sim.run(every * DT, dt=DT, chunk_steps=every)
        rows[sim.step_count] = [*sim.state.x[0], *sim.state.v[0], *sim.state.w[0]]
    return rows


def contacts(peer_path: Path) -> dict:
    peer = load_peer(peer_path)
    x_b = x_barrier_of_peer_lattice()
    y_lo = (W - S_OVER_R * R) / 2
    th = math.radians(THETA)
    cases = {
        "rolling down the slit face": ((x_b + 0.1, y_lo + R, 1.25), (0.0, 0.0, 0.0),
                                       (0.0, -9.81 * math.cos(th), -9.81 * math.sin(th)), 6000, 500),
        "5 m/s on the slit edge, 0.02 m inside the slit": ((x_b - 0.3, y_lo + 0.02, 0.6), (5.0, 0.0, 0.0), None,
                                                           1500, 100),
        "5 m/s grazing the slit edge, 0.04 m inside": ((x_b - 0.3, y_lo + 0.04, 0.6), (5.0, 0.0, 0.0), None,
                                                        1500, 100),
        "oblique impact on the upstream face": ((x_b - 0.3, 0.5, 0.6), (5.0, 2.0, 0.0), None, 1500, 100),
    }
    result = {}
    for name, (pos, vel, gravity, steps, every) in cases.items():
        a = liggghts_one_grain(peer, pos, vel, gravity, steps, every, x_b, y_lo)
        b = engine_one_grain(pos, vel, gravity, steps, every, x_b, y_lo)
        step = max(b)
        la, lb = np.array(a[step]), np.array(b[step])
        result[name] = {"step": step, "liggghts": la.tolist(), "engine": lb.tolist()}
        print(f"{name} (step {step}; LIGGGHTS / engine)")
        print(f"   x [m]       {np.round(la[0:3], 4)} / {np.round(lb[0:3], 4)}")
        print(f"   v [m/s]     {np.round(la[3:6], 3)} / {np.round(lb[3:6], 3)}")
        print(f"   ω [rad/s]   {np.round(la[6:9], 2)} / {np.round(lb[6:9], 2)}")
    return result


# ---------------------------------------------------------------------------------------- 2. the flow
def read_dump(path: Path) -> dict:
    frames, lines, i = {}, path.read_text().splitlines(), 0
    while i < len(lines):
        if lines[i].startswith("ITEM: TIMESTEP"):
            step, n = int(lines[i + 1]), int(lines[i + 3])
            cols = lines[i + 8].split()[2:]
            data = np.array([[float(v) for v in line.split()] for line in lines[i + 9:i + 9 + n]])
            frames[step] = dict(zip(cols, data.T))
            i += 9 + n
        else:
            i += 1
    return frames


def regions(x, x_b):
    return {"upstream (x < x_b - 1 m)": x < x_b - 1.0, "1 m in front of the barrier": (x >= x_b - 1.0) & (x < x_b),
            "in the slit": (x >= x_b) & (x < x_b + T), "downstream": x >= x_b + T}


def flow(peer: Path, steps: int, seed: int) -> dict:
    import numba

    from dem.scenes.slit_dam import SlitDamParameters, build

    with tempfile.TemporaryDirectory() as tmp:
        subprocess.run([sys.executable, str(peer), "--theta", str(THETA), "--s-over-r", str(S_OVER_R), "--steps",
                        str(steps), "--dt", str(DT), "--seed", str(seed), "--dump-every", "1000", "--out", tmp,
                        "--run"], capture_output=True, text=True, check=True)
        frames = read_dump(Path(tmp) / "dump.slit")
    numba.set_num_threads(1)
    p = SlitDamParameters(theta=THETA, s_over_r=S_OVER_R, dt=DT, seed=seed, lattice_jitter=0.0)
    sim, geometry = build(p, threads=1)
    sim.skin = 0.025
    x_b = geometry["x_barrier"]
    result = {}
    for _ in range(steps // 1000):
        sim.run(1000 * DT, dt=DT, chunk_steps=1000)
        step = sim.step_count
        if step < steps - 3000 or step not in frames:
            continue
        f = frames[step]
        m_l = RHO * 4 / 3 * np.pi * f["radius"] ** 3
        ke_l = 0.5 * m_l * (f["vx"] ** 2 + f["vy"] ** 2 + f["vz"] ** 2)
        x_e, v_e = sim.state.x, sim.state.v
        ke_e = 0.5 * sim.state.mass * (v_e ** 2).sum(axis=1)
        print(f"step {step}: translational kinetic energy LIGGGHTS {ke_l.sum():.0f} J, engine {ke_e.sum():.0f} J")
        print(f"   {'region':28s} {'grains':>13s} {'kinetic energy [J]':>20s} {'mean v_x [m/s]':>16s}")
        rl, re_ = regions(f["x"], x_b), regions(x_e[:, 0], x_b)
        rows = {}
        for name in rl:
            a, b = rl[name], re_[name]
            va = float(f["vx"][a].mean()) if a.any() else float("nan")
            vb = float(v_e[b, 0].mean()) if b.any() else float("nan")
            rows[name] = {"grains": [int(a.sum()), int(b.sum())],
                          "kinetic": [float(ke_l[a].sum()), float(ke_e[b].sum())], "mean_vx": [va, vb]}
            print(f"   {name:28s} {a.sum():6d}/{b.sum():6d} {ke_l[a].sum():9.0f}/{ke_e[b].sum():9.0f} "
                  f"{va:7.2f}/{vb:7.2f}")
        result[str(step)] = rows
    print("(LIGGGHTS/engine)")
    return result


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("checks", nargs="*", help="contacts and/or flow (default: both)")
    ap.add_argument("--steps", type=int, default=15000)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--peer", type=Path, default=DEFAULT_PEER)
    ap.add_argument("--out", type=Path, default=OUT)
    a = ap.parse_args()
    a.checks = a.checks or ["contacts", "flow"]
    for check in a.checks:
        if check not in ("contacts", "flow"):
            raise SystemExit(f"checks: {check!r} is not one of contacts, flow")
    report = json.loads(a.out.read_text()) if a.out.exists() else {}
    report["machine"] = platform.machine()
    if "contacts" in a.checks:
        report["contacts"] = contacts(a.peer)
    if "flow" in a.checks:
        report[f"flow_seed{a.seed}"] = flow(a.peer, a.steps, a.seed)
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
