"""``recommend_slit``: a band of slit widths S for a boulder radius, a slope and a material.

The article's scale is the grain radius: its state diagram is in S/r. A designer sets r to r*, the radius of
the smallest boulder the barrier must control, so that S = (S/r) · r*. The surrogates are scanned along S/r
(step ``S_OVER_R_STEP``) over the openings the release sampled at that slope, and the band is the
contiguous range of S/r that meets the objective:

``"full_retention"`` (article: "a small S/r* should be chosen, guaranteeing clogging with rapid
    characteristics"): the openings from the narrowest sampled one up to the widest whose probability of
    rapid clogging R is at least ``threshold``.
``"progressive"`` (energy breaking and filtering with a limited retained volume; the article's 6–7, or 6–8
    in its conclusions): the contiguous range where progressive clogging P is at least ``threshold``; failing
    that, where P is the most probable mechanism (with a warning giving its probability); failing that, where
    delayed clogging (P or B) is at least ``threshold`` and the predicted E_m is at least ``HOLDING_E_M``,
    with a warning that it is bidimensional rather than progressive; failing that, the opening of highest
    P(P), with a warning. Where several ranges qualify, the one of largest summed probability is chosen.
    The E_m condition keeps out the late, low arches that form at wide slits on steep slopes: the mechanism
    rule files them as B although they hold back a few per cent of the mass (the book's validation chapter),
    and such an opening does not break the flow.

E_m and E_K are given at the centre of the band with a 90 % interval, mean ± 1.645 σ with the regressors' σ
calibrated so that such intervals hold 90 % of the release's runs in leave-one-slope-out cross-validation
(:class:`designkit.surrogate.Surrogate`), E_m clipped to [0, 1], E_K to at most 1. ``mechanism`` is the
most probable mechanism averaged over the band and ``probability`` that average.

A query outside the sampled region (:mod:`designkit.region`) is not extrapolated: ``on_outside="simulate"``
runs the DEM sweep it needs (every S/r of ``s_over_r_values``, default those of the nearest sampled slope, at
the caller's ``fidelity``) with the campaign runner, stores the runs, makes a new release of the store,
refits and answers with ``source="dem"``; ``on_outside="raise"`` raises :class:`OutsideSampledRegion`.
"""

from __future__ import annotations

import math
import sys
from dataclasses import asdict, dataclass

import numpy as np

import database
from database.release import list_releases
from dem.constitutive import max_repose_angle

from .models import MECHANISMS, Z90
from .surrogate import load_surrogate

__all__ = ["Recommendation", "OutsideSampledRegion", "recommend_slit", "OBJECTIVES", "S_OVER_R_STEP"]

OBJECTIVES = ("full_retention", "progressive")
ON_OUTSIDE = ("simulate", "raise")
S_OVER_R_STEP = 0.1
HOLDING_E_M = 0.5  # least predicted E_m of a bidimensional-clogging band (progressive objective, fallback)
GENTLE_SLOPE = 0.5  # theta/phi below which the mass halts on the slope by itself (article, gentle slopes)


class OutsideSampledRegion(ValueError):
    """The query lies outside the region the release sampled; ``reasons`` says which coordinate and by how much."""

    def __init__(self, message: str, reasons: tuple[str, ...] = ()):
        super().__init__(message)
        self.reasons = reasons


@dataclass(frozen=True)
class Recommendation:
    """A recommended band of slit widths.

    r_star [m], theta [deg], phi [deg], objective: the query.
    s_min, s_max [m]: the band of slit widths S; s_over_r_min, s_over_r_max [-]: the same over r*.
    mechanism (str): most probable clogging mechanism over the band (R, P, B, I); probability (float): its
        probability averaged over the band.
    E_m, E_K [-]: retention and energy-breaking efficiency at the band centre; E_m_interval, E_K_interval:
        calibrated 90 % intervals (module docstring).
    source (str): "surrogate" (answered by the models of a shipped or earlier release) or "dem" (fresh DEM
        runs were made for this query first).
    release (str): the database release the answer comes from.
    warnings (tuple[str, ...]): caveats the designer must read.
    """

    r_star: float
    theta: float
    phi: float
    objective: str
    s_min: float
    s_max: float
    s_over_r_min: float
    s_over_r_max: float
    mechanism: str
    probability: float
    E_m: float
    E_m_interval: tuple[float, float]
    E_K: float
    E_K_interval: tuple[float, float]
    source: str
    release: str
    warnings: tuple[str, ...]

    def to_dict(self) -> dict:
        """Plain dict (tuples as lists), for JSON."""
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self).items()}


