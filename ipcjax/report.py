"""Tables and figures of a finished sweep, rebuilt from its saved rollouts alone.

The table is read group by group (one controller structure at a time) with
``pyarrow.dataset``: only the columns the statistics use, only one group's rows in memory,
so a summary of a million rollouts needs about 100 bytes per rollout. The worst rows are
then fetched whole by their ids.
"""

from __future__ import annotations

import contextlib
import shlex
import signal
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.dataset as ds
import pyarrow.parquet as pq

from ipcjax.control.registry import entry, option_names, registered, spec_label
from ipcjax.figures.sweep import write_figures
from ipcjax.interrupt import Interrupted, lost_signal_note
from ipcjax.sim.metrics import metric, summary_names
from ipcjax.sweep.stats import robustness_margin, summarize, worst_rollouts
from ipcjax.sweep.store import ROLLOUTS_FILE, rollouts_dataset

__all__ = ["write_report", "summary_markdown", "report_interrupts"]


def _interrupted_text(out: Path) -> str:
    """What a signal during the report leaves: the whole table, and how to finish."""
    table = out / ROLLOUTS_FILE
    try:
        n = f"all {pq.ParquetFile(table).metadata.num_rows:,} rollouts, "
    except (OSError, pa.ArrowException):
        n = ""
    again = shlex.join(["ipcjax", "summarize", str(out)])
    return (
        f"the table {table} is complete and saved ({n}nothing is lost); the summary and "
        f"figures may be unfinished: draw them again with: {again}"
    )


@contextlib.contextmanager
def report_interrupts(out: str | Path):
    """Inside, Ctrl-C or SIGTERM (the ``KeyboardInterrupt`` of
    :func:`ipcjax.interrupt.terminate_like_ctrl_c`) becomes an
    :class:`~ipcjax.interrupt.Interrupted` whose message says that ``out``'s table is
    complete and how to write the report again; a signal whose exception is lost (the
    fallback ends the process) says the same."""
    out = Path(out)

    def note(signum) -> str:
        return f"interrupted by {signal.Signals(signum).name}: " + _interrupted_text(out)

    with lost_signal_note(note):
        try:
            yield
        except KeyboardInterrupt as exc:
            signum = getattr(exc, "signum", signal.SIGINT)
            raise Interrupted(signum, 0, 0, out, text=_interrupted_text(out)) from None


# What the statistics and figures read of each rollout (besides keys, axes and the metrics
# declared summary=True); the summary table's own columns (the rest go below it).
_COLUMNS = ("rollout", "seed", "failed", "failure_time", "settling_time_theta")
_MAIN_TABLE = ("rms_theta", "rms_x", "control_energy")
_NO_MARGINS = pd.DataFrame(columns=["controller", "axis", "threshold", "margin", "tested_max"])


def number_text(v, digits: int = 4) -> str:
    """A table cell: ``n/a`` where there is no value (NaN or None: every rollout it would
    come from failed, or too few), a number to ``digits`` significant digits, anything
    else as it is."""
    if v is None:
        return "n/a"
    if isinstance(v, float | np.floating):
        return "n/a" if np.isnan(v) else f"{v:.{digits}g}"
    return str(v)


def _group_filter(keys, values):
    expr = None
    for k, v in zip(keys, values, strict=True):
        term = pc.field(k).is_null() if v is None else pc.field(k) == v
        expr = term if expr is None else expr & term
    return expr


def _constant(value, n: int):
    """A key column of one value: a category for a string (1 byte a row), a nullable
    integer for an integer option (``n_hidden``), missing where a controller lacks it."""
    if isinstance(value, int) and not isinstance(value, bool):
        return pd.array(np.full(n, value), dtype="Int64")
    return pd.Categorical(np.full(n, value, dtype=object))


