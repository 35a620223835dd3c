"""Observables of the slit-check dam, heap and triaxial scenes.

Every quantity that Marchelli et al. (2020, Géotechnique 70(3)) report is computed here from particle
arrays, so that the engine, the database and the tests share one definition of each measurement.

Conventions: SI units; x downslope, y across the channel (0 ... W), z normal to the channel floor.
Positions, velocities and angular velocities are arrays of shape (n, 3); per-particle scalars (mass
[kg], moment of inertia [kg m^2], radius [m]) are arrays of shape (n,). Angles are in degrees at this
interface. The module is pure numpy and imports nothing else from the package.

Measurements
------------
- :func:`kinetic_energy`, :func:`upstream_kinetic_energy`: Eq. 7.
- :func:`flow_front`: v_f, h_f and Fr of Table 4.
- :func:`energy_breaking_efficiency`: E_K, Eq. 8.
- :func:`retention_efficiency`, :func:`mass_at_rest_upstream`: E_m, Eq. 9.
- :func:`retention_settled`: whether the upstream mass has stopped draining through the slit (a stop rule).
- :func:`clogging_layer_state`, :func:`clogging_times`: the control volume of Fig. 9b and t_stop(z) of
  Fig. 14.
- :func:`mechanism_features`, :func:`classify_mechanism`: the four mechanisms of Fig. 15.
- :func:`angle_of_repose`: the ten-segment heap slope of the validation section.
- :func:`ridge_repose_angles`: both flanks of a ridge at once, its crest found by the fit.
- :func:`stress_invariants`, :func:`friction_angle_from_stress_ratio`,
  :func:`peak_and_residual_friction`: Eq. 2 and the friction angles of Fig. 8.
"""

import math

import numpy as np

__all__ = [
    "MECHANISMS",
    "angle_of_repose",
    "ridge_repose_angles",
    "classify_mechanism",
    "clogging_layer_state",
    "clogging_times",
    "energy_breaking_efficiency",
    "flow_front",
    "FRONT_VELOCITIES",
    "friction_angle_from_stress_ratio",
    "kinetic_energy",
    "mass_at_rest_upstream",
    "mechanism_features",
    "peak_and_residual_friction",
    "retention_efficiency",
    "retention_settled",
    "stress_invariants",
    "upstream_kinetic_energy",
]

#: Clogging mechanisms of Fig. 15: rapid, progressive, bidimensional, ineffective.
MECHANISMS = ("R", "P", "B", "I")


# ---------------------------------------------------------------------------------------------------
# input validation
# ---------------------------------------------------------------------------------------------------


def _vectors(name, value, n=None):
    """Return `value` as a finite float array of shape (n, 3), or raise ValueError naming it."""
    a = np.asarray(value, dtype=float)
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"{name} must have shape (n, 3), got shape {a.shape}")
    if n is not None and a.shape[0] != n:
        raise ValueError(f"{name} must have shape ({n}, 3) to match the other arrays, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite (no NaN or inf)")
    return a


def _per_particle(name, value, n, *, positive=False, nonnegative=False):
    """Return `value` as a finite float array of shape (n,), checking its sign if asked."""
    a = np.asarray(value, dtype=float)
    if a.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},) to match the other arrays, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite (no NaN or inf)")
    if positive and np.any(a <= 0.0):
        raise ValueError(f"{name} must be > 0, got minimum {float(a.min())!r}")
    if nonnegative and np.any(a < 0.0):
        raise ValueError(f"{name} must be >= 0, got minimum {float(a.min())!r}")
    return a


def _scalar(name, value, *, low=None, high=None, low_open=False, high_open=False):
    """Return `value` as a finite float inside the stated bounds, or raise ValueError naming it."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real number, got {value!r}") from None
    if not math.isfinite(x):
        raise ValueError(f"{name} must be finite, got {x!r}")
    bad_low = low is not None and (x <= low if low_open else x < low)
    bad_high = high is not None and (x >= high if high_open else x > high)
    if bad_low or bad_high:
        lo = "-inf" if low is None else repr(low)
        hi = "inf" if high is None else repr(high)
        interval = ("(" if low_open or low is None else "[") + f"{lo}, {hi}" + (
            ")" if high_open or high is None else "]")
        raise ValueError(f"{name} must lie in {interval}, got {x!r}")
    return x


def _mask(name, value, n):
    """Return a boolean mask of shape (n,); None selects every particle."""
    if value is None:
        return np.ones(n, dtype=bool)
    a = np.asarray(value)
    if a.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got {a.shape}")
    if a.dtype != bool:
        raise ValueError(f"{name} must be a boolean array, got dtype {a.dtype}")
    return a


def _time_series(name_t, t, name_k, k):
    """Return a strictly increasing time array and a finite non-negative energy array of equal length."""
    t = np.asarray(t, dtype=float)
    k = np.asarray(k, dtype=float)
    if t.ndim != 1 or t.size < 2:
        raise ValueError(f"{name_t} must be a 1-D array of at least 2 times, got shape {t.shape}")
    if k.shape != t.shape:
        raise ValueError(f"{name_k} must have the shape of {name_t} {t.shape}, got {k.shape}")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(k))):
        raise ValueError(f"{name_t} and {name_k} must be finite (no NaN or inf)")
    if np.any(np.diff(t) <= 0.0):
        raise ValueError(f"{name_t} must be strictly increasing")
    if np.any(k < 0.0):
        raise ValueError(f"{name_k} is a kinetic energy and must be >= 0, got minimum {float(k.min())!r}")
    return t, k


def _trapezoid(y, t):
    """Trapezoid-rule integral of samples y over times t.

    Written out because numpy renamed the function (np.trapz before 2.0, np.trapezoid after) and the
    project supports both sides of the rename.
    """
    return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(t)))


def _particle_energies(velocities, angular_velocities, masses, inertias):
    """Validate the four particle arrays and return each particle's kinetic energy [J], shape (n,)."""
    v = _vectors("velocities", velocities)
    n = v.shape[0]
    w = _vectors("angular_velocities", angular_velocities, n)
    m = _per_particle("masses", masses, n, nonnegative=True)
    inertia = _per_particle("inertias", inertias, n, nonnegative=True)
    return 0.5 * m * np.einsum("ij,ij->i", v, v) + 0.5 * inertia * np.einsum("ij,ij->i", w, w)


# ---------------------------------------------------------------------------------------------------
# kinetic energy (Eq. 7)
# ---------------------------------------------------------------------------------------------------


def kinetic_energy(velocities, angular_velocities, masses, inertias, mask=None):
    """Translational plus rotational kinetic energy of a set of particles (article Eq. 7).

    K = sum_i ( 1/2 m_i |v_i|^2 + 1/2 I_i |w_i|^2 ), over the particles where `mask` is True.

    Parameters
    ----------
    velocities : array_like, shape (n, 3)
        Translational velocities [m/s].
    angular_velocities : array_like, shape (n, 3)
        Angular velocities [rad/s].
    masses : array_like, shape (n,)
        Masses [kg], >= 0.
    inertias : array_like, shape (n,)
        Moments of inertia about the centre [kg m^2], >= 0 (2/5 m r^2 for spheres).
    mask : array_like of bool, shape (n,), optional
        Particles to include; all when None.

    Returns
    -------
    float
        Kinetic energy [J]; 0.0 when no particle is selected.
    """
    e = _particle_energies(velocities, angular_velocities, masses, inertias)
    return float(e[_mask("mask", mask, e.size)].sum())


