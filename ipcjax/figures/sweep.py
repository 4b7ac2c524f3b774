"""Figures of sweep results, written as PNG and PDF. Each says what it shows:
axes with units, controllers, rollout counts and failures."""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from ipcjax import space
from ipcjax.control.registry import spec_label
from ipcjax.figures.ticks import is_scale, scale_axis
from ipcjax.sweep.stats import structure_keys, survival_curve, wilson_interval

__all__ = ["write_figures"]


def _groups(df):
    """``(label, rows)`` per controller structure, in table order."""
    keys = structure_keys(df)
    for values, g in df.groupby(keys, sort=False, dropna=False):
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
        fig.savefig(out / f"{stem}.{ext}", dpi=120)
        written.append(out / f"{stem}.{ext}")
    plt.close(fig)


_MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*")
_STYLES = ("-", "--", "-.", ":")
MAX_LEVELS = 20  # more distinct values than this (random designs): bin them


def _levels(values: pd.Series, name: str, bins: int = 12) -> pd.Series:
    """The axis values, or bin centres when there are too many distinct ones to read."""
    if values.nunique() <= MAX_LEVELS:
        return values
    lo, hi = values.min(), values.max()
    if is_scale(name) and lo > 0:
        edges = np.geomspace(lo, hi, bins + 1)
        centres = np.sqrt(edges[:-1] * edges[1:])
    else:
        edges = np.linspace(lo, hi, bins + 1)
        centres = 0.5 * (edges[:-1] + edges[1:])
    idx = np.clip(np.searchsorted(edges, values, side="right") - 1, 0, bins - 1)
    return pd.Series(centres[idx], index=values.index)


def _failure_vs_axis(df, axis, out, written):
    fig, ax = plt.subplots(figsize=(9, 4.2))
    level = _levels(df[axis], axis)
    binned = level.nunique() < df[axis].nunique()
    groups = list(_groups(df))
    lo, hi = float(df[axis].min()), float(df[axis].max())
    handles = []
    for j, (key, g) in enumerate(groups):
        per = g.groupby(level.loc[g.index]).failed.agg(["sum", "count"]).sort_index()
        rate = per["sum"] / per["count"]
        # a small sideways offset per controller, so that curves at the same rate stay apart
        off = (j - (len(groups) - 1) / 2) * 0.012
        x = per.index * (1 + off) if is_scale(axis) else per.index + off * (hi - lo or 1.0)
        style = {"marker": _MARKERS[j % 8], "ls": _STYLES[j % 4], "ms": 4, "lw": 1.2}
        total = f"{int(per['sum'].sum())}/{len(g)} failed"
        if per["count"].max() == 1:  # one rollout per point: pass or fail, no interval
            (line,) = ax.plot(
                x, rate, alpha=0.9, label=f"{key} ({total}; 1 rollout per point)", **style
            )
            fails = rate > 0
            ax.plot(x[fails], rate[fails], "x", color=line.get_color(), ms=9, mew=2)
        else:
            ci = np.array(
                [wilson_interval(k, n) for k, n in zip(per["sum"], per["count"], strict=True)]
            )
            bars = ax.errorbar(
                x,
                rate,
                yerr=np.maximum(0.0, [rate - ci[:, 0], ci[:, 1] - rate]),
                elinewidth=0.7,
                capsize=2,
                alpha=0.9,
                label=f"{key} ({total}, >= {int(per['count'].min())} per point, "
                "95 % Wilson interval)",
                **style,
            )
            handles.append(bars)
    if is_scale(axis):
        scale_axis(ax, lo, hi)
    ax.set_xlabel(_axis_label(df, axis) + (" (binned)" if binned else ""))
    ax.set_ylabel("failure rate")
    ax.set_ylim(-0.04, 1.04)
    ax.set_title(
        f"Failure rate against {axis}, {len(df)} rollouts (x: one rollout per point failed)",
        fontsize=10,
    )
    ax.legend(
        handles=handles,
        fontsize=7,
        loc="upper left",
        bbox_to_anchor=(1.01, 1.0),
        borderaxespad=0,
    )
    ax.grid(alpha=0.3)
    _save(fig, out, f"failure_rate_vs_{axis}", written)


