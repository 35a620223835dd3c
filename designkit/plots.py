"""Design charts (matplotlib): each function draws on the ``ax`` it is given and returns it.

- :func:`state_diagram`: mechanism regions in (S/r, θ/φ) with the sampled runs on top (article Fig. 16).
- :func:`efficiency_curves`: E_m and E_K against S/r at one slope, with 90 % bands and the runs.
- :func:`recommended_band`: the recommended S/r band of an objective against θ/φ.
- :func:`replicate_state_diagram`: every sampled point of one φ as a bar split by its mechanism frequencies over
  the seeds, with its seed count (a release with replicates).
"""

from __future__ import annotations

import numpy as np

from .common import MECHANISMS

__all__ = ["MECHANISM_COLOURS", "state_diagram", "efficiency_curves", "recommended_band", "replicate_state_diagram"]

MECHANISM_COLOURS = {"R": "#b2182b", "P": "#ef8a62", "B": "#67a9cf", "I": "#999999"}
MECHANISM_NAMES = {"R": "rapid", "P": "progressive", "B": "bidimensional", "I": "ineffective"}


def _mechanism_legend(ax, **where):
    """The four mechanisms' colours and names as the legend of ``ax``, placed by ``where`` (loc, bbox_to_anchor)."""
    from matplotlib.patches import Patch
    ax.legend(handles=[Patch(color=MECHANISM_COLOURS[m], label=f"{m}: {MECHANISM_NAMES[m]}") for m in MECHANISMS],
              fontsize="small", **where)


def state_diagram(ax, surrogate, *, phi: float | None = None, resolution: int = 120):
    """Most probable mechanism over the sampled S/r and θ/φ ranges at ``phi`` (default the most sampled)."""
    from matplotlib.colors import ListedColormap

    table = surrogate.table
    phi = float(table["phi"].mode()[0]) if phi is None else phi
    rows = table[np.isclose(table["phi"], phi)]
    s = np.linspace(table["s_over_r"].min(), table["s_over_r"].max(), resolution)
    t = np.linspace(rows["theta_over_phi"].min(), rows["theta_over_phi"].max(), resolution)
    S, T = np.meshgrid(s, t)
    X = np.column_stack([T.ravel(), S.ravel(), np.full(S.size, phi)])
    raw = surrogate.classifier.predict_proba(X)  # the most probable letter is the same at any temperature
    labels = surrogate.classifier.classes_[np.argmax(raw, axis=1)]
    index = np.array([MECHANISMS.index(m) for m in labels]).reshape(S.shape)
    cmap = ListedColormap([MECHANISM_COLOURS[m] for m in MECHANISMS])
    ax.pcolormesh(S, T, index, cmap=cmap, vmin=-0.5, vmax=len(MECHANISMS) - 0.5, alpha=0.35, shading="auto")
    for m in MECHANISMS:
        pts = rows[rows["mechanism"] == m]
        ax.scatter(pts["s_over_r"], pts["theta_over_phi"], c=MECHANISM_COLOURS[m], edgecolors="k", s=40, zorder=3)
    _mechanism_legend(ax, loc="upper right")
    ax.set_xlabel("S/r [-]")
    ax.set_ylabel(r"$\theta/\phi$ [-]")
    ax.set_title(f"Clogging mechanism, phi = {phi:g} deg (release {surrogate.release})")
    return ax


def efficiency_curves(ax, surrogate, theta_over_phi: float, *, phi: float | None = None):
    """E_m and E_K against S/r at one slope: surrogate means, 90 % bands, and the runs at that slope."""
    table = surrogate.table
    phi = float(table["phi"].mode()[0]) if phi is None else phi
    s = np.linspace(table["s_over_r"].min(), table["s_over_r"].max(), 200)
    pred = surrogate.predict(theta_over_phi, phi, s)
    runs = table[np.isclose(table["theta_over_phi"], theta_over_phi, atol=1e-3) & np.isclose(table["phi"], phi)]
    for name, colour in (("E_m", "tab:blue"), ("E_K", "tab:orange")):
        ax.plot(s, pred[name], color=colour, label=f"{name} (surrogate)")
        ax.fill_between(s, pred[f"{name}_low"], pred[f"{name}_high"], color=colour, alpha=0.2)
        ax.scatter(runs["s_over_r"], runs[name], color=colour, edgecolors="k", zorder=3, label=f"{name} (DEM runs)")
    ax.set_xlabel("S/r [-]")
    ax.set_ylabel("efficiency [-]")
    ax.set_title(rf"$\theta/\phi$ = {theta_over_phi:.2f}, phi = {phi:g} deg")
    ax.legend(fontsize="small")
    return ax