def upstream_kinetic_energy(positions, velocities, angular_velocities, masses, inertias, x_barrier):
    """Kinetic energy (Eq. 7) of the particles upstream of the barrier plane.

    The article measures K "only in the portion of the domain located upstream of the barrier
    position, regardless of the presence of the barrier", so the same call serves the barrier run and
    the undisturbed run.

    Parameters
    ----------
    positions : array_like, shape (n, 3)
        Particle centres [m].
    velocities, angular_velocities : array_like, shape (n, 3)
        [m/s] and [rad/s].
    masses, inertias : array_like, shape (n,)
        [kg] and [kg m^2].
    x_barrier : float
        Downslope coordinate of the upstream face of the barrier [m]; particles with centre
        x < x_barrier count.

    Returns
    -------
    float
        Kinetic energy upstream of the barrier [J].
    """
    x = _vectors("positions", positions)
    e = _particle_energies(velocities, angular_velocities, masses, inertias)
    if e.size != x.shape[0]:
        raise ValueError(f"positions has {x.shape[0]} rows but velocities has {e.size}")
    xb = _scalar("x_barrier", x_barrier)
    return float(e[x[:, 0] < xb].sum())


# ---------------------------------------------------------------------------------------------------
# flow front (Table 4)
# ---------------------------------------------------------------------------------------------------


FRONT_VELOCITIES = ("mean", "upper", "max")  # readings of v_f in a slab (flow_front's ``velocity``)


def flow_front(positions, velocities, radii, *, offset=1.0, section_thickness=0.2, g=9.81,
               height_quantile=0.95, velocity="mean"):
    """Front velocity, front height and Froude number at a section behind the foremost particle.

    The article (Table 4) measures "the section located 1 m behind the foremost particle". Here the
    section is a slab of thickness `section_thickness` centred at x_front - offset, where x_front is
    the largest centre x; a particle belongs to it when x_front - offset - section_thickness/2 <= x <
    x_front - offset + section_thickness/2.

    - v_f is read from the downslope velocities v_x of the slab's particles [m/s], as ``velocity`` says:
      "mean" their mean; "upper" the mean over the upper half of the slab (centres at or above the slab's
      median centre height), where a sheared flow is fastest; "max" the fastest grain of the slab. The
      article does not say which reading Table 4 uses ("methods differ").
    - h_f is the `height_quantile` quantile (numpy's default linear interpolation) of z + r over the
      slab [m]: a quantile rather than the maximum, so that one saltating grain does not set the
      height of the flow.
    - Fr = v_f / sqrt(g h_f).

    Parameters
    ----------
    positions : array_like, shape (n, 3)
        Particle centres [m].
    velocities : array_like, shape (n, 3)
        Particle velocities [m/s].
    radii : array_like, shape (n,)
        Particle radii [m], > 0.
    offset : float, optional
        Distance of the section behind the foremost centre [m], >= 0. Default 1.0 (article).
    section_thickness : float, optional
        Downslope thickness of the slab [m], > 0. Default 0.2 m (two grain diameters in the slit-dam
        scene: thick enough to hold a few grains per layer, thin against the 1 m offset).
    g : float, optional
        Gravitational acceleration [m/s^2], > 0.
    height_quantile : float, optional
        Quantile of the grain tops taken as the flow height, in [0, 1].
    velocity : str, optional
        One of :data:`FRONT_VELOCITIES`; default "mean".

    Returns
    -------
    dict
        ``v_f`` [m/s], ``h_f`` [m], ``Fr`` [-], ``x_front`` [m] and ``n_section`` (particles in the
        slab). With no particle in the slab the three flow values are NaN and ``n_section`` is 0.
    """
    x = _vectors("positions", positions)
    n = x.shape[0]
    v = _vectors("velocities", velocities, n)
    r = _per_particle("radii", radii, n, positive=True)
    offset = _scalar("offset", offset, low=0.0)
    thickness = _scalar("section_thickness", section_thickness, low=0.0, low_open=True)
    g = _scalar("g", g, low=0.0, low_open=True)
    quantile = _scalar("height_quantile", height_quantile, low=0.0, high=1.0)
    if velocity not in FRONT_VELOCITIES:
        raise ValueError(f"velocity must be one of {', '.join(FRONT_VELOCITIES)}, got {velocity!r:.40}")

    out = {"v_f": math.nan, "h_f": math.nan, "Fr": math.nan, "x_front": math.nan, "n_section": 0}
    if n == 0:
        return out
    x_front = float(x[:, 0].max())
    centre = x_front - offset
    in_slab = (x[:, 0] >= centre - 0.5 * thickness) & (x[:, 0] < centre + 0.5 * thickness)
    out["x_front"] = x_front
    out["n_section"] = int(in_slab.sum())
    if out["n_section"] == 0:
        return out
    v_slab = v[in_slab, 0]
    if velocity == "mean":
        v_f = float(v_slab.mean())
    elif velocity == "upper":
        z_slab = x[in_slab, 2]
        v_f = float(v_slab[z_slab >= np.median(z_slab)].mean())
    else:
        v_f = float(v_slab.max())
    h_f = float(np.quantile(x[in_slab, 2] + r[in_slab], quantile))
    out["v_f"] = v_f
    out["h_f"] = h_f
    # A slab lying below the floor has no meaningful depth; report no Froude number rather than an
    # imaginary one.
    out["Fr"] = v_f / math.sqrt(g * h_f) if h_f > 0.0 else math.nan
    return out


# ---------------------------------------------------------------------------------------------------
# efficiencies (Eqs. 8 and 9)
# ---------------------------------------------------------------------------------------------------


def energy_breaking_efficiency(t_barrier, K_barrier, t_undisturbed, K_undisturbed, t0, window, *,
                               n_grid=2001, time_tolerance=1e-9):
    """Energy-breaking efficiency E_K of the barrier (article Eq. 8).

    E_K = int_{t0}^{t0+window} (K_undisturbed - K_barrier) dt / int_{t0}^{t0+window} K_undisturbed dt.

    Both records are linearly interpolated (np.interp) onto one grid that spans [t0, t0 + window]:
    `n_grid` equally spaced times plus every sample time of either record inside the window. Keeping
    the samples as grid nodes makes the trapezoid rule exact for the piecewise-linear interpolants, so
    the result does not depend on `n_grid` or on how the two records were sampled. The article uses
    window = 10 sqrt(H/g) and t0 = the first particle-barrier contact.

    Parameters
    ----------
    t_barrier, K_barrier : array_like, shape (n_b,)
        Times [s], strictly increasing, and upstream kinetic energy with the barrier [J], >= 0.
    t_undisturbed, K_undisturbed : array_like, shape (n_u,)
        Same for the run without barrier.
    t0 : float
        Start of the window [s].
    window : float
        Length of the window [s], > 0.
    n_grid : int, optional
        Number of equally spaced grid times, >= 2.
    time_tolerance : float, optional
        Relative tolerance (times `window`) on the coverage check, >= 0, so that a record ending at
        t0 + window up to rounding is accepted.

    Returns
    -------
    float
        E_K [-]. It is not clipped: a value below 0 means the barrier run kept more energy upstream.

    Raises
    ------
    ValueError
        If a record does not cover the window (the message names it and says by how much), or if the
        undisturbed integral is <= 0.
    """
    tb, kb = _time_series("t_barrier", t_barrier, "K_barrier", K_barrier)
    tu, ku = _time_series("t_undisturbed", t_undisturbed, "K_undisturbed", K_undisturbed)
    t0 = _scalar("t0", t0)
    window = _scalar("window", window, low=0.0, low_open=True)
    tol = _scalar("time_tolerance", time_tolerance, low=0.0) * window
    if int(n_grid) != n_grid or n_grid < 2:
        raise ValueError(f"n_grid must be an integer >= 2, got {n_grid!r}")
    t1 = t0 + window

    for name, t in (("t_barrier", tb), ("t_undisturbed", tu)):
        if t[0] > t0 + tol:
            raise ValueError(f"{name} starts at {float(t[0])!r} s, {float(t[0] - t0)!r} s after the window start "
                             f"t0 = {t0!r} s; the record must cover [t0, t0 + window]")
        if t[-1] < t1 - tol:
            raise ValueError(f"{name} ends at {float(t[-1])!r} s, {float(t1 - t[-1])!r} s before the window end "
                             f"t0 + window = {t1!r} s; the record must cover [t0, t0 + window]")

    inside = np.concatenate([tb[(tb > t0) & (tb < t1)], tu[(tu > t0) & (tu < t1)]])
    grid = np.unique(np.concatenate([np.linspace(t0, t1, int(n_grid)), inside]))
    kb_grid = np.interp(grid, tb, kb)
    ku_grid = np.interp(grid, tu, ku)
    integral_u = _trapezoid(ku_grid, grid)
    if not integral_u > 0.0:
        raise ValueError(f"the integral of K_undisturbed over [t0, t0 + window] must be > 0, got "
                         f"{integral_u!r} J s; E_K is undefined without undisturbed kinetic energy")
    return _trapezoid(ku_grid - kb_grid, grid) / integral_u


