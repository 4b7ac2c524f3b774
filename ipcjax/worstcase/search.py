"""Falsification by gradient ascent: the worst plant and disturbance inside a box.

Many starts at once: a Latin-hypercube sample of the box, one vmapped batch; each start's
point is ``sigmoid(theta)`` mapped onto the box (so every iterate is inside it), and
optax's Adam climbs a smooth *severity* through the closed loop (``jax.grad``; the
gradient of each start is clipped to norm 1). Severities:

- ``"max_theta"`` (default): the soft maximum of ``|theta|`` over the horizon plus the
  failure barrier (mean squared hinge past half the failure angle), which keeps rising as
  the pendulum nears the failure angle;
- ``"rms"``: the angle RMS; ``"settling"``: the settling surrogate (centroid time of
  ``theta^2``); ``"energy"``: the control energy; and any smooth declared metric whose
  lower values are better, by its own name (``"rms_x"``, a registered metric).

Every point reported is confirmed by an ordinary rollout (the sweep engine's numbers):
its failure flag and metrics come from the simulator, not from the surrogate.

:func:`monte_carlo` is the baseline: a Latin hypercube of the same box with the same
number of rollouts. A gradient evaluation counts as ``grad_cost`` rollouts (default 8: a
gradient through a checkpointed 10 s rollout took 7-8 times a forward rollout's wall time
on the 2-core CI machine); each comparison also measures the ratio and reports it.
"""

from __future__ import annotations

import dataclasses
import itertools
import time
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pandas as pd
from scipy.stats import qmc

from ipcjax.control.registry import ControllerSpec
from ipcjax.counts import COUNTS, check_count
from ipcjax.errors import BadInput
from ipcjax.sim.metrics import declared, metric
from ipcjax.sweep.design import SweepDesign
from ipcjax.sweep.population import base_params, evaluate_points, metrics_of
from ipcjax.worstcase.box import Box

__all__ = [
    "SEVERITIES",
    "Severity",
    "severity_names",
    "lookup",
    "severity",
    "confirmed_severity",
    "SearchOutcome",
    "ascend",
    "gradient_search",
    "monte_carlo",
    "distinct",
    "check_seed",
    "check_search",
]


class Severity(NamedTuple):
    """What a worst-case search maximises: a smooth value for the gradient and the same
    quantity confirmed from an ordinary rollout's own metrics (higher is worse)."""

    label: str  # what it measures, with its unit (figure labels)
    smooth: Callable[[Any, float], Any]  # (Metrics or table, T) -> severity
    confirmed: Callable[[pd.DataFrame, float], np.ndarray]  # (table, T) -> severity
    metric: str  # the declared metric it is confirmed by


def _column(name):
    return lambda df, T: df[name].to_numpy(float)


SEVERITIES = {
    "max_theta": Severity(
        "soft max |theta| + failure barrier, rad (fails near 1)",
        lambda m, T: m.soft_max_abs_theta + m.failure_barrier / T,
        _column("max_abs_theta"),
        "max_abs_theta",
    ),
    "rms": Severity("angle RMS, rad", lambda m, T: m.rms_theta, _column("rms_theta"), "rms_theta"),
    "settling": Severity(
        "settling surrogate of theta, s",
        lambda m, T: m.settling_surrogate_theta,
        # an unsettled rollout counts as settling at T
        lambda df, T: np.nan_to_num(df.settling_time_theta.to_numpy(float), nan=T),
        "settling_time_theta",
    ),
    "energy": Severity(
        "control energy, N^2 s",
        lambda m, T: m.control_energy,
        _column("control_energy"),
        "control_energy",
    ),
}
DISTINCT = 0.05  # points closer than this in every unit-cube coordinate are one point
SEED_MAX = 2**32 - 1  # scipy's Latin hypercube and numpy's generators take seeds up to here


