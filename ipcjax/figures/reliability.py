"""Figures of failure probabilities: where each controller's design points are, and how
each method's estimate and interval settle as rollouts are spent."""

from __future__ import annotations

import math

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

__all__ = ["design_point_figure", "convergence_figure", "METHOD_LABELS"]

METHOD_LABELS = {
    "mc": "crude Monte Carlo",
    "form": "FORM",
    "sorm": "SORM",
    "is": "importance sampling",
    "subset": "subset simulation",
}
_COLOURS = {"mc": "0.35", "form": "C1", "sorm": "C2", "is": "C0", "subset": "C3"}


def _panels(n: int, width: float, height: float, **kw):
    """A figure of ``n`` panels, three to a row."""
    cols = min(3, n)
    rows = math.ceil(n / cols)
    return plt.subplots(rows, cols, figsize=(width * cols, height * rows), squeeze=False, **kw)


def _finish(fig, axes, n: int, ylabel: str, title: str, fontsize: float):
    for ax in axes[:, 0]:
        ax.set_ylabel(ylabel)
    for ax in list(axes.flat)[n:]:
        ax.set_visible(False)
    fig.suptitle(title, fontsize=fontsize)
    fig.tight_layout()
    return fig


def _count(v, _pos=None) -> str:
    """A count in at most four characters: 500, 2k, 20k, 1.5M (``"10000"`` beside
    ``"20000"`` on a log axis ran together)."""
    for scale, suffix in ((1e9, "G"), (1e6, "M"), (1e3, "k")):
        if abs(v) >= scale:
            return f"{v / scale:g}{suffix}"
    return f"{v:g}"


def _log_ticks(axis, limits, counts: bool = False) -> None:
    """Labelled ticks on a log axis: 1, 2, 5 per decade over a narrow range (which may hold
    no power of ten), the decades over a wide one; ``counts``: labels as 2k, 20k."""
    decades = np.log10(limits[1] / limits[0])
    subs = (1.0, 2.0, 5.0) if decades < 2.5 else (1.0,)
    every = max(1, int(np.ceil(decades / 6)))  # at most about six labels
    axis.set_major_locator(LogLocator(base=10.0**every, subs=subs))
    axis.set_major_formatter(FuncFormatter(_count if counts else (lambda v, _pos: f"{v:g}")))
    axis.set_minor_formatter(NullFormatter())


def design_point_figure(estimates: dict, names, units=None):
    """One panel per controller: the standard-normal coordinates ``u*_i`` of its design
    points (bars; the most probable one solid), ``beta`` in the title. ``estimates``:
    ``{controller: Estimate}`` (FORM's or SORM's)."""
    fig, axes = _panels(len(estimates), 4.2, 3.4, sharey=True)
    x = np.arange(len(names))
    labels = [n.replace("_", "\n") + (f" [{units[n]}]" if units else "") for n in names]
    for ax, (controller, e) in zip(axes.flat, estimates.items(), strict=False):
        points = e.design_points[:3]
        width = 0.8 / max(1, len(points))
        for k, p in enumerate(points):
            ax.bar(
                x + (k - (len(points) - 1) / 2) * width,
                p.u,
                width,
                color="C0" if k == 0 else "none",
                edgecolor="C0",
                hatch=None if k == 0 else "//",
                label=f"beta = {p.beta:.2f}",
            )
        if points:  # the most probable point in the inputs' own values
            for xi, (name, v) in zip(x, points[0].x.items(), strict=True):
                text = f"x{v:.3g}" if units and units.get(name) == "x" else f"{v:.3g}"
                y = points[0].u[xi]
                ax.annotate(
                    text,
                    (xi - (len(points) - 1) / 2 * width, y),
                    fontsize=7,
                    ha="center",
                    va="bottom" if y >= 0 else "top",
                    xytext=(0, 2 if y >= 0 else -2),
                    textcoords="offset points",
                )
        ax.axhline(0, color="0.5", lw=0.8)
        ax.margins(y=0.12)  # room for the value labels above and below the bars
        ax.set_xticks(x, labels, fontsize=8)
        title = controller.upper()
        if points and points[0].beta < 0:
            title += "\n(the median fails: nearest safe points)"
        if points:
            ax.legend(fontsize=7, loc="best", title="design points", title_fontsize=7)
        else:
            title += "\n(no failure found by FORM)"
        ax.set_title(title, fontsize=10)
        ax.grid(axis="y", alpha=0.3)
    return _finish(
        fig,
        axes,
        len(estimates),
        "u* (standard deviations)",
        "Most probable failure points: how far each input is pushed "
        "(labels: the most probable point's values)",
        11,
    )


def convergence_figure(results: dict, exact: dict | None = None):
    """One panel per controller: each method's estimate (line) and 95 % interval (band)
    against the rollouts spent so far; FORM and SORM as points at their cost.
    ``results``: ``{controller: {method: Estimate}}``; ``exact``: ``{controller: p}``."""
    fig, axes = _panels(len(results), 4.4, 3.5)
    for ax, (controller, by_method) in zip(axes.flat, results.items(), strict=False):
        for method, e in by_method.items():
            colour, label = _COLOURS[method], METHOD_LABELS[method]
            h = np.asarray([[np.nan if v is None else v for v in row] for row in e.history], float)
            if method in ("form", "sorm"):
                if e.p_failure > 0 and np.isfinite(e.p_failure):
                    ax.plot([e.rollouts], [e.p_failure], "D", color=colour, label=label)
                continue
            if not len(h):
                continue
            n, p, lo, hi = h.T
            ok = p > 0
            if ok.any():
                ax.plot(n[ok], p[ok], "-o", ms=2.5, color=colour, label=label)
                ax.fill_between(n[ok], np.maximum(lo[ok], 1e-300), hi[ok], color=colour, alpha=0.15)
            elif np.isfinite(hi[-1]):
                ax.plot(n[-1:], hi[-1:], "v", color=colour, label=f"{label}: upper bound")
        if exact and controller in exact:
            ax.axhline(exact[controller], color="k", ls="--", lw=1, label="closed form")
        ax.set_xscale("log")
        ax.set_yscale("log")
        _log_ticks(ax.xaxis, ax.get_xlim(), counts=True)
        _log_ticks(ax.yaxis, ax.get_ylim())
        ax.set_xlabel("rollouts used")
        ax.set_title(controller.upper(), fontsize=10)
        ax.grid(True, which="both", alpha=0.25)
        ax.legend(fontsize=7, loc="best")
    return _finish(
        fig,
        axes,
        len(results),
        "failure probability",
        "Failure probability against rollouts used (bands: 95 % intervals; subset "
        "simulation passes through its levels' p0^i)",
        10,
    )