def _read_groups(path: Path, axes: list[str]):
    """``(keys, [slim frame of each structure])``, in table order."""
    dataset = ds.dataset(path, format="parquet")
    keys = ["controller"] + [c for c in option_names() if c in dataset.schema.names]
    distinct: dict[tuple, None] = {}  # the structures, in table order, one batch at a time
    # one thread: peak memory does not then depend on how many readers ran at once
    for batch in dataset.to_batches(columns=keys, use_threads=False):
        combos = pa.Table.from_batches([batch]).group_by(keys, use_threads=False).aggregate([])
        distinct.update(dict.fromkeys(tuple(r[k] for k in keys) for r in combos.to_pylist()))
    wanted = list(dict.fromkeys([*axes, *_COLUMNS, *summary_names()]))
    columns = [c for c in wanted if c in dataset.schema.names]
    lacking = [c for c in wanted if c not in columns]  # an older table: filled with nan
    frames = []
    for values in distinct:
        table = dataset.to_table(
            columns=columns, filter=_group_filter(keys, values), use_threads=False
        )
        frame = table.to_pandas(self_destruct=True)
        del table
        # the keys are one value per group: categories (1 byte a row), not a string per row
        for i, (k, v) in enumerate(zip(keys, values, strict=True)):
            frame.insert(i, k, _constant(v, len(frame)))
        for c in lacking:
            frame[c] = np.nan
        frames.append(frame)
    return keys, dataset, frames, lacking


def _interval(r) -> str:
    """``[lo, hi]`` of the median's 95 % interval, ``[n/a]`` where it does not exist."""
    lo, hi = r.rms_theta_median_ci_lo, r.rms_theta_median_ci_hi
    if pd.isna(lo) and pd.isna(hi):
        return "[n/a]"
    return f"[{number_text(lo)}, {number_text(hi)}]"


def _other_metrics(summary, name) -> list[str]:
    """A table of the summarised metrics the main table has no column for."""
    others = [m for m in summary_names() if m not in _MAIN_TABLE]
    if not others:
        return []
    head = " | ".join(metric(m).axis_label for m in others)
    lines = [
        "",
        "Other metrics, median [q25 - q75] over the rollouts that did not fail:",
        "",
        f"| controller | {head} |",
        "|---|" + "---|" * len(others),
    ]
    for _, r in summary.iterrows():
        cells = [
            f"{number_text(r[f'{m}_median'])} [{number_text(r[f'{m}_q25'])} - "
            f"{number_text(r[f'{m}_q75'])}]"
            for m in others
        ]
        lines.append(f"| {name(r)} | {' | '.join(cells)} |")
    return lines


