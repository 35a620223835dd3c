"""The settled stop rule replayed on finished runs: when it would have ended each run, and what it would change.

The settled rule (``SlitDamParameters(settle_fraction=f, settle_duration=D)``,
:func:`dem.measurements.retention_settled`) ends a run after the E_K window once the mass upstream of the
barrier face fell by less than f · m_tot · D over the last D seconds. It reads only the upstream mass at the
observations, which every run records (``kinetic_energy.csv``: t, m_upstream), and a run with the rule on is
bitwise the run with it off up to its stop; so the time at which each (f, D) would have stopped a finished run
is exact. What the run would then have reported is estimated from the same records:

* the mechanism exactly: rule v2 (:func:`dem.measurements.classify_mechanism_v2`) on the clogging history
  (``clogging.csv``) cut at the stop, with the E_m estimate below;
* E_m as (m_upstream(t_s) − m_base)/(m_tot − m_base). The run would have taken m_stop as the mass upstream
  moving slower than 0.05 m/s (:func:`dem.measurements.mass_at_rest_upstream`), which the records do not hold;
  the estimate counts the grains still faster than that upstream as stopped, so it is an upper bound of the
  E_m the rule would have reported. ΔE_m is this estimate less the full run's E_m: the mass that would still
  have left after the stop.

Candidates: f in ``FRACTIONS`` [1/s] × D in ``DURATIONS`` [s]. Runs: every finished barrier run under
``--runs`` (default the barrier comparison's folders, physics 3, both barriers).

Decision rule (written before this replay was first run; it uses runs whose E_m and mechanisms were known, but
not their m_upstream histories). A candidate is admissible when in every finished barrier run |ΔE_m| ≤ 0.02 and
the mechanism is the full run's. Among the admissible candidates the one that saves the most simulated seconds
over all runs is chosen (ties: the larger D, then the smaller f). The choice is a proposal: the rule changes the
stored outcomes, so it becomes a default only with a physics version, after the same replay on the release
campaign's runs agrees (and since E_m here is an upper bound, a rerun of the chosen rule's shortest run checks
the reported E_m).

    python -m benchmarks.settle_rule_study [--runs DIR] [--out benchmarks/results/settle_rule_study.json]
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
if str(HERE.parent) not in sys.path:
    sys.path.insert(0, str(HERE.parent))

FRACTIONS = (5e-4, 1e-3, 2e-3, 5e-3)  # [1/s] of m_tot
DURATIONS = (2.0, 5.0, 10.0, 20.0)  # [s]
E_M_MARGIN = 0.02
G = 9.81  # [m/s²]
DEFAULT_RUNS = HERE / "results" / "barrier_comparison_runs"
DEFAULT_OUT = HERE / "results" / "settle_rule_study.json"


def read_columns(path: Path) -> dict[str, np.ndarray]:
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    header, body = rows[0], np.array(rows[1:], dtype=float)
    return {name: body[:, k] for k, name in enumerate(header)}


def stop_time(t, m_upstream, m_tot, fraction, duration, window_end, t_end) -> float | None:
    """The first observation time at or after ``window_end`` [s] at which the rule holds, if before the run's
    own end ``t_end`` [s]; else None."""
    from dem.measurements import retention_settled
    for k in range(len(t)):
        if t[k] < window_end - 1e-9 or t[k] >= t_end - 1e-9:
            continue
        if retention_settled(t[: k + 1], m_upstream[: k + 1], m_tot, fraction, duration, t_start=window_end):
            return float(t[k])
    return None


def replay(folder: Path, fraction: float, duration: float) -> dict | None:
    """The rule (fraction, duration) on one finished barrier run; None for a run that is not one.
    ``replay_check``: the full history read back gives the run's own mechanism (rule v2)."""
    path = folder / "result.json"
    if not path.exists():
        return None
    result = json.loads(path.read_text())
    settings = result["settings"]
    if settings.get("no_barrier") or result.get("status") != "ok" or not math.isfinite(result.get("E_m", math.nan)):
        return None
    H = settings["H"]
    window_end = result["t0"] + 10.0 * math.sqrt(H / G)
    ke = read_columns(folder / "kinetic_energy.csv")
    t_s = stop_time(ke["t"], ke["m_upstream"], result["m_tot"], fraction, duration, window_end, result["t_end"])
    row = {"run": folder.name, "ended_by": result["ended_by"], "t_end": result["t_end"], "E_m": result["E_m"],
           "mechanism": result["mechanism"], "t_settled": t_s,
           "replay_check": bool(_classify(folder, result, math.inf, result["E_m"]) == result["mechanism_v2"])}
    if t_s is None:
        row.update({"saved_seconds": 0.0, "dE_m": 0.0, "mechanism_settled": result["mechanism"]})
        return row
    k = int(np.searchsorted(ke["t"], t_s + 1e-9)) - 1
    m_base, m_tot = result["m_base"], result["m_tot"]
    e_m = (ke["m_upstream"][k] - m_base) / (m_tot - m_base)
    letter = _classify(folder, result, t_s, e_m)
    row.update({"saved_seconds": result["t_end"] - t_s, "E_m_settled": float(e_m), "dE_m": float(e_m - result["E_m"]),
                "mechanism_settled": letter})
    return row


