"""An adaptive campaign: an initial design, then batches placed by the acquisition rule until it is done.

``adaptive_campaign(initial, budget=600, batch_dir=...)`` runs the initial sweep with
:func:`database.campaign.run_campaign` (stored runs are skipped), then repeats: read the campaign's barrier runs
from the store, ask :func:`designkit.acquisition.propose_batch` for the next batch within the budget left, write
it as a sweep file ``<batch_dir>/<name>-batch<k>.toml`` and run it. It ends when the rule proposes nothing
(every point settled, no boundary left), when the budget of barrier runs is spent, or after ``max_batches``;
and it stops ("stalled") when a new batch stores no outcome, all its runs having failed, rather than propose the
same batch again (failed runs are retried only on purpose: ``python -m database campaign FILE --retry-failed``).

The campaign's runs are the store's runs (every release and none: the "working" set) of the initial sweep's
fidelity and physics version, made by the code the campaign runs (its git commit), on the lines (θ/φ, φ) the
initial sweep samples; their count is what the budget counts. A new point takes its line's θ as the initial sweep
writes it and the other keys of its line's points there (overrides such as ``max_time``).

Resuming: the batch files are the campaign's record. A batch file already written is run again (its stored
runs skipped) instead of a new proposal, so a campaign stopped at any moment continues with the same batches;
only once the last written batch is complete is the next one proposed.
"""

from __future__ import annotations

import math
import os
import statistics
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from .acquisition import AcquisitionRule, proposals_as_points, propose_batch

__all__ = ["AdaptiveReport", "adaptive_campaign", "campaign_table", "sweep_text", "initial_design", "progress_line",
           "V1_THETA_OVER_PHI", "V1_S_OVER_R", "V1_SPARSE_THETA_OVER_PHI", "V1_SPARSE_S_OVER_R"]

#: release v1's initial design (the book's design chapter, "The next release"): the full grid at the main φ
#: (θ/φ in sixths: 0.33, 0.5, 0.67, 0.83, 1.0, 1.17, 1.33, so that φ = 30° gives θ = 10, 15, ... 40°) ...
V1_THETA_OVER_PHI = (2 / 6, 3 / 6, 4 / 6, 5 / 6, 6 / 6, 7 / 6, 8 / 6)
V1_S_OVER_R = (2.0, 4.0, 6.0, 8.0, 10.0, 14.0, 23.0)
#: ... and, at the other φ, this sparse grid when the θ/φ scaling holds (else the full one)
V1_SPARSE_THETA_OVER_PHI = (2 / 6, 4 / 6, 6 / 6, 8 / 6)
V1_SPARSE_S_OVER_R = (2.0, 4.0, 6.0, 10.0, 23.0)
V1_SEEDS = (1, 2, 3)


@dataclass
class AdaptiveReport:
    """What an adaptive campaign did: batch files run (the initial sweep first), runs counted against the
    budget, and why it ended ("done", "budget", "max_batches", "stalled": a new batch stored no outcome, or
    "no_outcomes": no run of the design has a mechanism and an E_m)."""

    batches: list = field(default_factory=list)
    barrier_runs: int = 0
    ended_by: str = ""


def initial_design(other_phis, *, scaling_holds: bool, main_phi: float = 30.0, fidelity: str = "quick",
                   name: str = "v1"):
    """Release v1's initial design as a Sweep: the full grid at ``main_phi`` [deg] and, at each of
    ``other_phis`` [deg], the sparse grid if ``scaling_holds`` (the φ study's θ/φ claim) else the full one; θ =
    θ/φ · φ rounded to 1e-6 deg; seeds 1-3. Raises SweepError for a φ or θ out of the scene's range."""
    from database.sweep import Sweep

    if not isinstance(scaling_holds, bool):
        raise ValueError(f"scaling_holds must be True or False (the phi study's answer), got {scaling_holds!r}")
    phis = [float(main_phi)] + [float(p) for p in other_phis]
    if len(set(phis)) != len(phis):
        raise ValueError(f"the angles of repose must differ, got main_phi = {main_phi!r}, other_phis = "
                         f"{tuple(other_phis)!r}")
    points = []
    for k, phi in enumerate(phis):
        sparse = k > 0 and scaling_holds
        for t in (V1_SPARSE_THETA_OVER_PHI if sparse else V1_THETA_OVER_PHI):
            for s in (V1_SPARSE_S_OVER_R if sparse else V1_S_OVER_R):
                for seed in V1_SEEDS:
                    points.append({"theta": round(t * phi, 6), "phi": phi, "s_over_r": s, "seed": seed})
    return Sweep(name=name, fidelity=fidelity, points=points, source=f"designkit.adaptive.initial_design({name})")


