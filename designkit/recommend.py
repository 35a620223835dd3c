"""``recommend_slit``: a band of slit widths S for a boulder radius, a slope and a material.

The article's scale is the grain radius: its state diagram is in S/r. A designer sets r to r*, the radius of
the smallest boulder the barrier must control, so that S = (S/r) · r*. The surrogates are scanned along S/r
(step ``S_OVER_R_STEP``) over the openings the release sampled at that slope, and the band is the
contiguous range of S/r that meets the objective (:func:`select_band`, a pure function of the scanned S/r,
the mechanism probabilities, E_m and E_K). Each objective is a rule with parameters
(:data:`OBJECTIVE_DEFAULTS`), in the engineer's terms:

``"full_retention"`` — stop the boulders of r* and larger. Parameters ``probability`` (default 0.9) and
    ``holding`` (0.9). The probability that an opening stops them is P(stop) = P(R) + [E_m >= holding] ·
    (P(P) + P(B)) (:func:`stop_probability`): rapid clogging, or a delayed clog that holds at least that
    fraction of the mass. A narrower opening stops whatever a wider one stops, so the band runs from the
    narrowest sampled opening to the widest where P(stop) >= ``probability``; its upper edge is the answer.
``"progressive"`` — the barrier keeps filtering: it clogs progressively and lets part of the flow through.
    Parameter ``retained`` (default (0.3, 0.9)): the openings where P is the most probable mechanism (a tie
    counts) and the predicted E_m lies in [low, high]; of several such ranges, the one of largest summed
    P(P) (the narrower on a tie).
``"energy_breaking"`` — break the flow's energy. Parameter ``E_K_level`` (default 0.5): the openings where the
    predicted E_K >= ``E_K_level``; of several ranges, the longest (the narrower on a tie).

Values exactly at a level meet it. "No opening meets this objective here" is a valid answer: the band is then
the nearest alternative (``met`` False, ``band_rule`` naming its rule, one of :data:`BAND_RULES`, and ``why``
saying why the objective fails and what the alternative is): for full retention the openings up to the widest
whose P(stop) is within :data:`NEAREST_TOLERANCE` of the highest (``"highest_stop_probability"``); for
progressive clogging the range where P is the most probable mechanism, whatever its E_m
(``"p_most_probable_outside_range"``), else, P being nowhere the most probable, the range where E_m lies in
[low, high] whatever the mechanism, the barrier still letting part of the flow through (``"retained_in_range"``;
of several, the longest, the narrower on a tie), else the openings around the one whose E_m comes closest to
[low, high] and as close within the tolerance (``"e_m_nearest_range"``; with E_m falling as S/r rises, the
narrowest openings where most of the mass passes everywhere, the widest where almost all is retained, and where
E_m jumps over the range between two openings those on the closer side); for energy breaking the openings around
the one of highest E_K whose E_K is within the tolerance of it (``"highest_E_K"``). The tolerance keeps an
alternative from jumping along S/r with the slope where the curve is flat. When met, ``band_rule`` is
``"as_asked"``.

Warnings are only those that may change the choice, each saying what to do: a full-retention or
energy-breaking band that reaches the widest sampled opening (a wider one may meet it too), a gentle slope,
an answer from the user's own runs, a development release or runs at another fidelity than the article's,
and not-final runs next to the band (cut by the time limit while the slit still drained, so their E_m and
mechanism may change with a longer run: :func:`not_final_near` says which runs count, :func:`not_final_caveat`
what the warning says), a verdict (met, or not met) that fewer than :data:`VERDICT_AGREEMENT` of the
bootstrap refits reach (:func:`uncertain_verdict_caveat`), and a level of E_m or E_K above what the models can
predict (:func:`unreachable_level_caveat`). The training table keeps not-final runs
(:mod:`designkit.data` says why).

E_m and E_K are given at the centre of the band with a 90 % interval: the regressors are fitted in the logit
of the fraction, so the central value and the interval stay in (0, 1), and the latent σ is calibrated so that
such intervals hold 90 % of the release's runs in leave-one-slope-out cross-validation
(:class:`designkit.surrogate.Surrogate`). ``mechanism`` is the most probable mechanism averaged over the band
and ``probability`` that average. The band's own uncertainty, how far its edges move when the models are
refitted to resampled runs, is in ``s_over_r_min_interval`` and ``s_over_r_max_interval``
(:meth:`designkit.surrogate.Surrogate.bootstrap`).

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

from .common import FRACTION_CLIP, MECHANISMS
from .stores import (FRESH_RUN_NOTE, WORK_DIR, Located, check_release_name, check_root, copy_release_parts,
                     is_fresh_run_release, locate, shipped_root, user_store_root)
from .surrogate import load_surrogate

__all__ = ["Recommendation", "OutsideSampledRegion", "DryRun", "FreshRunPlan", "fresh_run_plan",
           "FreshRunsInterrupted", "scan_openings", "band_edge_intervals", "recommend_slit", "select_band",
           "Band", "caveats", "OBJECTIVES", "OBJECTIVE_DEFAULTS", "BAND_RULES", "objective_parameters",
           "stop_probability", "S_OVER_R_STEP", "FRESH_RUN_FIDELITIES", "R_STAR_RANGE", "not_final_near",
           "not_final_caveat", "uncertain_verdict_caveat", "unreachable_level_caveat", "VERDICT_AGREEMENT",
           "NEAREST_TOLERANCE"]

OBJECTIVES = ("full_retention", "progressive", "energy_breaking")
#: the parameters of each objective's rule and their defaults (module docstring)
OBJECTIVE_DEFAULTS = {"full_retention": {"probability": 0.9, "holding": 0.9},
                      "progressive": {"retained": (0.3, 0.9)},
                      "energy_breaking": {"E_K_level": 0.5}}
ON_OUTSIDE = ("simulate", "raise")
BAND_RULES = ("as_asked", "highest_stop_probability", "p_most_probable_outside_range",
              "retained_in_range", "e_m_nearest_range", "highest_E_K")
S_OVER_R_STEP = 0.1
GENTLE_SLOPE = 0.5  # theta/phi below which the mass halts on the slope by itself (article, gentle slopes)
# fraction of the bootstrap refits that must reach the answer's verdict (met, or not met) for it to stand unqualified
VERDICT_AGREEMENT = 0.8
# a nearest alternative takes the openings whose P(stop) or E_K is this close to the highest, or whose E_m is this
# close to the retained range as the closest [-]: differences this small are far inside the models' uncertainty,
# and an argmax over a flat curve jumps with the slope
NEAREST_TOLERANCE = 0.02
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


class DryRun(OutsideSampledRegion):
    """A dry run stopped before fresh DEM runs; ``plan`` is the :class:`FreshRunPlan` it printed."""

    def __init__(self, message: str, reasons: tuple[str, ...] = (), plan=None):
        super().__init__(message, reasons)
        self.plan = plan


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
    meets_objective (bool): whether any sampled opening meets the objective; when not, the band is the
        nearest alternative and ``why`` says why and what it is.
    parameters (dict): the objective's rule parameters used (:data:`OBJECTIVE_DEFAULTS`).
    s_over_r_min_interval, s_over_r_max_interval: 90 % intervals of the band's edges [-] over bootstrap refits
        of the models (None when the release is too small to resample); ``band_met_fraction``: the fraction of
        refits in which the objective is met.
    material (dict | None): the friction the release's runs take for ``phi``: ``mu_s``, ``mu_r`` [-], the
        material ``map`` of its ``physics_version`` (None for a version this engine cannot make). φ alone does
        not fix the outcome in this engine (the book's φ study: another material of the same φ broke less
        energy), so the answer is for debris of this friction.
    models (dict | None): the model families that answered (:attr:`designkit.surrogate.Surrogate.models`):
        ``classifier``, ``temperature`` (of the mechanism probabilities; None when they are as the classifier
        gives them), ``E_m``, ``E_K``.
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
    meets_objective: bool = True
    why: str = ""
    parameters: dict | None = None
    s_over_r_min_interval: tuple[float, float] | None = None
    s_over_r_max_interval: tuple[float, float] | None = None
    band_met_fraction: float | None = None
    material: dict | None = None
    models: dict | None = None

    def to_dict(self) -> dict:
        """Plain dict (tuples as lists), for JSON."""
        def plain(v):
            if isinstance(v, tuple):
                return [plain(x) for x in v]
            if isinstance(v, dict):
                return {k: plain(x) for k, x in v.items()}
            return v

        return {k: plain(v) for k, v in asdict(self).items()}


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


def _material_maps() -> tuple[str, ...]:
    """The material maps of the physics versions this engine's runs can be made as, sorted
    (:data:`dem.scenes.slit_dam.MATERIAL_MAP_OF_PHYSICS`)."""
    from dem.scenes.slit_dam import MATERIAL_MAP_OF_PHYSICS
    return tuple(sorted(set(MATERIAL_MAP_OF_PHYSICS.values())))


def _map_of_release(located: Located) -> tuple[int, str | None]:
    """The release's physics version and the material map its runs took φ through (None: a version this engine
    cannot make; :data:`dem.scenes.slit_dam.MATERIAL_MAP_OF_PHYSICS`)."""
    from dem.scenes.slit_dam import MATERIAL_MAP_OF_PHYSICS
    version = int(located.manifest["physics_version"])
    return version, MATERIAL_MAP_OF_PHYSICS.get(version)


def material_of_release(phi: float, located: Located) -> dict | None:
    """The friction (μ_s, μ_r) [-] the runs of ``located``'s release take for ``phi`` [deg], with the material map
    of its physics version; None for a version this engine cannot make."""
    version, name = _map_of_release(located)
    if name is None:
        return None
    mu_s, mu_r = friction_from_repose_angle(phi, name)
    return {"mu_s": float(mu_s), "mu_r": float(mu_r), "map": name, "physics_version": version}


def check_phi_for_release(phi: float, located: Located) -> None:
    """ValueError naming ``phi`` when it lies outside the material map of the release's physics version (its
    runs' friction for φ came from that map; :data:`dem.scenes.slit_dam.MATERIAL_MAP_OF_PHYSICS`): that map's
    own refusal (:func:`dem.constitutive.friction_from_repose_angle`, with the range it reaches), naming the
    release; nothing for a version this engine cannot make, whose region alone then bounds the answer."""
    version, name = _map_of_release(located)
    if name is None:
        return
    try:
        friction_from_repose_angle(phi, name)
    except ValueError as exc:
        raise ValueError(f"{exc}, for release {located.release!r} (physics version {version}, whose runs take the "
                         f"{name} material map's friction)") from None


def _check_inputs(r_star, theta, phi, objective, on_outside, parameters, fidelity, s_over_r_values, seeds, workers,
                  progress, release, root) -> tuple[tuple | None, tuple, dict]:
    """Raise ValueError naming the first invalid argument; return ``s_over_r_values`` (None or a tuple),
    ``seeds`` (a tuple), each read once (an iterator is consumed here), and the objective's parameters."""
    _check_number("r_star", r_star, *R_STAR_RANGE, unit="m",
                  why=" (the radius of the smallest boulder to control: gravel to a boulder 20 m across)")
    theta_value = _check_number("theta", theta, 0.0, 90.0, high_open=True, unit="degrees")
    maps = _material_maps()
    phi_max = max(max_repose_angle(name) for name in maps)
    why = f" (the angles of repose the material maps of the releases reach: {', '.join(maps)})"
    phi_value = _check_number("phi", phi, 0.0, phi_max, low_open=True, unit="degrees", why=why)
    if not math.isfinite(theta_value / phi_value):
        raise ValueError(f"phi = {phi_value!r} degrees is too small for theta = {theta_value:g} degrees: theta/phi, "
                         f"the coordinate the surrogates answer in, overflows to infinity")
    if ("eq6" in maps and phi_value <= max_repose_angle("eq6")  # Eq. 6 reaches down to 0 (not up to the heaps' top)
            and min(friction_from_repose_angle(phi_value, "eq6")) == 0.0):
        raise ValueError(f"phi = {phi_value!r} degrees is too small: the friction Eq. 6 derives from it underflows to "
                         f"0, a frictionless material rather than one of this angle of repose")
    if not isinstance(objective, str) or objective not in OBJECTIVES:
        raise ValueError(f"objective must be one of {OBJECTIVES}, got {objective!r}")
    if not isinstance(on_outside, str) or on_outside not in ON_OUTSIDE:
        raise ValueError(f"on_outside must be one of {ON_OUTSIDE}, got {on_outside!r}")
    given = {k: v for k, v in parameters.items() if v is not None}
    foreign = set(given) - set(OBJECTIVE_DEFAULTS[objective])
    if foreign:
        raise ValueError(f"objective {objective!r} takes the parameters {', '.join(OBJECTIVE_DEFAULTS[objective])}; "
                         f"{', '.join(sorted(foreign))} belongs to another objective")
    params = objective_parameters(objective, **given)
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
    return s_over_r_values, seeds, params