def retention_efficiency(m_stop, m_base, m_tot, *, rtol=1e-9):
    """Retention efficiency E_m of the barrier (article Eq. 9).

    E_m = (m_stop - m_base) / (m_tot - m_base), with m_stop the mass at rest upstream of the barrier at
    the end of the barrier run, m_base the mass that stops upstream of the barrier plane without the
    barrier (basal friction alone) and m_tot the released mass. Both m_stop and m_base are meant to be
    measured with :func:`mass_at_rest_upstream` so that they count the same thing.

    E_m is not clipped below: m_stop < m_base gives a negative value, which is run-to-run scatter of
    the basal deposit and is worth keeping visible. m_stop may exceed m_tot by `rtol` (rounding in a
    sum of many masses); it is then taken as m_tot.

    Parameters
    ----------
    m_stop, m_base, m_tot : float
        Masses [kg], all >= 0, with m_tot > m_base and m_stop <= m_tot (1 + rtol).
    rtol : float, optional
        Relative tolerance of the m_stop <= m_tot check, >= 0.

    Returns
    -------
    float
        E_m [-], <= 1.
    """
    m_stop = _scalar("m_stop", m_stop, low=0.0)
    m_base = _scalar("m_base", m_base, low=0.0)
    m_tot = _scalar("m_tot", m_tot, low=0.0)
    rtol = _scalar("rtol", rtol, low=0.0)
    if not m_tot > m_base:
        raise ValueError(f"m_tot must be > m_base (Eq. 9 divides by m_tot - m_base), got m_tot = "
                         f"{m_tot!r} kg, m_base = {m_base!r} kg")
    if m_stop > m_tot * (1.0 + rtol):
        raise ValueError(f"m_stop must be <= m_tot (the barrier cannot hold more than was released), "
                         f"got m_stop = {m_stop!r} kg, m_tot = {m_tot!r} kg")
    m_stop = min(m_stop, m_tot)
    return (m_stop - m_base) / (m_tot - m_base)


def mass_at_rest_upstream(positions, velocities, masses, x_barrier, *, rest_speed=0.05):
    """Mass at rest upstream of the barrier plane [kg].

    Sum of m_i over particles with centre x_i < x_barrier and speed |v_i| < rest_speed. The slit-dam
    scene uses this one function for both m_stop (barrier run) and m_base (undisturbed run, same
    x_barrier) of Eq. 9, so that the two masses follow the same definition of "at rest".

    Parameters
    ----------
    positions, velocities : array_like, shape (n, 3)
        Centres [m] and velocities [m/s].
    masses : array_like, shape (n,)
        Masses [kg], >= 0.
    x_barrier : float
        Downslope coordinate of the barrier's upstream face [m].
    rest_speed : float, optional
        Speed below which a particle counts as at rest [m/s], > 0. Default 0.05 m/s: half a grain
        diameter per second for D = 0.1 m, far below the flow speeds of Table 4 (3.6-8.3 m/s).

    Returns
    -------
    float
        Mass at rest upstream [kg].
    """
    x = _vectors("positions", positions)
    n = x.shape[0]
    v = _vectors("velocities", velocities, n)
    m = _per_particle("masses", masses, n, nonnegative=True)
    xb = _scalar("x_barrier", x_barrier)
    rest_speed = _scalar("rest_speed", rest_speed, low=0.0, low_open=True)
    speed = np.sqrt(np.einsum("ij,ij->i", v, v))
    return float(m[(x[:, 0] < xb) & (speed < rest_speed)].sum())


def retention_settled(t, m_upstream, m_tot, settle_fraction, settle_duration, *, t_start=None):
    """Whether the mass upstream of the barrier has stopped draining through the slit (a stop rule).

    Rule: with t the latest observation and D = ``settle_duration``, let t_j be the latest observation at or
    before t - D that is not earlier than ``t_start``. The upstream mass has settled when such a t_j exists and

        m_upstream(t_j) - m_upstream(t) < settle_fraction · m_tot · D,

    i.e. the mass that left the region upstream of the barrier face over (at least) the last D seconds is
    less than ``settle_fraction`` of the released mass per second: the mean outflow through the slit over that
    time is below settle_fraction · m_tot [kg/s]. The comparison is strict (an outflow exactly at the rate
    does not settle); a mass that grew (a grain bouncing back upstream) counts as no outflow. The grains left
    upstream may still move: this rule ends a run whose slit passes almost nothing, where the kinetic-energy
    rest rule would wait for the last grain to stop.

    Parameters
    ----------
    t : array_like, shape (n,)
        Observation times [s], strictly increasing, n >= 1.
    m_upstream : array_like, shape (n,)
        Mass upstream of the barrier face at each observation [kg], >= 0.
    m_tot : float
        Released mass [kg], > 0: the scale of the rate.
    settle_fraction : float
        Outflow rate below which the mass counts as settled, as a fraction of m_tot per second [1/s], in
        (0, 1].
    settle_duration : float
        D, how long the outflow must stay below the rate [s], > 0.
    t_start : float, optional
        Earliest time [s] the window may begin (the end of the E_K window in the slit-dam scene); None: the
        first observation.

    Returns
    -------
    bool
        True when the rule holds at the latest observation.
    """
    t = np.asarray(t, dtype=float)
    m_up = np.asarray(m_upstream, dtype=float)
    if t.ndim != 1 or t.size < 1:
        raise ValueError(f"t must be a 1-D array of at least 1 time, got shape {t.shape}")
    if m_up.shape != t.shape:
        raise ValueError(f"m_upstream must have the shape of t {t.shape}, got {m_up.shape}")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(m_up))):
        raise ValueError("t and m_upstream must be finite (no NaN or inf)")
    if np.any(np.diff(t) <= 0.0):
        raise ValueError("t must be strictly increasing")
    if np.any(m_up < 0.0):
        raise ValueError(f"m_upstream is a mass and must be >= 0 [kg], got minimum {float(m_up.min())!r}")
    m_tot = _scalar("m_tot", m_tot, low=0.0, low_open=True)
    fraction = _scalar("settle_fraction", settle_fraction, low=0.0, high=1.0, low_open=True)
    duration = _scalar("settle_duration", settle_duration, low=0.0, low_open=True)
    start = t[0] if t_start is None else _scalar("t_start", t_start)
    # observation times are sums of time steps: a lag of D within rounding of t - D counts as D
    tolerance = 1e-9 * max(1.0, abs(float(t[-1])))
    j = int(np.searchsorted(t, t[-1] - duration + tolerance, side="right")) - 1
    if j < 0 or t[j] < start - tolerance:
        return False
    return bool(m_up[j] - m_up[-1] < fraction * m_tot * duration)


# ---------------------------------------------------------------------------------------------------
# clogging (Fig. 9b and Fig. 14)
# ---------------------------------------------------------------------------------------------------


