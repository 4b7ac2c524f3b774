"""Importance sampling around FORM's design points: FORM's approximation, corrected.

The points are drawn from ``h(u) = sum_j w_j N(u; u*_j, I)``, unit normals centred at the
design points ``u*_j`` with weights ``w_j`` proportional to ``Phi(-beta_j)``, and each
failure is weighted by ``phi(u) / h(u)``. The estimate ``mean(1[fail] phi / h)`` is unbiased
whatever the centres (a poor centre costs variance, not bias); its 95 % interval is
``p +- 1.96 s / sqrt(n)`` from the sample standard deviation ``s`` of the weighted
indicators (cut at 0).

Where the origin itself fails (every input at its median), FORM's design points are the
nearest *safe* points (``beta < 0``) and the failure set is most of the space: the same
estimator around them gives the probability ``q`` of the *safe* set, and ``p = 1 - q``
with the interval ``[1 - q_high, 1 - q_low]``. (Weighting the failures around a safe point
instead is unbiased too, but its weight sits in the rare draws near the origin: 100
samples gave 1.9e-8 for a probability of 1.)

Without a single hit (no failure, or no safe point where the origin fails) the samples
bound nothing -- a region the density missed may carry any weight -- so the interval's far
end is ``nan`` (printed n/a) and the note says so.
"""

from __future__ import annotations

import numpy as np
from scipy import special, stats

from ipcjax.counts import check_count
from ipcjax.errors import BadInput
from ipcjax.reliability.estimate import DesignPoint, Estimate, check_seed
from ipcjax.reliability.form import form
from ipcjax.reliability.limit import LimitState
from ipcjax.reliability.mc import checkpoints

__all__ = ["importance_sampling"]

_Z = stats.norm.ppf(0.975)


def _interval(values: np.ndarray, complement: bool = False) -> tuple[float, float, float]:
    """``(p, low, high)`` from the weighted indicators ``values`` of the failures (or, with
    ``complement``, of the safe points, and then of ``1 - q``); no hit: the far end nan."""
    n = len(values)
    q = float(np.mean(values))
    se = float(np.std(values, ddof=1) / np.sqrt(n)) if n > 1 else np.inf
    low, high = max(0.0, q - _Z * se), min(1.0, q + _Z * se)
    if not np.any(values):  # zero spread from zero hits is no evidence of a small q
        high = float("nan")
    if complement:
        return 1.0 - q, 1.0 - high, 1.0 - low
    return q, low, high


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
    n = check_count("samples", n, "n")
    if n < 2:
        raise BadInput(f"n = {n!r}: must be an integer >= 2 (rollouts)")
    chunk = check_count("chunk_size", chunk, "chunk")
    seed = check_seed(seed)
    start = ls.counting_from(form_estimate)
    f = form_estimate
    if design_points is None:
        f = f or form(ls, **form_options)
        design_points = f.design_points
    if not design_points:
        note = "FORM found no design point to centre on; " + (f.note if f else "")
        return Estimate(
            method="is",
            p_failure=f.p_failure if f is not None else 0.0,
            ci=f.ci if f is not None else (0.0, float("nan")),
            cost=ls.spent(start),
            note=note.strip("; "),
        )
    if not all(isinstance(p, DesignPoint) for p in design_points):
        raise BadInput("design_points: must be DesignPoint values (a FORM estimate's)")
    design_points = tuple(design_points)
    betas = np.asarray([p.beta for p in design_points])
    complement = bool(np.all(betas < 0))  # the origin fails: the centres are safe points
    if not complement and np.any(betas < 0):
        raise BadInput(
            "design points: all nearest failure points (beta >= 0) or all nearest safe points "
            "(beta < 0, the origin failing), not both"
        )
    centres = np.asarray([p.u for p in design_points])
    # each centre's share: its region's FORM probability, Phi(-|beta|)
    log_w = stats.norm.logsf(np.abs(betas))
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
    hit = ~failed if complement else failed
    weighted = np.where(hit, np.exp(log_ratio), 0.0)
    before = ls.spent(start)["rollouts"] - n  # FORM's, when it ran first
    history = [(before + m, *_interval(weighted[:m], complement)) for m in checkpoints(n) if m >= 2]
    p, low, high = _interval(weighted, complement)
    failures = int(np.count_nonzero(failed))
    hits = int(np.count_nonzero(hit))
    half = (high - p) if not complement else (p - low)
    cov = float(half / _Z / p) if p > 0 and hits and np.isfinite(half) else None
    if complement:
        note = "the origin fails: p = 1 - q, q the safe set's probability around the safe points"
        if not hits:
            note += f"; no safe point among the {n} samples: q is not bounded"
    else:
        note = (
            ""
            if hits
            else (f"no failure among the {n} samples around the design points: p is not bounded")
        )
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
            "complement": complement,
            "hits": hits,
        },
    )