# -- the band -----------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Band:
    """Outcome of :func:`select_band`: indices ``i``..``j`` (inclusive) into the scanned openings, the band
    ``s_over_r_min``..``s_over_r_max`` [-], the ``rule`` that set it (:data:`BAND_RULES`: ``"as_asked"`` when
    the objective is met, else the rule of the nearest alternative), ``met`` (whether any opening meets the
    objective), ``why`` (when not met: why not, and what the alternative is; "" when met) and the ``notes``
    that qualify it (each saying what to do)."""

    i: int
    j: int
    s_over_r_min: float
    s_over_r_max: float
    rule: str
    notes: tuple[str, ...]
    met: bool = True
    why: str = ""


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


def _run_around(mask: np.ndarray, k: int) -> tuple[int, int]:
    """The contiguous run [i, j] of ``mask`` (:func:`_runs_of`) that holds index ``k`` (``mask[k]`` must be True)."""
    return next((i, j) for i, j in _runs_of(mask) if i <= k <= j)


def _best_run(feasible: np.ndarray, target: np.ndarray) -> tuple[int, int]:
    """The contiguous run of ``feasible`` of largest summed ``target`` (the first, i.e. narrower, on a tie)."""
    runs = _runs_of(feasible)
    sums = [float(target[i:j + 1].sum()) for i, j in runs]
    return runs[int(np.argmax(sums))]