def clogging_layer_state(positions, velocities, angular_velocities, masses, inertias, radii_mean, *,
                         x_barrier, slit_y_min, slit_y_max, H, n_layers=10, K_threshold=1e-5,
                         length_in_radii=4.0):
    """State of the layers of the control volume at the slit (article Fig. 9b).

    The control volume is a cuboid as wide as the slit (slit_y_min <= y < slit_y_max), H high
    (0 <= z < H) and 4 r long just upstream of the barrier face (x_barrier - 4 r <= x < x_barrier,
    r = radii_mean), cut into `n_layers` equal layers along z. A particle belongs to the layer that
    holds its centre. A layer is clogged when it holds at least one particle and the summed kinetic
    energy (Eq. 7) of its particles is below `K_threshold` (the article uses 1e-5 J).

    Parameters
    ----------
    positions, velocities, angular_velocities : array_like, shape (n, 3)
        Centres [m], velocities [m/s], angular velocities [rad/s].
    masses, inertias : array_like, shape (n,)
        [kg] and [kg m^2].
    radii_mean : float
        Mean particle radius r [m], > 0; the control volume is `length_in_radii` r long.
    x_barrier : float
        Downslope coordinate of the barrier's upstream face [m].
    slit_y_min, slit_y_max : float
        Cross-channel edges of the slit [m], slit_y_max > slit_y_min.
    H : float
        Height of the barrier and of the control volume [m], > 0.
    n_layers : int, optional
        Number of layers along z, >= 1 (article: 10).
    K_threshold : float, optional
        Kinetic energy below which an occupied layer is clogged [J], > 0 (article: 1e-5 J).
    length_in_radii : float, optional
        Length of the control volume along x in units of radii_mean, > 0 (article: 4).

    Returns
    -------
    clogged : ndarray of bool, shape (n_layers,)
        Layer k (from the floor up) is clogged.
    counts : ndarray of int, shape (n_layers,)
        Particles per layer.
    K_layer : ndarray of float, shape (n_layers,)
        Kinetic energy per layer [J].
    """
    x = _vectors("positions", positions)
    e = _particle_energies(velocities, angular_velocities, masses, inertias)
    if e.size != x.shape[0]:
        raise ValueError(f"positions has {x.shape[0]} rows but velocities has {e.size}")
    r = _scalar("radii_mean", radii_mean, low=0.0, low_open=True)
    xb = _scalar("x_barrier", x_barrier)
    y_lo = _scalar("slit_y_min", slit_y_min)
    y_hi = _scalar("slit_y_max", slit_y_max)
    if not y_hi > y_lo:
        raise ValueError(f"slit_y_max must be > slit_y_min, got slit_y_min = {y_lo!r} m, "
                         f"slit_y_max = {y_hi!r} m")
    H = _scalar("H", H, low=0.0, low_open=True)
    if int(n_layers) != n_layers or n_layers < 1:
        raise ValueError(f"n_layers must be an integer >= 1, got {n_layers!r}")
    n_layers = int(n_layers)
    K_threshold = _scalar("K_threshold", K_threshold, low=0.0, low_open=True)
    length = _scalar("length_in_radii", length_in_radii, low=0.0, low_open=True) * r

    inside = ((x[:, 0] >= xb - length) & (x[:, 0] < xb)
              & (x[:, 1] >= y_lo) & (x[:, 1] < y_hi)
              & (x[:, 2] >= 0.0) & (x[:, 2] < H))
    # Rounding in z / dz can put a centre just below H into index n_layers; it belongs to the top layer.
    layer = np.minimum((x[inside, 2] / (H / n_layers)).astype(np.int64), n_layers - 1)
    counts = np.bincount(layer, minlength=n_layers)
    K_layer = np.bincount(layer, weights=e[inside], minlength=n_layers)
    clogged = (counts > 0) & (K_layer < K_threshold)
    return clogged, counts, K_layer


def clogging_times(times, clogged_history, t0):
    """Clogging time t_stop(z) of each layer of the control volume (article Fig. 14).

    The article defines t_stop(z) as the time between the first impact and the clogging of layer z,
    and notes that clogging proceeds "through the alternation of locking and unlocking of the
    outlet". A layer that locks and then unlocks has not clogged, so t_stop is taken from the start of
    the *last* uninterrupted clogged period, the one that lasts to the end of the record:

        t_stop = max(t_start - t0, 0),   t_start = first sample time of that final clogged period,

    NaN where the layer is not clogged at the last sample. It is clipped at 0 when the final period
    began before t0 (a layer filled by grains that stopped before the first impact). The resolution
    is the sampling interval of `times`.

    Parameters
    ----------
    times : array_like, shape (n_times,)
        Sample times [s], strictly increasing.
    clogged_history : array_like of bool, shape (n_times, n_layers)
        The ``clogged`` output of :func:`clogging_layer_state` at each time.
    t0 : float
        Time of the first particle-barrier contact [s].

    Returns
    -------
    ndarray of float, shape (n_layers,)
        t_stop for each layer from the floor up [s], NaN where not clogged at the end.
    """
    t, c = _clogged_history(times, clogged_history)
    t0 = _scalar("t0", t0)

    n_times, n_layers = c.shape
    # Index of the last unclogged sample per layer (-1 when clogged throughout); the final clogged
    # period starts right after it.
    not_clogged = ~c
    last_open = np.where(not_clogged.any(axis=0),
                         n_times - 1 - np.argmax(not_clogged[::-1], axis=0), -1)
    t_stop = np.full(n_layers, np.nan)
    done = c[-1]
    t_stop[done] = np.maximum(t[last_open[done] + 1] - t0, 0.0)
    return t_stop


# ---------------------------------------------------------------------------------------------------
# clogging mechanism (Fig. 15)
# ---------------------------------------------------------------------------------------------------


def _validate_t_stop(t_stop):
    t = np.asarray(t_stop, dtype=float)
    if t.ndim != 1 or t.size < 1:
        raise ValueError(f"t_stop must be a 1-D array with one entry per layer, got shape {t.shape}")
    if np.any(np.isinf(t)):
        raise ValueError("t_stop must be finite or NaN (NaN marks a layer not clogged), got inf")
    if np.any(t[np.isfinite(t)] < 0.0):
        raise ValueError("t_stop must be >= 0 where finite (times since the first impact)")
    return t


def mechanism_features(t_stop, E_m, *, H, g=9.81):
    """Numbers that :func:`classify_mechanism` decides on, for storage beside the mechanism.

    Parameters
    ----------
    t_stop : array_like, shape (n_layers,)
        Clogging times from :func:`clogging_times` [s], NaN where a layer is not clogged.
    E_m : float
        Retention efficiency (Eq. 9) [-], <= 1 (slightly negative values are accepted as scatter).
    H : float
        Barrier height [m], > 0; times are scaled by sqrt(H/g) as in the article's Fig. 14.
    g : float, optional
        Gravitational acceleration [m/s^2], > 0.

    Returns
    -------
    dict
        ``n_layers``; ``n_clogged`` (layers clogged at the end); ``clogged_fraction`` =
        n_clogged / n_layers [-]; ``tau_first`` and ``tau_last``, the smallest and largest scaled
        clogging time t_stop / sqrt(H/g) over the clogged layers [-] (NaN when none is clogged); ``E_m``.
    """
    t = _validate_t_stop(t_stop)
    E_m = _scalar("E_m", E_m, high=1.0 + 1e-9)
    H = _scalar("H", H, low=0.0, low_open=True)
    g = _scalar("g", g, low=0.0, low_open=True)
    tau = t[np.isfinite(t)] / math.sqrt(H / g)
    return {
        "n_layers": int(t.size),
        "n_clogged": int(tau.size),
        "clogged_fraction": tau.size / t.size,
        "tau_first": float(tau.min()) if tau.size else math.nan,
        "tau_last": float(tau.max()) if tau.size else math.nan,
        "E_m": E_m,
    }