def _line(theta_over_phi, phi) -> tuple:
    return round(float(theta_over_phi), 6), round(float(phi), 6)


def campaign_table(runs: pd.DataFrame, initial, commit: str | None, dirty: bool | None = None) -> pd.DataFrame:
    """The campaign's barrier runs among ``runs`` (a store frame): the initial sweep's fidelity, the commit
    (None: any) and work-tree state (``dirty``; None: any) and the lines (θ/φ, φ) of its points, with a mechanism
    and an E_m; columns theta_over_phi, phi, s_over_r, mechanism, E_m, E_K, seed, final, wall_seconds [s],
    run_id."""
    lines = {_line(p["theta"] / p["phi"], p["phi"]) for p in initial.points}
    sel = runs[~runs["no_barrier"].astype(bool) & (runs["fidelity"] == initial.fidelity)]
    if commit is not None:
        sel = sel[sel["git_commit"] == commit]
    if dirty is not None and "git_dirty" in sel:
        sel = sel[sel["git_dirty"].astype(bool) == dirty]
    sel = sel.dropna(subset=["mechanism", "E_m"])
    table = pd.DataFrame({"theta_over_phi": sel["theta"].to_numpy(float) / sel["phi"].to_numpy(float),
                          "phi": sel["phi"].to_numpy(float), "s_over_r": sel["s_over_r"].to_numpy(float),
                          "mechanism": sel["mechanism"].astype(str).to_numpy(), "E_m": sel["E_m"].to_numpy(float),
                          "E_K": sel["E_K"].to_numpy(float), "seed": sel["seed"].to_numpy(int),
                          "final": sel["final"].astype(bool).to_numpy() if "final" in sel else True,
                          "wall_seconds": (sel["wall_seconds"].to_numpy(float) if "wall_seconds" in sel
                                           else float("nan")),
                          "run_id": sel["run_id"].astype(str).to_numpy()})
    keep = [_line(t, p) in lines for t, p in zip(table["theta_over_phi"], table["phi"])]
    # a mask, not a bare list: an empty list would select no columns instead of no rows
    return table[pd.Series(keep, index=table.index, dtype=bool)].reset_index(drop=True)


def _value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ValueError(f"a sweep value must be finite, got {v!r}")
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    raise ValueError(f"a sweep value must be a number, a bool or a string, got {v!r}")


def sweep_text(name: str, fidelity: str, points: list[dict], physics_version: int | None = None,
               comment: str = "", reference_s_over_r: float | None = None) -> str:
    """A sweep file of ``[[points]]`` (:mod:`database.sweep`)."""
    lines = [f"# {line}" for line in comment.splitlines()]
    lines += [f"name = {_value(name)}", f"fidelity = {_value(fidelity)}"]
    if physics_version is not None:
        lines.append(f"physics_version = {int(physics_version)}")
    if reference_s_over_r is not None:
        lines.append(f"reference_s_over_r = {_value(float(reference_s_over_r))}")
    for point in points:
        lines += ["", "[[points]]"] + [f"{k} = {_value(v)}" for k, v in point.items()]
    return "\n".join(lines) + "\n"


def _with_line_keys(points: list[dict], initial) -> list[dict]:
    """Each new point with its line's θ as the initial sweep writes it and the other keys of its line's points there.

    The acquisition reads lines by θ/φ rounded to 6 digits, so θ/φ · φ is not always the line's θ (35/30 gives
    35.00001); a point at that θ would be another slope in the store, with another undisturbed run per seed."""
    extra = {}
    for p in initial.points:
        key = _line(p["theta"] / p["phi"], p["phi"])
        extra.setdefault(key, {"theta": p["theta"],
                               **{k: v for k, v in p.items() if k not in ("theta", "phi", "s_over_r", "seed")}})
    out = []
    for p in points:
        line = extra.get(_line(p["theta"] / p["phi"], p["phi"]), {})
        out.append({**p, **line})
    return out