def _longest_run(feasible: np.ndarray) -> tuple[int, int]:
    """The longest contiguous run of ``feasible`` (the first, i.e. narrower, on a tie)."""
    runs = _runs_of(feasible)
    return runs[int(np.argmax([j - i for i, j in runs]))]


def _check_fractions(name, values, n):
    if values is None:
        raise ValueError(f"{name} must be an array of shape ({n},) of fractions in [0, 1], got None")
    v = np.asarray(values, dtype=float)
    if v.shape != (n,) or not np.all(np.isfinite(v)) or v.min() < -1e-9 or v.max() > 1 + 1e-9:
        raise ValueError(f"{name} must be an array of shape ({n},) of fractions in [0, 1], got shape {v.shape}")
    return v


def _check_scan(s_over_r, proba, E_m, E_K):
    s = np.asarray(s_over_r, dtype=float)
    if s.ndim != 1 or len(s) == 0 or not np.all(np.isfinite(s)) or np.any(np.diff(s) <= 0):
        raise ValueError(f"s_over_r must be a non-empty 1-d array of finite, increasing openings, got {s_over_r!r}")
    p = np.asarray(proba, dtype=float)
    if (p.shape != (len(s), len(MECHANISMS)) or not np.all(np.isfinite(p)) or p.min() < -1e-9
            or p.max() > 1 + 1e-9):
        raise ValueError(f"proba must be an array of shape ({len(s)}, {len(MECHANISMS)}) of probabilities in [0, 1] "
                         f"(columns {', '.join(MECHANISMS)}), got shape {p.shape}")
    return s, p, _check_fractions("E_m", E_m, len(s)), _check_fractions("E_K", E_K, len(s))


def stop_probability(proba, E_m, holding: float) -> np.ndarray:
    """Probability that an opening stops the boulders (full retention): P(R), plus P(P) + P(B) where the
    predicted E_m is at least ``holding`` (a delayed clog that holds that fraction of the mass counts)."""
    p = np.asarray(proba, dtype=float)
    delayed = p[:, MECHANISMS.index("P")] + p[:, MECHANISMS.index("B")]
    return p[:, MECHANISMS.index("R")] + delayed * (np.asarray(E_m, dtype=float) >= holding)


def _full_retention(s, proba, E_m, E_K, *, probability, holding):
    stop = stop_probability(proba, E_m, holding)
    feasible = stop >= probability
    if feasible.any():
        # a narrower opening stops whatever a wider one stops: the band runs to the widest that meets the rule
        return 0, int(np.flatnonzero(feasible)[-1]), "as_asked", ""
    top = int(np.argmax(stop))
    k = int(np.flatnonzero(stop >= stop[top] - NEAREST_TOLERANCE)[-1])  # the widest as high, within the tolerance
    kept = "" if E_m[k] >= holding else f"; a delayed clog there holds E_m = {E_m[k]:.2f} < {holding:g}"
    reach = "" if k == top else f", and within {NEAREST_TOLERANCE:g} of it up to S/r = {s[k]:g}"
    return 0, k, "highest_stop_probability", (
        f"no sampled opening stops the boulders with probability >= {probability:g} (rapid clogging R, or P or B "
        f"holding E_m >= {holding:g}): the highest is P(stop) = {stop[top]:.2f} at S/r = {s[top]:g}{reach} (P(R) = "
        f"{proba[k, 0]:.2f}{kept}); the nearest alternative is the openings up to that one. Lower the probability "
        f"level or the held fraction if the site allows, or choose by the progressive objective")


def _span(values) -> str:
    lo, hi = f"{np.min(values):.2f}", f"{np.max(values):.2f}"
    return lo if lo == hi else f"{lo} to {hi}"


