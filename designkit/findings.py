"""The article's findings on the slit dam, each checked against a release with replicates by a stated rule.

Marchelli et al. (2020) and the design card (SPEC §2c, §3) state what the state diagram looks like. Release v1
has several seeds at every point, so each statement can be read as holding, shifted or failing in this engine.
The rules below were written before any run of release v1 (v0, one seed per point, had been seen: its E_K sits
near one half, the book's "Why E_K sits near one half"). They read the points' statistics
(:func:`designkit.acquisition.point_statistics`) only, no surrogate; a point's letter counts where the rule
says *settled* (its modal letter's 90 % Jeffreys interval no wider than 0.5: three of three seeds agree, five of
six), or *modal* (the letter most of its seeds give, no tie). Slopes: *steep* θ/φ > 1, as in the article.
Only points with at least three runs count (:data:`MIN_RUNS`; the design's seeds per point). Each finding is
judged per φ; the verdict over all φ is the worst of them (fails > shifted > holds), "not shown" where no φ has
the points a rule needs.

* ``order``, "with increasing S/r the mechanism goes from R through P and B to I" (article Fig. 15 at
  θ/φ = 1.17: S/r 4 R, 5 P, 6 B, 10 I): on every steep line (θ/φ, φ) no *inversion*, a settled point whose letter
  comes earlier in R, P, B, I than that of a settled point at a smaller S/r on the same line. Holds with at least
  one steep line of three settled points and no inversion; fails with any inversion.
* ``progressive_band``, "around S/r ≈ 6-7 progressive clogging dominates" (SPEC §3; the article's P is at S/r 5):
  read from modal letters, settled or not (P is a border state, rarely unanimous; a tie gives no letter). Over the
  steep lines that sample an opening in 5 <= S/r <= 8: holds when each has a P-modal point there; fails when no
  steep line has a P-modal point at any opening; shifted otherwise (P dominates somewhere, not in that band on
  every such line). Not shown for a φ without such a line.
* ``small_openings``, "S/r < 4 gives rapid clogging and full retention" (SPEC §3): every settled point with
  S/r < 4 is R with mean E_m >= 0.9: holds; shifted when all are R but some mean E_m is below 0.9; fails when
  a settled point there is not R.
* ``wide_openings``, "S/r > 9 is ineffective" (SPEC §3; Fig. 15's S/r 10 is I): per steep line with settled
  points at S/r >= 10: holds when all of them are I; shifted when those that are not I all lie below the line's
  first settled I (the threshold moved up); fails otherwise: no settled I there, or a settled point that is not I
  at a wider opening than a settled I.
* ``theta_over_phi``, "the interplay of gravity and friction is best represented by θ/φ" (article, after
  Fig. 10): at each (θ/φ, S/r) settled at the main φ (30°) and at another φ, the two *agree* when their letters
  are equal and their mean E_m differ by at most 0.10. Holds when at least 90 % of at least five such
  comparisons agree; fails below 50 %; shifted in between. Judged over all φ at once.
* ``energy_breaking``, "E_K is always very high and a weak function of the inclination, even at S/W = 0.6"
  (article, after Fig. 10): *very high* is read as a mean E_K >= 0.8 at every point, *weak* as a range of
  the mean E_K over the sampled θ/φ at each (φ, S/r) no larger than 0.15. Holds when both hold; shifted when
  the dependence is weak but the level is lower somewhere; fails when the dependence is not weak.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from .acquisition import AcquisitionRule, point_statistics
from .common import MECHANISMS

__all__ = ["Finding", "FINDINGS", "check_findings", "MAIN_PHI"]

MAIN_PHI = 30.0  # [deg] the article's φ, against which the other φ are compared
MIN_RUNS = 3  # runs a point needs to count
P_BAND = (5.0, 8.0)  # [S/r] where the progressive band is expected
SMALL_S_OVER_R = 4.0  # openings below this are "small"
WIDE_S_OVER_R = 10.0  # openings at or above this are "wide" (the design card's S/r > 9, sampled at 10)
FULL_RETENTION = 0.9  # mean E_m of "full retention" [-]
AGREE_E_M = 0.10  # largest |ΔE_m| of two points that agree [-]
VERY_HIGH_E_K = 0.8  # mean E_K of "very high" [-]
WEAK_E_K_RANGE = 0.15  # largest range of mean E_K over θ/φ of a "weak function" [-]
FINDINGS = ("order", "progressive_band", "small_openings", "wide_openings", "theta_over_phi", "energy_breaking")
_WORST = {"fails": 3, "shifted": 2, "holds": 1, "not shown": 0}


@dataclass
class Finding:
    """One finding's verdict ("holds", "shifted", "fails" or "not shown"), its statement and the evidence."""

    name: str
    statement: str
    verdict: str
    evidence: list = field(default_factory=list)  # sentences, one per φ or comparison that decided