def adaptive_campaign(initial, *, budget: int, batch_dir, root=None, rule: AcquisitionRule = AcquisitionRule(),
                      max_batches: int | None = None, commit: str | None = "current", **campaign) -> AdaptiveReport:
    """Run ``initial`` (a Sweep or a sweep file) and then the rule's batches (module docstring).

    budget: barrier runs the campaign may hold in all (the initial design's included); batch_dir: folder of the
    batch files (created); root: the store; rule: the acquisition thresholds; max_batches: stop after this many
    batches (None: no limit); commit: the git commit whose runs count ("current": this installation's, as the
    campaign runner records it; None: any); ``campaign``: passed to :func:`database.campaign.run_campaign`
    (workers, client, scheduler, scene_fn, parameters_cls, provenance, progress, work_dir, threads).

    Raises ValueError naming the argument for a budget that is not an integer >= 1 or a max_batches that is
    not an integer >= 0 or None, before any run.
    """
    import database
    from database.campaign import reference_s_over_r, run_campaign
    from database.provenance import current_provenance
    from database.sweep import Sweep, load_sweep, parse_sweep

    if isinstance(budget, bool) or not isinstance(budget, int) or budget < 1:
        raise ValueError(f"budget must be an integer >= 1 (barrier runs), got {budget!r}")
    if max_batches is not None and (isinstance(max_batches, bool) or not isinstance(max_batches, int)
                                    or max_batches < 0):
        raise ValueError(f"max_batches must be an integer >= 0 or None, got {max_batches!r}")
    sweep = initial if isinstance(initial, Sweep) else load_sweep(initial)
    batch_dir = Path(batch_dir)
    batch_dir.mkdir(parents=True, exist_ok=True)
    dirty = None  # the work tree's state of the runs that count (None: an explicit commit, any state)
    if commit == "current":
        provenance = campaign.get("provenance") or current_provenance()
        commit, dirty = provenance["git_commit"], bool(provenance.get("git_dirty"))
    report = AdaptiveReport()
    # the batches share the initial sweep's undisturbed runs, whatever the parameters class makes of a sweep
    if campaign.get("parameters_cls") is None:
        from dem.scenes.slit_dam import SlitDamParameters as parameters_cls
    else:
        parameters_cls = campaign["parameters_cls"]
    reference = reference_s_over_r(sweep, parameters_cls)

    def table():
        try:
            runs = database.load(database.WORKING, root=root, physics_version=_physics(sweep, campaign))
        except database.ReleaseError:
            return pd.DataFrame(columns=["theta_over_phi", "phi", "s_over_r", "mechanism", "E_m", "E_K", "seed",
                                         "final", "wall_seconds", "run_id"])
        return campaign_table(runs, sweep, commit, dirty)  # the runs the runner recognises as this campaign's

    def table_of_any_commit():
        try:
            runs = database.load(database.WORKING, root=root, physics_version=_physics(sweep, campaign))
        except database.ReleaseError:
            return runs_of_commits(pd.DataFrame(columns=["git_commit", "git_dirty"]))
        return runs_of_commits(runs[runs["run_id"].isin(set(campaign_table(runs, sweep, None)["run_id"]))])

    if commit is not None:
        _warn_of_other_commits(table_of_any_commit(), commit, dirty)
    show = campaign.get("progress", True)
    if campaign.get("client") is not None:
        parallel = sum(campaign["client"].nthreads().values()) or None  # the cluster's worker threads
    elif campaign.get("scheduler") is not None:
        parallel = None  # a scheduler's address: its workers are not known before the campaign connects
    else:
        workers = campaign.get("workers")
        parallel = 1 if workers == 0 else (workers or os.cpu_count() or 1)  # 0: in this process

    def say(current=None):
        if show:
            current = table() if current is None else current
            print(progress_line(sweep.name, len(current), budget, current["wall_seconds"], parallel), flush=True)

    say()
    run_campaign(sweep, root=root, **campaign)
    report.batches.append(str(getattr(sweep, "source", sweep.name)))
    tried = set()  # the points of the batch files run so far
    k = 0
    while True:
        k += 1
        path = batch_dir / f"{sweep.name}-batch{k}.toml"
        if path.exists():  # written before an interruption: run it again, stored runs are skipped
            say()
            earlier = load_sweep(path)
            run_campaign(earlier, root=root, **campaign)
            report.batches.append(str(path))
            tried |= {tuple(sorted(p.items())) for p in earlier.points}
            continue
        current = table()
        report.barrier_runs = len(current)
        say(current)
        left = budget - len(current)
        if left <= 0:
            report.ended_by = "budget"
            return report
        if max_batches is not None and k > max_batches:
            report.ended_by = "max_batches"
            return report
        if current.empty:
            # no run of the design has a mechanism and an E_m (e.g. a preset whose runs end before the front
            # reaches the barrier): nothing to place batches by
            report.ended_by = "no_outcomes"
            return report
        batch = propose_batch(current, rule, budget_left=left)
        if not batch:
            # nothing proposed at all, or nothing that fits in the budget left
            report.ended_by = "budget" if propose_batch(current, rule) else "done"
            return report
        points = _with_line_keys(proposals_as_points(batch), sweep)
        if {tuple(sorted(p.items())) for p in points} <= tried:
            # every run proposed was tried in an earlier batch and stored no outcome (it failed): stop here
            report.ended_by = "stalled"
            return report
        reasons = ", ".join(f"{p.reason} at θ/φ {p.theta_over_phi:.3g} φ {p.phi:g} S/r {p.s_over_r:g}"
                            for p in batch)
        text = sweep_text(f"{sweep.name}-batch{k}", sweep.fidelity, points, sweep.physics_version,
                          comment=f"batch {k} of the adaptive campaign {sweep.name} (designkit.acquisition):\n"
                                  f"{reasons}", reference_s_over_r=reference)
        parse_sweep(text, source=str(path))  # refuse before writing what the runner would refuse
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(text, encoding="utf-8")
        tmp.replace(path)
        run_campaign(load_sweep(path), root=root, **campaign)
        report.batches.append(str(path))
        tried |= {tuple(sorted(p.items())) for p in load_sweep(path).points}
        if len(table()) == len(current):
            # every run of the batch failed (stored as failed, skipped by later campaigns): proposing it again
            # would loop; its runs are retried only on purpose (python -m database campaign FILE --retry-failed)
            report.ended_by = "stalled"
            return report


