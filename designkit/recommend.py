"""``recommend_slit``: a band of slit widths S for a boulder radius, a slope and a material.

The article's scale is the grain radius: its state diagram is in S/r. A designer sets r to r*, the radius of
the smallest boulder the barrier must control, so that S = (S/r) · r*. The surrogates are scanned along S/r
(step ``S_OVER_R_STEP``) over the openings the release sampled at that slope, and the band is the
contiguous range of S/r that meets the objective (:func:`select_band`, a function of the scanned S/r, the
mechanism probabilities and E_m alone; its ``rule`` names the rule that set the band, one of
:data:`BAND_RULES`):

``"full_retention"`` (article: "a small S/r* should be chosen, guaranteeing clogging with rapid
    characteristics"): rule ``"as_asked"``, the openings from the narrowest sampled one to the end of the
    contiguous range, starting there, where the probability of rapid clogging R is at least ``threshold``;
    failing that at the narrowest opening, rule ``"narrowest_opening"``: that opening alone, with a warning.
``"progressive"`` (energy breaking and filtering with a limited retained volume; the article's 6–7, or 6–8
    in its conclusions): rule ``"as_asked"``, the contiguous range where progressive clogging P is at least
    ``threshold``; failing that, rule ``"p_most_probable"``, where P is the most probable mechanism (no other
    more probable; a tie counts), with a warning giving its largest probability in the band; failing that,
    rule ``"delayed_clogging"``, where delayed clogging (P or B) is at least ``threshold`` and the predicted
    E_m is at least ``HOLDING_E_M``, with a warning that it is bidimensional rather than progressive; failing
    that, rule ``"highest_p"``, the opening of highest P(P) (the narrowest on a tie), with a warning. Where
    several ranges qualify, the one of largest summed probability is chosen (the narrower on a tie). The E_m
    condition keeps out the late, low arches that form at wide slits on steep slopes: the mechanism rule
    files them as B although they hold back a few per cent of the mass (the book's validation chapter), and
    such an opening does not break the flow.

Probabilities exactly at ``threshold`` meet it. A band that reaches the narrowest (progressive objective) or
the widest scanned opening says so in a warning: the mechanism beyond it was not sampled.

E_m and E_K are given at the centre of the band with a 90 % interval, mean ± 1.645 σ with the regressors' σ
calibrated so that such intervals hold 90 % of the release's runs in leave-one-slope-out cross-validation
(:class:`designkit.surrogate.Surrogate`), E_m clipped to [0, 1], E_K to at most 1. ``mechanism`` is the
most probable mechanism averaged over the band and ``probability`` that average.

Where the answer comes from (:mod:`designkit.stores`): by default from the newest release of the shipped
store (``origin="shipped"``); from another store when ``root`` names one, or from a release of the user store
when ``release`` names it (``origin="user"``, with a warning saying so). A query outside the sampled region
is not extrapolated: ``on_outside="simulate"`` runs the DEM sweep it needs (every S/r of
``s_over_r_values``, default those of the nearest sampled slope, at the caller's ``fidelity``, one of
:data:`FRESH_RUN_FIDELITIES`) with the campaign runner in a user store (``root``, or the default user store
when the answer came from the shipped store, never the shipped store itself), makes a fresh-run release there
of the answering release's runs and the fresh ones, refits and answers with ``source="dem"`` and
``origin="user"``; that release is never the default of another query. ``on_outside="raise"`` raises
:class:`OutsideSampledRegion`. Fresh runs are stored as each ends, and each keeps its checkpoints in the user
store's ``designkit-work`` folder until it is stored, so Ctrl-C (:class:`FreshRunsInterrupted`) loses no
finished run, and asking again skips the stored runs and continues the interrupted ones from their last
checkpoint.
"""

from __future__ import annotations

import math
import numbers
import shutil
import sys
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

import database
from database.release import list_releases
from database.sweep import INT64_MAX
from dem.constitutive import friction_from_repose_angle, max_repose_angle