def _progressive(s, proba, E_m, E_K, *, retained):
    lo, hi = retained
    P = proba[:, MECHANISMS.index("P")]
    others = np.delete(proba, MECHANISMS.index("P"), axis=1).max(axis=1)
    most = P >= others   # a tie counts
    in_range = (E_m >= lo) & (E_m <= hi)
    feasible = most & in_range
    if feasible.any():
        i, j = _best_run(feasible, P)
        return i, j, "as_asked", ""
    asked = f"P the most probable mechanism with E_m in [{lo:g}, {hi:g}]"
    if most.any():
        i, j = _best_run(most, P)
        band = E_m[i:j + 1]
        if band.min() > hi:
            what = (f"E_m there is {_span(band)}, above {hi:g}: the barrier retains almost "
                    f"everything rather than filtering; the full_retention objective describes these openings")
        elif band.max() < lo:
            what = (f"E_m there is {_span(band)}, below {lo:g}: most of the mass passes; a "
                    f"narrower opening retains more")
        else:
            what = f"E_m there is {band.min():.2f} to {band.max():.2f}, never in the range at one opening"
        return i, j, "p_most_probable_outside_range", (
            f"no sampled opening has {asked}. P is the most probable mechanism at S/r = {s[i]:g} to {s[j]:g} (P(P) "
            f"up to {P[i:j + 1].max():.2f}), the nearest alternative, but {what}. Widen the retained range if "
            f"that suits the site")
    if in_range.any():
        i, j = _longest_run(in_range)
        not_p = [m for m in MECHANISMS if m != "P"]
        rival = not_p[int(np.argmax(np.delete(proba[i:j + 1].mean(axis=0), MECHANISMS.index("P"))))]
        return i, j, "retained_in_range", (
            f"no sampled opening has {asked}: progressive clogging is nowhere the most probable mechanism. At S/r = "
            f"{s[i]:g} to {s[j]:g}, the nearest alternative, the barrier still retains E_m = {_span(E_m[i:j + 1])} "
            f"of the mass; of the other mechanisms {rival} is the most probable there on average (P(P) up to "
            f"{P[i:j + 1].max():.2f}). Accept that mechanism's partial retention, or choose another objective for "
            f"this slope")
    # E_m nowhere in the range: the openings whose E_m comes closest to it
    distance = np.maximum(lo - E_m, 0.0) + np.maximum(E_m - hi, 0.0)
    k = int(np.argmin(distance))
    i, j = _run_around(distance <= distance[k] + NEAREST_TOLERANCE, k)  # as close around it, within the tolerance
    rival = MECHANISMS[int(np.argmax(proba[k]))]
    where = f"S/r = {s[k]:g}" if i == j else f"S/r = {s[i]:g} to {s[j]:g} (E_m within {NEAREST_TOLERANCE:g} as close)"
    if E_m.min() > hi:
        what = ("the barrier retains almost everything at every sampled opening: the full_retention objective "
                "describes this slope")
    elif E_m.max() < lo:
        what = "most of the mass passes at every sampled opening: choose another objective for this slope"
    else:
        what = ("E_m passes from one side of the range to the other between two neighbouring scanned openings: "
                "the retention changes too fast with the opening here to filter")
    return i, j, "e_m_nearest_range", (
        f"no sampled opening has {asked}: P is nowhere the most probable mechanism (P(P) at most {P.max():.2f}) and "
        f"E_m nowhere in the range. The nearest alternative is {where}, where E_m = {E_m[k]:.2f} comes closest to "
        f"it and {rival} is the most probable mechanism ({proba[k].max():.2f}); {what}")


def _energy_breaking(s, proba, E_m, E_K, *, E_K_level):
    feasible = E_K >= E_K_level
    if feasible.any():
        i, j = _longest_run(feasible)
        return i, j, "as_asked", ""
    k = int(np.argmax(E_K))
    i, j = _run_around(E_K >= E_K[k] - NEAREST_TOLERANCE, k)  # the openings as high around it, within the tolerance
    where = (f"S/r = {s[k]:g}, the nearest alternative" if i == j else
             f"S/r = {s[k]:g}; the nearest alternative is S/r = {s[i]:g} to {s[j]:g}, where E_K is within "
             f"{NEAREST_TOLERANCE:g} of it")
    return i, j, "highest_E_K", (
        f"no sampled opening breaks the flow's energy to E_K >= {E_K_level:g}: the highest is E_K = {E_K[k]:.2f} at "
        f"{where}. Lower the level or accept that opening's E_K")


_RULES = {"full_retention": _full_retention, "progressive": _progressive, "energy_breaking": _energy_breaking}


def objective_parameters(objective: str, **given) -> dict:
    """The parameters of ``objective``'s rule: :data:`OBJECTIVE_DEFAULTS` with those ``given`` (None: the
    default) and checked (ValueError naming the parameter and its range)."""
    if not isinstance(objective, str) or objective not in OBJECTIVES:
        raise ValueError(f"objective must be one of {OBJECTIVES}, got {objective!r}")
    out = {}
    for name, default in OBJECTIVE_DEFAULTS[objective].items():
        value = given.get(name)
        value = default if value is None else value
        if name == "retained":
            if isinstance(value, (str, bytes)) or not hasattr(value, "__len__") or len(value) != 2:
                raise ValueError(f"retained must be a pair (low, high) of fractions 0 <= low < high <= 1, got "
                                 f"{value!r:.80}")
            lo = _check_number("retained low", value[0], 0.0, 1.0, why=" (least E_m of progressive clogging)")
            hi = _check_number("retained high", value[1], 0.0, 1.0, why=" (largest E_m of progressive clogging)")
            if not lo < hi:
                raise ValueError(f"retained must be a pair (low, high) with low < high, got {value!r:.80}")
            value = (lo, hi)
        elif name == "probability":
            value = _check_number("probability", value, 0.0, 1.0, low_open=True,
                                  why=" (the probability of stopping the boulders)")
        else:
            value = _check_number(name, value, 0.0, 1.0, why=" (a fraction)")
        out[name] = value
    return out


