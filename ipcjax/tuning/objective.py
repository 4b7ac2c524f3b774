"""The robust tuning objective: a smooth cost per rollout, a population measure over a
training design.

Per rollout (metrics of SPEC §8 and their smooth surrogates, horizon ``T``)::

    c = w_theta rms_theta^2 + w_x rms_x^2 + w_energy control_energy / T
        + w_chattering chattering_smooth / T + w_barrier failure_barrier / T
        + w_failure failed + sum_m w_m m

where the last sum runs over any other smooth declared metric the user weighs
(``Weights(metrics={"name": w})``, ``[weights.metrics]`` in a tuning file; the weight's
unit is one over the metric's).

``failure_barrier`` grows smoothly once ``|theta|`` passes half the failure angle, so the
gradient points away from failure before the pendulum is lost; a rollout that does fail
adds ``w_failure`` (a step, no gradient) and its metrics stop at the failure. Over the
training rollouts the objective is the mean, or the CVaR at level ``alpha`` (the mean of
the worst ``1 - alpha`` share), and is divided by its value at the start, so it reads
as "fraction of the starting cost".
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ipcjax.control.registry import ControllerSpec
from ipcjax.errors import BadInput
from ipcjax.sim.metrics import Metrics, metric, smooth_names
from ipcjax.sim.params import SimConfig, SimParams
from ipcjax.sweep.design import SweepDesign, rollout_table
from ipcjax.sweep.population import metrics_of, params_for_rows, row_keys
from ipcjax.tuning.parametrize import Parametrization

__all__ = ["Weights", "TrainingSet", "training_set", "rollout_cost", "population", "Objective"]

OBJECTIVES = ("mean", "cvar")


@dataclasses.dataclass(frozen=True)
class Weights:
    """Weights of the per-rollout cost (units make each term dimensionless)."""

    theta: float = 1.0  # 1/rad^2, on rms_theta^2
    x: float = 1.0  # 1/m^2, on rms_x^2
    energy: float = 1e-4  # 1/N^2, on the mean u^2 (control_energy / T)
    chattering: float = 1e-5  # s/N, on chattering_smooth / T
    barrier: float = 1.0  # on failure_barrier / T (the fraction of time near failure)
    failure: float = 1.0  # per failed rollout
    # any other smooth declared metric: name -> weight (1 / the metric's unit)
    metrics: tuple[tuple[str, float], ...] = ()

    def __post_init__(self):
        for f in dataclasses.fields(self):
            if f.name != "metrics":
                _check_weight(f"weights.{f.name}", getattr(self, f.name))
        extra = self.metrics
        if not isinstance(extra, dict | tuple | list):
            raise BadInput(f"weights.metrics = {extra!r}: must be a table of metric = weight")
        pairs = tuple(sorted(dict(extra).items()))
        for name, v in pairs:
            m = metric(name)  # an unknown name: the known ones listed
            if not m.smooth:
                raise BadInput(
                    f"weights.metrics.{name}: not a smooth metric, a gradient cannot use it; "
                    f"smooth: {', '.join(smooth_names())}"
                )
            _check_weight(f"weights.metrics.{name}", v)
        object.__setattr__(self, "metrics", pairs)
        named = [getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "metrics"]
        if not any(named) and not any(v for _, v in pairs):
            raise BadInput("weights: all zero; the cost would be 0 for any gains: weigh something")


def _check_weight(label, v):
    number = isinstance(v, int | float) and not isinstance(v, bool)
    if not (number and 0 <= v < math.inf):
        raise BadInput(f"{label} = {v!r}: must be a finite number >= 0")


class TrainingSet(NamedTuple):
    """A batch of rollouts to tune on: one structure, batched parameters, keys."""

    config: SimConfig
    params: SimParams  # leaves shape=(B,)
    keys: jax.Array  # shape=(B,)
    T: float


def training_set(design: SweepDesign, controller: str | ControllerSpec) -> TrainingSet:
    """The rollouts of ``design`` for one controller, as one batch (no files written).

    The training rollouts use ``jax.checkpoint`` per sample, so reverse-mode memory grows
    with the horizon by the scan carry alone.
    """
    spec = ControllerSpec.of(controller)
    design = dataclasses.replace(design, controllers=(spec.name,))
    table = rollout_table(design)
    params = jax.tree.map(jnp.asarray, params_for_rows(design, spec, table))
    keys = row_keys(table)
    config = design.sim_config(spec, surrogates=True, checkpoint=True)
    return TrainingSet(config, params, keys, design.T)


def rollout_cost(m: Metrics, T: float, w: Weights) -> jax.Array:
    """The cost of each rollout (see the module docstring)."""
    cost = (
        w.theta * m.rms_theta**2
        + w.x * m.rms_x**2
        + w.energy * m.control_energy / T
        + w.chattering * m.chattering_smooth / T
        + w.barrier * m.failure_barrier / T
        + w.failure * m.failed.astype(m.rms_x.dtype)
    )
    for name, weight in w.metrics:
        cost = cost + weight * m[name]
    return cost


def population(costs: jax.Array, kind: str = "mean", level: float = 0.9) -> jax.Array:
    """Mean, or CVaR at ``level``: the mean of the ``ceil((1 - level) n)`` largest costs."""
    if kind == "mean":
        return jnp.mean(costs)
    k = max(1, math.ceil((1.0 - level) * costs.shape[0]))
    return jnp.mean(jnp.sort(costs)[-k:])


@dataclasses.dataclass(frozen=True, eq=False)  # identity hash: jit caches by the object
class Objective:
    """``J(theta)``: the population cost of the training set with the gains of ``theta``,
    divided by its value at the start."""

    train: TrainingSet
    parametrization: Parametrization
    weights: Weights = Weights()
    kind: str = "mean"
    level: float = 0.9
    scale: float = dataclasses.field(init=False, repr=False)  # the raw cost at the start

    def __post_init__(self):
        if self.kind not in OBJECTIVES:
            raise BadInput(f"objective = {self.kind!r}: must be one of {', '.join(OBJECTIVES)}")
        if not 0 < self.level < 1:
            raise BadInput(f"cvar level = {self.level!r}: must be in (0, 1)")
        theta0 = jnp.asarray(self.parametrization.theta())
        scale = float(jax.jit(self.raw)(theta0))  # once, outside any trace
        if not (np.isfinite(scale) and scale > 0):
            raise BadInput(f"the starting cost is {scale}: cannot normalise the objective")
        object.__setattr__(self, "scale", scale)

    def metrics(self, theta) -> Metrics:
        """Metrics of every training rollout with the gains of ``theta``."""
        gains = self.parametrization.gains(theta)
        n = self.train.keys.shape[0]
        batch = jax.tree.map(lambda g: jnp.broadcast_to(g, (n,)), gains)
        params = dataclasses.replace(self.train.params, gains=batch)
        return jax.vmap(lambda p, k: metrics_of(self.train.config, p, k))(params, self.train.keys)

    def raw(self, theta) -> jax.Array:
        """The population cost, not normalised."""
        costs = rollout_cost(self.metrics(theta), self.train.T, self.weights)
        return population(costs, self.kind, self.level)

    def __call__(self, theta) -> jax.Array:
        return self.raw(theta) / self.scale

    @property
    def rollouts(self) -> int:
        """Rollouts per evaluation."""
        return int(self.train.keys.shape[0])
