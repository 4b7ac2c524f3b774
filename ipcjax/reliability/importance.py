"""Importance sampling around FORM's design points: FORM's approximation, corrected.

The points are drawn from ``h(u) = sum_j w_j N(u; u*_j, I)``, unit normals centred at the
design points ``u*_j`` with weights ``w_j`` proportional to ``Phi(-beta_j)``, and each
failure is weighted by ``phi(u) / h(u)``. The estimate ``mean(1[fail] phi / h)`` is unbiased
whatever the centres (a poor centre costs variance, not bias); its 95 % interval is
``p +- 1.96 s / sqrt(n)`` from the sample standard deviation ``s`` of the weighted
indicators (cut at 0).
"""

from __future__ import annotations

import numpy as np
from scipy import special, stats

from ipcjax.errors import BadInput
from ipcjax.reliability.estimate import Estimate
from ipcjax.reliability.form import form
from ipcjax.reliability.limit import LimitState
from ipcjax.reliability.mc import checkpoints

__all__ = ["importance_sampling"]

_Z = stats.norm.ppf(0.975)


def _interval(values: np.ndarray) -> tuple[float, float, float]:
    n = len(values)
    p = float(np.mean(values))
    se = float(np.std(values, ddof=1) / np.sqrt(n)) if n > 1 else np.inf
    return p, max(0.0, p - _Z * se), min(1.0, p + _Z * se)


def importance_sampling(
    ls: LimitState,
    n: int = 2000,
    seed: int = 0,
    design_points=None,
    chunk: int = 1024,
    form_estimate=None,
    **form_options,
) -> Estimate:
    """Importance sampling with ``n`` rollouts around ``design_points``, or around those
    of ``form_estimate`` (a FORM result of the same limit state, its cost counted in this
    one's), or around those FORM finds first with ``form_options`` (counted too). Given
    ``design_points`` alone, the cost is the sampling's."""
    if not (isinstance(n, int) and n >= 2):
        raise BadInput(f"n = {n!r}: must be an integer >= 2 (rollouts)")
    start = ls.counting_from(form_estimate)
    f = form_estimate
    if design_points is None:
        f = f or form(ls, **form_options)
        design_points = f.design_points
    if not design_points:
        note = "FORM found no design point to centre on; " + (f.note if f else "")
        return Estimate(
            method="is",
            p_failure=0.0,
            ci=(0.0, float("nan")),
            cost=ls.spent(start),
            note=note.strip("; "),
        )
    centres = np.asarray([p.u for p in design_points])
    log_w = stats.norm.logsf([p.beta for p in design_points])
    log_w -= special.logsumexp(log_w)
    rng = np.random.default_rng(seed)
    comp = rng.choice(len(centres), size=n, p=np.exp(log_w))
    u = centres[comp] + rng.standard_normal((n, ls.dim))
    # log phi(u) - log h(u) = -log sum_j w_j exp(u . c_j - |c_j|^2 / 2)
    log_ratio = -special.logsumexp(
        log_w[None, :] + u @ centres.T - 0.5 * np.sum(centres**2, 1)[None, :], axis=1
    )
    sampling_start = ls.cost["rollouts"]
    failed = np.concatenate([ls.values(u[s : s + chunk])[1] for s in range(0, n, chunk)])
    weighted = np.where(failed, np.exp(log_ratio), 0.0)
    before = ls.spent(start)["rollouts"] - n  # FORM's, when it ran first
    history = [(before + m, *_interval(weighted[:m])) for m in checkpoints(n) if m >= 2]
    p, low, high = _interval(weighted)
    failures = int(np.count_nonzero(weighted))
    cov = float((high - p) / _Z / p) if p > 0 else None
    note = "" if failures else f"no failure among the {n} samples around the design points"
    return Estimate(
        method="is",
        p_failure=p,
        ci=(low, high),
        cov=cov,
        beta=None,
        design_points=tuple(design_points),
        history=tuple(history),
        cost=ls.spent(start),
        note=note,
        details={
            "failures": failures,
            "samples": n,
            "sampling_rollouts": ls.cost["rollouts"] - sampling_start,
            "p_form": f.p_failure if f is not None else None,
            "centres": len(centres),
        },
    )