def select_band(objective: str, s_over_r, proba, E_m, E_K, **parameters) -> Band:
    """The band of the scanned openings ``s_over_r`` (increasing) that meets ``objective`` (module docstring),
    or, when none does, the nearest alternative with ``met=False`` and the reason in ``why``.

    proba: (n, 4) mechanism probabilities along the scan, columns in the order of MECHANISMS (R, P, B, I);
    E_m, E_K: (n,) predicted efficiencies along the scan [-]; parameters: those of the objective's rule
    (:data:`OBJECTIVE_DEFAULTS`; a missing one takes its default). A function of its arguments alone.
    """
    params = objective_parameters(objective, **parameters)
    unknown = set(parameters) - set(params)
    if unknown:
        raise ValueError(f"objective {objective!r} takes the parameters {', '.join(params)}, not "
                         f"{', '.join(sorted(unknown))}")
    s, proba, E_m, E_K = _check_scan(s_over_r, proba, E_m, E_K)
    i, j, rule, why = _RULES[objective](s, proba, E_m, E_K, **params)
    notes = []
    if j == len(s) - 1 and objective in ("full_retention", "energy_breaking") and rule == "as_asked":
        notes.append(f"the band reaches the widest sampled opening S/r = {s[-1]:g}: a wider opening may meet the "
                     f"objective too; to know, run wider openings at this slope before choosing one wider than "
                     f"S/r = {s[-1]:g}: a few seeds of `python -m dem run slit-dam --theta THETA --phi PHI "
                     f"--s-over-r S_OVER_R --fidelity FIDELITY --seed N --out DIR` at the release's fidelity, and "
                     f"the undisturbed run (--no-barrier)")
    return Band(int(i), int(j), float(s[i]), float(s[j]), rule, tuple(notes), rule == "as_asked", why)


def caveats(theta_over_phi: float, *, release: str, note: str, fidelities, origin: str | None,
            store=None) -> list[str]:
    """The warnings an answer carries beside its band's notes, each one that may change the choice and saying
    what to do: a gentle slope, an answer from the user's own runs, runs of a development release or at another
    fidelity than the article's."""
    warn = []
    if theta_over_phi < GENTLE_SLOPE:
        warn.append(f"theta is well below phi (theta/phi = {theta_over_phi:.2f} < {GENTLE_SLOPE}): the mass comes "
                    f"to rest on the slope by itself, so the opening changes little (article, gentle slopes); "
                    f"choose it by other needs (sediment continuity, cost)")
    if origin == "user":
        made = (" made by recommend_slit from an earlier release and fresh DEM runs"
                if is_fresh_run_release({"note": note}) else "")
        warn.append(f"this answer comes from your own runs, not from the shipped database: release {release!r}"
                    f"{made} of store {store}; drop --root/--release (root=, release=) for the shipped answer")
    fidelities = sorted(set(map(str, fidelities)))
    development = "development" in note.lower()
    if development or fidelities != ["paper"]:
        what = []
        if development:
            what.append(f"release {release!r} is a development release")
        if fidelities != ["paper"]:
            what.append(f"its runs are at fidelity {', '.join(fidelities)}, not the article's")
        warn.append(f"{' and '.join(what)}: treat the band as indicative, and confirm the chosen opening with a "
                    f"reviewed release or runs at fidelity 'paper' (`python -m dem run slit-dam --fidelity paper "
                    f"...`; the book's fidelity chapter says what changes)")
    return warn


def not_final_near(table, region, theta_over_phi: float, phi: float, s_over_r_min: float,
                   s_over_r_max: float):
    """The not-final runs of a training table (``final`` false) that could move a band [s_over_r_min, s_over_r_max]
    of S/r [-] answered at (θ/φ [-], φ [deg]).

    A run counts when it lies at a sampled (θ/φ, φ) pair the query is scanned from (the pair it coincides with,
    else its two nearest in the region's scaled units, as :meth:`designkit.region.SampledRegion.s_over_r_values`)
    and at an opening inside the band or at the nearest sampled opening below or above it there: the runs the
    band's edges are drawn between. Runs further along S/r leave the band where it is whatever they become.
    Returns the rows of ``table``, sorted by θ/φ and S/r.
    """
    if "final" not in table.columns:
        return table.iloc[0:0]
    q = np.array([theta_over_phi, phi], dtype=float)
    points = region.points
    d = np.linalg.norm((points - q) / region.scale, axis=1)
    order = np.argsort(d)[:2]
    if d[order[0]] < 1e-6:
        order = order[:1]
    pairs = np.round(table[["theta_over_phi", "phi"]].to_numpy(float), 9)
    s_all = table["s_over_r"].to_numpy(float)
    tol = 1e-9
    near = np.zeros(len(table), dtype=bool)
    for i in order:
        at = np.all(pairs == points[i], axis=1)
        sampled = np.unique(s_all[at])
        edges = [sampled[sampled < s_over_r_min - tol].max(initial=-np.inf),
                 sampled[sampled > s_over_r_max + tol].min(initial=np.inf)]
        inside = (s_all >= s_over_r_min - tol) & (s_all <= s_over_r_max + tol)
        near |= at & (inside | np.isin(s_all, edges))
    found = table[near & ~table["final"].astype(bool).to_numpy()]
    return found.sort_values(["theta_over_phi", "s_over_r"])


def unreachable_level_caveat(objective: str, params: dict) -> list[str]:
    """The warning of a level of E_m or E_K that the models' central values hardly pass: they are fitted on the
    logit of the fraction clipped to [ε, 1 − ε] (ε = :data:`designkit.common.FRACTION_CLIP`), so a ``holding``
    or ``E_K_level`` above 1 − ε is met by almost no opening; saying what to do. Empty otherwise."""
    top = 1.0 - FRACTION_CLIP
    name, value = {"full_retention": ("holding", params.get("holding")),
                   "energy_breaking": ("E_K_level", params.get("E_K_level"))}.get(objective, (None, None))
    if value is None or value <= top:
        return []
    what = ("almost no delayed clog (P or B) can count as stopping the boulders, so the answer rests on rapid "
            "clogging R" if name == "holding" else "almost no opening can meet it")
    return [f"{name} = {value:g} is above {top:g}, the highest fraction the models are fitted to (the logit of the "
            f"runs' fractions clipped to [{FRACTION_CLIP:g}, {top:g}]), which their central values hardly pass: "
            f"{what}. Ask for a level below {top:g}"]


def uncertain_verdict_caveat(met: bool, met_fraction: float | None, *, theta: float, phi: float, fidelity: str,
                             objective: str) -> list[str]:
    """The warning of an answer whose verdict (the objective met, or not) fewer than :data:`VERDICT_AGREEMENT`
    of the bootstrap refits reach (``met_fraction``: the fraction of refits that meet it; None: no refits), saying
    what to do: confirm the opening chosen with runs at the release's ``fidelity``; empty otherwise."""
    if met_fraction is None:
        return []
    agree = met_fraction if met else 1.0 - met_fraction
    if agree >= VERDICT_AGREEMENT:
        return []
    refits = (f"{100 * met_fraction:.0f} % of the models refitted to resampled runs meet the {objective} objective "
              f"here")
    if met:
        told = (f"the objective is met, but only {refits}: the verdict rests on few runs near this slope; treat the "
                f"band as tentative")
    else:
        told = (f"no opening meets the objective, but {refits}: it may be within reach; decide by the nearest "
                f"alternative's reason below")
    return [f"{told}, and confirm the opening you choose with a few seeds of `python -m dem run slit-dam --theta "
            f"{theta:g} --phi {phi:g} --s-over-r S_OVER_R --fidelity {fidelity} --seed N --out DIR` (and its "
            f"undisturbed run, --no-barrier) before relying on it"]


