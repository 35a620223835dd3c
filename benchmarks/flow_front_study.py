"""Flow-front study: which of the choices the article leaves open reproduce its Table 4?

Table 4 of Marchelli et al. (2020) gives the front velocity v_f and height h_f "at the section located 1 m
behind the foremost particle" before impact, at θ = 10, 20, 30, 35 and 40° (φ = 30°; ``benchmarks/reference/
flow_front_table4.csv``). The article gives N, D, the solid volume, a "cubic pattern, which breaks rapidly", the
release 3.4 m from the barrier and walls 1.35 m high, but not the block's spacing or jitter, nor how v_f and h_f
are read off the section (it warns that methods differ). The scene's physics-2 reading (slab mean v_x, 95 %
quantile of the grain tops) is 35-54 % slow in v_f and 24-50 % high in h_f on the stored runs.

Runs (each an undisturbed run of the slit-dam scene, ``no_barrier=True``, fidelity ``quick`` — the design
database's — stepped until the foremost centre passes the barrier plane, as the scene reads v_f):

* block variants (:data:`VARIANTS`): the lattice jitter 1.0, 0.5 and 0 of the free room at spacing 1.05 D; the
  default block (jitter 1.0) at seeds 1, 2, 3, the others at seed 1. The spacing is not free: 18 columns across
  W = 1.9 m allow at most 1.9 / 1.8 = 1.056 D, and grains of radius up to 1.05 r need at least 1.05 D (the
  spacing 1.1 D first planned here put the outer columns into the side walls, which the engine refused);
* at every observation before the front reaches the barrier plane, x_front; at the last one, every reading:
  v_f as the slab mean, the upper half of the slab, the slab's fastest grain (``dem.measurements.flow_front``'s
  ``velocity``) and the front's propagation speed dx_front/dt (least-squares slope of x_front over the last
  0.2 s of observations); h_f as the 95 % and 90 % quantiles and the maximum of the grain tops in the slab, and as
  the solid-fraction depth V_solid / (A_slab φ_dense), the depth the slab's grains would fill at a dense
  solid fraction φ_dense = 0.6 over the slab's area A_slab = section thickness × W.
* a check, not in the decision: the default block at fidelity ``paper`` (dt = t_c/50), seed 1.

Decision rule (written before the runs): the relative errors e_v = v_f / v_Table4 − 1 and e_h = h_f / h_Table4 − 1
at each slope (mean over the seeds a variant has) give a variant's score for a pair of readings,
``max over the five slopes of max(|e_v| / 0.15, |e_h| / 0.25)``: 1 or less meets the target (v_f within 15 % and
h_f within 25 % at every slope). The readings (v and h) are chosen by the lowest score; a block variant replaces
the default only if its score is lower than the default's by more than the default's seed resolution, the
spread (max − min) of the default's score over its three seeds scored one by one with the same readings. If
nothing scores 1 or less, the closest is reported as closest, not as a match.

Resuming: each run writes ``--work/<key>.json`` when it ends; finished runs are read, not rerun (refused if their
settings differ from the script's). ``benchmarks/results/flow_front_study.json`` is rewritten after every run.

    python benchmarks/flow_front_study.py [--workers 2] [--work benchmarks/results/flow_front_runs]
    python benchmarks/flow_front_study.py --analyse   # rewrite the summary from the finished runs
"""
from __future__ import annotations

import argparse
import concurrent.futures as cf
import csv
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
if not __package__ and str(ROOT) not in sys.path[:1]:
    # run as python benchmarks/<this file>: import this work tree's dem, not an installed one
    sys.path.insert(0, str(ROOT))
TABLE4 = HERE / "reference" / "flow_front_table4.csv"
DEFAULT_WORK = HERE / "results" / "flow_front_runs"
SUMMARY = HERE / "results" / "flow_front_study.json"