def classify_mechanism(t_stop, E_m, *, H, g=9.81, min_clogged_fraction=0.1, full_height_fraction=0.9,
                       rapid_time=135.0, low_retention=0.2, significant_fraction=0.5):
    """Clogging mechanism of a slit-dam run, one of R, P, B, I (article Fig. 15).

    The article describes the mechanisms in words only; this is the operational rule, applied in
    order, on the features of :func:`mechanism_features` (f = fraction of layers clogged at the end,
    tau_last = latest scaled clogging time t_stop / sqrt(H/g) among them):

    1. f < min_clogged_fraction                        -> "I" ineffective
    2. f >= full_height_fraction and tau_last <= rapid_time -> "R" rapid
    3. E_m < low_retention                             -> "B" bidimensional
    4. f >= significant_fraction                       -> "P" progressive
    5. otherwise                                       -> "B" bidimensional

    Thresholds and why (all from the article's text, not fitted to runs):

    - min_clogged_fraction = 0.1: I is "clogging does not occur at all"; with ten layers this means no
      layer holds grains at rest at the end.
    - full_height_fraction = 0.9: R "concerns the full outlet height"; one layer of ten may stay empty
      because the deposit's free surface is rough on the scale of a grain (a layer is 1.35 D here).
    - rapid_time = 135: the article calls clogging "rapid" when it happens "usually within the first
      50 s"; 50 s / sqrt(1.35 m / 9.81 m/s^2) = 135 scaled units. Later full clogging is the
      "delay in time" of P.
    - low_retention = 0.2: B is the case where "the barrier retention efficiency is very low, and yet
      a stable structure forms"; "very low" is read as under a fifth of the mass the barrier could
      hold (m_tot - m_base), against the "intermediate retention" of P.
    - significant_fraction = 0.5: P is "clogging of a significant height of the outlet", read as at
      least half of it; a clogged structure lower than that, holding a fair mass, is the arch at the
      slit that anticipates a basal stop, which the article files under B on gentle slopes ("clogging
      occurs rapidly ... but concerns a small number of layers").

    Parameters
    ----------
    t_stop : array_like, shape (n_layers,)
        Clogging times [s] from :func:`clogging_times`, NaN where not clogged.
    E_m : float
        Retention efficiency (Eq. 9) [-].
    H : float
        Barrier height [m], > 0.
    g : float, optional
        Gravitational acceleration [m/s^2], > 0.
    min_clogged_fraction, full_height_fraction, significant_fraction : float, optional
        Fractions of the layers [-], in [0, 1].
    rapid_time : float, optional
        Largest scaled clogging time of a rapid clog [-], > 0.
    low_retention : float, optional
        Retention efficiency below which a clogged slit is bidimensional [-].

    Returns
    -------
    str
        One of "R", "P", "B", "I".
    """
    for name, value in (("min_clogged_fraction", min_clogged_fraction),
                        ("full_height_fraction", full_height_fraction),
                        ("significant_fraction", significant_fraction)):
        _scalar(name, value, low=0.0, high=1.0)
    _scalar("rapid_time", rapid_time, low=0.0, low_open=True)
    _scalar("low_retention", low_retention)
    f = mechanism_features(t_stop, E_m, H=H, g=g)
    if f["clogged_fraction"] < min_clogged_fraction or f["n_clogged"] == 0:
        return "I"
    if f["clogged_fraction"] >= full_height_fraction and f["tau_last"] <= rapid_time:
        return "R"
    if f["E_m"] < low_retention:
        return "B"
    if f["clogged_fraction"] >= significant_fraction:
        return "P"
    return "B"


# ---------------------------------------------------------------------------------------------------
# angle of repose (heap validation)
# ---------------------------------------------------------------------------------------------------


def _segment_tops(h, z, r, edges):
    """(horizontal, height) centres [m] of the highest particle (largest top z + r) of each non-empty segment
    between consecutive ``edges`` [m], in segment order, as an array of shape (k, 2); the last segment is closed
    on the right."""
    # searchsorted on the inner edges puts the maximum into the last segment (closed on the right).
    segment = np.searchsorted(edges[1:-1], h, side="right")
    top = z + r
    points = []
    for k in range(len(edges) - 1):
        members = np.flatnonzero(segment == k)
        if members.size:
            i = members[np.argmax(top[members])]
            points.append((h[i], z[i]))
    return np.array(points).reshape(-1, 2)


def angle_of_repose(horizontal, height, radii, *, n_segments=10):
    """Angle of repose of one heap flank by the article's ten-segment method.

    The flank is split along the horizontal coordinate into `n_segments` equal segments between its
    minimum and maximum; in each non-empty segment the highest particle (largest top, height + r) is
    taken, and its centre (horizontal, height) is one point. A least-squares line through the points
    gives the slope, and phi = atan(|slope|).

    The caller chooses the flank and passes the horizontal distance from the crest (or any horizontal
    coordinate along the flank) for the particles of that flank only.

    Parameters
    ----------
    horizontal : array_like, shape (n,)
        Horizontal coordinate of the particle centres along the flank [m].
    height : array_like, shape (n,)
        Height of the centres above the plate [m].
    radii : array_like, shape (n,)
        Particle radii [m], > 0.
    n_segments : int, optional
        Number of segments, >= 2 (article: 10).

    Returns
    -------
    dict
        ``phi_deg`` [deg], ``slope`` [-] and ``intercept`` [m] of the fitted line height = slope *
        horizontal + intercept, and ``points``, array shape (k, 2) of the (horizontal, height) centres
        used, k <= n_segments.
    """
    h = np.asarray(horizontal, dtype=float)
    if h.ndim != 1:
        raise ValueError(f"horizontal must be a 1-D array, got shape {h.shape}")
    n = h.size
    h = _per_particle("horizontal", h, n)
    z = _per_particle("height", height, n)
    r = _per_particle("radii", radii, n, positive=True)
    if int(n_segments) != n_segments or n_segments < 2:
        raise ValueError(f"n_segments must be an integer >= 2, got {n_segments!r}")
    n_segments = int(n_segments)
    if n < 2 or not h.max() > h.min():
        raise ValueError("horizontal must span a non-zero range (at least two distinct values) to "
                         "split the flank into segments")

    points = _segment_tops(h, z, r, np.linspace(h.min(), h.max(), n_segments + 1))
    if points.shape[0] < 2 or not np.ptp(points[:, 0]) > 0.0:
        raise ValueError("fewer than two segments with distinct highest-particle positions; "
                         "the flank cannot be fitted with a line")
    slope, intercept = np.polyfit(points[:, 0], points[:, 1], 1)
    return {"phi_deg": float(np.degrees(np.arctan(abs(slope)))), "slope": float(slope),
            "intercept": float(intercept), "points": points}