def not_final_caveat(near, release: str) -> list[str]:
    """The warning of an answer with not-final runs next to its band (:func:`not_final_near`), naming them and
    saying what to do; empty when there are none."""
    if len(near) == 0:
        return []
    where = "; ".join(f"theta = {theta:g} deg at S/r = {', '.join(f'{s:g}' for s in group['s_over_r'])}"
                      for theta, group in near.groupby("theta", sort=True))
    presets = sorted(set(map(str, near["fidelity"]))) if "fidelity" in near else []
    fidelity = presets[0] if len(presets) == 1 else "FIDELITY"
    return [f"{len(near)} run(s) of release {release!r} next to this band were cut by the time limit while the slit "
            f"still drained (not final: {where}): their E_m and mechanism may change in a longer run (a late arch "
            f"reads as ineffective), and the band with them; before choosing an opening there, rerun those points "
            f"with a longer time limit, e.g. twice theirs (`python -m dem run slit-dam --theta THETA --phi PHI "
            f"--s-over-r S_OVER_R --fidelity {fidelity} --max-time SECONDS --out DIR`, or a sweep of them with a "
            f"longer max_time into a new release)"]


# -- fresh runs ---------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class FreshRunPlan:
    """The fresh DEM runs a query outside the sampled region needs, before any is made.

    theta, phi [deg], fidelity: where and how; openings (S/r) and seeds: the barrier runs are every opening
    with every seed, each with an undisturbed run per seed (``runs`` in all); target: the user store they go
    to. The cost comes from the stored runs' ``wall_seconds`` at the ``nearest`` sampled (θ/φ, φ), at the
    fidelities ``priced_fidelities`` there: ``priced`` of the openings were sampled there, the others are
    priced at the median of those; ``core_seconds`` is the estimate for all the runs, ``wall_seconds`` that
    over ``processes`` parallel processes (None when nothing there could price them).
    """

    theta: float
    phi: float
    fidelity: str
    openings: tuple[float, ...]
    seeds: tuple[int, ...]
    runs: int
    target: str
    nearest: tuple[float, float]
    priced: int
    priced_fidelities: tuple[str, ...]
    core_seconds: float | None
    processes: int
    wall_seconds: float | None
    measured_core_seconds: float = 0.0

    def text(self) -> str:
        cost = ("cannot be estimated: no stored run there has a wall time" if self.wall_seconds is None else
                f"about {self.wall_seconds / 3600:.2g} h of wall time on {self.processes} process"
                f"{'es' if self.processes > 1 else ''} ({self.core_seconds / 3600:.2g} core-hours)")
        same = "" if list(self.priced_fidelities) in ([], [self.fidelity]) else (
            f"; the runs there are at fidelity {', '.join(self.priced_fidelities)}, so the estimate is for those")
        lines = [f"plan: {len(self.openings) * len(self.seeds)} barrier runs at theta = {self.theta:g} deg, phi = "
                 f"{self.phi:g} deg, fidelity {self.fidelity!r}, and {len(self.seeds)} undisturbed run"
                 f"{'s' if len(self.seeds) > 1 else ''} ({self.runs} in all), into {self.target}",
                 f"  openings S/r: {', '.join(f'{float(v):g}' for v in self.openings)}",
                 f"  seeds: {', '.join(map(str, self.seeds))}",
                 f"  estimated cost: {cost}, from the stored wall times at the nearest sampled slope (theta/phi = "
                 f"{self.nearest[0]:.3g}, phi = {self.nearest[1]:g} deg; {self.priced} of the {len(self.openings)} "
                 f"openings sampled there){same}"]
        return "\n".join(lines)


def fresh_run_plan(theta, phi, s_over_r_values, seeds, fidelity, base: Located, nearest, workers=None,
                   target=None) -> FreshRunPlan:
    """The :class:`FreshRunPlan` of a query outside the region of ``base`` (see there for the estimate)."""
    import os

    runs = database.load(base.release, root=base.root)
    at = np.isclose(runs["theta"] / runs["phi"], nearest[0]) & np.isclose(runs["phi"], nearest[1])
    openings = tuple(float(v) for v in s_over_r_values)
    same = at & (runs["no_barrier"].astype(bool) | runs["s_over_r"].isin(openings))
    # one run per opening and one undisturbed run (a release may hold several, from several engine commits)
    kind = runs.loc[same].assign(key=lambda r: np.where(r["no_barrier"].astype(bool), -1.0, r["s_over_r"]))
    per = kind.groupby("key")["wall_seconds"].median()
    barrier = per[per.index >= 0]
    measured = float(per.sum()) * len(seeds)
    core = None
    if len(barrier):
        reference = float(per.get(-1.0, barrier.median()))
        core = (float(barrier.median()) * (len(openings) - len(barrier)) + float(barrier.sum()) + reference)
        core *= len(seeds)
    n_runs = (len(openings) + 1) * len(seeds)
    pool = (os.cpu_count() or 1) if workers is None else max(workers, 1)
    processes = max(1, min(n_runs, pool))
    if target is None:
        target = user_store_root().resolve() if base.root == shipped_root() else base.root
    return FreshRunPlan(
        theta=float(theta), phi=float(phi), fidelity=fidelity, openings=openings, seeds=tuple(seeds), runs=n_runs,
        target=str(target), nearest=(float(nearest[0]), float(nearest[1])), priced=int(len(barrier)),
        priced_fidelities=tuple(sorted(set(runs.loc[same, "fidelity"].astype(str)))), core_seconds=core,
        processes=processes, wall_seconds=None if core is None else core / processes,
        measured_core_seconds=measured)