def _check_inputs(r_star, theta, phi, objective, on_outside):
    for name, value in (("r_star", r_star), ("theta", theta), ("phi", phi)):
        if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
            raise ValueError(f"{name} must be a number, got {value!r}")
        if math.isnan(value):
            raise ValueError(f"{name} must be a number, got NaN")
    if not (r_star > 0.0 and math.isfinite(r_star)):
        raise ValueError(f"r_star must be a finite radius > 0 m, got {r_star}")
    if not 0.0 < theta < 90.0:
        raise ValueError(f"theta must lie in (0, 90) degrees, got {theta}")
    phi_max = max_repose_angle()
    if not 0.0 < phi <= phi_max:
        raise ValueError(f"phi must lie in (0, {phi_max:.2f}] degrees (the angles of repose the contact law's "
                         f"friction reaches, article Eq. 6), got {phi}")
    if objective not in OBJECTIVES:
        raise ValueError(f"objective must be one of {OBJECTIVES}, got {objective!r}")
    if on_outside not in ON_OUTSIDE:
        raise ValueError(f"on_outside must be one of {ON_OUTSIDE}, got {on_outside!r}")


def _runs_of(mask: np.ndarray) -> list[tuple[int, int]]:
    """Contiguous runs [i, j] (inclusive) where mask is True."""
    runs, start = [], None
    for i, flag in enumerate(mask):
        if flag and start is None:
            start = i
        if not flag and start is not None:
            runs.append((start, i - 1))
            start = None
    if start is not None:
        runs.append((start, len(mask) - 1))
    return runs


def _band(objective: str, proba: np.ndarray, threshold: float,
          E_m: np.ndarray | None = None) -> tuple[int, int, list[str]]:
    """Indices [i, j] of the band along the scanned openings, and the notes that qualify it.

    proba: (n, 4) mechanism probabilities (order MECHANISMS) along the scan; E_m: (n,) predicted retention
    efficiency along the scan (the progressive objective's fallback to B needs it; None: no E_m condition).
    """
    notes = []
    p = {m: proba[:, k] for k, m in enumerate(MECHANISMS)}
    if objective == "full_retention":
        feasible = p["R"] >= threshold
        if not feasible[0]:
            notes.append(f"no sampled opening clogs rapidly with probability >= {threshold:g}; the band is the "
                         f"narrowest sampled opening, where P(R) = {p['R'][0]:.2f}")
            return 0, 0, notes
        return 0, _runs_of(feasible)[0][1], notes
    target = p["P"]
    feasible = target >= threshold
    if not feasible.any():
        # progressive clogging may still be the most likely outcome, only less certain than asked
        feasible = np.argmax(proba, axis=1) == MECHANISMS.index("P")
        if feasible.any():
            notes.append(f"progressive clogging (P) is the most probable mechanism in this band, but with "
                         f"probability {target[feasible].max():.2f} at most, under the threshold {threshold:g}")
    if not feasible.any():
        target = p["P"] + p["B"]
        holds = np.ones(len(target), dtype=bool) if E_m is None else np.asarray(E_m) >= HOLDING_E_M
        feasible = (target >= threshold) & holds
        if not feasible.any():
            k = int(np.argmax(p["P"]))
            held = "" if E_m is None else f" and holds back E_m >= {HOLDING_E_M:g}"
            notes.append(f"no sampled opening clogs with delay (P or B) with probability >= {threshold:g}{held}; "
                         f"the band is the opening of highest P(P) = {p['P'][k]:.2f}")
            return k, k, notes
        notes.append("the surrogate predicts bidimensional (B) rather than progressive (P) clogging in this band: "
                     "delayed clogging by a single-layer arch, with a lower retention than progressive clogging")
    runs = _runs_of(feasible)
    i, j = max(runs, key=lambda ij: target[ij[0]:ij[1] + 1].sum())
    return i, j, notes


def _interval(mean: float, std: float, lo: float | None, hi: float | None) -> tuple[float, float]:
    a, b = mean - Z90 * std, mean + Z90 * std
    if lo is not None:
        a, b = max(a, lo), max(b, lo)
    if hi is not None:
        a, b = min(a, hi), min(b, hi)
    return float(a), float(b)