def ridge_repose_angles(horizontal, height, radii, *, lo=None, hi=None, n_segments=20, n_crest=1001):
    """Angles of both flanks of a ridge-shaped heap, fitted together with the crest's position.

    The article's rule for the points, the fit of a tent for the line: [lo, hi] (default: the span of the
    grains) is split into ``n_segments`` equal segments (20 across the plate of the heap test: ten per flank);
    in each non-empty segment the highest particle (largest top, height + r) gives one point, its centre
    (horizontal, height). Through the points a continuous two-piece line is fitted by least squares,

        height = h − t_l (c − horizontal)  for horizontal ≤ c,    height = h − t_r (horizontal − c)  beyond,

    the crest c scanned over ``n_crest`` values between the second and the second-last point (at least two
    points on each side), h, t_l and t_r solved linearly for each c. φ_l = atan t_l, φ_r = atan t_r (signed:
    a negative angle is a flank that does not fall away from the crest), φ their mean.

    Unlike :func:`angle_of_repose` applied to the two halves of a plate, the split between the flanks
    follows the heap: a crest off the plate's centre does not put part of one flank into the other (on a
    synthetic ridge of 25° and 35° flanks whose crest lies 2 D off the centre of a 20 D plate, the halves'
    fit reads the 35° flank as 29°).

    Parameters
    ----------
    horizontal, height, radii : array_like, shape (n,)
        Horizontal coordinate across the ridge [m], height above the plate [m] and radius (> 0) [m] of the
        particle centres.
    lo, hi : float, optional
        Span of the segments [m] (the plate's edges); default min and max of ``horizontal``.
    n_segments : int
        Segments over [lo, hi], >= 4. n_crest : int, crest positions tried, >= 3.

    Returns
    -------
    dict
        ``phi_deg``, ``phi_left_deg``, ``phi_right_deg`` [deg]; ``slope_left`` t_l, ``slope_right`` t_r [-];
        ``crest_x`` c [m], ``crest_height`` h [m]; ``rms_residual`` [m] of the points about the tent;
        ``points``, array (k, 2) of the (horizontal, height) points; ``n_left_points``, ``n_right_points``.
    """
    h = np.asarray(horizontal, dtype=float)
    if h.ndim != 1:
        raise ValueError(f"horizontal must be a 1-D array, got shape {h.shape}")
    n = h.size
    h = _per_particle("horizontal", h, n)
    z = _per_particle("height", height, n)
    r = _per_particle("radii", radii, n, positive=True)
    if int(n_segments) != n_segments or n_segments < 4:
        raise ValueError(f"n_segments must be an integer >= 4, got {n_segments!r}")
    if int(n_crest) != n_crest or n_crest < 3:
        raise ValueError(f"n_crest must be an integer >= 3, got {n_crest!r}")
    if n < 4:
        raise ValueError("at least four particles are needed to fit two flanks")
    lo = float(h.min()) if lo is None else _scalar("lo", lo)
    hi = float(h.max()) if hi is None else _scalar("hi", hi)
    if not hi > lo:
        raise ValueError(f"hi must exceed lo, got lo = {lo!r}, hi = {hi!r}")
    inside = (h >= lo) & (h <= hi)
    h, z, r = h[inside], z[inside], r[inside]
    points = _segment_tops(h, z, r, np.linspace(lo, hi, int(n_segments) + 1))
    if points.shape[0] < 4:
        raise ValueError(f"only {points.shape[0]} segments hold particles; at least four are needed to fit "
                         "two flanks")
    x, y = points[:, 0], points[:, 1]
    crests = np.linspace(x[1], x[-2], int(n_crest))
    # height = h + t_l min(x − c, 0) − t_r max(x − c, 0): linear in (h, t_l, t_r), solved for every c at once
    d = x[None, :] - crests[:, None]
    a = np.stack([np.ones_like(d), np.minimum(d, 0.0), -np.maximum(d, 0.0)], axis=2)  # (n_crest, k, 3)
    coef = np.linalg.solve(np.einsum("cki,ckj->cij", a, a), np.einsum("cki,k->ci", a, y)[..., None])[..., 0]
    sse_all = np.sum((np.einsum("cki,ci->ck", a, coef) - y) ** 2, axis=1)
    best = int(np.argmin(sse_all))
    sse, c, (h0, t_l, t_r) = float(sse_all[best]), float(crests[best]), coef[best]
    phi_l, phi_r = float(np.degrees(np.arctan(t_l))), float(np.degrees(np.arctan(t_r)))
    return {"phi_deg": 0.5 * (phi_l + phi_r), "phi_left_deg": phi_l, "phi_right_deg": phi_r,
            "slope_left": float(t_l), "slope_right": float(t_r), "crest_x": c, "crest_height": float(h0),
            "rms_residual": math.sqrt(sse / x.size), "points": points,
            "n_left_points": int(np.sum(x <= c)), "n_right_points": int(np.sum(x > c))}


# ---------------------------------------------------------------------------------------------------
# triaxial test (Eq. 2)
# ---------------------------------------------------------------------------------------------------


def stress_invariants(sigma_x, sigma_y, sigma_z):
    """Mean and deviatoric stress of the triaxial test (article Eq. 2).

    p = (sigma_x + sigma_y + sigma_z) / 3,  q = sigma_z - sigma_x (z is the axial direction).

    Parameters
    ----------
    sigma_x, sigma_y, sigma_z : float or array_like (broadcastable shapes)
        Principal wall stresses [Pa], compression positive.

    Returns
    -------
    p, q : float or ndarray
        Mean stress [Pa] and deviatoric stress [Pa], with the broadcast shape of the inputs.
    """
    sx, sy, sz = (np.asarray(s, dtype=float) for s in (sigma_x, sigma_y, sigma_z))
    for name, s in (("sigma_x", sx), ("sigma_y", sy), ("sigma_z", sz)):
        if not np.all(np.isfinite(s)):
            raise ValueError(f"{name} must be finite (no NaN or inf)")
    try:
        sx, sy, sz = np.broadcast_arrays(sx, sy, sz)
    except ValueError:
        raise ValueError(f"sigma_x, sigma_y, sigma_z must have broadcastable shapes, got "
                         f"{sx.shape}, {sy.shape}, {sz.shape}") from None
    p = (sx + sy + sz) / 3.0
    q = sz - sx
    if p.ndim == 0:
        return float(p), float(q)
    return p, q


def friction_angle_from_stress_ratio(q_over_p):
    """Mobilised friction angle for triaxial compression from eta = q/p.

    With sigma_1 = sigma_z and sigma_2 = sigma_3 = sigma_x, Mohr-Coulomb gives
    sin psi = (sigma_1 - sigma_3) / (sigma_1 + sigma_3) = 3 eta / (6 + eta).

    Parameters
    ----------
    q_over_p : float or array_like
        Stress ratio eta [-], in [0, 3] (eta = 3 is psi = 90 deg; eta < 0 is extension).

    Returns
    -------
    float or ndarray
        psi [deg], with the shape of the input.
    """
    eta = np.asarray(q_over_p, dtype=float)
    if not np.all(np.isfinite(eta)):
        raise ValueError("q_over_p must be finite (no NaN or inf)")
    if np.any(eta < 0.0) or np.any(eta > 3.0):
        raise ValueError(f"q_over_p must lie in [0, 3] for triaxial compression, got range "
                         f"[{float(eta.min())!r}, {float(eta.max())!r}]")
    psi = np.degrees(np.arcsin(3.0 * eta / (6.0 + eta)))
    return float(psi) if psi.ndim == 0 else psi


def peak_and_residual_friction(axial_strain, q_over_p, *, residual_from=0.8):
    """Peak and residual internal friction angles from a triaxial stress-ratio record.

    The peak ratio is max(eta); the residual ratio is the mean of eta over the samples with
    axial_strain >= residual_from * max(axial_strain), the tail where the article's curves (Fig. 7)
    have decayed to a plateau. Both are turned into angles by
    :func:`friction_angle_from_stress_ratio`.

    Parameters
    ----------
    axial_strain : array_like, shape (n,)
        Axial strain epsilon_z [-], compression positive, with max > 0.
    q_over_p : array_like, shape (n,)
        Stress ratio eta at each strain [-], in [0, 3].
    residual_from : float, optional
        Fraction of the largest strain where the residual tail starts, in (0, 1).

    Returns
    -------
    dict
        ``psi_peak``, ``psi_res`` [deg] and ``eta_peak``, ``eta_res`` [-].
    """
    e = np.asarray(axial_strain, dtype=float)
    if e.ndim != 1 or e.size < 1:
        raise ValueError(f"axial_strain must be a 1-D array, got shape {e.shape}")
    e = _per_particle("axial_strain", e, e.size)
    eta = _per_particle("q_over_p", q_over_p, e.size)
    frac = _scalar("residual_from", residual_from, low=0.0, high=1.0, low_open=True, high_open=True)
    if not e.max() > 0.0:
        raise ValueError(f"axial_strain must reach a positive value, got maximum {float(e.max())!r}")
    eta_peak = float(eta.max())
    eta_res = float(eta[e >= frac * e.max()].mean())
    return {"psi_peak": friction_angle_from_stress_ratio(eta_peak),
            "psi_res": friction_angle_from_stress_ratio(eta_res),
            "eta_peak": eta_peak, "eta_res": eta_res}


