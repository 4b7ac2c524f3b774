"""What a reliability method returns: the failure probability, its interval, its cost.

Every method gives an :class:`Estimate`; :meth:`Estimate.to_dict` is the JSON of
``ipcjax reliability --json`` (``p_failure``, ``ci``, ``rollouts``, ``method``, and for
FORM and SORM ``beta`` and ``design_point``).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from scipy import stats

from ipcjax.sim.params import check_seed  # re-exported: every method checks its seed

__all__ = ["Estimate", "DesignPoint", "clopper_pearson", "check_seed", "over_seeds", "LEVEL"]

LEVEL = 0.95  # every interval is a 95 % one


def clopper_pearson(k: int, n: int, level: float = LEVEL) -> tuple[float, float]:
    """The exact binomial interval of ``k`` failures in ``n`` trials (Clopper and Pearson,
    1934): it contains the true probability with at least ``level`` probability."""
    a = 1 - level
    low = 0.0 if k == 0 else float(stats.beta.ppf(a / 2, k, n - k + 1))
    high = 1.0 if k == n else float(stats.beta.ppf(1 - a / 2, k + 1, n - k))
    return low, high


@dataclasses.dataclass(frozen=True)
class DesignPoint:
    """A most probable failure point: the point of the failure boundary nearest the
    origin of standard-normal space along its direction (a local minimum of ``|u|``).

    Attributes:
        u: its standard-normal coordinates.
        x: the same point in the inputs' own values.
        beta: its distance from the origin (negative when the origin itself fails).
        bracket: ``(beta_low, beta_high)``, the bisection's bracket of ``beta``.
        converged: whether the direction stopped changing within the tolerance.
    """

    u: tuple[float, ...]
    x: dict
    beta: float
    bracket: tuple[float, float]
    converged: bool

    @property
    def alpha(self) -> np.ndarray:
        """The unit direction ``u / |u|``; ``alpha_i^2`` are the importance factors."""
        u = np.asarray(self.u)
        return u / np.linalg.norm(u)

    def to_dict(self, names) -> dict:
        alpha = self.alpha
        return {
            "beta": self.beta,
            "beta_bracket": list(self.bracket),
            "p_form": float(stats.norm.sf(self.beta)),
            "u": dict(zip(names, map(float, self.u), strict=True)),
            "x": {k: float(v) for k, v in self.x.items()},
            "importance": dict(zip(names, map(float, alpha**2), strict=True)),
            "alpha": dict(zip(names, map(float, alpha), strict=True)),
            "converged": self.converged,
        }


def _clean(v):
    """JSON-safe: NaN and inf become None, numpy numbers plain floats."""
    if isinstance(v, dict):
        return {k: _clean(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_clean(x) for x in v]
    if isinstance(v, np.bool_ | bool):
        return bool(v)
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, float | np.floating):
        return float(v) if math.isfinite(v) else None
    return v


@dataclasses.dataclass(frozen=True)
class Estimate:
    """A failure probability and how it was obtained.

    Attributes:
        method: ``mc``, ``form``, ``sorm``, ``is`` or ``subset``.
        p_failure: the estimate.
        ci: a 95 % interval ``(low, high)``: exact binomial for Monte Carlo, from the
            estimator's standard error for importance sampling, from its coefficient of
            variation for subset simulation; for FORM and SORM only the bracket the
            bisection left on ``beta`` (their approximation error is not in it).
        cov: coefficient of variation of the estimate (sampling methods).
        beta: the reliability index ``-Phi^-1(p)`` of FORM / SORM's design point.
        design_points: FORM's design points, most probable first.
        history: ``(rollouts, p, low, high)`` as the estimate went on.
        cost: ``{"rollouts", "forward", "with_gradient", "with_hessian"}``: the rollouts
            run, every kind counted in ``"rollouts"`` (:attr:`rollouts`), and split.
        note: what a reader must know (no failure seen, an approximation that broke).
        details: method-specific numbers (curvatures, levels, acceptance rates).
    """

    method: str
    p_failure: float
    ci: tuple[float, float]
    cov: float | None = None
    beta: float | None = None
    design_points: tuple[DesignPoint, ...] = ()
    history: tuple[tuple[int, float, float, float], ...] = ()
    cost: dict = dataclasses.field(default_factory=dict)
    note: str = ""
    details: dict = dataclasses.field(default_factory=dict)

    @property
    def rollouts(self) -> int:
        """Rollouts run, every kind counted."""
        return int(self.cost.get("rollouts", 0))

    def to_dict(self, names=()) -> dict:
        d = {
            "method": self.method,
            "p_failure": self.p_failure,
            "ci": list(self.ci),
            "rollouts": self.rollouts,
            "cov": self.cov,
            "cost": self.cost,
            "note": self.note,
        }
        if self.beta is not None:
            d["beta"] = self.beta
        if self.design_points:
            points = [p.to_dict(names) for p in self.design_points]
            d["design_point"] = points[0]
            d["design_points"] = points
        d["details"] = self.details
        d["history"] = [list(h) for h in self.history]
        return _clean(d)


def over_seeds(estimates, seeds) -> Estimate:
    """The failure probability over random ELM features: the mean of one estimate per ELM
    seed (each an estimate of that seed's probability, with its own sampling seed), and a
    Student-t 95 % interval from their spread, which holds both the seeds' differences and
    each estimate's own noise (for FORM and SORM, whose values carry no sampling noise,
    the seeds' differences only). With few seeds and one seed much worse than the others
    the interval is rough: the spread of a handful of skewed values is itself uncertain.

    Where the estimates do not spread at all (no failure at any seed, every rollout
    failing, or the same count at each) their spread says nothing, and a zero-width
    interval would claim certainty: crude Monte Carlo then pools its rollouts, the exact
    binomial interval of all failures in all rollouts (for zero failures exact for the
    seeds' mean too: ``prod (1 - p_k)^n <= (1 - mean p)^(K n)``); any other method gives
    the union of the seeds' own intervals (``nan`` where one of them has no end).

    Args:
        estimates: one :class:`Estimate` per seed, all of one method.
        seeds: the ELM seeds, in the same order.
    """
    estimates, seeds = list(estimates), [int(s) for s in seeds]
    if len(estimates) == 1:
        return estimates[0]
    ps = np.array([e.p_failure for e in estimates], float)
    cost: dict = {}
    for e in estimates:
        for key, v in e.cost.items():
            cost[key] = cost.get(key, 0) + v
    # after each seed: the running mean and its interval (the first seed's own interval)
    spent = np.cumsum([e.rollouts for e in estimates])
    history = [(int(spent[0]), float(ps[0]), *estimates[0].ci)] + [
        (int(spent[j - 1]), *_t_interval(ps[:j])) for j in range(2, len(ps) + 1)
    ]
    p, low, high = history[-1][1:]
    interval = "Student t over the seeds' estimates"
    if np.all(ps == ps[0]):  # no spread to take an interval from
        if estimates[0].method == "mc":
            k = sum(
                int(e.details.get("failures", round(e.p_failure * e.rollouts))) for e in estimates
            )
            n = sum(e.rollouts for e in estimates)
            low, high = clopper_pearson(k, n)
            interval = f"exact binomial of {k} failures in the seeds' {n} rollouts (no spread)"
        else:
            lows = [e.ci[0] for e in estimates]
            highs = [e.ci[1] for e in estimates]
            low = float("nan") if np.isnan(lows).any() else min(lows)
            high = float("nan") if np.isnan(highs).any() else max(highs)
            interval = "the union of the seeds' own intervals (no spread)"
        history[-1] = (history[-1][0], p, low, high)
    # a reliability index only where the method gives one (FORM, SORM)
    beta = float(-stats.norm.ppf(p)) if estimates[0].beta is not None and 0 < p < 1 else None
    notes = sorted({e.note for e in estimates if e.note})
    return Estimate(
        method=estimates[0].method,
        p_failure=p,
        ci=(low, high),
        cov=float(ps.std(ddof=1) / math.sqrt(len(ps)) / p) if p > 0 and ps.std() > 0 else None,
        beta=beta,
        design_points=estimates[0].design_points,
        history=tuple(history),
        cost=cost,
        note="; ".join(
            [f"mean over ELM seeds {seeds[0]}..{seeds[-1]}: interval from {_short(interval)}"]
            + [f"design points of seed {seeds[0]}"] * bool(estimates[0].design_points)
            + notes
        ),
        details={
            "elm_seeds": seeds,
            "per_seed": [
                {"seed": s, "p_failure": e.p_failure, "ci": list(e.ci), "rollouts": e.rollouts}
                for s, e in zip(seeds, estimates, strict=True)
            ],
            "interval": interval,
        },
    )


def _short(interval: str) -> str:
    return "their spread" if interval.startswith("Student") else interval


def _t_interval(ps: np.ndarray) -> tuple[float, float, float]:
    """``(mean, low, high)``: the mean of ``ps`` and its Student-t interval (low cut at 0)."""
    mean = float(ps.mean())
    half = float(stats.t.ppf(0.5 + LEVEL / 2, len(ps) - 1) * ps.std(ddof=1) / math.sqrt(len(ps)))
    return mean, max(0.0, mean - half), mean + half