def _announce(theta, phi, s_over_r_values, seeds, fidelity, base_release, nearest, root) -> None:
    """Say on stderr what the fresh DEM runs are and what the same runs cost at the nearest sampled slope."""
    runs = database.load(base_release, root=root)
    at = np.isclose(runs["theta"] / runs["phi"], nearest[0]) & np.isclose(runs["phi"], nearest[1])
    same = at & (runs["no_barrier"].astype(bool) | runs["s_over_r"].isin([float(v) for v in s_over_r_values]))
    # one run per opening and one undisturbed run (a release may hold several, from several engine commits)
    kind = runs.loc[same].assign(key=lambda r: np.where(r["no_barrier"].astype(bool), -1.0, r["s_over_r"]))
    cost = float(kind.groupby("key")["wall_seconds"].median().sum()) * len(seeds)
    priced = int(kind.loc[kind["key"] >= 0, "key"].nunique())
    fidelities = ", ".join(sorted(set(runs.loc[same, "fidelity"].astype(str)))) or "-"
    print(f"recommend_slit: theta = {theta:g} deg, phi = {phi:g} deg is outside the region release "
          f"{base_release!r} sampled; running {len(s_over_r_values) * len(seeds)} barrier runs (S/r "
          f"{', '.join(f'{float(v):g}' for v in s_over_r_values)}; seeds {', '.join(map(str, seeds))}) and their "
          f"undisturbed runs at fidelity {fidelity!r}. The same runs at the nearest sampled slope (theta/phi = "
          f"{nearest[0]:.3g}, phi = {nearest[1]:g} deg; fidelity {fidelities}; {priced} of the "
          f"{len(s_over_r_values)} openings sampled there) took {cost / 3600:.2g} core-hours. "
          f"Each run is stored as it finishes, and asking again after an interruption skips the stored ones; "
          f"on_outside='raise' refuses instead.",
          file=sys.stderr, flush=True)


def _simulate(theta, phi, s_over_r_values, *, fidelity, seeds, root, workers, progress, base_release,
              nearest) -> str:
    """Run the sweep at (theta, phi), store it, and release ``base_release``'s runs with the fresh ones; return
    the new release's name. ``nearest``: the nearest sampled (θ/φ, φ), for the announcement when ``progress``.

    Raises ReleaseError, before any run, if ``base_release`` is of another physics version than the engine
    (its runs and the fresh ones could not form one release).
    """
    from database.campaign import run_campaign
    from database.sweep import Sweep
    from dem import PHYSICS_VERSION

    store = database.Store(root)
    manifests = {m["name"]: m for m in list_releases(store.root)}
    base = manifests[base_release]
    if int(base["physics_version"]) != PHYSICS_VERSION:
        raise database.ReleaseError(
            f"release {base_release!r} holds runs of physics version {base['physics_version']}, the engine makes "
            f"version {PHYSICS_VERSION}: fresh runs could not join it; answer from a release of version "
            f"{PHYSICS_VERSION} (release=...) or regenerate {base_release!r}'s campaign with this engine")
    # every opening with every seed, in the order of a [grid] of these values
    points = [{"theta": float(theta), "phi": float(phi), "s_over_r": float(s), "seed": int(seed)}
              for s in s_over_r_values for seed in seeds]
    sweep = Sweep(name=f"recommend-theta{theta:g}-phi{phi:g}", fidelity=fidelity, points=points,
                  source="recommend_slit")
    if progress:
        _announce(theta, phi, s_over_r_values, seeds, fidelity, base_release, nearest, root)
    report = run_campaign(sweep, root=root, workers=workers, progress=progress)
    k = 1
    while f"{base_release}-dem{k}" in manifests:
        k += 1
    name = f"{base_release}-dem{k}"
    # the base release as it was, and the fresh runs: not every run the store holds (runs of other campaigns,
    # longer reruns of the base release's points) that would change the answers at the points already sampled
    run_ids = [r["run_id"] for r in base["runs"]] + list(report.ok_run_ids)
    database.create_release(store, name, run_ids=run_ids,
                            note=f"{base_release} and DEM runs made by recommend_slit at theta = {theta:g} deg, "
                                 f"phi = {phi:g} deg, fidelity {fidelity} ({report.summary()})")
    return name


