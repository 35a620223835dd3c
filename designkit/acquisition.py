"""Where the next runs of a campaign go: the acquisition rule of release v1's adaptive batches.

A design point is (θ/φ, φ, S/r); its runs are seeds. From the runs stored so far (the training table of
:func:`designkit.data.training_table`, or any frame with its columns) the rule proposes a batch of new runs
where the answer is least certain, and says when the campaign is done. It reads the replicates only (no
surrogate), so that what it proposes follows from the stored runs by a rule one can check by hand.

The rule (acquisition v1), with its thresholds (:class:`AcquisitionRule`):

* **Settled point**: the modal mechanism's frequency k/n over a point's n runs has a 90 % Jeffreys interval
  (the 5 % and 95 % quantiles of Beta(k + ½, n − k + ½), its upper end 1 when k = n) no wider than ``width``
  (0.5). Three of three runs agreeing is settled (width 0.44); two of three is not (0.70), nor four of six
  (0.55); five of six is (0.46), and so is six of nine (0.47).
  The campaign is done when every point is settled and no boundary below remains, or when the budget is
  spent.
* **Seeds** for an unsettled point: ``seeds_per_point`` (3) more runs, scored by its interval width.
* **Boundaries**: along S/r at fixed (θ/φ, φ), two neighbouring sampled openings whose modal letters differ
  (or have no modal letter) or whose mean E_m differ by more than ``e_m_jump`` (0.2) bracket a change of the
  answer; if they are more than ``min_gap`` (1.0) apart, their midpoint (rounded to ``resolution``, 0.5) is
  proposed with ``seeds_per_point`` runs, scored 1 + |ΔE_m| (a change of letter scores as much as E_m's whole
  range).
* **Batch**: proposals in decreasing score (ties: smaller θ/φ, φ, S/r first), each taken whole while it fits
  in ``batch_runs`` (24) and the budget left; new seeds continue a point's largest seed.

A run cut by the time limit (``final`` false) counts like any other: its letter is what the barrier did within
the preset's time limit (:mod:`designkit.data`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

__all__ = ["AcquisitionRule", "Proposal", "point_statistics", "jeffreys_interval", "propose_batch",
           "campaign_done", "proposals_as_points"]


@dataclass(frozen=True)
class AcquisitionRule:
    """Thresholds of the acquisition rule (module docstring)."""

    width: float = 0.5             # largest 90 % interval width of a settled point's modal frequency [-]
    e_m_jump: float = 0.2          # |ΔE_m| between neighbouring openings that marks a boundary [-]
    min_gap: float = 1.0           # openings closer than this in S/r are not split further [-]
    resolution: float = 0.5        # a new opening's S/r is rounded to a multiple of this [-]
    seeds_per_point: int = 3       # runs added to a point or a new opening per proposal
    batch_runs: int = 24           # runs per batch
    confidence: float = 0.90       # of the Jeffreys interval

    def __post_init__(self):
        for name, lo, hi in (("width", 0.0, 1.0), ("e_m_jump", 0.0, 1.0), ("confidence", 0.0, 1.0)):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and lo < value <= hi):
                raise ValueError(f"{name} must lie in ({lo}, {hi}], got {value!r}")
        for name in ("min_gap", "resolution"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a finite number > 0 [S/r], got {value!r}")
        for name in ("seeds_per_point", "batch_runs"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")


@dataclass(frozen=True)
class Proposal:
    """New runs at one point: ``seeds`` to run there, why, and the score that ranked it."""

    theta_over_phi: float
    phi: float
    s_over_r: float
    seeds: tuple[int, ...]
    reason: str                    # "seeds" (an unsettled point) or "boundary" (a new opening)
    score: float


def jeffreys_interval(k: int, n: int, confidence: float = 0.90) -> tuple[float, float]:
    """Equal-tailed Jeffreys interval of a frequency k/n (Beta(k + ½, n − k + ½)); (0, 1) for n = 0."""
    from scipy.stats import beta
    if n == 0:
        return 0.0, 1.0
    tail = 0.5 * (1.0 - confidence)
    lo = 0.0 if k == 0 else float(beta.ppf(tail, k + 0.5, n - k + 0.5))
    hi = 1.0 if k == n else float(beta.ppf(1.0 - tail, k + 0.5, n - k + 0.5))
    return lo, hi


def _key(theta_over_phi, phi, s_over_r) -> tuple:
    return round(float(theta_over_phi), 6), round(float(phi), 6), round(float(s_over_r), 6)


def point_statistics(table: pd.DataFrame, rule: AcquisitionRule = AcquisitionRule()) -> pd.DataFrame:
    """Per design point: runs n, the letters' counts, the modal letter (None on a tie), its frequency's
    interval and width, whether the point is settled, E_m's mean and standard deviation (and E_K's, when the
    table has an E_K column; NaN values left out), the largest seed."""
    needed = {"theta_over_phi", "phi", "s_over_r", "mechanism", "E_m", "seed"}
    missing = needed - set(table.columns)
    if missing:
        raise ValueError(f"table lacks the columns {sorted(missing)}")
    rows = []
    groups = {}
    for r in table.itertuples(index=False):
        groups.setdefault(_key(r.theta_over_phi, r.phi, r.s_over_r), []).append(r)
    for (t, p, s), runs in sorted(groups.items()):
        letters = [str(r.mechanism) for r in runs]
        counts = pd.Series(letters).value_counts()
        top = counts.iloc[0]
        modal = counts.index[0] if (len(counts) == 1 or counts.iloc[1] < top) else None
        lo, hi = jeffreys_interval(int(top), len(runs), rule.confidence)
        e_m = np.array([float(r.E_m) for r in runs])
        row = {"theta_over_phi": t, "phi": p, "s_over_r": s, "n": len(runs),
               "counts": dict(sorted(counts.items())), "modal": modal, "modal_frequency": top / len(runs),
               "interval": (lo, hi), "width": hi - lo, "settled": hi - lo <= rule.width,
               "E_m_mean": float(e_m.mean()), "E_m_sd": float(e_m.std(ddof=1)) if len(e_m) > 1 else math.nan,
               "max_seed": int(max(int(r.seed) for r in runs))}
        if "E_K" in table.columns:
            e_k = np.array([float(r.E_K) for r in runs])
            e_k = e_k[np.isfinite(e_k)]
            row["E_K_n"] = len(e_k)
            row["E_K_mean"] = float(e_k.mean()) if len(e_k) else math.nan
            row["E_K_sd"] = float(e_k.std(ddof=1)) if len(e_k) > 1 else math.nan
        rows.append(row)
    return pd.DataFrame(rows)


def _boundaries(stats: pd.DataFrame, rule: AcquisitionRule) -> list[Proposal]:
    out = []
    sampled = {_key(r.theta_over_phi, r.phi, r.s_over_r) for r in stats.itertuples(index=False)}
    for (t, p), line in stats.groupby(["theta_over_phi", "phi"], sort=True):
        line = line.sort_values("s_over_r")
        pts = list(line.itertuples(index=False))
        for a, b in zip(pts, pts[1:]):
            jump = abs(b.E_m_mean - a.E_m_mean)
            letters_differ = a.modal is None or b.modal is None or a.modal != b.modal
            if not (letters_differ or jump > rule.e_m_jump):
                continue
            if b.s_over_r - a.s_over_r <= rule.min_gap:
                continue
            mid = round(0.5 * (a.s_over_r + b.s_over_r) / rule.resolution) * rule.resolution
            if not a.s_over_r < mid < b.s_over_r or _key(t, p, mid) in sampled:
                continue
            score = (1.0 if letters_differ else 0.0) + jump
            out.append(Proposal(float(t), float(p), float(mid), tuple(range(1, rule.seeds_per_point + 1)),
                                "boundary", score))
    return out


def _reseeds(stats: pd.DataFrame, rule: AcquisitionRule) -> list[Proposal]:
    return [Proposal(float(r.theta_over_phi), float(r.phi), float(r.s_over_r),
                     tuple(range(r.max_seed + 1, r.max_seed + 1 + rule.seeds_per_point)), "seeds", float(r.width))
            for r in stats.itertuples(index=False) if not r.settled]


def propose_batch(table: pd.DataFrame, rule: AcquisitionRule = AcquisitionRule(),
                  budget_left: int | None = None) -> list[Proposal]:
    """The next batch of runs by the module's rule; empty when the campaign is done or no budget is left."""
    if budget_left is not None and (isinstance(budget_left, bool) or not isinstance(budget_left, (int, np.integer))
                                    or budget_left < 0):
        raise ValueError(f"budget_left must be an integer >= 0 (runs) or None, got {budget_left!r}")
    if table.empty:
        return []
    stats = point_statistics(table, rule)
    candidates = _reseeds(stats, rule) + _boundaries(stats, rule)
    candidates.sort(key=lambda c: (-c.score, c.theta_over_phi, c.phi, c.s_over_r))
    room = rule.batch_runs if budget_left is None else min(rule.batch_runs, int(budget_left))
    batch = []
    for c in candidates:
        if len(c.seeds) <= room:
            batch.append(c)
            room -= len(c.seeds)
    return batch


def campaign_done(table: pd.DataFrame, rule: AcquisitionRule = AcquisitionRule(),
                  budget_left: int | None = None) -> bool:
    """True when the rule proposes nothing more (every point settled, no boundary left) or no budget is left."""
    if budget_left is not None and budget_left <= 0:
        return True
    stats = point_statistics(table, rule) if not table.empty else pd.DataFrame()
    return bool(not table.empty and not _reseeds(stats, rule) and not _boundaries(stats, rule))


def proposals_as_points(batch: list[Proposal]) -> list[dict]:
    """The batch as a sweep's ``[[points]]`` (θ = θ/φ · φ [deg], φ [deg], S/r, seed), one per run."""
    return [{"theta": round(p.theta_over_phi * p.phi, 6), "phi": p.phi, "s_over_r": p.s_over_r, "seed": seed}
            for p in batch for seed in p.seeds]