SLOPES = (10.0, 20.0, 30.0, 35.0, 40.0)  # [deg], Table 4
VARIANTS = {  # block variants: SlitDamParameters overrides
    "s1.05_j1.0": {"lattice_spacing": 1.05, "lattice_jitter": 1.0},  # the scene's default block
    "s1.05_j0.5": {"lattice_spacing": 1.05, "lattice_jitter": 0.5},
    "s1.05_j0.0": {"lattice_spacing": 1.05, "lattice_jitter": 0.0},
}
DEFAULT_VARIANT = "s1.05_j1.0"
DEFAULT_SEEDS = (1, 2, 3)
FIDELITY = "quick"
CHECK_FIDELITY = "paper"
V_READINGS = ("mean", "upper", "max", "propagation")
H_READINGS = ("q95", "q90", "max", "solid")
TOL_V, TOL_H = 0.15, 0.25  # the target: v_f within 15 %, h_f within 25 %
PHI_DENSE = 0.6  # [-] solid fraction of the solid-fraction depth
PROPAGATION_WINDOW = 0.2  # [s] of observations behind the reading for dx_front/dt
SECTION_THICKNESS = 0.2  # [m], as dem.measurements.flow_front's default
MAX_TIME = 10.0  # [s]: the front reaches the barrier within 2.3 s at θ = 10° in the stored runs


def plan() -> list[dict]:
    """Every run of the study: key, variant, θ, seed, fidelity."""
    runs = []
    for name in VARIANTS:
        seeds = DEFAULT_SEEDS if name == DEFAULT_VARIANT else (1,)
        for seed in seeds:
            for theta in SLOPES:
                runs.append({"key": f"{name}_theta{theta:g}_seed{seed}_{FIDELITY}", "variant": name,
                             "theta": theta, "seed": seed, "fidelity": FIDELITY})
    for theta in SLOPES:
        runs.append({"key": f"{DEFAULT_VARIANT}_theta{theta:g}_seed1_{CHECK_FIDELITY}", "variant": DEFAULT_VARIANT,
                     "theta": theta, "seed": 1, "fidelity": CHECK_FIDELITY})
    return runs


def table4() -> dict[float, dict]:
    """Table 4's v_f [m/s] and h_f [m] by θ [deg]."""
    with open(TABLE4) as fh:
        rows = [r for r in csv.DictReader(line for line in fh if not line.startswith("#"))]
    return {float(r["theta_deg"]): {"v_f": float(r["v_f_m_s"]), "h_f": float(r["h_f_m"])} for r in rows}


def propagation_speed(t, x_front, window=PROPAGATION_WINDOW) -> float:
    """Least-squares slope [m/s] of x_front(t) over the samples within ``window`` [s] of the last one (NaN with
    fewer than three)."""
    t, x = np.asarray(t, float), np.asarray(x_front, float)
    keep = t >= t[-1] - window - 1e-12
    if keep.sum() < 3:
        return math.nan
    return float(np.polyfit(t[keep], x[keep], 1)[0])


def solid_fraction_depth(z, radii, x, x_front, W, *, offset=1.0, thickness=SECTION_THICKNESS,
                         phi_dense=PHI_DENSE) -> float:
    """Depth [m] that the grains of the slab (centres within ``thickness``/2 of x_front − offset) would fill at
    solid fraction ``phi_dense`` over the slab's area thickness × W."""
    centre = x_front - offset
    in_slab = (x >= centre - 0.5 * thickness) & (x < centre + 0.5 * thickness)
    volume = float((4.0 / 3.0 * math.pi * radii[in_slab] ** 3).sum())
    return volume / (thickness * W * phi_dense)


def readings(sim, W: float) -> dict:
    """Every v_f and h_f reading of the section 1 m behind the foremost particle, but the propagation speed."""
    from dem import measurements
    x, v, r = sim.positions, sim.velocities, sim.radii
    out = {}
    for name in ("mean", "upper", "max"):
        out[f"v_{name}"] = measurements.flow_front(x, v, r, velocity=name)["v_f"]
    for name, q in (("q95", 0.95), ("q90", 0.9), ("max", 1.0)):
        out[f"h_{name}"] = measurements.flow_front(x, v, r, height_quantile=q)["h_f"]
    front = measurements.flow_front(x, v, r)
    out["h_solid"] = solid_fraction_depth(x[:, 2], r, x[:, 0], front["x_front"], W)
    out["n_section"] = front["n_section"]
    return out