def recommend_slit(r_star: float, theta: float, phi: float, *, objective: str = "progressive",
                   on_outside: str = "simulate", threshold: float = 0.5, release: str | None = None,
                   root=None, fidelity: str = "quick", s_over_r_values=None, seeds=(1,),
                   workers: int | None = None, progress: bool = True) -> Recommendation:
    """Recommended band of slit widths S [m] for boulders of radius ``r_star`` and larger.

    r_star (float): radius of the smallest boulder to control [m], > 0.
    theta (float): channel slope [deg], in (0, 90); phi (float): angle of repose of the material [deg], in
        (0, 35.95] (:func:`dem.constitutive.max_repose_angle`, the largest the contact law's friction reaches).
    objective (str): "full_retention" or "progressive" (module docstring).
    on_outside (str): "simulate" (fresh DEM runs, then answer) or "raise" (:class:`OutsideSampledRegion`).
    threshold (float): probability a mechanism needs over the band, in (0, 1).
    release (str | None): database release to answer from (newest when None).
    root: store folder (default: the shipped store).
    fidelity (str): DEM preset of fresh runs (dem.scenes.presets); s_over_r_values: their openings
        (default: those sampled at the nearest slope); seeds: their lattice seeds; workers: their process
        pool size (default one per CPU; 0 runs in this process); progress (bool): progress bar of fresh runs.

    Raises ValueError naming the argument for invalid input, OutsideSampledRegion with ``on_outside="raise"``.
    """
    _check_inputs(r_star, theta, phi, objective, on_outside)
    if not 0.0 < threshold < 1.0:
        raise ValueError(f"threshold must lie in (0, 1), got {threshold}")
    surrogate = load_surrogate(release, root=root)
    theta_over_phi = theta / phi
    check = surrogate.region.check(theta_over_phi, phi)
    source = "surrogate"
    if not check.inside:
        message = (f"(theta/phi = {theta_over_phi:.3g}, phi = {phi:g} deg) lies outside the region sampled by "
                   f"release {surrogate.release!r}: " + "; ".join(check.reasons))
        if on_outside == "raise":
            raise OutsideSampledRegion(message, check.reasons)
        if s_over_r_values is None:
            s_over_r_values = surrogate.region.s_over_r_values(*check.nearest)
        new_release = _simulate(theta, phi, s_over_r_values, fidelity=fidelity, seeds=seeds, root=root,
                                workers=workers, progress=progress, base_release=surrogate.release,
                                nearest=check.nearest)
        surrogate = load_surrogate(new_release, root=root)
        check = surrogate.region.check(theta_over_phi, phi)
        if not check.inside:
            raise OutsideSampledRegion(f"the fresh DEM runs left no usable run at theta = {theta:g} deg, "
                                       f"phi = {phi:g} deg: " + "; ".join(check.reasons), check.reasons)
        source = "dem"

    sampled = surrogate.region.s_over_r_values(theta_over_phi, phi)
    lo, hi = float(sampled.min()), float(sampled.max())
    grid = np.round(np.arange(lo, hi + 0.5 * S_OVER_R_STEP, S_OVER_R_STEP), 10)
    pred = surrogate.predict(theta_over_phi, phi, grid)
    i, j, notes = _band(objective, pred["proba"], threshold, pred["E_m"])
    mean_proba = pred["proba"][i:j + 1].mean(axis=0)
    k = int(np.argmax(mean_proba))
    centre = 0.5 * (grid[i] + grid[j])
    at_centre = surrogate.predict(theta_over_phi, phi, [centre])
    E_m, E_m_std = float(np.clip(at_centre["E_m"][0], 0.0, 1.0)), float(at_centre["E_m_std"][0])
    E_K, E_K_std = float(min(at_centre["E_K"][0], 1.0)), float(at_centre["E_K_std"][0])

    warn = list(notes)
    if theta_over_phi < GENTLE_SLOPE:
        warn.append(f"theta is well below phi (theta/phi = {theta_over_phi:.2f} < {GENTLE_SLOPE}): the mass comes "
                    f"to rest on the slope by itself, so the opening changes little (article, gentle slopes)")
    if i == 0 and objective != "full_retention":
        warn.append(f"the band reaches the narrowest sampled opening S/r = {lo:g}; narrower ones were not sampled")
    if j == len(grid) - 1:
        warn.append(f"the band reaches the widest sampled opening S/r = {hi:g}; wider ones were not sampled")
    if "development" in surrogate.note.lower():
        warn.append(f"release {surrogate.release!r} is a development release; its note: {surrogate.note}")
    fidelities = sorted(set(surrogate.table["fidelity"]))
    if fidelities != ["paper"]:
        warn.append(f"the runs behind this answer are at fidelity {', '.join(fidelities)}, not the article's; "
                    f"see the book's fidelity chapter for what that changes")
    return Recommendation(
        r_star=float(r_star), theta=float(theta), phi=float(phi), objective=objective,
        s_min=float(grid[i] * r_star), s_max=float(grid[j] * r_star),
        s_over_r_min=float(grid[i]), s_over_r_max=float(grid[j]),
        mechanism=MECHANISMS[k], probability=float(mean_proba[k]),
        E_m=E_m, E_m_interval=_interval(E_m, E_m_std, 0.0, 1.0),
        E_K=E_K, E_K_interval=_interval(E_K, E_K_std, None, 1.0),
        source=source, release=surrogate.release, warnings=tuple(warn))
