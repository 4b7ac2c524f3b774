"""Figures of sensitivity analyses: each says what it shows, over how many rollouts."""

from __future__ import annotations

import matplotlib.pyplot as plt
import matplotlib.ticker as mticker
import numpy as np
import pandas as pd

from ipcjax import space
from ipcjax.figures.ticks import is_scale, scale_axis
from ipcjax.sim.metrics import metric

__all__ = ["local_figure", "oat_figure", "sobol_figure"]


def _label(name: str) -> str:
    """A metric's short label from its declaration (``failed``: the failure indicator)."""
    if name == "failed":
        return "failure indicator"
    try:
        m = metric(name)
    except ValueError:
        return name
    return m.label or name


def local_figure(df: pd.DataFrame, metric: str, controller: str, top: int = 12):
    """Elasticities of ``metric`` across the population, one box per parameter (the
    ``top`` with the largest median |elasticity|); failed rollouts left out."""
    d = df[(df.metric == metric) & ~df.failed & np.isfinite(df.elasticity)]
    n = d.groupby("name").size().max() if len(d) else 0
    order = d.groupby("name").elasticity.apply(lambda e: np.median(np.abs(e)))
    order = order.sort_values(ascending=False).index[:top][::-1]
    fig, ax = plt.subplots(figsize=(7, 0.35 * len(order) + 1.6))
    ax.boxplot(
        [d[d.name == k].elasticity for k in order],
        vert=False,
        widths=0.6,
        showfliers=True,
        flierprops={"markersize": 3},
    )
    ax.set_yticks(range(1, len(order) + 1), order, fontsize=8)
    ax.axvline(0, color="0.5", lw=0.8)
    ax.set_xlabel(f"elasticity of {_label(metric)}: % change per 1 % of the parameter")
    failed = int(df[df.metric == metric].failed.sum() // max(1, df.name.nunique()))
    ax.set_title(
        f"{controller}: local sensitivity of {_label(metric)} over "
        f"{n} rollouts ({failed} failed, left out)",
        fontsize=9,
    )
    ax.grid(alpha=0.3, axis="x")
    fig.tight_layout()
    return fig


def oat_figure(curves: pd.DataFrame, name: str, metric: str = "rms_theta"):
    """Median and 5-95 % band of ``metric`` against ``name``, per controller, over the
    rollouts that did not fail; a bar in the controller's colour along the top marks the
    values where some of its rollouts failed (darker: more of them)."""
    fig, ax = plt.subplots(figsize=(8, 4.4))
    xs = np.sort(curves[name].unique())
    if len(xs) > 1:
        mids = np.sqrt(xs[1:] * xs[:-1]) if is_scale(name) else (xs[1:] + xs[:-1]) / 2
        edges = np.concatenate([[xs[0]], mids, [xs[-1]]])
    else:
        edges = np.array([xs[0], xs[0]])
    for j, (c, g) in enumerate(curves.groupby("controller", sort=False)):
        g = g.sort_values(name)
        ok = g["median"].notna()
        (line,) = ax.plot(
            g[name][ok],
            g["median"][ok],
            marker="o",
            ms=3,
            label=f"{c} ({int(g.failed.sum())}/{int(g.rollouts.sum())} failed)",
        )
        ax.fill_between(g[name][ok], g.p5[ok], g.p95[ok], color=line.get_color(), alpha=0.18)
        y = 0.975 - 0.035 * j  # this controller's failure strip, in axes coordinates
        for _, r in g[g.failure_rate > 0].iterrows():
            i = int(np.searchsorted(xs, r[name]))
            ax.axvspan(
                edges[i],
                edges[i + 1],
                ymin=y - 0.012,
                ymax=y + 0.012,
                color=line.get_color(),
                alpha=0.35 + 0.65 * r.failure_rate,
                lw=0,
            )
    data = curves[["p5", "p95"]].to_numpy(float)
    data = data[np.isfinite(data) & (data > 0)]
    if data.size and data.max() / data.min() > 10:  # a log scale only across decades
        ax.set_yscale("log")
        lo, hi = ax.get_ylim()
        ax.set_ylim(lo, hi * (hi / lo) ** 0.25)  # room for the failure strips on top
    else:
        lo, hi = ax.get_ylim()
        ax.set_ylim(lo, hi + 0.25 * (hi - lo))
        ax.yaxis.set_major_formatter(mticker.ScalarFormatter(useOffset=False))
    if is_scale(name):
        scale_axis(ax, xs.min(), xs.max())
    elif xs.min() > 0 and xs.max() / xs.min() >= 20:
        ax.set_xscale("log")
        ax.xaxis.set_major_formatter(mticker.FuncFormatter(lambda v, _: f"{v:g}"))
    ax.set_xlabel(space.label(name, tuple(curves.controller.unique())))
    ax.set_ylabel(f"{_label(metric)} (median, 5-95 % band)")
    per = sorted(curves.rollouts.unique())
    per_text = f"{per[0]}" if len(per) == 1 else f"{per[0]}-{per[-1]}"
    ax.set_title(
        f"{_label(metric)} against {name}: {per_text} rollouts per value, "
        "curves over the survivors\nbars along the top: the values where that controller "
        "failed (darker: more often)",
        fontsize=9,
    )
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)
    fig.tight_layout()
    return fig


def sobol_figure(table: pd.DataFrame, title: str):
    """First-order and total Sobol indices (95 % bootstrap bars) per input, one panel per
    metric; the DGSM bound on the total index as a marker where it applies."""
    metrics = list(dict.fromkeys(table.metric))
    fig, axes = plt.subplots(
        1, len(metrics), figsize=(3.6 * len(metrics) + 0.6, 4.0), sharey=True, squeeze=False
    )
    for ax, name in zip(axes[0], metrics, strict=True):
        t = table[table.metric == name].reset_index(drop=True)
        x = np.arange(len(t))
        for off, key, label in ((-0.18, "S1", "first order"), (0.18, "ST", "total")):
            err = np.array([t[key] - t[f"{key}_low"], t[f"{key}_high"] - t[key]])
            ax.bar(
                x + off,
                t[key],
                width=0.34,
                label=label,
                yerr=np.where(np.isfinite(err), np.maximum(err, 0), 0),
                capsize=2,
            )
        if "ST_bound" in t and bool(t.get("bound_applies", pd.Series([False])).all()):
            ax.plot(
                x + 0.18,
                np.minimum(t.ST_bound, 1.05),
                "kv",
                ms=5,
                label="DGSM bound on total (clipped at 1.05)",
            )
        ax.set_xticks(x, t.input, rotation=35, ha="right", fontsize=8)
        ax.set_ylim(-0.05, 1.1)
        sub = _label(name)
        note = f"\n{t.policy[0]}" if name != "failed" and t.failures[0] else ""
        if float(np.abs(t.S1).max() + np.abs(t.ST).max()) == 0 and name == "failed":
            ax.text(
                0.5,
                0.5,
                "no rollout failed:\nthe indicator is constant",
                ha="center",
                va="center",
                transform=ax.transAxes,
                fontsize=8,
                color="0.3",
            )
        ax.set_title(f"{sub}{note}", fontsize=8)
        ax.grid(alpha=0.3, axis="y")
    axes[0, 0].set_ylabel("Sobol index (95 % bootstrap interval)")
    axes[0, -1].legend(fontsize=7, loc="upper left")
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    return fig