def run_one(spec: dict, work: Path) -> dict:
    """Step one undisturbed run until its front passes the barrier plane; write and return its readings."""
    import dem
    from dem.provenance import provenance
    from dem.scenes.slit_dam import SlitDamParameters, build

    out_file = work / f"{spec['key']}.json"
    params = SlitDamParameters(theta=spec["theta"], seed=spec["seed"], fidelity=spec["fidelity"], no_barrier=True,
                               **VARIANTS[spec["variant"]])
    sim, geometry = build(params, threads=1)
    x_barrier = geometry["x_barrier"]
    history_t, history_x, last = [], [], {}
    start = time.perf_counter()

    def observe(s):
        x_front = float(s.positions[:, 0].max())
        if x_front >= x_barrier:
            return True  # the reading is that of the observation before
        history_t.append(s.time)
        history_x.append(x_front)
        last.clear()
        last.update(readings(s, params.W), t=s.time, x_front=x_front)
        return False

    steps = max(1, round(params.observe_interval / params.dt))
    observe(sim)
    sim.run(MAX_TIME, dt=params.dt, chunk_steps=steps, callback=observe)
    reached = float(sim.positions[:, 0].max()) >= x_barrier
    last["v_propagation"] = propagation_speed(history_t, history_x)
    row = {**spec, **last, "reached_barrier": bool(reached), "t_end": sim.time,
           "wall_seconds": time.perf_counter() - start, "settings": json.loads(json.dumps(params.__dict__)),
           **provenance(), "physics_version": dem.PHYSICS_VERSION}
    tmp = out_file.with_suffix(".tmp")
    tmp.write_text(json.dumps(row, indent=1, default=float))
    tmp.replace(out_file)
    return row


def load_finished(work: Path, runs: list[dict]) -> dict[str, dict]:
    """The finished runs' rows by key; a row whose spec differs from the plan's is refused."""
    done = {}
    for spec in runs:
        f = work / f"{spec['key']}.json"
        if f.exists():
            row = json.loads(f.read_text())
            for k in ("variant", "theta", "seed", "fidelity"):
                if row[k] != spec[k]:
                    raise SystemExit(f"{f} was run with {k} = {row[k]!r}, the plan has {spec[k]!r}: move it away")
            done[spec["key"]] = row
    return done


def errors(rows: list[dict], reference: dict, v_reading: str, h_reading: str) -> dict[float, tuple[float, float]]:
    """(e_v, e_h) per slope [-] of the mean over ``rows`` of each slope (NaN where a slope has no row)."""
    out = {}
    for theta in SLOPES:
        at = [r for r in rows if r["theta"] == theta]
        if not at:
            out[theta] = (math.nan, math.nan)
            continue
        v = float(np.mean([r[f"v_{v_reading}"] for r in at]))
        h = float(np.mean([r[f"h_{h_reading}"] for r in at]))
        out[theta] = (v / reference[theta]["v_f"] - 1.0, h / reference[theta]["h_f"] - 1.0)
    return out


def score(errs: dict[float, tuple[float, float]]) -> float:
    """The rule's score: max over slopes of max(|e_v|/0.15, |e_h|/0.25); NaN if a slope is missing."""
    values = [max(abs(ev) / TOL_V, abs(eh) / TOL_H) for ev, eh in errs.values()]
    return float(max(values)) if values and all(math.isfinite(s) for s in values) else math.nan


