"""Closed-form cases of the contact law, numerical against analytical, written for the book.

The same cases as tests/dem/test_contact_closed_form.py (which asserts the tolerances), run here over a range
of time steps and kept as curves: the book's verification chapter plots them without running the engine.

    python benchmarks/closed_form_cases.py            # writes benchmarks/results/closed_form.json (~1 min)
"""
from __future__ import annotations

import argparse
import json
import math
import platform
import time
from pathlib import Path

import numpy as np

import dem
from dem.provenance import provenance

G = 9.81
R = 0.05
RHO = 2500.0
MASS = RHO * 4.0 / 3.0 * math.pi * R**3
K_N = 1.0e6
OUT = Path(__file__).resolve().parent / "results" / "closed_form.json"


def restitution_against_step(c: float, fraction: float, gap: float = 2e-3) -> float:
    """Returned coefficient of a head-on impact of two equal spheres at dt = fraction · t_c, closing at 1 m/s
    from ``gap`` [m] apart (the gap sets where in a step the contact begins)."""
    sim = dem.Simulation(gravity=(0.0, 0.0, 0.0))
    sim.set_contact(k_n=K_N, restitution=c, mu_s=0.0, mu_r=0.0)
    sim.add_spheres([[-R - gap / 2, 0, 0], [R + gap / 2, 0, 0]], radii=R, density=RHO,
                    velocities=[[0.5, 0, 0], [-0.5, 0, 0]])
    sim.time_step_fraction = fraction
    sim.run(3 * sim.contact_duration + 4e-3)
    v = sim.velocities
    return float(-(v[0, 0] - v[1, 0]))


def resting_sphere(gravity, **contact):
    sim = dem.Simulation(gravity=gravity)
    sim.set_contact(k_n=K_N, restitution=0.5, **contact)
    sim.add_plane((0, 0, 0), (0, 0, 1))
    return sim, R - MASS * (-gravity[2]) / K_N


def sliding_to_rolling(mu: float = 0.3, u0: float = 2.0) -> dict:
    """Sphere launched sliding: u(t) = u0 - mu g t, omega r = 5/2 mu g t until both reach 5/7 u0 at t*."""
    sim, z0 = resting_sphere((0.0, 0.0, -G), mu_s=mu, mu_r=0.0)
    sim.add_spheres([[0, 0, z0]], radii=R, density=RHO, velocities=[[u0, 0, 0]])
    t_star = 2 * u0 / (7 * mu * G)
    rows = []
    sim.run(1.5 * t_star, dt=1e-5, chunk_steps=20,
            callback=lambda s: rows.append((s.time, s.velocities[0, 0], s.angular_velocities[0, 1] * R)))
    t, u, wr = map(np.asarray, zip(*rows))
    u_exact = np.where(t < t_star, u0 - mu * G * t, 5 / 7 * u0)
    wr_exact = np.where(t < t_star, 2.5 * mu * G * t, 5 / 7 * u0)
    return {"mu": mu, "u0": u0, "t_star": t_star, "t": t.tolist(), "u": u.tolist(), "omega_r": wr.tolist(),
            "u_exact": u_exact.tolist(), "omega_r_exact": wr_exact.tolist()}


def rolling_resistance_stop(mu_r: float = 0.05, u0: float = 0.5) -> dict:
    """Rolling sphere on a floor with rolling resistance: u(t) = u0 - 5/7 mu_r g t, then at rest."""
    sim, z0 = resting_sphere((0.0, 0.0, -G), mu_s=0.5, mu_r=0.0, wall_mu_r=mu_r, alpha_t=0.5)
    sim.add_spheres([[0, 0, z0]], radii=R, density=RHO, velocities=[[u0, 0, 0]],
                    angular_velocities=[[0, u0 / R, 0]])
    a = 5 / 7 * mu_r * G
    t_stop = u0 / a
    rows = []
    sim.run(1.3 * t_stop, dt=2e-5, chunk_steps=100, callback=lambda s: rows.append((s.time, s.velocities[0, 0])))
    t, u = map(np.asarray, zip(*rows))
    return {"mu_r": mu_r, "u0": u0, "t_stop": t_stop, "t": t.tolist(), "u": u.tolist(),
            "u_exact": np.clip(u0 - a * t, 0.0, None).tolist()}


def incline(theta: float, mu_r: float) -> dict:
    """Sphere rolling down an incline: a = 5/7 g (sin theta - mu_r cos theta) [m/s²]."""
    th = math.radians(theta)
    gravity = (G * math.sin(th), 0.0, -G * math.cos(th))
    sim, z0 = resting_sphere(gravity, mu_s=0.5, mu_r=0.0, wall_mu_r=mu_r)
    sim.add_spheres([[0, 0, z0]], radii=R, density=RHO)
    rows = []
    sim.run(1.0, dt=2e-5, chunk_steps=100, callback=lambda s: rows.append((s.time, s.velocities[0, 0])))
    t, u = map(np.asarray, zip(*rows))
    late = t > 0.2
    return {"theta": theta, "mu_r": mu_r, "a": float(np.polyfit(t[late], u[late], 1)[0]),
            "a_exact": max(0.0, 5 / 7 * G * (math.sin(th) - mu_r * math.cos(th)))}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args(argv)
    tic = time.perf_counter()
    fractions = [1 / 6, 1 / 8, 1 / 10, 1 / 12, 1 / 20, 1 / 30, 1 / 50, 1 / 100]
    restitution = [{"c": c, "fraction": f, "returned": restitution_against_step(c, f)}
                   for c in (0.2, 0.5, 0.8, 1.0) for f in fractions]
    # at coarse steps the result depends on where in a step the contact begins: nine onsets, c = 0.8
    gaps = [1e-4 + k * (2e-3 - 1e-4) / 8 for k in range(9)]
    phases = []
    for f in fractions:
        returned = [restitution_against_step(0.8, f, gap) for gap in gaps]
        phases.append({"c": 0.8, "fraction": f, "mean": sum(returned) / len(returned), "min": min(returned),
                       "max": max(returned), "onsets": len(returned)})
    result = {
        "description": "closed-form cases of the contact law (benchmarks/closed_form_cases.py)",
        "provenance": provenance(), "machine": platform.processor() or platform.machine(),
        "restitution": restitution, "restitution_onsets": phases, "sliding": sliding_to_rolling(),
        "rolling": rolling_resistance_stop(),
        "incline": [incline(th, mr) for th, mr in ((10, 0.0), (10, 0.1), (20, 0.1), (5, 0.1))],
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1) + "\n")
    for row in restitution:
        print(f"c = {row['c']:.1f}  dt = t_c/{1 / row['fraction']:.0f}: returned {row['returned']:.4f} "
              f"({100 * (row['returned'] / row['c'] - 1):+.2f} %)")
    for row in phases:
        print(f"c = 0.8  dt = t_c/{1 / row['fraction']:.0f}, {row['onsets']} onsets: returned {row['mean']:.4f} on "
              f"average, {row['min']:.4f} to {row['max']:.4f}")
    for row in result["incline"]:
        print(f"incline {row['theta']} deg, mu_r {row['mu_r']}: a = {row['a']:.4f} m/s², exact {row['a_exact']:.4f}")
    print(f"wrote {args.out} in {time.perf_counter() - tic:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
