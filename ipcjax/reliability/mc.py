"""Crude Monte Carlo: the baseline every other method is measured against.

``n`` points of the standard-normal inputs, the fraction that fails, and the exact
binomial (Clopper-Pearson) interval. To estimate a probability ``p`` to a coefficient of
variation ``delta`` it needs about ``(1 - p) / (p delta^2)`` rollouts
(:func:`rollouts_needed`): 10^7 for ``p = 10^-5`` at 10 %.
"""

from __future__ import annotations

import numpy as np

from ipcjax.counts import check_count
from ipcjax.reliability.estimate import Estimate, check_seed, clopper_pearson
from ipcjax.reliability.limit import LimitState

__all__ = ["monte_carlo", "rollouts_needed", "checkpoints"]


def checkpoints(n: int) -> list[int]:
    """Where a running estimate is recorded: 100, 200, 500, 1000 ... and ``n``."""
    marks = [m * 10**k for k in range(2, 12) for m in (1, 2, 5) if m * 10**k < n]
    return marks + [n]


def rollouts_needed(p: float, cov: float) -> float:
    """Rollouts crude Monte Carlo needs for coefficient of variation ``cov`` at ``p``."""
    return (1 - p) / (p * cov**2)


def monte_carlo(ls: LimitState, n: int = 10_000, seed: int = 0, chunk: int = 8192) -> Estimate:
    """Crude Monte Carlo with ``n`` rollouts, ``chunk`` per batch (the history records the
    running estimate at 100, 200, 500 ... rollouts).

    The points are the first ``n`` of one stream (``numpy`` generator ``seed``), so a
    larger ``n`` extends a smaller run; they are drawn a chunk at a time (the same stream),
    so memory holds one chunk of points and one flag per rollout.
    """
    n = check_count("samples", n, "n")
    chunk = check_count("chunk_size", chunk, "chunk")
    rng = np.random.default_rng(check_seed(seed))
    start = ls.cost
    failed = np.concatenate(
        [ls.values(rng.standard_normal((min(chunk, n - s), ls.dim)))[1] for s in range(0, n, chunk)]
    )
    failures = int(np.sum(failed))
    counts = np.cumsum(failed)
    history = [
        (int(m), counts[m - 1] / m, *clopper_pearson(int(counts[m - 1]), int(m)))
        for m in checkpoints(n)
    ]
    p = failures / n
    low, high = clopper_pearson(failures, n)
    cov = float(np.sqrt((1 - p) / (p * n))) if failures else None
    note = "" if failures else f"no failure in {n} rollouts: p < {high:.3g} at 95 %"
    return Estimate(
        method="mc",
        p_failure=p,
        ci=(low, high),
        cov=cov,
        history=tuple(history),
        cost=ls.spent(start),
        note=note,
        details={"failures": failures},
    )