# ---------------------------------------------------------------------------------------------------
# clogging mechanism, rule v2 (Fig. 13-15): the clogged height over time
# ---------------------------------------------------------------------------------------------------
#
# Rule v1 (classify_mechanism) counts clogged layers and calls any clog with E_m < 0.2 bidimensional. Rule
# v2 follows the clogged height h(t) instead: how high the lasting clog reaches, how soon, and whether it
# grew in steps. Both stay; the database stores v1's letter.

#: Default step time of rule v2 [-]: the time a grain needs to fall from rest through the barrier height H,
#: sqrt(2 H / g), in the article's time unit sqrt(H / g): sqrt(2) = 1.414.
STEP_TIME = math.sqrt(2.0)


def clogging_height(t_stop, *, H, g=9.81):
    """The lasting clogged height h(tau) in front of the slit, as a staircase.

    Layer k (from the floor up, of n) spans z/H from k/n to (k+1)/n. From the scaled clogging time
    tau_k = t_stop_k / sqrt(H/g) on, layer k is clogged for good (t_stop marks the start of its final,
    lasting clogged period, :func:`clogging_times`), so the height of the lasting clog at tau is

        h(tau) = max{(k+1)/n : tau_k <= tau}   (0 before the first lasting clog),

    the top of the highest layer clogged for good by then, as a fraction of H. h never falls. Layers
    below h need not be clogged (an arch may stand over a layer that holds no grain at rest).

    Parameters
    ----------
    t_stop : array_like, shape (n_layers,)
        Clogging times [s] from :func:`clogging_times`, NaN where a layer is not clogged at the end.
    H : float
        Barrier height [m], > 0.
    g : float, optional
        Gravitational acceleration [m/s^2], > 0.

    Returns
    -------
    tau : ndarray of float, shape (n_steps,)
        Scaled times t / sqrt(H/g) [-] at which h rises, strictly increasing; empty when no layer is
        clogged at the end.
    h : ndarray of float, shape (n_steps,)
        h [-] (fraction of H) from each of those times on, strictly increasing, in (0, 1].
    """
    t = _validate_t_stop(t_stop)
    H = _scalar("H", H, low=0.0, low_open=True)
    g = _scalar("g", g, low=0.0, low_open=True)
    layers = np.flatnonzero(np.isfinite(t))
    tau = t[layers] / math.sqrt(H / g)
    top = (layers + 1) / t.size
    steps_tau, steps_h = [], []
    # by time, and at one time from the lowest layer up: the last layer of a time is its highest
    for tau_k, top_k in sorted(zip(tau.tolist(), top.tolist())):
        if steps_h and top_k <= steps_h[-1]:
            continue
        if steps_tau and tau_k == steps_tau[-1]:
            steps_h[-1] = top_k
        else:
            steps_tau.append(tau_k)
            steps_h.append(top_k)
    return np.array(steps_tau, dtype=float), np.array(steps_h, dtype=float)


def _clogged_history(times, clogged_history):
    """Validated (times [s], clogged history of shape (n_times, n_layers)), for :func:`clogging_times` and
    :func:`clogging_history_features`."""
    t = np.asarray(times, dtype=float)
    if t.ndim != 1 or t.size < 1:
        raise ValueError(f"times must be a 1-D array of at least one time, got shape {t.shape}")
    if not np.all(np.isfinite(t)):
        raise ValueError("times must be finite (no NaN or inf)")
    if np.any(np.diff(t) <= 0.0):
        raise ValueError("times must be strictly increasing")
    c = np.asarray(clogged_history)
    if c.ndim != 2 or c.shape[0] != t.size:
        raise ValueError(f"clogged_history must have shape (n_times, n_layers) = ({t.size}, n_layers), "
                         f"got {c.shape}")
    if c.dtype != bool:
        raise ValueError(f"clogged_history must be a boolean array, got dtype {c.dtype}")
    return t, c


def clogging_history_features(times, clogged_history, *, H, g=9.81, min_lock_time=STEP_TIME):
    """Lockings of the layers that were later undone, seen in the whole clogged history.

    The article's progressive clogging grows "through the alternation of locking and unlocking of the
    outlet". A locking of layer k is a run of consecutive samples at which it is clogged; its duration is
    the time from its first sample to the first sample after it at which the layer is not clogged, scaled
    by sqrt(H/g). It is an unlocking when it ends before the last sample and lasted at least
    `min_lock_time`: a shorter one is a grain at rest for an instant, not a structure. The final period of a
    layer clogged at the last sample is its lasting clog (t_stop), never an unlocking.

    Parameters
    ----------
    times : array_like, shape (n_times,)
        Sample times [s], strictly increasing (the ``t`` column of a run's ``clogging.csv``).
    clogged_history : array_like of bool, shape (n_times, n_layers)
        Clogged state of each layer at each sample (its ``layer_0 ... layer_9`` columns).
    H : float
        Barrier height [m], > 0.
    g : float, optional
        Gravitational acceleration [m/s^2], > 0.
    min_lock_time : float, optional
        Shortest locking that counts [-, units of sqrt(H/g)], >= 0. Default sqrt(2) = 1.414, the fall of a
        grain from rest through the height H, sqrt(2 H / g) (0.52 s for H = 1.35 m): a locking that lasted
        that long carried the flow arriving above it.

    Returns
    -------
    dict
        ``n_unlockings``, the number of lockings that counted and were undone; ``unlocked_layers``, the
        layers with at least one, from the floor up (tuple of int); ``t_unlockings``, the time of the first
        unclogged sample after each [s], sorted.
    """
    t, c = _clogged_history(times, clogged_history)
    H = _scalar("H", H, low=0.0, low_open=True)
    g = _scalar("g", g, low=0.0, low_open=True)
    min_lock = _scalar("min_lock_time", min_lock_time, low=0.0)
    unit = math.sqrt(H / g)
    t_unlock, layers = [], set()
    for k in range(c.shape[1]):
        column = c[:, k]
        start = None
        for i in range(t.size):
            if column[i] and start is None:
                start = i
            elif not column[i] and start is not None:
                if (t[i] - t[start]) / unit >= min_lock:
                    t_unlock.append(float(t[i]))
                    layers.add(k)
                start = None
    return {"n_unlockings": len(t_unlock), "unlocked_layers": tuple(sorted(layers)),
            "t_unlockings": sorted(t_unlock)}