def analyse(rows: dict[str, dict]) -> dict:
    """Scores of every (variant, v reading, h reading), the seed resolution of the default, and the decision."""
    reference = table4()
    quick = [r for r in rows.values() if r["fidelity"] == FIDELITY and r.get("reached_barrier")]
    table = []
    for name in VARIANTS:
        mine = [r for r in quick if r["variant"] == name]
        for vr in V_READINGS:
            for hr in H_READINGS:
                errs = errors(mine, reference, vr, hr)
                table.append({"variant": name, "v": vr, "h": hr, "score": score(errs),
                              "e_v": [errs[t][0] for t in SLOPES], "e_h": [errs[t][1] for t in SLOPES]})
    scored = [t for t in table if math.isfinite(t["score"])]
    decision = {"complete": len(scored) == len(table)}
    if scored:
        # readings: lowest score over all variants
        best = min(scored, key=lambda t: (round(t["score"], 9), t["variant"] != DEFAULT_VARIANT))  # ties: default
        vr, hr = best["v"], best["h"]
        default = next(t for t in table if t["variant"] == DEFAULT_VARIANT and t["v"] == vr and t["h"] == hr)
        per_seed = []
        for seed in DEFAULT_SEEDS:
            mine = [r for r in quick if r["variant"] == DEFAULT_VARIANT and r["seed"] == seed]
            per_seed.append(score(errors(mine, reference, vr, hr)))
        resolution = (max(per_seed) - min(per_seed)) if all(map(math.isfinite, per_seed)) else math.nan
        variant = DEFAULT_VARIANT
        if (best["variant"] != DEFAULT_VARIANT and math.isfinite(resolution)
                and default["score"] - best["score"] > resolution + 1e-9):
            variant = best["variant"]
        chosen = next(t for t in table if t["variant"] == variant and t["v"] == vr and t["h"] == hr)
        decision.update(v_reading=vr, h_reading=hr, best_variant=best["variant"], best_score=best["score"],
                        default_score=default["score"], default_seed_scores=per_seed, seed_resolution=resolution,
                        variant=variant, score=chosen["score"], meets_target=bool(chosen["score"] <= 1.0),
                        e_v=chosen["e_v"], e_h=chosen["e_h"])
    checks = [{k: r[k] for k in ("theta", "fidelity", "v_mean", "v_max", "v_propagation", "h_q95", "h_q90")}
              for r in rows.values() if r["fidelity"] == CHECK_FIDELITY]
    walls = [r["wall_seconds"] for r in rows.values() if r["fidelity"] == FIDELITY]
    return {"rule": "score = max over slopes of max(|e_v|/0.15, |e_h|/0.25); readings by lowest score; a block "
                    "variant replaces the default only if it beats it by more than the default's seed spread",
            "slopes": list(SLOPES), "table4": {str(k): v for k, v in reference.items()}, "decision": decision,
            "scores": sorted(table, key=lambda t: (math.isnan(t["score"]), t["score"])),
            "paper_check": sorted(checks, key=lambda c: c["theta"]),
            "runs": len(rows), "quick_wall_seconds_median": float(np.median(walls)) if walls else math.nan,
            "quick_wall_seconds_total": float(np.sum(walls)) if walls else 0.0}


def write_summary(rows: dict[str, dict], path: Path = SUMMARY) -> dict:
    summary = analyse(rows)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(summary, indent=1, default=float, allow_nan=True))
    tmp.replace(path)
    return summary


def print_summary(summary: dict) -> None:
    d = summary["decision"]
    print(f"{summary['runs']} runs; quick runs median {summary['quick_wall_seconds_median']:.0f} s wall")
    for t in summary["scores"][:8]:
        print(f"  {t['variant']:<12} v={t['v']:<12} h={t['h']:<6} score {t['score']:.2f}  "
              f"e_v {' '.join(f'{100 * e:+.0f}' for e in t['e_v'])} %  e_h {' '.join(f'{100 * e:+.0f}' for e in t['e_h'])} %")
    if "variant" in d:
        print(f"decision: block {d['variant']}, v_f {d['v_reading']}, h_f {d['h_reading']}: score {d['score']:.2f} "
              f"({'meets' if d['meets_target'] else 'does not meet'} the target); seed resolution "
              f"{d['seed_resolution']:.2f}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=1, help="runs at once, one thread each (default 1)")
    ap.add_argument("--work", type=Path, default=DEFAULT_WORK, help=f"run folder (default {DEFAULT_WORK})")
    ap.add_argument("--analyse", action="store_true", help="rewrite the summary from the finished runs only")
    args = ap.parse_args(argv)
    if args.workers < 1:
        ap.error(f"--workers must be at least 1, got {args.workers}")
    args.work.mkdir(parents=True, exist_ok=True)
    runs = plan()
    rows = load_finished(args.work, runs)
    todo = [r for r in runs if r["key"] not in rows]
    if not args.analyse:
        print(f"{len(rows)} of {len(runs)} runs finished; running {len(todo)}", flush=True)
        with cf.ProcessPoolExecutor(max_workers=args.workers) as pool:
            futures = {pool.submit(run_one, spec, args.work): spec for spec in todo}
            for fut in cf.as_completed(futures):
                row = fut.result()
                rows[row["key"]] = row
                print(f"  {row['key']}: v_max {row.get('v_max', math.nan):.2f} m/s, h_q90 "
                      f"{row.get('h_q90', math.nan):.3f} m, {row['wall_seconds']:.0f} s", flush=True)
                write_summary(rows)
    print_summary(write_summary(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