def _classify(folder: Path, result: dict, t_cut: float, e_m: float) -> str:
    """Mechanism rule v2 on the run's clogging history up to ``t_cut`` [s] with retention ``e_m``."""
    from dem import measurements
    clog = read_columns(folder / "clogging.csv")
    keep = clog["t"] <= t_cut + 1e-9
    history = np.column_stack([clog[f"layer_{j}"][keep] for j in range(len(clog) - 1)]).astype(bool)
    t_stop = measurements.clogging_times(clog["t"][keep], history, result["t0"])
    return measurements.classify_mechanism_v2(t_stop, e_m, H=result["settings"]["H"], g=G, times=clog["t"][keep],
                                              clogged_history=history)


def study(runs_dir: Path) -> dict:
    folders = sorted(p for p in runs_dir.iterdir() if p.is_dir())
    candidates = []
    for fraction in FRACTIONS:
        for duration in DURATIONS:
            rows = [r for r in (replay(f, fraction, duration) for f in folders) if r is not None]
            worst = max((abs(r["dE_m"]) for r in rows), default=0.0)
            changed = [r["run"] for r in rows if r["mechanism_settled"] != r["mechanism"]]
            candidates.append({"settle_fraction": fraction, "settle_duration": duration, "runs": len(rows),
                               "stopped_early": sum(r["t_settled"] is not None for r in rows),
                               "saved_seconds": sum(r["saved_seconds"] for r in rows),
                               "simulated_seconds": sum(r["t_end"] for r in rows),
                               "max_abs_dE_m": worst, "mechanism_changed": changed,
                               "replay_mismatches": [r["run"] for r in rows if not r["replay_check"]],
                               "admissible": bool(rows) and worst <= E_M_MARGIN and not changed, "per_run": rows})
    admissible = [c for c in candidates if c["admissible"]]
    chosen = max(admissible, key=lambda c: (c["saved_seconds"], c["settle_duration"], -c["settle_fraction"]),
                 default=None)
    return {"runs_dir": str(runs_dir), "E_m_margin": E_M_MARGIN, "candidates": candidates,
            "proposal": None if chosen is None else {"settle_fraction": chosen["settle_fraction"],
                                                     "settle_duration": chosen["settle_duration"],
                                                     "saved_seconds": chosen["saved_seconds"],
                                                     "simulated_seconds": chosen["simulated_seconds"]}}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=Path, default=DEFAULT_RUNS, help="folder of run folders")
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT, help="summary JSON")
    args = ap.parse_args(argv)
    out = study(args.runs)
    args.out.write_text(json.dumps(out, indent=1) + "\n")
    for c in out["candidates"]:
        print(f"f = {c['settle_fraction']:g}/s D = {c['settle_duration']:g} s: {c['stopped_early']}/{c['runs']} "
              f"runs stopped early, {c['saved_seconds']:.0f} of {c['simulated_seconds']:.0f} s saved, max |dE_m| "
              f"{c['max_abs_dE_m']:.3f}, mechanism changed in {len(c['mechanism_changed'])}"
              f"{'  admissible' if c['admissible'] else ''}")
    print("proposal:", out["proposal"])
    return 0


if __name__ == "__main__":
    sys.exit(main())