def _announce(theta, phi, s_over_r_values, seeds, fidelity, base_release, nearest, root, target=None,
              workers=None) -> None:
    """Say on stderr what the fresh DEM runs are (the plan, with its estimated cost: :func:`fresh_run_plan`), where
    they are stored and what the same runs cost at the nearest sampled slope of ``base_release``."""
    base = locate(base_release, root)
    plan = fresh_run_plan(theta, phi, s_over_r_values, seeds, fidelity, base, nearest, workers, target)
    where = f" in the user store {target}" if target is not None else ""
    fidelities = ", ".join(plan.priced_fidelities) or "-"
    print(plan.text(), file=sys.stderr, flush=True)
    print(f"recommend_slit: theta = {theta:g} deg, phi = {phi:g} deg is outside the region release "
          f"{base_release!r} sampled; running {len(s_over_r_values) * len(seeds)} barrier runs (S/r "
          f"{', '.join(f'{float(v):g}' for v in s_over_r_values)}; seeds {', '.join(map(str, seeds))}) and their "
          f"undisturbed runs at fidelity {fidelity!r}{where}. The same runs at the nearest sampled slope "
          f"(theta/phi = {nearest[0]:.3g}, phi = {nearest[1]:g} deg; fidelity {fidelities}; {plan.priced} of the "
          f"{len(s_over_r_values)} openings sampled there) took {plan.measured_core_seconds / 3600:.2g} core-hours. "
          f"Each run is stored as it finishes; after Ctrl-C, asking again skips the stored runs and continues the "
          f"interrupted ones from their last checkpoint. on_outside='raise' refuses instead, --dry-run "
          f"(dry_run=True) stops after this plan.",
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

    The fresh runs use the measurement settings of ``base``'s physics version
    (:data:`dem.scenes.slit_dam.MEASUREMENTS_OF_PHYSICS`), so that they are runs of that version. Raises
    ReleaseError, before any run, if ``base`` is of a physics version this engine cannot make, SweepError (a
    ValueError naming the key) if the scene refuses a point, and :class:`FreshRunsInterrupted` on Ctrl-C.
    """
    from database.campaign import plan_runs, run_campaign
    from database.sweep import Sweep
    from dem.scenes.runner import Interrupted
    from dem.scenes.slit_dam import MEASUREMENTS_OF_PHYSICS

    version = int(base.manifest["physics_version"])
    if version not in MEASUREMENTS_OF_PHYSICS:
        raise database.ReleaseError(
            f"release {base.release!r} holds runs of physics version {version}; this engine makes runs of version "
            f"{' or '.join(map(str, sorted(MEASUREMENTS_OF_PHYSICS)))}: fresh runs could not join it; answer from a "
            f"release of one of those (release=...) or regenerate {base.release!r}'s campaign with this engine")
    target = user_store_root().resolve() if base.root == shipped_root() else base.root
    # every opening with every seed, in the order of a [grid] of these values, read as the release's runs were
    # (an earlier physics version's measurement settings: the same flow, read as that version read it)
    points = [{"theta": float(theta), "phi": float(phi), "s_over_r": float(s), "seed": int(seed)}
              for s in s_over_r_values for seed in seeds]
    sweep = Sweep(name=f"recommend-theta{theta:g}-phi{phi:g}", fidelity=fidelity, points=points,
                  source="recommend_slit", physics_version=version)
    planned = plan_runs(sweep)  # the scene's own checks of every point, before anything is written
    if progress:
        _announce(theta, phi, s_over_r_values, seeds, fidelity, base.release, nearest, base.root, target, workers)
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
                   probability: float | None = None, holding: float | None = None, retained=None,
                   E_K_level: float | None = None, on_outside: str = "simulate", release: str | None = None,
                   root=None, fidelity: str = "quick", s_over_r_values=None, seeds=(1,),
                   workers: int | None = None, progress: bool = True, dry_run: bool = False,
                   band_uncertainty: bool = True) -> Recommendation:
    """Recommended band of slit widths S [m] for boulders of radius ``r_star`` and larger.

    r_star (float): radius of the smallest boulder to control [m], in [0.01, 10] (:data:`R_STAR_RANGE`).
    theta (float): channel slope [deg], in [0, 90); phi (float): angle of repose of the material [deg], inside
        the range of the material map of the answering release's physics version
        (:data:`dem.scenes.slit_dam.MATERIAL_MAP_OF_PHYSICS`, :func:`dem.constitutive.repose_angle_range`): Eq. 6's
        (0, 35.95] for versions 2 and 3, the heaps' map for version 4.
    objective (str): one of :data:`OBJECTIVES` (module docstring), with its rule's parameters (None: the
        default of :data:`OBJECTIVE_DEFAULTS`; a parameter of another objective is refused):
        probability (float, (0, 1], full_retention: the least probability of stopping the boulders, 0.9),
        holding (float, [0, 1], full_retention: the least E_m of a delayed clog that counts as stopping, 0.9),
        retained ((low, high), 0 <= low < high <= 1, progressive: the range of E_m, (0.3, 0.9)),
        E_K_level (float, [0, 1], energy_breaking: the least E_K, 0.5).
    on_outside (str): "simulate" (fresh DEM runs, then answer) or "raise" (:class:`OutsideSampledRegion`).
    release (str | None): database release to answer from (None: the newest of the store that fresh runs did
        not make; a name absent from the shipped store is looked for in the default user store).
    root (str | os.PathLike | None): store folder (default: the shipped store); fresh runs go to it, or to the
        default user store when it is the shipped store (:mod:`designkit.stores`).
    fidelity (str): DEM preset of fresh runs, one of :data:`FRESH_RUN_FIDELITIES`; s_over_r_values: their
        openings (default: those sampled at the nearest slope); seeds: their lattice seeds (integers in
        [0, 2**63 - 1], the store's int64);
        workers: their process pool size (default one per CPU; 0 runs in this process); progress (bool): say
        what they are (the plan, with its estimated wall time) and show a progress bar.
    dry_run (bool): outside the sampled region, print the plan and raise :class:`DryRun` instead of running.
    band_uncertainty (bool): also give the 90 % intervals of the band's edges over the bootstrap refits.

    Raises ValueError naming the argument for invalid input, OutsideSampledRegion with ``on_outside="raise"``,
    DryRun (an OutsideSampledRegion) with ``dry_run``, ReleaseError for a release that cannot be found or
    joined, FreshRunsInterrupted on Ctrl-C during fresh runs.
    """
    parameters = {"probability": probability, "holding": holding, "retained": retained, "E_K_level": E_K_level}
    s_over_r_values, seeds, params = _check_inputs(r_star, theta, phi, objective, on_outside, parameters, fidelity,
                                                   s_over_r_values, seeds, workers, progress, release, root)
    if not isinstance(dry_run, bool) or not isinstance(band_uncertainty, bool):
        raise ValueError(f"dry_run and band_uncertainty must be True or False, got {dry_run!r:.40}, "
                         f"{band_uncertainty!r:.40}")
    r_star, theta, phi = float(r_star), float(theta), float(phi)
    located = locate(release, root)
    check_phi_for_release(phi, located)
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
        if dry_run:
            plan = fresh_run_plan(theta, phi, s_over_r_values, seeds, fidelity, located, check.nearest, workers)
            if progress:
                print(plan.text(), file=sys.stderr, flush=True)
            raise DryRun(message + "; dry run: nothing was run", check.reasons, plan)
        located, fresh_warnings = _simulate(theta, phi, s_over_r_values, fidelity=fidelity, seeds=seeds,
                                            base=located, workers=workers, progress=progress,
                                            nearest=check.nearest)
        surrogate = load_surrogate(located.release, root=located.root)
        check = surrogate.region.check(theta_over_phi, phi)
        if not check.inside:
            raise OutsideSampledRegion(f"the fresh DEM runs left no usable run at theta = {theta:g} deg, "
                                       f"phi = {phi:g} deg: " + "; ".join(check.reasons), check.reasons)
        source = "dem"

    scan = scan_openings(surrogate, theta_over_phi, phi)
    band = select_band(objective, scan["s_over_r"], scan["proba"], scan["E_m"], scan["E_K"], **params)
    grid = scan["s_over_r"]
    i, j = band.i, band.j
    mean_proba = scan["proba"][i:j + 1].mean(axis=0)
    k = int(np.argmax(mean_proba))
    centre = 0.5 * (grid[i] + grid[j])
    at_centre = surrogate.predict(theta_over_phi, phi, [centre])
    edges = {}
    if band_uncertainty:
        edges = band_edge_intervals(surrogate, theta_over_phi, phi, objective, params)
    warn = list(band.notes) + fresh_warnings
    warn += caveats(theta_over_phi, release=surrogate.release, note=surrogate.note,
                    fidelities=surrogate.table["fidelity"], origin=located.origin, store=located.root)
    warn += not_final_caveat(not_final_near(surrogate.table, surrogate.region, theta_over_phi, phi, float(grid[i]),
                                            float(grid[j])), surrogate.release)
    warn += unreachable_level_caveat(objective, params)
    fidelities = sorted(set(map(str, surrogate.table["fidelity"])))
    fidelity = fidelities[0] if len(fidelities) == 1 else "FIDELITY"  # a release of several presets: the user's pick
    warn += uncertain_verdict_caveat(band.met, edges.get("met_fraction"), theta=theta, phi=phi, fidelity=fidelity,
                                     objective=objective)
    return Recommendation(
        r_star=r_star, theta=theta, phi=phi, objective=objective,
        s_min=float(grid[i] * r_star), s_max=float(grid[j] * r_star),
        s_over_r_min=float(grid[i]), s_over_r_max=float(grid[j]),
        mechanism=MECHANISMS[k], probability=float(mean_proba[k]),
        E_m=float(at_centre["E_m"][0]), E_m_interval=(float(at_centre["E_m_low"][0]), float(at_centre["E_m_high"][0])),
        E_K=float(at_centre["E_K"][0]), E_K_interval=(float(at_centre["E_K_low"][0]), float(at_centre["E_K_high"][0])),
        source=source, release=surrogate.release, warnings=tuple(warn), origin=located.origin,
        store=str(located.root), band_rule=band.rule, meets_objective=band.met, why=band.why, parameters=params,
        s_over_r_min_interval=edges.get("min"), s_over_r_max_interval=edges.get("max"),
        band_met_fraction=edges.get("met_fraction"), material=material_of_release(phi, located),
        models=surrogate.models)


def scan_grid(surrogate, theta_over_phi: float, phi: float) -> np.ndarray:
    """The openings S/r scanned at a query: every ``S_OVER_R_STEP`` over those the release sampled there."""
    sampled = surrogate.region.s_over_r_values(theta_over_phi, phi)
    lo, hi = float(sampled.min()), float(sampled.max())
    return np.round(np.arange(lo, hi + 0.5 * S_OVER_R_STEP, S_OVER_R_STEP), 10)


def scan_openings(surrogate, theta_over_phi: float, phi: float) -> dict:
    """:meth:`Surrogate.predict` along :func:`scan_grid` (kept per surrogate for repeated queries)."""
    return surrogate.predict(theta_over_phi, phi, scan_grid(surrogate, theta_over_phi, phi))


def band_edge_intervals(surrogate, theta_over_phi: float, phi: float, objective: str, params: dict,
                        level: float = 0.9) -> dict:
    """The ``level`` intervals (central, by quantiles) of the band's lower and upper edges S/r over the
    bootstrap refits of ``surrogate`` (:meth:`designkit.surrogate.Surrogate.bootstrap`), each refit's band
    chosen by the same rule; ``met_fraction``, the fraction of refits in which the objective is met. Empty
    when the surrogate has no refits."""
    refits = surrogate.bootstrap()
    if not refits:
        return {}
    grid = scan_grid(surrogate, theta_over_phi, phi)
    lows, highs, met = [], [], []
    for pred in surrogate.bootstrap_predict(theta_over_phi, phi, grid):
        band = select_band(objective, grid, pred["proba"], pred["E_m"], pred["E_K"], **params)
        lows.append(band.s_over_r_min)
        highs.append(band.s_over_r_max)
        met.append(band.met)
    q = [(1.0 - level) / 2.0, (1.0 + level) / 2.0]
    lo, hi = np.quantile(lows, q, method="nearest"), np.quantile(highs, q, method="nearest")
    return {"min": (float(lo[0]), float(lo[1])), "max": (float(hi[0]), float(hi[1])),
            "met_fraction": float(np.mean(met))}