def check_seed(value, label: str = "seed") -> int:
    """``value`` as an int if it is a whole number in ``0 ... 2^32 - 1``, else
    :class:`~ipcjax.errors.BadInput` naming it (``True`` and ``False`` are not seeds)."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        if not (isinstance(value, float) and value.is_integer()):
            raise BadInput(f"{label} = {value!r}: must be a whole number in 0 ... {SEED_MAX:,}")
    if not 0 <= value <= SEED_MAX:
        shown = f"{value:,}" if isinstance(value, int | np.integer) else f"{value:g}"
        raise BadInput(f"{label} = {shown}: must be in 0 ... {SEED_MAX:,}")
    return int(value)


def _positive_finite(value, label: str) -> float:
    ok = isinstance(value, int | float | np.floating) and not isinstance(value, bool)
    if not (ok and 0 < value < float("inf")):
        raise BadInput(f"{label} = {value!r}: must be a number > 0, finite")
    return float(value)


def check_search(starts: int, steps: int, grad_cost: int) -> tuple[int, int, int]:
    """The counts of a gradient search, each in its declared range, and the rollouts it
    counts as, ``(steps + 1) x starts x grad_cost`` (the Monte Carlo baselines run as
    many), within the ``budget`` limit: all from the counts alone, before any work."""
    starts = check_count("starts", starts)
    steps = check_count("steps", steps)
    grad_cost = check_count("grad_cost", grad_cost)
    total = (steps + 1) * starts * grad_cost
    limit = COUNTS["budget"]
    if total > limit.maximum:
        raise BadInput(
            f"(steps + 1) x starts x grad_cost = {steps + 1:,} x {starts:,} x {grad_cost:,} "
            f"= {total:,} rollouts: must be <= {limit.maximum:,} ({limit.why})"
        )
    return starts, steps, grad_cost


def severity_names() -> tuple[str, ...]:
    """The named severities, then every smooth declared metric a table holds whose lower
    values are better and no named severity covers (``rms_x``, a registered metric ...),
    by its own name."""
    covered = {s.metric for s in SEVERITIES.values()}
    extra = (
        m.name
        for m in declared()
        if m.smooth and not m.surrogate and m.lower_is_better and m.name not in covered
    )
    return (*SEVERITIES, *extra)


def lookup(kind: str) -> Severity:
    """The severity called ``kind`` (:func:`severity_names`)."""
    if kind in SEVERITIES:
        return SEVERITIES[kind]
    if kind in severity_names():
        m = metric(kind)
        return Severity(m.axis_label, lambda ms, T: ms[kind], _column(kind), kind)
    raise BadInput(f"severity = {kind!r}: must be one of {', '.join(severity_names())}")


def severity(m, kind: str, T: float) -> jax.Array:
    """The smooth severity of rollout metrics ``m`` (higher is worse); ``m`` may be a
    :class:`~ipcjax.sim.metrics.Metrics` or a table with the same columns."""
    return lookup(kind).smooth(m, T)


def confirmed_severity(df: pd.DataFrame, kind: str, T: float) -> np.ndarray:
    """The same quantity from an ordinary rollout's own metrics."""
    return lookup(kind).confirmed(df, T)


def ascend(f, theta0, *, steps: int, learning_rate: float = 0.2):
    """Adam ascent of ``f(theta) -> (value, aux)`` from every row of ``theta0`` at once
    (one vmapped batch), each row's gradient clipped to norm 1 (``optax.clip_by_global_norm``
    per row) and a row whose gradient is not finite left in place for that step
    (``optax.apply_if_finite``).

    Returns:
        ``(thetas, values, aux)``, stacked over the ``steps + 1`` evaluated iterates:
        shapes ``(steps + 1, starts, d)``, ``(steps + 1, starts)`` and aux's.
    """

    def neg(th):
        value, aux = f(th)
        return -value, aux

    grad = jax.jit(jax.vmap(jax.value_and_grad(neg, has_aux=True)))
    # optax's own pieces, per start (vmapped): the gradient clipped to norm 1, Adam, and a
    # start whose gradient is not finite left where it is for that step
    opt = optax.apply_if_finite(
        optax.chain(optax.clip_by_global_norm(1.0), optax.adam(learning_rate)),
        max_consecutive_errors=steps + 1,  # never apply a non-finite step
    )
    theta = jnp.asarray(theta0, float)
    with jax.numpy_dtype_promotion("standard"):  # optax mixes int32 counts with floats
        state = jax.vmap(opt.init)(theta)
    update = jax.jit(jax.vmap(opt.update))
    thetas, values, auxes = [], [], []
    for i in range(steps + 1):
        (v, aux), g = grad(theta)
        thetas.append(np.asarray(theta))
        values.append(-np.asarray(v))
        auxes.append(np.asarray(aux))
        if i == steps:
            break
        with jax.numpy_dtype_promotion("standard"):
            upd, state = update(g, state, theta)  # a descent step on -f
        theta = optax.apply_updates(theta, upd)
    return np.stack(thetas), np.stack(values), np.stack(auxes)