def summary_markdown(summary, margins, design, n, keys, lacking=()) -> str:
    axes = [a["name"] for a in design["axes"]]

    def name(r) -> str:
        return spec_label(r["controller"], {k: r[k] for k in keys[1:]})

    keyed = [c for c in design["controllers"] if c in registered() and entry(c).uses_key]
    seeds = (
        f"{design['seeds']} ELM seeds per point for {', '.join(keyed)} (the other "
        "controllers: one rollout per point)"
        if keyed
        else "one rollout per point (no controller here draws random ELM features)"
    )
    lines = [
        f"# Sweep summary: {n} rollouts",
        "",
        f"Scenario '{design['scenario']}', axes {', '.join(axes) or 'none (one point)'}, design "
        f"'{design['kind']}', T = {design['T']:g} s, dt = {design['dt']:g} s, "
        f"{seeds}. Quantiles over the rollouts that did not fail; failure "
        "rate with a 95 % Wilson interval; 95 % interval of the median from order "
        "statistics. Settling of the angle (band 0.005 rad) over the rollouts that did "
        "not fail: 'not settled' is the fraction of them still outside the band at T "
        "(censored there); the settling median is the Kaplan-Meier median.",
        "",
        "| controller | rollouts | failed | failure rate [95 % CI] "
        "| angle RMS median [95 % CI] (rad) | angle RMS IQR q25 - q75 (rad) "
        "| position RMS median (m) | control energy median (N^2 s) "
        "| not settled (fraction of survivors) | settling median (s) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for _, r in summary.iterrows():
        lines.append(
            f"| {name(r)} | {r.n_rollouts} | {r.n_failed} | {r.failure_rate:.3f} "
            f"[{r.failure_rate_lo:.3f}, {r.failure_rate_hi:.3f}] | "
            f"{number_text(r.rms_theta_median)} {_interval(r)} | "
            f"{number_text(r.rms_theta_q25)} - {number_text(r.rms_theta_q75)} | "
            f"{number_text(r.rms_x_median)} | "
            f"{number_text(r.control_energy_median)} | {number_text(r.not_settled_fraction, 3)} | "
            f"{number_text(r.settling_time_theta_median)} |"
        )
    lines += _other_metrics(summary, name)
    if lacking:
        lines += [
            "",
            f"This table lacks the columns {', '.join(lacking)} (written by an older ipcjax, "
            "before those metrics were declared): their statistics are n/a.",
        ]
    lines += [
        "",
        "n/a: no value exists (every rollout failed, so there is no survivor to take a "
        "quantile of; or half or more never settled, so the median settling time is "
        "beyond T). An interval [n/a]: fewer than 6 rollouts survived, too few for a "
        "distribution-free 95 % interval of the median. A failed rollout's values are not "
        "in these columns (its RMS would cover only the samples before it failed).",
        "",
        "Robustness margin: the largest tested value up to which the failure rate "
        "stays <= 5 % (walking up from the smallest tested value). A margin of n/a "
        "means the failure rate is above 5 % already at the smallest tested value.",
        "",
        "| controller | axis | margin | largest tested |",
        "|---|---|---|---|",
    ]
    for _, r in margins.iterrows():
        margin, tested = number_text(r.margin), number_text(r.tested_max)
        lines.append(f"| {name(r)} | {r.axis} | {margin} | {tested} |")
    if not len(margins):
        lines[-2:] = ["The design has no axis: there is no margin to walk."]
    return "\n".join(lines) + "\n"


def write_report(out: str | Path, figures: bool = True) -> str:
    """Write ``summary.csv``, ``summary.md``, ``worst.csv``, ``margins.csv`` and figures of
    the sweep in ``out`` (from its ``rollouts.parquet``); return the Markdown summary."""
    out = Path(out)
    path, meta = rollouts_dataset(out)
    with report_interrupts(out):
        return _write_report(out, path, meta, figures)


def _write_report(out: Path, path: Path, meta: dict, figures: bool) -> str:
    design = meta["design"]
    axes = [a["name"] for a in design["axes"]]
    keys, dataset, frames, lacking = _read_groups(path, axes)
    summaries, worst_ids, margins = [], [], []
    for g in frames:
        summaries.append(summarize(g))
        worst_ids.append(worst_rollouts(g).rollout.to_numpy())
        margins += [robustness_margin(g, a) for a in axes]
    summary = pd.concat(summaries, ignore_index=True)
    summary.to_csv(out / "summary.csv", index=False)
    ids = np.concatenate(worst_ids)
    worst = dataset.to_table(filter=pc.field("rollout").isin(pa.array(ids))).to_pandas()
    order = {r: i for i, r in enumerate(ids)}
    worst = worst.iloc[np.argsort([order[r] for r in worst.rollout])].reset_index(drop=True)
    worst.to_csv(out / "worst.csv", index=False)
    # a design without axes has no margin to walk
    margins = pd.concat(margins, ignore_index=True) if margins else _NO_MARGINS
    margins.to_csv(out / "margins.csv", index=False)
    n = sum(len(g) for g in frames)
    text = summary_markdown(summary, margins, design, n, keys, lacking)
    (out / "summary.md").write_text(text)
    if figures:
        whole = frames[0] if len(frames) == 1 else pd.concat(frames, ignore_index=True)
        write_figures(whole, design, out / "figures")
    return text