def _heatmaps(df, ax_x, ax_y, out, written):
    for key, g in _groups(df):
        fail = g.pivot_table(index=ax_y, columns=ax_x, values="failed", aggfunc="mean")
        rms = (
            g[~g.failed]
            .pivot_table(index=ax_y, columns=ax_x, values="rms_theta", aggfunc="median")
            .reindex_like(fail)
        )
        fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
        for a, data, title, cmap in (
            (axes[0], fail, "failure rate", "Reds"),
            (axes[1], rms, "median angle RMS (rad), survivors", "viridis"),
        ):
            im = a.pcolormesh(
                np.arange(data.shape[1] + 1),
                np.arange(data.shape[0] + 1),
                data.to_numpy(float),
                cmap=cmap,
                shading="flat",
            )
            a.set_xticks(
                np.arange(data.shape[1]) + 0.5,
                [f"{v:.3g}" for v in data.columns],
                rotation=60,
                fontsize=7,
            )
            a.set_yticks(
                np.arange(data.shape[0]) + 0.5, [f"{v:.3g}" for v in data.index], fontsize=7
            )
            a.set_xlabel(_axis_label(df, ax_x))
            a.set_ylabel(_axis_label(df, ax_y))
            a.set_title(title, fontsize=9)
            fig.colorbar(im, ax=a)
        fig.suptitle(
            f"{key}: {len(g)} rollouts, {int(g.failed.sum())} failed (blank: every rollout failed)",
            fontsize=10,
        )
        _save(fig, out, f"heatmap_{ax_x}_{ax_y}_{_stem(key)}", written)


def _ecdf(df, out, written):
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for key, g in _groups(df):
        v = np.sort(g[~g.failed].rms_theta.to_numpy(float))
        if v.size:
            # the curve tops out at the survivors' share: failures are not averaged in
            ax.step(
                v,
                np.arange(1, v.size + 1) / len(g),
                where="post",
                label=f"{key} ({int(g.failed.sum())}/{len(g)} failed)",
            )
    ax.set_xscale("log")
    ax.set_xlabel("angle RMS (rad)")
    ax.set_ylabel("fraction of all rollouts (failures never reach 1)")
    ax.set_title("ECDF of angle RMS over the rollouts that did not fail", fontsize=10)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    _save(fig, out, "ecdf_rms_theta", written)


def _survival(df, T, out, written):
    t = np.linspace(0, T, 400)
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for key, g in _groups(df):
        st = np.where(g.failed, np.nan, g.settling_time_theta.to_numpy(float))
        ax.step(
            t,
            survival_curve(st, t),
            where="post",
            label=f"{key} ({int(g.failed.sum())} failed, counted as never settled)",
        )
    ax.set_xlabel("time t (s)")
    ax.set_ylabel("fraction not yet settled (|theta| > band)")
    ax.set_title(
        f"Settling-time survival, {len(df)} rollouts; unsettled at T = {T:g} s are censored",
        fontsize=9,
    )
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    _save(fig, out, "settling_survival_theta", written)


def _seed_spread(df, axis, out, written):
    elm = df[df.groupby(structure_keys(df), dropna=False).seed.transform("nunique") > 1]
    if elm.empty:
        return
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for key, g in _groups(elm):
        ok = g[~g.failed]
        per = ok.groupby(axis).rms_theta
        x = per.median().index
        (line,) = ax.plot(
            x,
            per.median(),
            marker="o",
            ms=3,
            label=f"{key}: median, 5-95 % over {g.seed.nunique()} seeds",
        )
        ax.fill_between(
            x, per.quantile(0.05), per.quantile(0.95), color=line.get_color(), alpha=0.2
        )
    if axis.endswith("mass_scale"):
        ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(_axis_label(df, axis))
    ax.set_ylabel("angle RMS (rad), rollouts that did not fail")
    ax.set_title("Spread over ELM seeds", fontsize=10)
    ax.legend(fontsize=7)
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
        _heatmaps(df, axes[0], axes[1], out, written)
    _ecdf(df, out, written)
    _survival(df, design["T"], out, written)
    _seed_spread(df, axes[0], out, written)
    return written