def _rank(letter) -> int:
    return MECHANISMS.index(letter)


def _settled(stats: pd.DataFrame) -> pd.DataFrame:
    return stats[stats["settled"] & stats["modal"].notna()]


def _steep_lines(stats: pd.DataFrame):
    steep = stats[stats["theta_over_phi"] > 1.0 + 1e-9]
    for (t, p), line in steep.groupby(["theta_over_phi", "phi"]):
        yield t, p, line.sort_values("s_over_r")


def _worst(verdicts: list[str]) -> str:
    return max(verdicts, key=_WORST.get) if verdicts else "not shown"


def _order(stats):
    verdicts, evidence = [], []
    for phi, at_phi in stats.groupby("phi"):
        inversions, lines = [], 0
        for t, p, line in _steep_lines(at_phi):
            settled = _settled(line)
            lines += len(settled) >= 3
            letters = list(zip(settled["s_over_r"], settled["modal"]))
            for k, (s_a, m_a) in enumerate(letters):
                for s_b, m_b in letters[k + 1:]:
                    if _rank(m_b) < _rank(m_a):
                        inversions.append(f"θ/φ {t:.2f}: {m_a} at S/r {s_a:g} before {m_b} at S/r {s_b:g}")
        if inversions:
            verdicts.append("fails")
            evidence.append(f"φ {phi:g}: " + "; ".join(inversions))
        elif lines:
            verdicts.append("holds")
            evidence.append(f"φ {phi:g}: no inversion on {lines} steep line(s) of three or more settled points")
    return _worst(verdicts), evidence


def _progressive_band(stats):
    verdicts, evidence = [], []
    lo, hi = P_BAND
    for phi, at_phi in stats.groupby("phi"):
        where, testable = [], []
        for t, p, line in _steep_lines(at_phi):
            p_points = line[line["modal"] == "P"]["s_over_r"].tolist()
            where.append((t, p_points))
            if ((line["s_over_r"] >= lo) & (line["s_over_r"] <= hi)).any():
                testable.append(any(lo <= s <= hi for s in p_points))
        if not testable:
            continue
        if all(testable):
            verdicts.append("holds")
        elif not any(pts for _, pts in where):
            verdicts.append("fails")
        else:
            verdicts.append("shifted")
        evidence.append(f"φ {phi:g}: P modal at " + "; ".join(
            f"θ/φ {t:.2f}: " + (", ".join(f"S/r {s:g}" for s in pts) if pts else "no opening") for t, pts in where))
    return _worst(verdicts), evidence


def _small_openings(stats):
    verdicts, evidence = [], []
    for phi, at_phi in stats.groupby("phi"):
        small = _settled(at_phi[at_phi["s_over_r"] < SMALL_S_OVER_R])
        if small.empty:
            continue
        not_r = small[small["modal"] != "R"]
        low = small[(small["modal"] == "R") & (small["E_m_mean"] < FULL_RETENTION)]
        if len(not_r):
            verdicts.append("fails")
            evidence.append(f"φ {phi:g}: not R at " + ", ".join(
                f"θ/φ {r.theta_over_phi:.2f} S/r {r.s_over_r:g} ({r.modal})" for r in not_r.itertuples()))
        elif len(low):
            verdicts.append("shifted")
            evidence.append(f"φ {phi:g}: R everywhere, mean E_m below {FULL_RETENTION:g} at " + ", ".join(
                f"θ/φ {r.theta_over_phi:.2f} S/r {r.s_over_r:g} ({r.E_m_mean:.2f})" for r in low.itertuples()))
        else:
            verdicts.append("holds")
            evidence.append(f"φ {phi:g}: {len(small)} settled point(s), all R with mean E_m >= {FULL_RETENTION:g}")
    return _worst(verdicts), evidence


def _wide_openings(stats):
    verdicts, evidence = [], []
    for phi, at_phi in stats.groupby("phi"):
        for t, p, line in _steep_lines(at_phi):
            settled = _settled(line)
            wide = settled[settled["s_over_r"] >= WIDE_S_OVER_R]
            if wide.empty:
                continue
            not_i = wide[wide["modal"] != "I"]
            first_i = wide[wide["modal"] == "I"]["s_over_r"]
            others = ", ".join(f"{r.modal} at S/r {r.s_over_r:g}" for r in not_i.itertuples())
            if not_i.empty:
                verdicts.append("holds")
                evidence.append(f"φ {phi:g} θ/φ {t:.2f}: I at every settled S/r >= {WIDE_S_OVER_R:g}")
            elif first_i.empty:
                verdicts.append("fails")
                evidence.append(f"φ {phi:g} θ/φ {t:.2f}: {others}, no settled I")
            elif first_i.min() > not_i["s_over_r"].max():
                verdicts.append("shifted")
                evidence.append(f"φ {phi:g} θ/φ {t:.2f}: {others}, I from S/r {first_i.min():g}")
            else:
                verdicts.append("fails")
                evidence.append(f"φ {phi:g} θ/φ {t:.2f}: {others}, not I beyond the first settled I "
                                f"(S/r {first_i.min():g})")
    return _worst(verdicts), evidence