def _rank(df: pd.DataFrame, kind: str, T: float) -> pd.DataFrame:
    """Failures first (earliest first), then the worst confirmed severity."""
    df = df.assign(confirmed_severity=confirmed_severity(df, kind, T))
    key = np.where(df.failed, -1e9 + df.failure_time.fillna(0.0), -df.confirmed_severity)
    return df.assign(_k=key).sort_values("_k", kind="stable").drop(columns="_k")


def distinct(u: np.ndarray, threshold: float = DISTINCT) -> int:
    """How many points of ``u`` (unit cube) are more than ``threshold`` apart (L-inf),
    counted greedily."""
    kept: list[np.ndarray] = []
    for p in np.atleast_2d(u):
        if all(np.max(np.abs(p - q)) > threshold for q in kept):
            kept.append(p)
    return len(kept)


@dataclasses.dataclass(frozen=True)
class SearchOutcome:
    """What a search found, all confirmed by ordinary rollouts."""

    method: str
    points: pd.DataFrame  # confirmed points, worst first: box values, metrics, severity
    rollouts: int  # rollout budget spent (gradient evaluations x grad_cost)
    first_failure: int | None  # rollouts spent when the first (confirmed) failure was found
    failing_distinct: int  # distinct confirmed failing points found
    seconds: float
    history: pd.DataFrame | None = None  # per step and start: severity, failed (gradient)
    trace: np.ndarray | None = None  # per sample, in order: surrogate severity (Monte Carlo)

    @property
    def worst(self) -> pd.Series:
        return self.points.iloc[0]


SHARPNESS = 1000.0  # 1/rad: the soft max is within log(n)/beta = 0.009 rad of the max (n = 1e4)


def _design(base: SweepDesign | None, controller: str, sharpness: float) -> SweepDesign:
    base = base or SweepDesign(seeds=1)
    values = {"surrogate.beta_theta": sharpness, **base.values}  # the caller's value wins
    # the Monte Carlo baseline ranks its rows by the same smooth severity as the gradient
    return dataclasses.replace(base, controllers=(controller,), values=values, surrogates=True)


def gradient_search(
    controller: str | ControllerSpec,
    box: Box,
    *,
    starts: int = 16,
    steps: int = 20,
    learning_rate: float = 1.0,
    kind: str = "max_theta",
    base: SweepDesign | None = None,
    seed: int = 0,
    grad_cost: int = 8,
    keep: int = 10,
    sharpness: float = SHARPNESS,
) -> SearchOutcome:
    """Adam ascent of ``kind`` from ``starts`` Latin-hypercube points, ``steps`` steps.

    Args:
        controller: the controller under test (a name, or a spec with its options).
        box: where to search.
        starts, steps: the batch of starts and the iteration budget.
        learning_rate: Adam's step in the unconstrained (logit) coordinates: 1.0 crosses
            the box in a few steps.
        kind: the severity (:data:`SEVERITIES`).
        base: scenario, horizon and fixed values (default: nominal, 10 s); ELM seed
            ``base.first_seed``.
        seed: seed of the Latin hypercube.
        grad_cost: rollouts one gradient evaluation counts as.
        keep: how many of the best confirmed points to report.
        sharpness: ``surrogate.beta_theta`` of the soft maximum, unless ``base`` sets it.
    """
    lookup(kind)  # an unknown severity: the known ones listed
    starts, steps, grad_cost = check_search(starts, steps, grad_cost)
    seed = check_seed(seed)
    keep = check_count("starts", keep, "keep")
    learning_rate = _positive_finite(learning_rate, "learning_rate")
    sharpness = _positive_finite(sharpness, "sharpness")
    spec = ControllerSpec.of(controller)
    box.check(spec)
    design = _design(base, spec.name, sharpness)
    T = design.T
    config = design.sim_config(spec, surrogates=True, checkpoint=True)
    p0 = jax.tree.map(jnp.asarray, base_params(design, spec))
    key = jax.random.key(design.first_seed)
    u0 = qmc.LatinHypercube(d=len(box.dims), seed=seed).random(starts)
    theta = jnp.asarray(Box.to_theta(u0))

    def objective(th):
        m = metrics_of(config, p0, key, box.from_theta(th))
        return severity(m, kind, T), m.failed

    start = time.perf_counter()
    thetas, sev, failed = ascend(objective, theta, steps=steps, learning_rate=learning_rate)
    seconds = time.perf_counter() - start
    u = 1.0 / (1.0 + np.exp(-thetas))

    # The candidates: each start's best iterate, and every iterate the search saw fail.
    best = np.argmax(np.where(failed, np.inf, sev), axis=0)
    cand = [(int(best[j]), j) for j in range(starts)]
    cand += [(int(s), int(j)) for s, j in zip(*np.nonzero(failed), strict=True)]
    cand = sorted(set(cand))
    pts = box.from_unit(np.stack([u[s, j] for s, j in cand]))
    confirmed = evaluate_points(design, spec, pts).drop(columns=["rollout", "seed"])
    confirmed = confirmed.assign(
        step=[s for s, _ in cand],
        start=[j for _, j in cand],
        surrogate_severity=[float(sev[s, j]) for s, j in cand],
    )
    fails = confirmed[confirmed.failed]
    order = fails.step * starts + fails.start
    first = None if fails.empty else int((order.min() + 1) * grad_cost)
    history = pd.DataFrame(
        {
            "step": np.repeat(np.arange(steps + 1), starts),
            "start": np.tile(np.arange(starts), steps + 1),
            "severity": sev.ravel(),
            "failed": failed.ravel(),
        }
    )
    return SearchOutcome(
        "gradient ascent (Adam)",
        _rank(confirmed, kind, T).head(keep).reset_index(drop=True),
        (steps + 1) * starts * grad_cost,
        first,
        distinct(box.to_unit(fails)) if len(fails) else 0,
        seconds,
        history,
    )


