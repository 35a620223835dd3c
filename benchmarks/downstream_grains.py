"""Where the grains that passed the slit go: can a grain ``quick`` removes ever act on the flow upstream?

``quick`` removes every grain 2 m past the barrier's downstream face (``keep_downstream``); ``paper`` and
``standard`` keep them until they leave the 20 m channel. Removal can change what happens at the slit only if
a grain that got 2 m past the barrier comes back, or if the passed grains pile up into a deposit that reaches
back to the slit. This script reads the checkpoints of slit-dam runs in flight that keep their passed grains
(each run rewrites its checkpoint every five minutes of wall time, so calling this repeatedly while they run
samples each at several simulated times) and appends, per run and checkpoint time, where the passed grains
are and how they move:

    python benchmarks/downstream_grains.py [--work-dir runs/fidelity_study]
                                           [--out benchmarks/results/downstream_grains.csv]

Columns (x along the channel, z normal to its floor, all relative to the barrier's downstream face x_back):
n_upstream (grains with x < x_barrier), n_passed (x > x_back), and per band of x − x_back (0–0.5, 0.5–2 and
beyond 2 m, the band ``quick`` removes): the number of grains, their least and median velocity along the
channel vx [m/s] (negative: moving back towards the barrier), how many move back (vx < 0) and how many are
at rest (speed < 0.01 m/s), and the highest centre above the floor z_max [m] (one layer of grains: ≈ r).
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from dem.scenes.runner import CHECKPOINT, SCENE_STATE

HERE = Path(__file__).resolve().parent
BANDS = (("near", 0.0, 0.5), ("mid", 0.5, 2.0), ("far", 2.0, float("inf")))
REST_SPEED = 0.01  # m/s


def snapshot(run_dir: Path) -> dict | None:
    """One row for the run's current checkpoint, or None if the run has no checkpoint or removes grains."""
    import numpy as np

    state_file, checkpoint_file = run_dir / SCENE_STATE, run_dir / CHECKPOINT
    if not (state_file.exists() and checkpoint_file.exists()):
        return None
    state = json.loads(state_file.read_text())
    settings, geometry = state["settings"], state["geometry"]
    if settings["no_barrier"]:
        return None
    x_back = geometry["x_barrier"] + settings["barrier_thickness"]
    if geometry["x_remove"] < settings["channel_length"]:
        return None  # removes its passed grains: nothing to learn about them
    with np.load(checkpoint_file) as data:
        x, v = data["x"], data["v"]
    t = state["t"][-1] if state["t"] else 0.0
    speed = np.linalg.norm(v, axis=1)
    past = x[:, 0] - x_back
    row = {"run_dir": run_dir.name, "fidelity": settings["fidelity"], "theta": settings["theta"],
           "s_over_r": settings["s_over_r"], "seed": settings["seed"], "t": round(float(t), 4),
           "n_upstream": int((x[:, 0] < geometry["x_barrier"]).sum()), "n_passed": int((past > 0).sum())}
    for name, lo, hi in BANDS:
        inside = (past > lo) & (past <= hi)
        vx = v[inside, 0]
        row.update({f"n_{name}": int(inside.sum()),
                    f"vx_min_{name}": float(vx.min()) if vx.size else float("nan"),
                    f"vx_median_{name}": float(np.median(vx)) if vx.size else float("nan"),
                    f"n_back_{name}": int((vx < 0).sum()),
                    f"n_rest_{name}": int((speed[inside] < REST_SPEED).sum()),
                    f"z_max_{name}": float(x[inside, 2].max()) if vx.size else float("nan")})
    return row


def main(argv=None) -> int:
    import pandas as pd

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--work-dir", default=str(HERE.parent / "runs" / "fidelity_study"))
    parser.add_argument("--out", default=str(HERE / "results" / "downstream_grains.csv"))
    args = parser.parse_args(argv)
    rows = [r for d in sorted(Path(args.work_dir).iterdir()) if d.is_dir() and (r := snapshot(d)) is not None]
    out = Path(args.out)
    table = pd.DataFrame(rows)
    if out.exists():
        table = pd.concat([pd.read_csv(out), table], ignore_index=True)
    if table.empty:
        print("no checkpoint of a run that keeps its passed grains")
        return 0
    table = table.drop_duplicates(["run_dir", "t"]).sort_values(["theta", "s_over_r", "fidelity", "seed", "t"])
    table.to_csv(out, index=False)
    print(table.to_string(index=False))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
