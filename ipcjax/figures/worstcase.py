"""Figures of worst-case searches and failure boundaries."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from ipcjax import space
from ipcjax.figures.ticks import is_scale, scale_axis

__all__ = ["search_figure", "boundary_figure", "critical_figure"]


def search_figure(outcomes: dict, controller: str, severity_label: str):
    """Best severity found against rollouts spent: gradient ascent (the searched
    surrogate, best over the starts after each step) beside Latin-hypercube Monte Carlo
    (running best, in sample order); first confirmed failures marked."""
    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    for label, o in outcomes.items():
        if o.history is not None:
            h = o.history.groupby("step").severity.max()
            per_step = o.rollouts / len(h)
            x = (h.index.to_numpy() + 1) * per_step
            ax.plot(
                x,
                np.maximum.accumulate(h.to_numpy()),
                lw=1.8,
                label=f"{label} ({o.rollouts} rollouts)",
            )
        else:
            sev = o.trace
            ax.plot(
                np.arange(1, len(sev) + 1),
                np.maximum.accumulate(sev),
                lw=1.4,
                label=f"{label} ({o.rollouts} rollouts)",
            )
        if o.first_failure is not None:
            ax.axvline(o.first_failure, color=ax.lines[-1].get_color(), ls=":", lw=1.2)
    ax.set_xscale("log")
    ax.set_xlabel("rollouts spent (a gradient evaluation counts as its cost in rollouts)")
    ax.set_ylabel(f"worst severity so far:\n{severity_label}")
    ax.set_title(
        f"{controller}: worst case found against cost; dotted: first confirmed failure", fontsize=9
    )
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def boundary_figure(grid: pd.DataFrame, curve: pd.DataFrame, x: str, y: str, controller: str):
    """Failure (per grid cell) of a sweep over ``x`` and ``y`` with the bisected boundary
    on top."""
    fig, ax = plt.subplots(figsize=(7, 4.8))
    xs, ys = np.sort(grid[x].unique()), np.sort(grid[y].unique())
    rate = grid.pivot_table(index=y, columns=x, values="failed", aggfunc="mean")
    rate = rate.reindex(index=ys, columns=xs)
    xe = _edges(xs, is_scale(x))
    ye = _edges(ys, is_scale(y))
    mesh = ax.pcolormesh(
        xe, ye, rate.to_numpy(float), cmap="Reds", vmin=0.0, vmax=1.0, shading="flat"
    )
    ok = curve.status == "boundary"
    ax.plot(curve[x][ok], curve[y][ok], "k.-", lw=1.6, ms=5, label="boundary (bisection)")
    if (~ok).any():
        ax.plot(curve[x][~ok], curve[y][~ok], "kx", ms=6, label="no failure to the edge")
    if is_scale(x):
        scale_axis(ax, xs.min(), xs.max(), "x")
    if is_scale(y):
        scale_axis(ax, ys.min(), ys.max(), "y")
    ax.set_xlabel(space.label(x, (controller,)))
    ax.set_ylabel(space.label(y, (controller,)))
    fig.colorbar(mesh, ax=ax, label="failure rate in the cell (0 white, 1 dark red)")
    ax.set_title(
        f"{controller}: failure boundary over {x} and {y} ({len(grid)} grid rollouts, "
        f"{int(ok.sum())} rays)",
        fontsize=9,
    )
    ax.legend(fontsize=8, loc="upper right")
    fig.tight_layout()
    return fig


def _edges(v, log):
    if len(v) == 1:
        return np.array([v[0] * 0.9, v[0] * 1.1]) if log else np.array([v[0] - 0.5, v[0] + 0.5])
    if log:
        mid = np.sqrt(v[1:] * v[:-1])
        return np.concatenate([[v[0] ** 2 / mid[0]], mid, [v[-1] ** 2 / mid[-1]]])
    mid = 0.5 * (v[1:] + v[:-1])
    return np.concatenate([[2 * v[0] - mid[0]], mid, [2 * v[-1] - mid[-1]]])


def critical_figure(rows: pd.DataFrame, param: str = "mass_scale"):
    """Critical values per controller and scenario (median over seeds, bars: min-max)."""
    scenarios = list(dict.fromkeys(rows.scenario))
    controllers = list(dict.fromkeys(rows.controller))
    fig, ax = plt.subplots(figsize=(8, 4.2))
    width = 0.8 / max(1, len(scenarios))
    for i, sc in enumerate(scenarios):
        r = rows[rows.scenario == sc].set_index("controller").reindex(controllers)
        x = np.arange(len(controllers)) + (i - (len(scenarios) - 1) / 2) * width
        y = r.critical.to_numpy(float)
        err = np.array([y - r.critical_min.to_numpy(float), r.critical_max.to_numpy(float) - y])
        ax.errorbar(
            x, y, yerr=np.where(np.isfinite(err), err, 0), fmt="o", ms=5, capsize=3, label=sc
        )
    ax.set_xticks(np.arange(len(controllers)), controllers)
    if is_scale(param):
        finite = rows.critical.dropna()
        if len(finite):
            scale_axis(ax, finite.min() * 0.8, finite.max() * 1.25, "y")
    ax.set_ylabel(f"critical {space.label(param)} (failure starts above)")
    ax.set_title(
        f"Where failure starts, by bisection to 0.1 %: {param}, the paper's four "
        "scenarios (bars: spread over ELM seeds)",
        fontsize=9,
    )
    ax.grid(alpha=0.3, axis="y", which="both")
    ax.legend(fontsize=8, title="scenario", title_fontsize=8)
    fig.tight_layout()
    return fig