def mechanism_features_v2(t_stop, E_m, *, H, g=9.81, times=None, clogged_history=None, full_height=0.9,
                          min_lock_time=STEP_TIME):
    """Numbers that :func:`classify_mechanism_v2` decides on, from h(tau) of :func:`clogging_height`.

    Parameters
    ----------
    t_stop : array_like, shape (n_layers,)
        Clogging times [s] from :func:`clogging_times`, NaN where a layer is not clogged at the end.
    E_m : float
        Retention efficiency (Eq. 9) [-], <= 1 (slightly negative values are accepted as scatter).
    H : float
        Barrier height [m], > 0.
    g : float, optional
        Gravitational acceleration [m/s^2], > 0.
    times, clogged_history : array_like, optional
        The run's whole clogged history (:func:`clogging_history_features`), both or neither. Its last
        sample must be clogged exactly where t_stop is finite.
    full_height : float, optional
        Height h [-] that ``tau_full`` waits for, in (0, 1].
    min_lock_time : float, optional
        As in :func:`clogging_history_features` [-], >= 0.

    Returns
    -------
    dict
        ``n_layers``; ``n_clogged`` (layers clogged at the end); ``h_end``, the final clogged height h [-]
        (0 when none); ``tau_first``, the scaled time of the first lasting clog [-]; ``tau_top``, when h
        reached h_end [-]; ``tau_full``, when h first reached `full_height` [-] (NaN if never);
        ``growth`` = tau_top - tau_first [-] (the times are NaN and growth 0 when nothing is clogged);
        ``n_unlockings`` from the history (None without one); ``E_m``.
    """
    t = _validate_t_stop(t_stop)
    E_m = _scalar("E_m", E_m, high=1.0 + 1e-9)
    full_height = _scalar("full_height", full_height, low=0.0, high=1.0, low_open=True)
    _scalar("min_lock_time", min_lock_time, low=0.0)
    tau, h = clogging_height(t, H=H, g=g)
    n_unlockings = None
    if (times is None) != (clogged_history is None):
        raise ValueError("times and clogged_history must be given together, or neither")
    if times is not None:
        _, c = _clogged_history(times, clogged_history)
        if c.shape[1] != t.size:
            raise ValueError(f"clogged_history must have one column per layer of t_stop ({t.size}), "
                             f"got {c.shape[1]}")
        if not np.array_equal(c[-1], np.isfinite(t)):
            raise ValueError("clogged_history must end clogged exactly where t_stop is finite: "
                             f"last sample {c[-1].astype(int).tolist()}, t_stop finite at "
                             f"{np.isfinite(t).astype(int).tolist()}")
        n_unlockings = clogging_history_features(times, clogged_history, H=H, g=g,
                                                 min_lock_time=min_lock_time)["n_unlockings"]
    full = np.flatnonzero(h >= full_height)
    return {
        "n_layers": int(t.size),
        "n_clogged": int(np.isfinite(t).sum()),
        "h_end": float(h[-1]) if h.size else 0.0,
        "tau_first": float(tau[0]) if tau.size else math.nan,
        "tau_top": float(tau[-1]) if tau.size else math.nan,
        "tau_full": float(tau[full[0]]) if full.size else math.nan,
        "growth": float(tau[-1] - tau[0]) if tau.size else 0.0,
        "n_unlockings": n_unlockings,
        "E_m": E_m,
    }


def classify_mechanism_v2(t_stop, E_m, *, H, g=9.81, times=None, clogged_history=None, full_height=0.9,
                          rapid_time=135.0, significant_height=0.5, small_retention=0.1, step_time=STEP_TIME,
                          min_lock_time=STEP_TIME):
    """Clogging mechanism of a slit-dam run, rule v2: one of R, P, B, I (article Fig. 15), timed.

    The rule reads the lasting clogged height h(tau) of :func:`clogging_height` (h = top of the highest
    layer clogged for good by the scaled time tau = t / sqrt(H/g), as a fraction of H) through the
    features of :func:`mechanism_features_v2`, and applies, first match wins:

    1. no layer clogged at the end                                   -> "I" ineffective
    2. tau_full <= rapid_time (h reached full_height by then)        -> "R" rapid
    3. h_end < significant_height and E_m < small_retention          -> "I" ineffective
    4. h_end >= significant_height and (growth > step_time
       or tau_top > rapid_time or n_unlockings >= 1)                 -> "P" progressive
    5. otherwise                                                     -> "B" bidimensional

    (tau_full: when h first reached full_height; tau_top: when h reached its final value h_end; growth =
    tau_top - tau_first, tau_first the first lasting clog; n_unlockings: lockings undone, only counted when
    the history is given.) h never falls, so a clog that reached full_height stays there.

    Thresholds (defaults) and their sources:

    - full_height = 0.9: R "concerns the full outlet height"; the top of the highest clogged layer must
      reach 0.9 H, so the top layer (a tenth of H, 1.35 grain diameters here) may stay unclogged where the
      deposit's free surface is rough on the scale of a grain.
    - rapid_time = 135: "clogging occurs rapidly (usually within the first 50 s)";
      50 s / sqrt(1.35 m / 9.81 m/s^2) = 50 / 0.3710 = 134.8, rounded to 135. A clog that reaches full
      height later is the "delay in time" of P.
    - significant_height = 0.5: P is "clogging of a significant height of the outlet", read as at least
      half of it; a lasting clog lower than that is the low arch of B (or of I, next item).
    - small_retention = 0.1: I is "clogging does not occur at all", and yet "a small amount of material
      always remains behind the barrier wings, therefore zero retention efficiency is never achieved in
      practice". A clog lower than half the outlet that holds E_m < 0.1 is read as that small amount, not
      as the "stable structure" of B; "small" as under a tenth of the mass the barrier could hold
      (m_tot - m_base) is a reading of the words, not a number of the article.
    - step_time = sqrt(2) = 1.414: P grows "through the alternation of locking and unlocking", "with some
      delay in time (especially for the upper layers)". Layers that clog for good within the time a grain
      falls from rest through H, sqrt(2 H / g) = sqrt(2) sqrt(H/g) (0.52 s for H = 1.35 m), clog in one
      event; the height grew in steps when its top clogged later than that after the first lasting clog.
    - min_lock_time = sqrt(2): see :func:`clogging_history_features`; only used with a history.

    With the history, an unlocking is seen directly; without it (the database stores t_stop only) the
    steps of h(tau) and the delay stand for it.

    Parameters
    ----------
    t_stop : array_like, shape (n_layers,)
        Clogging times [s] from :func:`clogging_times`, NaN where not clogged at the end.
    E_m : float
        Retention efficiency (Eq. 9) [-], <= 1.
    H : float
        Barrier height [m], > 0.
    g : float, optional
        Gravitational acceleration [m/s^2], > 0.
    times, clogged_history : array_like, optional
        Sample times [s], shape (n_times,), and clogged state, bool of shape (n_times, n_layers): the
        run's ``clogging.csv``. Both or neither.
    full_height, significant_height : float, optional
        Clogged heights as fractions of H [-], in (0, 1].
    rapid_time : float, optional
        Latest scaled time at which a rapid clog reaches full_height [-], > 0.
    small_retention : float, optional
        Retention efficiency under which a low clog is ineffective [-], in [0, 1].
    step_time, min_lock_time : float, optional
        Scaled times [-], >= 0.

    Returns
    -------
    str
        One of "R", "P", "B", "I".
    """
    _scalar("rapid_time", rapid_time, low=0.0, low_open=True)
    _scalar("significant_height", significant_height, low=0.0, high=1.0, low_open=True)
    _scalar("small_retention", small_retention, low=0.0, high=1.0)
    _scalar("step_time", step_time, low=0.0)
    f = mechanism_features_v2(t_stop, E_m, H=H, g=g, times=times, clogged_history=clogged_history,
                              full_height=full_height, min_lock_time=min_lock_time)
    if f["n_clogged"] == 0:
        return "I"
    if f["tau_full"] <= rapid_time:
        return "R"
    if f["h_end"] < significant_height and f["E_m"] < small_retention:
        return "I"
    unlocked = f["n_unlockings"] is not None and f["n_unlockings"] >= 1
    if f["h_end"] >= significant_height and (f["growth"] > step_time or f["tau_top"] > rapid_time or unlocked):
        return "P"
    return "B"


__all__ += ["STEP_TIME", "classify_mechanism_v2", "clogging_height", "clogging_history_features",
            "mechanism_features_v2"]