def monte_carlo(
    controller: str | ControllerSpec,
    box: Box,
    *,
    rollouts: int,
    kind: str = "max_theta",
    base: SweepDesign | None = None,
    seed: int = 0,
    keep: int = 10,
    sharpness: float = SHARPNESS,
    corners_first: bool = False,
) -> SearchOutcome:
    """A Latin hypercube of ``rollouts`` points of ``box``, run by the sweep engine.

    ``corners_first``: the box's ``2^d`` corners come first (the first thing an engineer
    tries: every parameter at an extreme at once), Latin-hypercube points fill the rest of
    ``rollouts``; with fewer rollouts than corners, that many distinct corners at random.
    """
    lookup(kind)
    rollouts = check_count("budget", rollouts, "rollouts")
    seed = check_seed(seed)
    keep = check_count("budget", keep, "keep")
    sharpness = _positive_finite(sharpness, "sharpness")
    d = len(box.dims)
    u = qmc.LatinHypercube(d=d, seed=seed).random(rollouts)
    if not corners_first:
        return _points_search(
            "Latin-hypercube Monte Carlo", controller, box, u, kind, base, keep, sharpness
        )
    rng = np.random.default_rng(seed)
    if d > 20:  # 2^d beyond counting: random corners (repeats are negligible)
        corners = rng.integers(0, 2, (rollouts, d)).astype(float)
    else:
        corners = np.array(list(itertools.product((0.0, 1.0), repeat=d)))
        if len(corners) > rollouts:
            corners = corners[rng.permutation(len(corners))[:rollouts]]
    u = np.vstack([corners, u[: rollouts - len(corners)]])
    return _points_search(
        "corners, then Latin hypercube", controller, box, u, kind, base, keep, sharpness
    )


def _points_search(method, controller, box, u, kind, base, keep, sharpness) -> SearchOutcome:
    """Run the unit-cube points ``u`` of ``box`` in order (one batch); rank them."""
    spec = ControllerSpec.of(controller)
    box.check(spec)
    design = _design(base, spec.name, sharpness)
    start = time.perf_counter()
    df = evaluate_points(design, spec, box.from_unit(u)).drop(columns=["seed"])
    seconds = time.perf_counter() - start
    fails = df[df.failed]
    first = None if fails.empty else int(fails.rollout.min()) + 1
    return SearchOutcome(
        method,
        _rank(df.drop(columns=["rollout"]), kind, design.T).head(keep).reset_index(drop=True),
        len(u),
        first,
        distinct(box.to_unit(fails)) if len(fails) else 0,
        seconds,
        trace=np.asarray(severity(df, kind, design.T), float),
    )
