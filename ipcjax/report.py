"""Tables and figures of a finished sweep, rebuilt from its saved rollouts alone."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from ipcjax.control.registry import spec_label
from ipcjax.figures.sweep import write_figures
from ipcjax.sweep.stats import robustness_margin, structure_keys, summarize, worst_rollouts

__all__ = ["write_report"]


def _fmt(v, digits=4):
    if isinstance(v, float | np.floating):
        return "n/a" if np.isnan(v) else f"{v:.{digits}g}"
    return str(v)


def write_report(df: pd.DataFrame, meta: dict, out: str | Path, figures: bool = True) -> str:
    """Write ``summary.csv``, ``summary.md``, ``worst.csv``, ``margins.csv`` and figures;
    return the Markdown summary."""
    out = Path(out)
    design = meta["design"]
    axes = [a["name"] for a in design["axes"]]
    summary = summarize(df)
    summary.to_csv(out / "summary.csv", index=False)
    worst = worst_rollouts(df)
    worst.to_csv(out / "worst.csv", index=False)
    margins = pd.concat([robustness_margin(df, a) for a in axes], ignore_index=True)
    margins.to_csv(out / "margins.csv", index=False)

    lines = [
        f"# Sweep summary: {len(df)} rollouts",
        "",
        f"Scenario '{design['scenario']}', axes {', '.join(axes)}, design "
        f"'{design['kind']}', T = {design['T']:g} s, dt = {design['dt']:g} s, "
        f"{design['seeds']} ELM seeds per point (controllers without an ELM: one "
        "rollout per point). Quantiles over the rollouts that did not fail; failure "
        "rate with a 95 % Wilson interval; settling time of the angle (band 0.005 rad) "
        "with unsettled rollouts censored.",
        "",
        "| controller | rollouts | failed | failure rate [95 % CI] "
        "| angle RMS median [IQR] (rad) | position RMS median (m) | control energy "
        "median (N^2 s) | not settled | settling median (s) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    keys = structure_keys(df)

    def name(r) -> str:
        return spec_label(r["controller"], {k: r[k] for k in keys[1:]})

    for _, r in summary.iterrows():
        lines.append(
            f"| {name(r)} | {r.n_rollouts} | "
            f"{r.n_failed} | {r.failure_rate:.3f} [{r.failure_rate_lo:.3f}, "
            f"{r.failure_rate_hi:.3f}] | {_fmt(r.rms_theta_median)} [{_fmt(r.rms_theta_q25)}, "
            f"{_fmt(r.rms_theta_q75)}] | {_fmt(r.rms_x_median)} | "
            f"{_fmt(r.control_energy_median)} | {_fmt(r.not_settled_fraction, 3)} | "
            f"{_fmt(r.settling_time_theta_median)} |"
        )
    lines += [
        "",
        "Robustness margin: the largest tested value up to which the failure rate "
        "stays <= 5 % (walking up from the smallest tested value).",
        "",
        "| controller | axis | margin | largest tested |",
        "|---|---|---|---|",
    ]
    for _, r in margins.iterrows():
        lines.append(f"| {name(r)} | {r.axis} | {_fmt(r.margin)} | {_fmt(r.tested_max)} |")
    text = "\n".join(lines) + "\n"
    (out / "summary.md").write_text(text)
    if figures:
        write_figures(df, design, out / "figures")
    return text
