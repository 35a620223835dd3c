"""The one-figure report of a recommendation: ``python -m designkit report ... --out report.png|.html``.

Four panels: the state diagram at the query's φ (most probable mechanism over S/r and θ/φ, the runs on top)
with the query's slope marked; E_m and E_K against S/r* at the query's slope with their calibrated 90 %
intervals; the mechanism probabilities along S/r*; in each S/r* panel the recommended band shaded (its edges'
bootstrap intervals hatched). The caption gives the answer, the release and the warnings. ``.html`` embeds
the PNG and the answer as text.
"""

from __future__ import annotations

import base64
import html
import io
import textwrap
from pathlib import Path

import numpy as np

from .common import MECHANISMS
from .plots import MECHANISM_COLOURS, MECHANISM_NAMES, state_diagram

__all__ = ["answer_text", "figure_caption", "models_text", "report_figure", "write_report", "REPORT_SUFFIXES"]

REPORT_SUFFIXES = (".png", ".html")


def figure_caption(rec, width: int = 95) -> str:
    """The text answer as the figure prints it beside its panels: every line at most ``width`` characters, a
    long line continued under its own indent plus four spaces, the explanation wrapped once (not cut again)."""
    out = []
    for line in answer_text(rec, width):
        indent = " " * (len(line) - len(line.lstrip()))
        out.append(textwrap.fill(line, width, subsequent_indent=indent + "    ", break_on_hyphens=False))
    return "\n".join(out)


def models_text(models: dict) -> str:
    """The families of :attr:`designkit.recommend.Recommendation.models` in words."""
    scaled = ("as the classifier gives them" if models["temperature"] is None
              else f"temperature-scaled, T = {models['temperature']:.2f}")
    regressors = (f"{models['E_m']} for E_m and E_K" if models["E_m"] == models["E_K"]
                  else f"{models['E_m']} for E_m, {models['E_K']} for E_K")
    return f"{models['classifier']} for the mechanism (probabilities {scaled}), {regressors}"


def answer_text(rec, width: int = 110) -> list[str]:
    """The answer as lines of text (what ``python -m designkit recommend`` prints); the explanation of a missed
    objective is wrapped at ``width`` characters, its continuation lines indented under it."""
    lo, hi = rec.E_m_interval
    klo, khi = rec.E_K_interval
    params = ", ".join(f"{k} {v}" for k, v in (rec.parameters or {}).items())
    lines = [f"Slit for boulders of r* = {rec.r_star:g} m and larger, theta = {rec.theta:g} deg, phi = {rec.phi:g} "
             f"deg, objective {rec.objective} ({params}):"]
    band = (f"S = {rec.s_min:.3g} to {rec.s_max:.3g} m   (S/r* = {rec.s_over_r_min:.3g} to "
            f"{rec.s_over_r_max:.3g})")
    if rec.meets_objective:
        lines.append(f"  {band}")
    else:
        lines.append("  no sampled opening meets this objective here.")
        lines.append(f"  nearest alternative: {band} (rule {rec.band_rule})")
        lines += textwrap.wrap(rec.why, width, initial_indent="  why: ", subsequent_indent="       ")
    if rec.s_over_r_min_interval is not None:
        (a, b), (c, d) = rec.s_over_r_min_interval, rec.s_over_r_max_interval
        lines.append(f"  band edges over bootstrap refits (90 %): S/r* from {a:.3g}-{b:.3g} to {c:.3g}-{d:.3g}; "
                     f"objective met in {100 * rec.band_met_fraction:.0f} % of the refits")
    lines.append(f"  mechanism {rec.mechanism} with probability {rec.probability:.2f} (mean over the band)")
    lines.append(f"  E_m = {rec.E_m:.2f} (90 % interval {lo:.2f} to {hi:.2f}), "
                 f"E_K = {rec.E_K:.2f} (90 % interval {klo:.2f} to {khi:.2f}), at the band centre")
    if rec.material is not None:
        m = rec.material
        lines.append(f"  material: mu_s = {m['mu_s']:.3f}, mu_r = {m['mu_r']:.4f}, the friction of phi = {rec.phi:g} "
                     f"deg in this release ({m['map']} map, physics {m['physics_version']}); phi alone does not fix "
                     f"the outcome (book: the phi study), so the answer is for debris of this friction")
    data = "the shipped database" if rec.origin == "shipped" else "your own runs"
    how = "fresh DEM runs made now and " if rec.source == "dem" else ""
    lines.append(f"  source: {how}{data}, release {rec.release} of store {rec.store}")
    if rec.models is not None:
        lines.append(f"  models: {models_text(rec.models)}")
    lines += [f"  warning: {w}" for w in rec.warnings]
    return lines