from .models import MECHANISMS, Z90
from .stores import (FRESH_RUN_NOTE, WORK_DIR, Located, check_release_name, check_root, copy_release_parts,
                     is_fresh_run_release, locate, shipped_root, user_store_root)
from .surrogate import load_surrogate

__all__ = ["Recommendation", "OutsideSampledRegion", "FreshRunsInterrupted", "recommend_slit", "select_band",
           "Band", "caveats", "OBJECTIVES", "BAND_RULES", "S_OVER_R_STEP", "FRESH_RUN_FIDELITIES", "R_STAR_RANGE"]

OBJECTIVES = ("full_retention", "progressive")
ON_OUTSIDE = ("simulate", "raise")
BAND_RULES = ("as_asked", "narrowest_opening", "p_most_probable", "delayed_clogging", "highest_p")
S_OVER_R_STEP = 0.1
HOLDING_E_M = 0.5  # least predicted E_m of a bidimensional-clogging band (progressive objective, fallback)
GENTLE_SLOPE = 0.5  # theta/phi below which the mass halts on the slope by itself (article, gentle slopes)
# the slit-dam presets the speed-versus-accuracy study accepted for design data (dem/scenes/presets.py,
# benchmarks/fidelity_study.py); "tiny" and "smoke" only check the pipeline and are meaningless as physics
FRESH_RUN_FIDELITIES = ("quick", "standard", "paper")
# r* [m]: from gravel (below a centimetre interstitial fluid and cohesion, which the dry DEM leaves out,
# matter) to a boulder 20 m across, larger than any a debris flow is known to carry
R_STAR_RANGE = (0.01, 10.0)


class OutsideSampledRegion(ValueError):
    """The query lies outside the region the release sampled; ``reasons`` says which coordinate and by how much."""

    def __init__(self, message: str, reasons: tuple[str, ...] = ()):
        super().__init__(message)
        self.reasons = reasons


class FreshRunsInterrupted(KeyboardInterrupt):
    """Ctrl-C while fresh DEM runs were being made. ``store``: the user store holding the runs that finished;
    ``work_dir``: where the interrupted runs keep their checkpoints; ``finished`` of ``planned`` runs are
    stored. Asking the same question again resumes."""

    def __init__(self, message: str, *, store: Path, work_dir: Path, finished: int, planned: int):
        super().__init__(message)
        self.store, self.work_dir, self.finished, self.planned = store, work_dir, finished, planned


