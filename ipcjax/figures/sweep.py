"""Figures of sweep results, written as PNG and PDF. Each says what it shows:
axes with units, controllers, rollout counts and failures.

Legends sit below the axes, in columns (:func:`_legend_below`): five controllers and LQR
with their counts fit there without taking width from the plot."""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import matplotlib.ticker as mticker
import matplotlib.transforms as mtransforms
import numpy as np
import pandas as pd

from ipcjax import space
from ipcjax.control.registry import spec_label
from ipcjax.figures import save_figure
from ipcjax.figures.ticks import PlainFormatter, is_scale, log_axis, plain_axis, scale_axis
from ipcjax.sweep.stats import structure_keys, survival_curve, wilson_interval

__all__ = ["write_figures"]


def _groups(df):
    """``(label, rows)`` per controller structure, in table order."""
    keys = structure_keys(df)
    for values, g in df.groupby(keys, sort=False, dropna=False, observed=True):
        values = values if isinstance(values, tuple) else (values,)
        yield spec_label(values[0], dict(zip(keys[1:], values[1:], strict=True))), g


def _stem(label: str) -> str:
    """A file-name part from a controller label."""
    return "".join(ch if ch.isalnum() or ch in "-." else "_" for ch in label).strip("_")


def _axis_label(df, axis) -> str:
    return space.label(axis, tuple(df.controller.unique()))


def _save(fig, out: Path, stem: str, written: list):
    fig.tight_layout()
    for ext in ("png", "pdf"):
        save_figure(fig, out / f"{stem}.{ext}")
        written.append(out / f"{stem}.{ext}")
    plt.close(fig)


# room under the axes for their tick labels and x label (one line at 10 pt), in inches;
# a legend below the axes starts there
_BELOW_AXES = 0.55
_LEGEND_FONT = 7


def _legend_columns(labels) -> int:
    """Columns for a legend under a 9 in wide axes: as many as the longest label allows."""
    longest = max(map(len, labels), default=0)
    return max(1, min(len(labels), 3 if longest <= 38 else 2 if longest <= 62 else 1))