def _theta_over_phi(stats):
    settled = _settled(stats)
    main = {(round(r.theta_over_phi, 6), r.s_over_r): r for r in settled.itertuples() if np.isclose(r.phi, MAIN_PHI)}
    agree, disagree = 0, []
    for r in settled.itertuples():
        if np.isclose(r.phi, MAIN_PHI):
            continue
        m = main.get((round(r.theta_over_phi, 6), r.s_over_r))
        if m is None:
            continue
        if m.modal == r.modal and abs(m.E_m_mean - r.E_m_mean) <= AGREE_E_M:
            agree += 1
        else:
            disagree.append(f"θ/φ {r.theta_over_phi:.2f} S/r {r.s_over_r:g}: φ {MAIN_PHI:g} {m.modal} "
                            f"E_m {m.E_m_mean:.2f}, φ {r.phi:g} {r.modal} E_m {r.E_m_mean:.2f}")
    n = agree + len(disagree)
    if n < 5:
        return "not shown", [f"{n} comparison(s) of settled points, fewer than five"]
    share = agree / n
    verdict = "holds" if share >= 0.9 else ("fails" if share < 0.5 else "shifted")
    return verdict, [f"{agree} of {n} comparisons agree ({share:.0%})"] + disagree


def _energy_breaking(stats):
    if "E_K_mean" not in stats.columns:
        return "not shown", ["no E_K in the table"]
    e_k = stats.dropna(subset=["E_K_mean"])
    if e_k.empty:
        return "not shown", ["no point has an E_K"]
    low = e_k[e_k["E_K_mean"] < VERY_HIGH_E_K]
    ranges = [(phi, s, float(g["E_K_mean"].max() - g["E_K_mean"].min()))
              for (phi, s), g in e_k.groupby(["phi", "s_over_r"]) if len(g) >= 2]
    strong = [(phi, s, d) for phi, s, d in ranges if d > WEAK_E_K_RANGE]
    evidence = [f"mean E_K {e_k['E_K_mean'].min():.2f}-{e_k['E_K_mean'].max():.2f} over {len(e_k)} points; "
                f"{len(low)} below {VERY_HIGH_E_K:g}",
                f"largest range over θ/φ at one (φ, S/r): {max((d for *_, d in ranges), default=float('nan')):.2f}"
                f" ({len(strong)} of {len(ranges)} above {WEAK_E_K_RANGE:g})"]
    if not ranges:
        return "not shown", evidence + ["no (φ, S/r) sampled at two slopes"]
    if strong:
        return "fails", evidence
    return ("shifted" if len(low) else "holds"), evidence


_RULES = {
    "order": ("with increasing S/r the mechanism goes from R through P and B to I", _order),
    "progressive_band": ("around S/r 6-7 progressive clogging dominates", _progressive_band),
    "small_openings": ("S/r < 4 gives rapid clogging and full retention", _small_openings),
    "wide_openings": ("S/r > 9 is ineffective", _wide_openings),
    "theta_over_phi": ("theta/phi represents the interplay of gravity and friction (outcomes collapse across phi)",
                       _theta_over_phi),
    "energy_breaking": ("E_K is always very high and a weak function of the inclination", _energy_breaking),
}


def check_findings(table: pd.DataFrame, rule: AcquisitionRule = AcquisitionRule()) -> list[Finding]:
    """Each of :data:`FINDINGS` judged on ``table`` (barrier runs with columns theta_over_phi, phi, s_over_r,
    mechanism, E_m, E_K, seed; e.g. :func:`designkit.adaptive.campaign_table`) by the module's rules."""
    stats = point_statistics(table, rule)
    if not stats.empty:
        stats = stats[stats["n"] >= MIN_RUNS]
    out = []
    for name in FINDINGS:
        statement, judge = _RULES[name]
        verdict, evidence = (judge(stats) if not stats.empty
                             else ("not shown", [f"no point has {MIN_RUNS} runs or more"]))
        out.append(Finding(name, statement, verdict, evidence))
    return out