@dataclass(frozen=True)
class Recommendation:
    """A recommended band of slit widths.

    r_star [m], theta [deg], phi [deg], objective: the query.
    s_min, s_max [m]: the band of slit widths S; s_over_r_min, s_over_r_max [-]: the same over r*.
    mechanism (str): most probable clogging mechanism over the band (R, P, B, I); probability (float): its
        probability averaged over the band.
    E_m, E_K [-]: retention and energy-breaking efficiency at the band centre; E_m_interval, E_K_interval:
        calibrated 90 % intervals (module docstring).
    source (str): "surrogate" (answered by the models of an existing release) or "dem" (fresh DEM runs were
        made for this query first).
    release (str): the database release the answer comes from.
    warnings (tuple[str, ...]): caveats the designer must read; an answer from a user store says so here.
    origin (str): "shipped" (the release is the repository's shipped data) or "user" (a release of a user
        store: the user's own runs, or the fresh runs of this or an earlier query).
    store (str): the store folder the release was read from.
    band_rule (str): the rule of :func:`select_band` that set the band, one of :data:`BAND_RULES`.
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
    origin: str = "shipped"
    store: str = ""
    band_rule: str = "as_asked"

    def to_dict(self) -> dict:
        """Plain dict (tuples as lists), for JSON."""
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self).items()}


# -- input checks -------------------------------------------------------------------------------------------------


def _interval_text(low, high, low_open, high_open) -> str:
    return f"{'(' if low_open else '['}{low:.4g}, {high:.4g}{')' if high_open else ']'}"


def _check_number(name: str, value, low: float, high: float, *, low_open: bool = False, high_open: bool = False,
                  unit: str = "", why: str = "") -> float:
    """``value`` as a float, or ValueError naming ``name`` and its range (finite, within [low, high] with the
    given open ends)."""
    span = f"{_interval_text(low, high, low_open, high_open)}{' ' + unit if unit else ''}{why}"
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name} must be a number in {span}, got {value!r:.80}")
    try:
        v = float(value)
    except OverflowError:  # an integer beyond the float range, 10**400 say
        raise ValueError(f"{name} must lie in {span}, got an integer of {len(str(abs(int(value))))} "
                         f"digits") from None
    if math.isnan(v):
        raise ValueError(f"{name} must be a number in {span}, got NaN")
    if (not math.isfinite(v) or v < low or v > high or (low_open and v == low) or (high_open and v == high)):
        raise ValueError(f"{name} must lie in {span}, got {value!r}")
    return v


def _check_inputs(r_star, theta, phi, objective, on_outside, threshold, fidelity, s_over_r_values, seeds, workers,
                  progress, release, root) -> tuple[tuple | None, tuple]:
    """Raise ValueError naming the first invalid argument; return ``s_over_r_values`` (None or a tuple) and
    ``seeds`` (a tuple), each read once (an iterator is consumed here)."""
    _check_number("r_star", r_star, *R_STAR_RANGE, unit="m",
                  why=" (the radius of the smallest boulder to control: gravel to a boulder 20 m across)")
    theta_value = _check_number("theta", theta, 0.0, 90.0, high_open=True, unit="degrees")
    phi_max = max_repose_angle()
    phi_value = _check_number("phi", phi, 0.0, phi_max, low_open=True, unit="degrees",
                              why=" (the angles of repose the contact law's friction reaches, article Eq. 6)")
    if not math.isfinite(theta_value / phi_value):
        raise ValueError(f"phi = {phi_value!r} degrees is too small for theta = {theta_value:g} degrees: theta/phi, "
                         f"the coordinate the surrogates answer in, overflows to infinity")
    if min(friction_from_repose_angle(phi_value)) == 0.0:
        raise ValueError(f"phi = {phi_value!r} degrees is too small: the friction Eq. 6 derives from it underflows to "
                         f"0, a frictionless material rather than one of this angle of repose")
    if not isinstance(objective, str) or objective not in OBJECTIVES:
        raise ValueError(f"objective must be one of {OBJECTIVES}, got {objective!r}")
    if not isinstance(on_outside, str) or on_outside not in ON_OUTSIDE:
        raise ValueError(f"on_outside must be one of {ON_OUTSIDE}, got {on_outside!r}")
    _check_number("threshold", threshold, 0.0, 1.0, low_open=True, high_open=True,
                  why=" (the probability a mechanism needs over the band)")
    if not isinstance(fidelity, str) or fidelity not in FRESH_RUN_FIDELITIES:
        raise ValueError(f"fidelity must be one of {FRESH_RUN_FIDELITIES} (the presets the fidelity study accepted; "
                         f"'tiny' and 'smoke' only check the pipeline and are meaningless as physics), got "
                         f"{fidelity!r}")
    if s_over_r_values is not None:
        if isinstance(s_over_r_values, (str, bytes)) or not hasattr(s_over_r_values, "__iter__"):
            raise ValueError(f"s_over_r_values must be a sequence of openings S/r > 0 or None, got "
                             f"{s_over_r_values!r}")
        s_over_r_values = tuple(s_over_r_values)
        if not s_over_r_values:
            raise ValueError("s_over_r_values must hold at least one opening S/r > 0 (or be None)")
        for v in s_over_r_values:
            _check_number("s_over_r_values", v, 0.0, math.inf, low_open=True, high_open=True,
                          why=" (each a slit opening over the grain radius)")
    if isinstance(seeds, (str, bytes)) or not hasattr(seeds, "__iter__"):
        raise ValueError(f"seeds must be a sequence of integers >= 0, got {seeds!r:.80}")
    seeds = tuple(seeds)
    if not seeds or any(isinstance(s, bool) or not isinstance(s, numbers.Integral) or not 0 <= s <= INT64_MAX
                        for s in seeds):
        raise ValueError(f"seeds must be a non-empty sequence of integers >= 0 (at most {INT64_MAX}, the largest "
                         f"the store keeps), got {seeds!r:.80}")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, numbers.Integral)
                                or workers < 0):
        raise ValueError(f"workers must be an integer >= 0 (0 runs in this process) or None (one per CPU), got "
                         f"{workers!r}")
    if not isinstance(progress, bool):
        raise ValueError(f"progress must be True or False, got {progress!r:.80}")
    check_release_name(release)
    check_root(root)
    return s_over_r_values, seeds


# -- the band -----------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Band:
    """Outcome of :func:`select_band`: indices ``i``..``j`` (inclusive) into the scanned openings, the band
    ``s_over_r_min``..``s_over_r_max`` [-], the ``rule`` that set it (:data:`BAND_RULES`) and the ``notes``
    that qualify it (fallbacks, band edges)."""

    i: int
    j: int
    s_over_r_min: float
    s_over_r_max: float
    rule: str
    notes: tuple[str, ...]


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


def _best_run(feasible: np.ndarray, target: np.ndarray) -> tuple[int, int]:
    """The contiguous run of ``feasible`` of largest summed ``target`` (the first, i.e. narrower, on a tie)."""
    runs = _runs_of(feasible)
    sums = [float(target[i:j + 1].sum()) for i, j in runs]
    return runs[int(np.argmax(sums))]


def _check_scan(s_over_r, proba, E_m):
    s = np.asarray(s_over_r, dtype=float)
    if s.ndim != 1 or len(s) == 0 or not np.all(np.isfinite(s)) or np.any(np.diff(s) <= 0):
        raise ValueError(f"s_over_r must be a non-empty 1-d array of finite, increasing openings, got {s_over_r!r}")
    p = np.asarray(proba, dtype=float)
    if (p.shape != (len(s), len(MECHANISMS)) or not np.all(np.isfinite(p)) or p.min() < -1e-9
            or p.max() > 1 + 1e-9):
        raise ValueError(f"proba must be an array of shape ({len(s)}, {len(MECHANISMS)}) of probabilities in [0, 1] "
                         f"(columns {', '.join(MECHANISMS)}), got shape {p.shape}")
    if E_m is not None:
        E_m = np.asarray(E_m, dtype=float)
        if E_m.shape != (len(s),) or not np.all(np.isfinite(E_m)):
            raise ValueError(f"E_m must be None or a finite array of shape ({len(s)},), got shape {E_m.shape}")
    return s, p, E_m


def select_band(objective: str, s_over_r, proba, threshold: float = 0.5, E_m=None) -> Band:
    """The band of the scanned openings ``s_over_r`` (increasing) that meets ``objective`` (module docstring).

    proba: (n, 4) mechanism probabilities along the scan, columns in the order of MECHANISMS (R, P, B, I);
    threshold: the probability a mechanism needs, in (0, 1); E_m: (n,) predicted retention efficiency along
    the scan (the progressive objective's fallback to delayed clogging needs it; None: no E_m condition).
    A function of its arguments alone.
    """
    if not isinstance(objective, str) or objective not in OBJECTIVES:
        raise ValueError(f"objective must be one of {OBJECTIVES}, got {objective!r}")
    threshold = _check_number("threshold", threshold, 0.0, 1.0, low_open=True, high_open=True)
    s, proba, E_m = _check_scan(s_over_r, proba, E_m)
    notes = []
    p = {m: proba[:, k] for k, m in enumerate(MECHANISMS)}
    if objective == "full_retention":
        feasible = p["R"] >= threshold
        if feasible[0]:
            i, j = 0, _runs_of(feasible)[0][1]
            rule = "as_asked"
        else:
            i = j = 0
            rule = "narrowest_opening"
            if feasible.any():
                k = int(np.argmax(feasible))
                notes.append(f"rapid clogging (R) has probability {p['R'][0]:.2f} < {threshold:g} at the narrowest "
                             f"sampled opening, the band; it reaches {threshold:g} only at wider openings (from S/r = "
                             f"{s[k]:g}), which the band leaves out: the surrogate is not monotone there")
            else:
                notes.append(f"no sampled opening clogs rapidly with probability >= {threshold:g}; the band is the "
                             f"narrowest sampled opening, where P(R) = {p['R'][0]:.2f}")
    else:
        rule = "as_asked"
        target = p["P"]
        feasible = target >= threshold
        if not feasible.any():
            # progressive clogging may still be the most likely outcome, only less certain than asked
            others = np.delete(proba, MECHANISMS.index("P"), axis=1).max(axis=1)
            feasible = p["P"] >= others
            rule = "p_most_probable"
        if not feasible.any():
            target = p["P"] + p["B"]
            holds = np.ones(len(target), dtype=bool) if E_m is None else E_m >= HOLDING_E_M
            feasible = (target >= threshold) & holds
            rule = "delayed_clogging"
        if feasible.any():
            i, j = _best_run(feasible, target)
            if rule == "p_most_probable":
                notes.append(f"progressive clogging (P) is the most probable mechanism in this band, but with "
                             f"probability {p['P'][i:j + 1].max():.2f} at most, under the threshold {threshold:g}")
            elif rule == "delayed_clogging":
                notes.append("the surrogate predicts bidimensional (B) rather than progressive (P) clogging in this "
                             "band: delayed clogging by a single-layer arch, with a lower retention than "
                             "progressive clogging")
        else:
            i = j = int(np.argmax(p["P"]))
            rule = "highest_p"
            held = "" if E_m is None else f" and holds back E_m >= {HOLDING_E_M:g}"
            notes.append(f"no sampled opening clogs with delay (P or B) with probability >= {threshold:g}{held}; "
                         f"the band is the opening of highest P(P) = {p['P'][i]:.2f}")
    if i == 0 and objective != "full_retention":
        notes.append(f"the band reaches the narrowest sampled opening S/r = {s[0]:g}; narrower ones were not sampled")
    if j == len(s) - 1:
        notes.append(f"the band reaches the widest sampled opening S/r = {s[-1]:g}; wider ones were not sampled")
    return Band(int(i), int(j), float(s[i]), float(s[j]), rule, tuple(notes))


def caveats(theta_over_phi: float, *, release: str, note: str, fidelities, origin: str | None,
            store=None) -> list[str]:
    """The warnings an answer carries beside its band's notes, from the query's slope, the release (its name,
    note and origin, :mod:`designkit.stores`) and the fidelities of the runs behind it."""
    warn = []
    if theta_over_phi < GENTLE_SLOPE:
        warn.append(f"theta is well below phi (theta/phi = {theta_over_phi:.2f} < {GENTLE_SLOPE}): the mass comes "
                    f"to rest on the slope by itself, so the opening changes little (article, gentle slopes)")
    if origin == "user":
        made = (" made by recommend_slit from an earlier release and fresh DEM runs"
                if is_fresh_run_release({"note": note}) else "")
        warn.append(f"this answer comes from your own runs, not from the shipped database: release {release!r}"
                    f"{made} of store {store}")
    if "development" in note.lower():
        warn.append(f"release {release!r} is a development release; its note: {note}")
    fidelities = sorted(set(map(str, fidelities)))
    if fidelities != ["paper"]:
        warn.append(f"the runs behind this answer are at fidelity {', '.join(fidelities)}, not the article's; "
                    f"see the book's fidelity chapter for what that changes")
    return warn


def _interval(mean: float, std: float, lo: float | None, hi: float | None) -> tuple[float, float]:
    a, b = mean - Z90 * std, mean + Z90 * std
    if lo is not None:
        a, b = max(a, lo), max(b, lo)
    if hi is not None:
        a, b = min(a, hi), min(b, hi)
    return float(a), float(b)


# -- fresh runs ---------------------------------------------------------------------------------------------------


def _announce(theta, phi, s_over_r_values, seeds, fidelity, base_release, nearest, root, target=None) -> None:
    """Say on stderr what the fresh DEM runs are, where they are stored and what the same runs cost at the
    nearest sampled slope of ``base_release`` (of the store at ``root``)."""
    runs = database.load(base_release, root=root)
    at = np.isclose(runs["theta"] / runs["phi"], nearest[0]) & np.isclose(runs["phi"], nearest[1])
    same = at & (runs["no_barrier"].astype(bool) | runs["s_over_r"].isin([float(v) for v in s_over_r_values]))
    # one run per opening and one undisturbed run (a release may hold several, from several engine commits)
    kind = runs.loc[same].assign(key=lambda r: np.where(r["no_barrier"].astype(bool), -1.0, r["s_over_r"]))
    cost = float(kind.groupby("key")["wall_seconds"].median().sum()) * len(seeds)
    priced = int(kind.loc[kind["key"] >= 0, "key"].nunique())
    fidelities = ", ".join(sorted(set(runs.loc[same, "fidelity"].astype(str)))) or "-"
    where = f" in the user store {target}" if target is not None else ""
    print(f"recommend_slit: theta = {theta:g} deg, phi = {phi:g} deg is outside the region release "
          f"{base_release!r} sampled; running {len(s_over_r_values) * len(seeds)} barrier runs (S/r "
          f"{', '.join(f'{float(v):g}' for v in s_over_r_values)}; seeds {', '.join(map(str, seeds))}) and their "
          f"undisturbed runs at fidelity {fidelity!r}{where}. The same runs at the nearest sampled slope "
          f"(theta/phi = {nearest[0]:.3g}, phi = {nearest[1]:g} deg; fidelity {fidelities}; {priced} of the "
          f"{len(s_over_r_values)} openings sampled there) took {cost / 3600:.2g} core-hours. "
          f"Each run is stored as it finishes; after Ctrl-C, asking again skips the stored runs and continues the "
          f"interrupted ones from their last checkpoint. on_outside='raise' refuses instead.",
          file=sys.stderr, flush=True)


def _fresh_release(target: Path, base: Located, run_ids: list[str], note: str) -> dict:
    """The fresh-run release of ``target`` holding exactly ``run_ids``: an existing one, or a new one named
    ``<base>-dem<k>`` (a name neither ``target`` nor the shipped store uses)."""
    wanted = set(run_ids)
    existing = list_releases(target)
    for manifest in existing:
        if is_fresh_run_release(manifest) and {r["run_id"] for r in manifest["runs"]} == wanted:
            return manifest
    taken = {m["name"] for m in existing} | {m["name"] for m in list_releases(shipped_root())}
    k = 1
    while f"{base.release}-dem{k}" in taken:
        k += 1
    return database.create_release(database.Store(target), f"{base.release}-dem{k}", run_ids=sorted(wanted),
                                   note=note)


def _simulate(theta, phi, s_over_r_values, *, fidelity, seeds, base: Located, workers, progress,
              nearest) -> tuple[Located, list[str]]:
    """Run the sweep at (theta, phi) in a user store and release ``base``'s runs with the fresh ones there;
    return the release (located) and the warnings of the fresh runs.

    The user store is ``base``'s own store unless that is the shipped store (whatever the release); then it is
    the default user store (:func:`designkit.stores.user_store_root`), which first receives a checked copy of the parts
    ``base`` uses. ``nearest``: the nearest sampled (θ/φ, φ), for the announcement when ``progress``.

    Raises ReleaseError, before any run, if ``base`` is of another physics version than the engine (its runs
    and the fresh ones could not form one release), SweepError (a ValueError naming the key) if the scene
    refuses a point, and :class:`FreshRunsInterrupted` on Ctrl-C.
    """
    from database.campaign import plan_runs, run_campaign
    from database.sweep import Sweep
    from dem import PHYSICS_VERSION
    from dem.scenes.runner import Interrupted

    if int(base.manifest["physics_version"]) != PHYSICS_VERSION:
        raise database.ReleaseError(
            f"release {base.release!r} holds runs of physics version {base.manifest['physics_version']}, the "
            f"engine makes version {PHYSICS_VERSION}: fresh runs could not join it; answer from a release of "
            f"version {PHYSICS_VERSION} (release=...) or regenerate {base.release!r}'s campaign with this engine")
    target = user_store_root().resolve() if base.root == shipped_root() else base.root
    # every opening with every seed, in the order of a [grid] of these values
    points = [{"theta": float(theta), "phi": float(phi), "s_over_r": float(s), "seed": int(seed)}
              for s in s_over_r_values for seed in seeds]
    sweep = Sweep(name=f"recommend-theta{theta:g}-phi{phi:g}", fidelity=fidelity, points=points,
                  source="recommend_slit")
    planned = plan_runs(sweep)  # the scene's own checks of every point, before anything is written
    if progress:
        _announce(theta, phi, s_over_r_values, seeds, fidelity, base.release, nearest, base.root, target)
    work_dir = target / WORK_DIR
    try:
        if target != base.root:
            copy_release_parts(base.manifest, base.root, target)
        report = run_campaign(sweep, root=target, workers=workers, progress=progress, work_dir=work_dir)
    except (KeyboardInterrupt, Interrupted) as exc:
        status = database.Store(target).run_status()
        finished = sum(status.get(p.run_id) == "ok" for p in planned)
        raise FreshRunsInterrupted(
            f"interrupted: {finished} of the {len(planned)} fresh runs are stored in {target}; ask the same "
            f"question again to go on: the stored runs are skipped and an interrupted run continues from its last "
            f"checkpoint in {work_dir}", store=target, work_dir=work_dir, finished=finished,
            planned=len(planned)) from exc
    for run_id in report.ok_run_ids:  # stored: their checkpoints and outputs are no longer needed
        shutil.rmtree(work_dir / run_id, ignore_errors=True)
    base_note = base.manifest.get("note", "")
    note = (f"{FRESH_RUN_NOTE}: release {base.release!r} of store {base.root} and the runs at theta = {theta:g} "
            f"deg, phi = {phi:g} deg, fidelity {fidelity} ({report.summary()}). Note of {base.release!r}: "
            f"{base_note}")
    run_ids = [r["run_id"] for r in base.manifest["runs"]] + list(report.ok_run_ids)
    manifest = _fresh_release(target, base, run_ids, note)
    warn = []
    if report.failed:
        warn.append(f"{len(report.failed)} of the {report.planned} fresh runs failed and are left out; they are "
                    f"stored with their errors in {target} (`python -m database list --runs --root {target}`) and "
                    f"are not run again")
    return Located(target, manifest, "user"), warn


# -- the answer ---------------------------------------------------------------------------------------------------


def recommend_slit(r_star: float, theta: float, phi: float, *, objective: str = "progressive",
                   on_outside: str = "simulate", threshold: float = 0.5, release: str | None = None,
                   root=None, fidelity: str = "quick", s_over_r_values=None, seeds=(1,),
                   workers: int | None = None, progress: bool = True) -> Recommendation:
    """Recommended band of slit widths S [m] for boulders of radius ``r_star`` and larger.

    r_star (float): radius of the smallest boulder to control [m], in [0.01, 10] (:data:`R_STAR_RANGE`).
    theta (float): channel slope [deg], in [0, 90); phi (float): angle of repose of the material [deg], in
        (0, 35.95] (:func:`dem.constitutive.max_repose_angle`, the largest the contact law's friction reaches).
    objective (str): "full_retention" or "progressive" (module docstring).
    on_outside (str): "simulate" (fresh DEM runs, then answer) or "raise" (:class:`OutsideSampledRegion`).
    threshold (float): probability a mechanism needs over the band, in (0, 1).
    release (str | None): database release to answer from (None: the newest of the store that fresh runs did
        not make; a name absent from the shipped store is looked for in the default user store).
    root (str | os.PathLike | None): store folder (default: the shipped store); fresh runs go to it, or to the
        default user store when it is the shipped store (:mod:`designkit.stores`).
    fidelity (str): DEM preset of fresh runs, one of :data:`FRESH_RUN_FIDELITIES`; s_over_r_values: their
        openings (default: those sampled at the nearest slope); seeds: their lattice seeds (integers in
        [0, 2**63 - 1], the store's int64);
        workers: their process pool size (default one per CPU; 0 runs in this process); progress (bool): say
        what they are and show a progress bar.

    Raises ValueError naming the argument for invalid input, OutsideSampledRegion with ``on_outside="raise"``,
    ReleaseError for a release that cannot be found or joined, FreshRunsInterrupted on Ctrl-C during fresh
    runs.
    """
    s_over_r_values, seeds = _check_inputs(r_star, theta, phi, objective, on_outside, threshold, fidelity,
                                           s_over_r_values, seeds, workers, progress, release, root)
    r_star, theta, phi, threshold = float(r_star), float(theta), float(phi), float(threshold)
    located = locate(release, root)
    surrogate = load_surrogate(located.release, root=located.root)
    theta_over_phi = theta / phi
    check = surrogate.region.check(theta_over_phi, phi)
    source = "surrogate"
    fresh_warnings: list[str] = []
    if not check.inside:
        message = (f"(theta/phi = {theta_over_phi:.3g}, phi = {phi:g} deg) lies outside the region sampled by "
                   f"release {surrogate.release!r}: " + "; ".join(check.reasons))
        if on_outside == "raise":
            raise OutsideSampledRegion(message, check.reasons)
        if s_over_r_values is None:
            s_over_r_values = surrogate.region.s_over_r_values(*check.nearest)
        located, fresh_warnings = _simulate(theta, phi, s_over_r_values, fidelity=fidelity, seeds=seeds,
                                            base=located, workers=workers, progress=progress,
                                            nearest=check.nearest)
        surrogate = load_surrogate(located.release, root=located.root)
        check = surrogate.region.check(theta_over_phi, phi)
        if not check.inside:
            raise OutsideSampledRegion(f"the fresh DEM runs left no usable run at theta = {theta:g} deg, "
                                       f"phi = {phi:g} deg: " + "; ".join(check.reasons), check.reasons)
        source = "dem"

    sampled = surrogate.region.s_over_r_values(theta_over_phi, phi)
    lo, hi = float(sampled.min()), float(sampled.max())
    grid = np.round(np.arange(lo, hi + 0.5 * S_OVER_R_STEP, S_OVER_R_STEP), 10)
    pred = surrogate.predict(theta_over_phi, phi, grid)
    band = select_band(objective, grid, pred["proba"], threshold, pred["E_m"])
    i, j = band.i, band.j
    mean_proba = pred["proba"][i:j + 1].mean(axis=0)
    k = int(np.argmax(mean_proba))
    centre = 0.5 * (grid[i] + grid[j])
    at_centre = surrogate.predict(theta_over_phi, phi, [centre])
    E_m, E_K = float(at_centre["E_m"][0]), float(at_centre["E_K"][0])
    warn = list(band.notes) + fresh_warnings
    warn += caveats(theta_over_phi, release=surrogate.release, note=surrogate.note,
                    fidelities=surrogate.table["fidelity"], origin=located.origin, store=located.root)
    return Recommendation(
        r_star=r_star, theta=theta, phi=phi, objective=objective,
        s_min=float(grid[i] * r_star), s_max=float(grid[j] * r_star),
        s_over_r_min=float(grid[i]), s_over_r_max=float(grid[j]),
        mechanism=MECHANISMS[k], probability=float(mean_proba[k]),
        E_m=E_m, E_m_interval=(float(at_centre["E_m_low"][0]), float(at_centre["E_m_high"][0])),
        E_K=E_K, E_K_interval=(float(at_centre["E_K_low"][0]), float(at_centre["E_K_high"][0])),
        source=source, release=surrogate.release, warnings=tuple(warn), origin=located.origin,
        store=str(located.root), band_rule=band.rule)