def recommended_band(ax, surrogate, *, objective: str = "progressive", phi: float | None = None,
                     n: int = 25, r_star: float = 1.0):
    """The recommended S/r band of ``objective`` against θ/φ, over the sampled slopes."""
    from .recommend import recommend_slit

    table = surrogate.table
    phi = float(table["phi"].mode()[0]) if phi is None else phi
    rows = table[np.isclose(table["phi"], phi)]
    slopes = np.linspace(rows["theta_over_phi"].min(), rows["theta_over_phi"].max(), n)
    lo, hi = [], []
    for top in slopes:
        rec = recommend_slit(r_star, top * phi, phi, objective=objective, on_outside="raise", band_uncertainty=False,
                             release=surrogate.release, root=surrogate.root)
        lo.append(rec.s_over_r_min)
        hi.append(rec.s_over_r_max)
    ax.fill_betweenx(slopes, lo, hi, color="tab:green", alpha=0.4, label=f"{objective} band")
    ax.plot(lo, slopes, color="tab:green")
    ax.plot(hi, slopes, color="tab:green")
    ax.set_xlabel("S/r* [-]")
    ax.set_ylabel(r"$\theta/\phi$ [-]")
    ax.set_title(f"Recommended openings, {objective}, phi = {phi:g} deg")
    ax.legend(fontsize="small")
    return ax


def replicate_state_diagram(ax, stats, *, phi: float, title: str | None = None):
    """Every point of ``stats`` (:func:`designkit.acquisition.point_statistics`) at ``phi`` [deg]: at (S/r, θ/φ)
    a bar whose segments are the frequencies of R, P, B and I over the point's runs, in that order, and its run
    count above it. Bars are 0.8 of the closest spacing of the sampled S/r wide and 0.5 of that of θ/φ high.
    Raises ValueError when ``stats`` has no point at ``phi``."""
    from matplotlib.patches import Rectangle

    rows = stats[np.isclose(stats["phi"].to_numpy(float), phi)]
    if rows.empty:
        raise ValueError(f"phi: no sampled point at phi = {phi!r} deg (sampled: {sorted(set(stats['phi']))})")

    def spacing(values):
        gaps = np.diff(np.unique(np.round(values, 9)))
        return float(gaps.min()) if len(gaps) else 1.0

    width = 0.8 * spacing(rows["s_over_r"].to_numpy(float))
    height = 0.5 * spacing(rows["theta_over_phi"].to_numpy(float))
    for r in rows.itertuples(index=False):
        x = r.s_over_r - width / 2
        y = r.theta_over_phi - height / 2
        for m in MECHANISMS:
            share = r.counts.get(m, 0) / r.n
            if share > 0:
                ax.add_patch(Rectangle((x, y), width * share, height, facecolor=MECHANISM_COLOURS[m],
                                       edgecolor="none"))
                x += width * share
        ax.add_patch(Rectangle((r.s_over_r - width / 2, y), width, height, fill=False, edgecolor="k", lw=0.6))
        ax.text(r.s_over_r, y + height * 1.08, str(r.n), ha="center", va="bottom", fontsize="x-small")
    ax.set_xlim(rows["s_over_r"].min() - width, rows["s_over_r"].max() + width)
    ax.set_ylim(rows["theta_over_phi"].min() - 1.5 * height, rows["theta_over_phi"].max() + 1.5 * height)
    _mechanism_legend(ax, loc="upper left", bbox_to_anchor=(1.01, 1.0))  # beside the points, not on them
    ax.set_xlabel("S/r [-]")
    ax.set_ylabel(r"$\theta/\phi$ [-]")
    ax.set_title(title if title is not None else f"Mechanism frequencies over the seeds, phi = {phi:g} deg")
    return ax
