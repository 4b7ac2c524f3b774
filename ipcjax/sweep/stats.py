"""Statistics of sweep results (issue 3): failure rates with Wilson intervals, quantiles
over the rollouts that did not fail, censored settling times, bootstrap intervals, worst
cases and robustness margins. Failed rollouts are counted, never averaged in.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from scipy.stats import norm

from ipcjax.control.registry import option_names

__all__ = [
    "wilson_interval",
    "survival_curve",
    "censored_median",
    "bootstrap_median_ci",
    "summarize",
    "worst_rollouts",
    "robustness_margin",
    "SUMMARY_METRICS",
    "structure_keys",
]

SUMMARY_METRICS = ("rms_x", "rms_theta", "control_energy", "chattering")


def structure_keys(df: pd.DataFrame) -> list[str]:
    """The columns that name a controller structure: ``controller`` and its options."""
    return ["controller"] + [c for c in option_names() if c in df.columns]


def wilson_interval(k, n, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion ``k / n`` (``nan`` if ``n == 0``)."""
    if n == 0:
        return (np.nan, np.nan)
    z = norm.ppf(0.5 + confidence / 2)
    p = k / n
    centre = (p + z**2 / (2 * n)) / (1 + z**2 / n)
    half = z * np.sqrt(p * (1 - p) / n + z**2 / (4 * n**2)) / (1 + z**2 / n)
    return (max(0.0, centre - half), min(1.0, centre + half))


def survival_curve(settling: np.ndarray, t_grid: np.ndarray) -> np.ndarray:
    """Fraction of rollouts not yet settled at each time; unsettled (``nan``) never settle.

    Every censored rollout is censored at the horizon ``T``, after every observed settling
    time, so the Kaplan-Meier estimate reduces to this empirical fraction on ``[0, T]``.
    """
    s = np.asarray(settling, float)
    if s.size == 0:
        return np.full(len(t_grid), np.nan)
    done = np.where(np.isnan(s), np.inf, s)
    return np.array([(done > t).mean() for t in t_grid])


def censored_median(settling: np.ndarray) -> float:
    """Median settling time with unsettled rollouts as censored (``nan`` if over half are)."""
    s = np.asarray(settling, float)
    if s.size == 0:
        return np.nan
    ordered = np.sort(np.where(np.isnan(s), np.inf, s))
    # the median of a sample whose upper part may be +inf (censored): defined while the
    # middle order statistic(s) are observed
    m = 0.5 * (ordered[(s.size - 1) // 2] + ordered[s.size // 2])
    return float(m) if np.isfinite(m) else np.nan


def bootstrap_median_ci(
    values, n_boot: int = 1000, confidence: float = 0.95, seed: int = 0
) -> tuple[float, float]:
    """Percentile bootstrap interval of the median (seeded, so summaries reproduce)."""
    v = np.asarray(values, float)
    if v.size == 0:
        return (np.nan, np.nan)
    rng = np.random.default_rng(seed)
    meds = np.median(v[rng.integers(0, v.size, (n_boot, v.size))], axis=1)
    a = (1 - confidence) / 2
    return (float(np.quantile(meds, a)), float(np.quantile(meds, 1 - a)))


def _group_summary(g: pd.DataFrame) -> dict:
    n = len(g)
    failed = g.failed.to_numpy(bool)
    k = int(failed.sum())
    lo, hi = wilson_interval(k, n)
    ok = g[~failed]
    row = {
        "n_rollouts": n,
        "n_failed": k,
        "failure_rate": k / n if n else np.nan,
        "failure_rate_lo": lo,
        "failure_rate_hi": hi,
    }
    for name in SUMMARY_METRICS:
        v = ok[name].to_numpy(float)
        q = np.percentile(v, [5, 25, 50, 75, 95]) if v.size else [np.nan] * 5
        row.update(
            {
                f"{name}_p5": q[0],
                f"{name}_q25": q[1],
                f"{name}_median": q[2],
                f"{name}_q75": q[3],
                f"{name}_p95": q[4],
            }
        )
    ci = bootstrap_median_ci(ok.rms_theta.to_numpy(float))
    row["rms_theta_median_ci_lo"], row["rms_theta_median_ci_hi"] = ci
    st = ok.settling_time_theta.to_numpy(float)
    row["not_settled_fraction"] = float(np.isnan(st).mean()) if st.size else np.nan
    row["settling_time_theta_median"] = censored_median(st)
    return row


def summarize(df: pd.DataFrame, by: list[str] | None = None) -> pd.DataFrame:
    """One row per controller structure (and per value of each column in ``by``)."""
    keys = structure_keys(df) + list(by or [])
    rows = []
    for values, g in df.groupby(keys, sort=False, dropna=False):
        rows.append({**dict(zip(keys, values, strict=True)), **_group_summary(g)})
    return pd.DataFrame(rows)


def worst_rollouts(df: pd.DataFrame, k: int = 5) -> pd.DataFrame:
    """Per controller: failures first (earliest first), then the largest angle RMS."""
    ranked = df.assign(_ft=df.failure_time.fillna(np.inf)).sort_values(
        ["failed", "_ft", "rms_theta"], ascending=[False, True, False]
    )
    return ranked.groupby(structure_keys(df), sort=False, dropna=False).head(k).drop(columns="_ft")


def robustness_margin(
    df: pd.DataFrame, axis: str, threshold: float = 0.05, start: float | None = None
) -> pd.DataFrame:
    """Largest value of ``axis`` up to which the failure rate stays <= ``threshold``.

    Walking up the tested values from ``start`` (default: the smallest tested value), the
    margin is the last value before the first one whose failure rate exceeds the threshold;
    ``nan`` when already the first fails it. For a downward margin, negate the axis.
    """
    rows = []
    keys = structure_keys(df)
    for values, g in df.groupby(keys, sort=False, dropna=False):
        rates = g.groupby(axis).failed.mean().sort_index()
        if start is not None:
            rates = rates[rates.index >= start]
        margin = np.nan
        for value, rate in rates.items():
            if rate > threshold:
                break
            margin = value
        rows.append(
            {
                **dict(zip(keys, values, strict=True)),
                "axis": axis,
                "threshold": threshold,
                "margin": margin,
                "tested_max": rates.index.max() if len(rates) else np.nan,
            }
        )
    return pd.DataFrame(rows)
