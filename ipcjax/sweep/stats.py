"""Statistics of sweep results: failure rates with Wilson intervals, quantiles over the
rollouts that did not fail, censored settling times, intervals of the median, worst cases
and robustness margins. Failed rollouts are counted, never averaged in.

The estimators are SciPy's, tested and maintained there: the Wilson interval
(``binomtest(...).proportion_ci(method="wilson")``), the Kaplan-Meier survival curve of
censored settling times (``ecdf`` on ``CensoredData``), and the distribution-free
interval of a quantile from order statistics (``quantile_test(...).confidence_interval``:
exact coverage >= the level for any continuous distribution, O(n log n) time and O(n)
memory, no resampling).

Settling convention (the same in the table and the figure): settling statistics are
over the rollouts that did not fail; a survivor still outside its band at ``T`` is
censored at ``T``.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from scipy import stats

from ipcjax.control.registry import option_names
from ipcjax.sim.metrics import summary_names

__all__ = [
    "wilson_interval",
    "survival_curve",
    "censored_median",
    "median_ci",
    "summarize",
    "worst_rollouts",
    "robustness_margin",
    "structure_keys",
]


def structure_keys(df: pd.DataFrame) -> list[str]:
    """The columns that name a controller structure: ``controller`` and its options."""
    return ["controller"] + [c for c in option_names() if c in df.columns]


def wilson_interval(k, n, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion ``k / n`` (``nan`` if ``n == 0``)."""
    if n == 0:
        return (np.nan, np.nan)
    ci = stats.binomtest(int(k), int(n)).proportion_ci(confidence, method="wilson")
    return (float(ci.low), float(ci.high))


def _kaplan_meier(settling) -> stats._survival.ECDFResult | None:
    """Kaplan-Meier fit of settling times; ``nan`` (not settled) is right-censored after
    every observed time (at the horizon: the only place a survivor can be censored)."""
    s = np.asarray(settling, float)
    observed, censored = s[~np.isnan(s)], int(np.isnan(s).sum())
    if s.size == 0:
        return None
    at = (observed.max() if observed.size else 0.0) + 1.0
    data = stats.CensoredData(uncensored=observed, right=np.full(censored, at))
    return stats.ecdf(data)


def survival_curve(settling: np.ndarray, t_grid: np.ndarray) -> np.ndarray:
    """Kaplan-Meier estimate of the fraction not yet settled at each time of ``t_grid``
    (``nan`` = not settled by ``T``, censored there)."""
    fit = _kaplan_meier(settling)
    if fit is None:
        return np.full(len(t_grid), np.nan)
    return fit.sf.evaluate(np.asarray(t_grid, float))


def censored_median(settling: np.ndarray) -> float:
    """Median settling time from the Kaplan-Meier curve (``nan`` while half or more are
    censored: the curve never goes below 1/2 then).

    Where the curve sits at exactly 1/2 over ``[t_i, t_(i+1))`` the median is the midpoint,
    as for an uncensored sample (so ``[1, 2, 3, nan]`` gives 2.5).
    """
    fit = _kaplan_meier(settling)
    if fit is None:
        return np.nan
    t, sf = fit.sf.quantiles, fit.sf.probabilities
    observed = np.isin(t, np.asarray(settling, float))
    tol = 1e-12  # the product-limit's rounding: (9/10)(8/9)... lands next to 1/2, not on it
    at_half = t[observed & (sf <= 0.5 + tol)]
    below = t[observed & (sf < 0.5 - tol)]
    if not at_half.size or not below.size:
        return np.nan
    return float(0.5 * (at_half[0] + below[0]))


def median_ci(values, confidence: float = 0.95) -> tuple[float, float]:
    """Distribution-free interval of the median from order statistics
    (``scipy.stats.quantile_test``): exact, no resampling; ``nan`` where the sample is too
    small to reach the level (fewer than 6 values at 95 %)."""
    v = np.asarray(values, float)
    if v.size == 0:
        return (np.nan, np.nan)
    ci = stats.quantile_test(v, q=float(np.median(v)), p=0.5).confidence_interval(confidence)
    lo, hi = float(ci.low), float(ci.high)
    return (lo if np.isfinite(lo) else np.nan, hi if np.isfinite(hi) else np.nan)


def _group_summary(g: pd.DataFrame) -> dict:
    n = len(g)
    failed = g.failed.to_numpy(bool)
    k = int(failed.sum())
    lo, hi = wilson_interval(k, n)
    ok = ~failed  # column by column below: no copy of the whole group

    def survivors(name):  # a column an older table lacks: no values
        return g[name].to_numpy(float)[ok] if name in g else np.zeros(0)

    row = {
        "n_rollouts": n,
        "n_failed": k,
        "failure_rate": k / n if n else np.nan,
        "failure_rate_lo": lo,
        "failure_rate_hi": hi,
    }
    for name in summary_names():  # the metrics declared summary=True
        v = survivors(name)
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
    ci = median_ci(survivors("rms_theta"))
    row["rms_theta_median_ci_lo"], row["rms_theta_median_ci_hi"] = ci
    st = survivors("settling_time_theta")
    row["not_settled_fraction"] = float(np.isnan(st).mean()) if st.size else np.nan
    row["settling_time_theta_median"] = censored_median(st)
    return row


def summarize(df: pd.DataFrame, by: list[str] | None = None) -> pd.DataFrame:
    """One row per controller structure (and per value of each column in ``by``)."""
    keys = structure_keys(df) + list(by or [])
    rows = []
    for values, g in df.groupby(keys, sort=False, dropna=False, observed=True):
        rows.append({**dict(zip(keys, values, strict=True)), **_group_summary(g)})
    return pd.DataFrame(rows)


def worst_rollouts(df: pd.DataFrame, k: int = 5) -> pd.DataFrame:
    """Per controller: failures first (earliest first), then the largest angle RMS."""
    # rank on the few columns it needs, then take the whole rows of the chosen ones
    keys = structure_keys(df)
    slim = df[[*keys, "failed", "rms_theta"]].assign(_ft=df.failure_time.fillna(np.inf))
    order = slim.sort_values(["failed", "_ft", "rms_theta"], ascending=[False, True, False])
    return df.loc[order.groupby(keys, sort=False, dropna=False, observed=True).head(k).index]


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
    for values, g in df.groupby(keys, sort=False, dropna=False, observed=True):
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