def runs_of_commits(runs: pd.DataFrame) -> dict[tuple[str, bool], int]:
    """Runs per (git commit, work tree with changes) of a store frame."""
    dirty = runs["git_dirty"].astype(bool) if "git_dirty" in runs else pd.Series(False, index=runs.index)
    counts = pd.DataFrame({"c": runs["git_commit"].astype(str), "d": dirty}).value_counts()
    return {(str(c), bool(d)): int(n) for (c, d), n in counts.items()}


def _state(commit: str, dirty: bool | None) -> str:
    return commit[:7] + (", with changes" if dirty else "")


def _warn_of_other_commits(by_commit: dict[tuple[str, bool], int], commit: str, dirty: bool | None) -> None:
    """Warn when the store holds barrier runs of the campaign's lines at commits other than ``commit``, or from a
    work tree in another state than ``dirty`` (None: any): the run ids hash the commit and the dirty flag, so they
    do not count here and the campaign runs their points again."""
    others = {key: n for key, n in by_commit.items() if key[0] != commit or (dirty is not None and key[1] != dirty)}
    if others:
        listed = ", ".join(f"{_state(c, d)} ({n})" for (c, d), n in sorted(others.items(), key=lambda kn: -kn[1]))
        warnings.warn(f"the store holds {sum(others.values())} barrier runs of this campaign's lines at another "
                      f"commit or work-tree state ({listed}), which do not count here ({_state(commit, dirty)}): "
                      f"their points are run again. To continue a campaign, run it from a clean work tree at its "
                      f"commit (git worktree add --detach DIR COMMIT)", RuntimeWarning, stacklevel=3)


def progress_line(name: str, done: int, budget: int, wall_seconds, parallel: int | None) -> str:
    """One line of the campaign's progress: barrier runs ``done`` of the ``budget``, runs left, and the time left
    if every run left costs the mean of ``wall_seconds`` (the campaign's finished barrier runs [s]) with
    ``parallel`` runs at once, in rounds of that many (ceil(left / parallel) means; the mean, not the median,
    since the time left is a sum and the costs are heavy-tailed: the slow runs at the time limit are the ones the
    median leaves out); None, for a cluster whose workers are not known: the mean cost only; "unknown" before any
    run has finished. The undisturbed runs left are not counted (they are outside the budget)."""
    left = max(int(budget) - int(done), 0)
    walls = [float(t) for t in wall_seconds if t is not None and math.isfinite(float(t)) and float(t) > 0]
    if not walls:
        eta = "time left unknown until a run has finished"
    else:
        mean, median = statistics.fmean(walls), statistics.median(walls)
        cost = f"{mean:.0f} s a run (mean of {len(walls)}, median {median:.0f} s)"
        if parallel is None:
            eta = cost
        else:
            hours = math.ceil(left / max(int(parallel), 1)) * mean / 3600.0
            eta = f"about {hours:.1f} h left at {cost}, {max(int(parallel), 1)} at once"
    return f"campaign {name}: {done} of {budget} barrier runs done, {left} left; {eta}"


def _physics(sweep, campaign) -> int | None:
    """The physics version of the campaign's runs: the sweep's, else the provenance's, else the engine's."""
    if sweep.physics_version is not None:
        return sweep.physics_version
    prov = campaign.get("provenance")
    if prov and prov.get("physics_version") is not None:
        return int(prov["physics_version"])
    import dem
    return dem.PHYSICS_VERSION