def _shade(ax, rec, vertical=True):
    colour = "tab:green" if rec.meets_objective else "tab:grey"
    ax.axvspan(rec.s_over_r_min, rec.s_over_r_max, color=colour, alpha=0.18,
               label="band" if rec.meets_objective else "nearest alternative")
    for edge in (rec.s_over_r_min_interval, rec.s_over_r_max_interval):
        if edge is not None and edge[1] > edge[0]:
            ax.axvspan(edge[0], edge[1], facecolor="none", edgecolor=colour, hatch="//", lw=0.0)


def report_figure(rec, surrogate):
    """The report's matplotlib Figure for recommendation ``rec`` answered from ``surrogate``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .recommend import scan_grid

    top = rec.theta / rec.phi
    s = scan_grid(surrogate, top, rec.phi)
    pred = surrogate.predict(top, rec.phi, s)
    fig, axes = plt.subplots(2, 2, figsize=(12, 9))
    ax = axes[0, 0]
    state_diagram(ax, surrogate, phi=rec.phi)
    ax.axhline(top, color="k", ls="--", lw=1.2)
    ax.annotate(f"query theta/phi = {top:.2f}", (ax.get_xlim()[0], top), xytext=(4, 4),
                textcoords="offset points", fontsize="small")
    ax.plot([rec.s_over_r_min, rec.s_over_r_max], [top, top], color="tab:green", lw=5, solid_capstyle="butt")
    ax.set_title(f"Clogging mechanism, phi = {rec.phi:g} deg; band at the query's slope")
    for ax, name, colour in ((axes[0, 1], "E_m", "tab:blue"), (axes[0, 1], "E_K", "tab:orange")):
        ax.plot(s, pred[name], color=colour, label=f"{name}")
        ax.fill_between(s, pred[f"{name}_low"], pred[f"{name}_high"], color=colour, alpha=0.2,
                        label=f"{name} 90 % interval")
    table = surrogate.table
    near = table[np.isclose(table["theta_over_phi"], top, atol=1e-3) & np.isclose(table["phi"], rec.phi)]
    for name, colour in (("E_m", "tab:blue"), ("E_K", "tab:orange")):
        if len(near):
            axes[0, 1].scatter(near["s_over_r"], near[name], color=colour, edgecolors="k", zorder=3,
                               label=f"{name} DEM runs")
    axes[0, 1].set_ylim(0, 1)
    axes[0, 1].set_ylabel("efficiency [-]")
    axes[0, 1].set_title(f"E_m and E_K at theta = {rec.theta:g} deg (theta/phi = {top:.2f})")
    ax = axes[1, 0]
    for k, m in enumerate(MECHANISMS):
        ax.plot(s, pred["proba"][:, k], color=MECHANISM_COLOURS[m], lw=2, label=f"{m}: {MECHANISM_NAMES[m]}")
    ax.set_ylim(0, 1)
    ax.set_ylabel("probability [-]")
    ax.set_title("Mechanism probabilities along the opening")
    for ax in (axes[0, 1], axes[1, 0]):
        _shade(ax, rec)
        ax.set_xlabel("S/r* [-]")
        secondary = ax.secondary_xaxis("top", functions=(lambda x: x * rec.r_star, lambda x: x / rec.r_star))
        secondary.set_xlabel(f"S [m] for r* = {rec.r_star:g} m")
        ax.legend(fontsize="x-small", loc="best")
    axes[1, 1].axis("off")
    caption = figure_caption(rec)
    axes[1, 1].text(0.0, 1.0, caption, va="top", ha="left", family="monospace", fontsize=6.6,
                    transform=axes[1, 1].transAxes)
    fig.suptitle(f"designkit report: {rec.objective}, r* = {rec.r_star:g} m, theta = {rec.theta:g} deg, "
                 f"phi = {rec.phi:g} deg (release {rec.release})")
    fig.tight_layout()
    return fig


def write_report(rec, surrogate, out) -> Path:
    """Write the report of ``rec`` to ``out`` (``.png``, or ``.html`` with the PNG embedded and the answer as
    text); return the path."""
    import matplotlib.pyplot as plt

    out = Path(out)
    if out.suffix.lower() not in REPORT_SUFFIXES:
        raise ValueError(f"out must end in {' or '.join(REPORT_SUFFIXES)}, got {str(out)!r}")
    fig = report_figure(rec, surrogate)
    try:
        if out.suffix.lower() == ".png":
            fig.savefig(out, dpi=130)
        else:
            buffer = io.BytesIO()
            fig.savefig(buffer, format="png", dpi=130)
            image = base64.b64encode(buffer.getvalue()).decode("ascii")
            text = html.escape("\n".join(answer_text(rec)))
            out.write_text(f"<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>designkit report</title>"
                           f"</head><body>\n<img alt=\"designkit report\" src=\"data:image/png;base64,{image}\">\n"
                           f"<pre>{text}</pre>\n</body></html>\n", encoding="utf-8")
    finally:
        plt.close(fig)
    return out