def _legend_rows(labels) -> int:
    return -(-len(labels) // _legend_columns(labels)) if labels else 0


def _legend_below(ax, handles=None, labels=None):
    """The legend under the axes (below their x label), centred, in columns; the figure
    grows by the legend's rows, so that the legend takes none of the plot's width and
    little of its height."""
    if handles is None:
        handles, labels = ax.get_legend_handles_labels()
    elif labels is None:
        labels = [h.get_label() for h in handles]
    if not labels:
        return None
    fig = ax.figure
    fig.set_figheight(fig.get_figheight() + 0.16 * _legend_rows(labels) + 0.15)
    anchor = mtransforms.offset_copy(ax.transAxes, fig=fig, y=-_BELOW_AXES, units="inches")
    return ax.legend(
        handles,
        labels,
        fontsize=_LEGEND_FONT,
        ncols=_legend_columns(labels),
        loc="upper center",
        bbox_to_anchor=(0.5, 0.0),
        bbox_transform=anchor,
        borderaxespad=0.0,
        frameon=False,
        columnspacing=1.5,
        handlelength=2.0,
    )


_MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*")
MAX_LEVELS = 64  # more distinct values than this (random designs): bin them


def _bins(values: pd.Series, name: str, bins: int) -> tuple[np.ndarray, np.ndarray]:
    """``(bin index of each value, bin centres)``: log-spaced bins for scales."""
    lo, hi = float(values.min()), float(values.max())
    if is_scale(name) and lo > 0:
        edges = np.geomspace(lo, hi, bins + 1)
        centres = np.sqrt(edges[:-1] * edges[1:])
    else:
        edges = np.linspace(lo, hi, bins + 1)
        centres = 0.5 * (edges[:-1] + edges[1:])
    return np.clip(np.searchsorted(edges, values, side="right") - 1, 0, bins - 1), centres


def _levels(values: pd.Series, name: str, bins: int | None = None) -> pd.Series:
    """The axis values, or bin centres when there are too many distinct ones to read
    (default: about 25 points per bin, 12 to 40 bins)."""
    if values.nunique() <= MAX_LEVELS:
        return values
    bins = bins or int(np.clip(round(values.nunique() / 25), 12, 40))
    idx, centres = _bins(values, name, bins)
    return pd.Series(centres[idx], index=values.index)


def _failure_vs_axis(df, axis, out, written):
    """Failure rate per tested value of ``axis`` (or per bin of a random design), one marker
    per controller and value, with its 95 % Wilson interval where a point holds several
    rollouts; ``x`` over a point whose one rollout failed.

    Markers only, no line between them: a rate is measured only at the tested values, and
    a line would show rates in between that no rollout measured (between a value where
    nothing failed and one where everything did, the threshold may lie anywhere). The
    controllers are set slightly apart sideways so that equal rates stay distinguishable.
    """
    level = _levels(df[axis], axis)
    binned = level.nunique() < df[axis].nunique()
    groups = list(_groups(df))
    lo, hi = float(df[axis].min()), float(df[axis].max())
    per_group, labels = [], []
    for key, g in groups:
        per = g.groupby(level.loc[g.index]).failed.agg(["sum", "count"]).sort_index()
        total = f"{int(per['sum'].sum())}/{len(g)} failed"
        single = per["count"].max() == 1  # one rollout per point: pass or fail, no interval
        per_group.append((per, single))
        labels.append(
            f"{key} ({total}; 1 rollout per point)"
            if single
            else f"{key} ({total}, >= {int(per['count'].min())} per point)"
        )
    fig, ax = plt.subplots(figsize=(9, 4.2))
    handles = []
    for j, ((per, single), label) in enumerate(zip(per_group, labels, strict=True)):
        rate = per["sum"] / per["count"]
        off = (j - (len(groups) - 1) / 2) * 0.012
        x = per.index * (1 + off) if is_scale(axis) else per.index + off * (hi - lo or 1.0)
        style = {"marker": _MARKERS[j % 8], "ls": "none", "ms": 6, "mfc": "none", "mew": 1.2}
        if single:
            (mark,) = ax.plot(x, rate, label=label, **style)
            fails = rate > 0
            ax.plot(x[fails], rate[fails], "x", color=mark.get_color(), ms=9, mew=2)
            handles.append(mark)
        else:
            ci = np.array(
                [wilson_interval(k, n) for k, n in zip(per["sum"], per["count"], strict=True)]
            )
            bars = ax.errorbar(
                x,
                rate,
                yerr=np.maximum(0.0, [rate - ci[:, 0], ci[:, 1] - rate]),
                elinewidth=0.8,
                capsize=2.5,
                label=label,
                **style,
            )
            handles.append(bars)
    if is_scale(axis):
        scale_axis(ax, lo, hi)
    ax.set_xlabel(_axis_label(df, axis) + (" (binned)" if binned else ""))
    intervals = any(not single for _, single in per_group)
    ax.set_ylabel("failure rate" + ("\n(bars: 95 % Wilson interval)" if intervals else ""))
    ax.set_ylim(-0.04, 1.04)
    where = "bin" if binned else "tested value"
    ax.set_title(
        f"Failure rate against {axis}, {len(df)} rollouts\n"
        f"measured at each {where} only (markers, no line between); "
        "x: the one rollout at a point failed",
        fontsize=10,
    )
    _legend_below(ax, handles, labels)
    ax.grid(alpha=0.3)
    _save(fig, out, f"failure_rate_vs_{axis}", written)


MAX_CELLS = 20  # heatmap cells per side: a random design is binned onto at most this


def _cells(values: pd.Series, name: str) -> tuple[pd.Series, np.ndarray]:
    """Cell index of each value and the cells' labels: the distinct values of a grid axis,
    or bins (log-spaced for scales) of a random design's axis: about four points per cell
    on average, at most ``MAX_CELLS`` per side."""
    distinct = np.sort(values.unique())
    if len(distinct) <= MAX_CELLS:
        return pd.Series(np.searchsorted(distinct, values), index=values.index), distinct
    if len(values) >= 2 * len(distinct):  # a grid axis (values repeat): as many cells as fit
        bins = MAX_CELLS
    else:  # a random design: about four points per cell
        bins = int(np.clip(round(np.sqrt(len(distinct) / 4)), 4, MAX_CELLS))
    idx, centres = _bins(values, name, bins)
    return pd.Series(idx, index=values.index), centres


def _cell_ticks(set_ticks, labels, binned: bool, **kw):
    """At most 7 labelled ticks per side, at the cell centres, level and readable."""
    step = max(1, int(np.ceil(len(labels) / 7)))
    pos = np.arange(len(labels))[::step]
    text = [("≈" if binned else "") + f"{labels[i]:.3g}" for i in pos]
    set_ticks(pos + 0.5, text, fontsize=9, **kw)


def _heatmaps(df, ax_x, ax_y, out, written, pooled=()):
    cx, lx = _cells(df[ax_x], ax_x)
    cy, ly = _cells(df[ax_y], ax_y)
    binned_x, binned_y = len(lx) < df[ax_x].nunique(), len(ly) < df[ax_y].nunique()
    for key, g in _groups(df):
        cells = pd.DataFrame({"x": cx.loc[g.index], "y": cy.loc[g.index]})
        full = pd.MultiIndex.from_product([range(len(ly)), range(len(lx))], names=["y", "x"])
        fail = g.failed.groupby([cells.y, cells.x]).mean().reindex(full).unstack("x")
        ok = ~g.failed.to_numpy(bool)
        rms = (
            g.rms_theta[ok].groupby([cells.y[ok], cells.x[ok]]).median().reindex(full).unstack("x")
        )
        fig, axes = plt.subplots(1, 2, figsize=(11.5, 4.6))
        for a, data, title, cmap, limits, bar in (
            (axes[0], fail, "failure rate", "Reds", (0.0, 1.0), "failure rate"),
            (
                axes[1],
                rms,
                "median angle RMS (rad), rollouts that did not fail",
                "viridis",
                None,
                "median angle RMS (rad)",
            ),
        ):
            cm = plt.get_cmap(cmap).with_extremes(bad="none")  # empty: hatched background
            a.set_facecolor("0.85")
            a.add_patch(
                plt.Rectangle(
                    (0, 0), len(lx), len(ly), fill=False, hatch="//", ec="0.6", lw=0, zorder=0
                )
            )
            finite = data.to_numpy(float)[np.isfinite(data.to_numpy(float))]
            if limits is None and not finite.size:  # every rollout failed: nothing to colour
                limits = (0.0, 1.0)
            vmin, vmax = limits or (finite.min(), finite.max())
            im = a.pcolormesh(
                np.arange(len(lx) + 1),
                np.arange(len(ly) + 1),
                np.ma.masked_invalid(data.to_numpy(float)),
                cmap=cm,
                vmin=vmin,
                vmax=vmax,
                shading="flat",
                zorder=1,
            )
            _cell_ticks(a.set_xticks, lx, binned_x)
            _cell_ticks(a.set_yticks, ly, binned_y)
            a.set_xlabel(_axis_label(df, ax_x) + (" (binned)" if binned_x else ""))
            a.set_ylabel(_axis_label(df, ax_y) + (" (binned)" if binned_y else ""))
            a.set_title(title, fontsize=9)
            fig.colorbar(im, ax=a, label=bar)
        over = f"; each cell pools every {', '.join(pooled)}" if pooled else ""
        fig.suptitle(
            f"{key}: {len(g)} rollouts, {int(g.failed.sum())} failed{over}. Grey hatched: "
            "no rollout in the cell (right: or every rollout there failed)",
            fontsize=9,
        )
        _save(fig, out, f"heatmap_{ax_x}_{ax_y}_{_stem(key)}", written)


N_QUANTILES = 512  # an ECDF is drawn from this many exact quantiles, whatever the size


def _ecdf(df, out, written):
    fig, ax = plt.subplots(figsize=(9, 4.2))
    shown = []
    for key, g in _groups(df):
        v = g.rms_theta.to_numpy(float)[~g.failed.to_numpy(bool)]
        if v.size:
            # exact quantiles on a fixed grid of levels, scaled by the survivors' share: the
            # curve tops out below 1 when rollouts failed (failures are not averaged in)
            # (with as many levels as values this is the sample ECDF itself); it starts
            # from 0 at the smallest value, so one rollout is a visible step too
            levels = np.arange(1, min(N_QUANTILES, v.size) + 1) / min(N_QUANTILES, v.size)
            q = np.quantile(v, levels, method="inverted_cdf")
            ax.step(
                np.concatenate([q[:1], q]),
                np.concatenate([[0.0], levels * v.size / len(g)]),
                where="post",
                label=f"{key} ({int(g.failed.sum())}/{len(g)} failed)",
            )
            shown.append(v)
        else:  # every rollout failed: no curve, but the legend says so
            ax.plot([], [], ls="none", marker="x", label=f"{key} (all {len(g)} failed: no curve)")
    values = np.concatenate(shown) if shown else np.zeros(0)
    positive = values[values > 0]
    # a log axis where the values span a decade or more; plain numbers on a narrow range
    if positive.size and positive.max() >= 10 * positive.min():
        log_axis(ax, float(positive.min()), float(positive.max()))
    else:
        plain_axis(ax, "x")
    ax.margins(x=0.05)
    ax.set_xlabel("angle RMS (rad)")
    ax.set_ylabel("fraction of all rollouts")
    ax.set_ylim(-0.02, 1.02)
    ax.set_title(
        "ECDF of angle RMS over the rollouts that did not fail (top < 1: the rest failed)",
        fontsize=10,
    )
    _legend_below(ax)
    ax.grid(alpha=0.3)
    _save(fig, out, "ecdf_rms_theta", written)


def _survival(df, T, out, written):
    t = np.linspace(0, T, 400)
    fig, ax = plt.subplots(figsize=(9, 4.2))
    for key, g in _groups(df):
        # the table's convention: over the rollouts that did not fail
        st = g.settling_time_theta.to_numpy(float)[~g.failed.to_numpy(bool)]
        if not st.size:
            continue
        ax.step(
            t,
            survival_curve(st, t),
            where="post",
            label=f"{key} ({st.size} did not fail, {int(np.isnan(st).sum())} not settled by T)",
        )
    ax.set_xlabel("time t (s)")
    ax.set_ylabel("fraction not yet settled")
    ax.set_ylim(-0.02, 1.02)
    ax.set_title(
        "Settling of the angle (settled: |\u03b8| stays inside 0.005 rad from then on)\n"
        f"rollouts that did not fail; unsettled at T = {T:g} s are censored (Kaplan-Meier)",
        fontsize=9,
    )
    _legend_below(ax)
    ax.grid(alpha=0.3)
    _save(fig, out, "settling_survival_theta", written)


def _seed_spread(df, axis, out, written, others=()):
    elm = df[
        df.groupby(structure_keys(df), dropna=False, observed=True).seed.transform("nunique") > 1
    ]
    if elm.empty:
        return
    fig, ax = plt.subplots(figsize=(9, 4.2))
    level = _levels(elm[axis], axis)
    pooled = f" x every {', '.join(others)}" if others else ""
    if len(pooled) > 30:
        pooled = " x the other axes"
    for key, g in _groups(elm):
        ok = g[~g.failed]
        per = ok.rms_theta.groupby(level.loc[ok.index])
        x = per.median().index
        (line,) = ax.plot(
            x,
            per.median(),
            marker="o",
            ms=3,
            label=f"{key}: median and 5-95 % over {g.seed.nunique()} seeds{pooled}",
        )
        ax.fill_between(
            x,
            per.quantile(0.05),
            per.quantile(0.95),
            color=line.get_color(),
            alpha=0.3,
            edgecolor=line.get_color(),
            linewidth=0.8,
        )
    if is_scale(axis):
        scale_axis(ax, float(elm[axis].min()), float(elm[axis].max()))
    # round steps (1, 2, 5 x 10^n) and as many digits as they need: 0.0102, 0.0104 ...
    ax.yaxis.set_major_locator(mticker.MaxNLocator(nbins=6, steps=[1, 2, 5, 10]))
    ax.yaxis.set_major_formatter(PlainFormatter())
    ax.yaxis.set_minor_formatter(mticker.NullFormatter())
    ax.set_xlabel(_axis_label(df, axis))
    ax.set_ylabel("angle RMS (rad), rollouts that did not fail")
    ax.set_title(
        "Spread over ELM seeds"
        + (f"\nand over every {', '.join(others)} (pooled: not seeds alone)" if others else ""),
        fontsize=9,
    )
    _legend_below(ax)
    ax.grid(alpha=0.3)
    _save(fig, out, f"elm_seed_spread_{axis}", written)


def write_figures(df: pd.DataFrame, design: dict, out: str | Path) -> list[Path]:
    """All sweep figures for a rollouts table; returns the files written."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    axes = [a["name"] for a in design["axes"]]
    written: list[Path] = []
    for axis in axes:
        _failure_vs_axis(df, axis, out, written)
    if len(axes) >= 2:
        _heatmaps(df, axes[0], axes[1], out, written, pooled=axes[2:])
    _ecdf(df, out, written)
    _survival(df, design["T"], out, written)
    if axes:  # a design without axes is one point: nothing to spread along
        _seed_spread(df, axes[0], out, written, others=axes[1:])
    return written
