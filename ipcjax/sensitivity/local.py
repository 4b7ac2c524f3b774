"""Local sensitivities: exact derivatives of the metrics with respect to named
parameters, at every rollout of a population.

For each rollout of the population (a sweep design: masses, disturbances, seeds) and
each metric ``f`` (angle and position RMS, control energy, the smooth chattering, the
settling surrogate), ``df/dp`` for every named parameter ``p`` by forward-mode autodiff
(``jax.jacfwd``) through the closed loop, vmapped over the population, and the elasticity
``(df/dp) p / f`` (the percentage change of ``f`` per percent of ``p``). Seen over the
population, each sensitivity is a distribution, not a number.

A rollout that failed has metrics of its states before the failure; its derivatives are
reported (``failed`` column) and left out of the figures' distributions.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd

from ipcjax import space
from ipcjax.control.registry import ControllerSpec
from ipcjax.errors import BadInput
from ipcjax.sim.metrics import metric, smooth_names
from ipcjax.sim.params import SimConfig
from ipcjax.sweep.design import SweepDesign, rollout_table
from ipcjax.sweep.population import metrics_of, params_for_rows, row_keys

__all__ = [
    "metric_jacobians",
    "DEFAULT_METRICS",
    "check_smooth",
    "default_names",
    "local_sensitivities",
    "metric_function",
]

# The smooth metrics: derivatives exist (chattering and settling time through their
# surrogates; SPEC §8's step-like metrics have none).
DEFAULT_METRICS = (
    "rms_theta",
    "rms_x",
    "control_energy",
    "chattering_smooth",
    "settling_surrogate_theta",
)


def check_smooth(metrics: Sequence[str]) -> None:
    """Refuse a metric that has no derivative (a step-like one: use its surrogate)."""
    for name in metrics:
        if not metric(name).smooth:  # an unknown name: the known ones listed
            raise BadInput(
                f"metric {name!r}: not smooth, it has no useful derivative; smooth metrics: "
                f"{', '.join(smooth_names())}"
            )


def default_names(controller: str) -> tuple[str, ...]:
    """Every gain of the controller and every plant parameter."""
    return tuple(n for n, i in space.names(controller).items() if i.group in ("gains", "plant"))


@functools.lru_cache(maxsize=32)
def _compiled_jacobian(config: SimConfig, names: tuple, metrics: tuple, logs: tuple):
    """One compiled, vmapped forward-mode pass: metrics, their Jacobian, failed."""
    f = metric_function(config, names, metrics)
    log = jnp.asarray(logs)

    def g(z, p, k):  # the metrics as a function of each name's coordinate (value or log)
        m, failed = f(jnp.where(log, jnp.exp(z), z), p, k)
        return m, (m, failed)

    return jax.jit(jax.vmap(jax.jacfwd(g, has_aux=True)))


def metric_jacobians(config, names, metrics, params, keys, z, logs=None, batch: int = 32):
    """Metrics (B, s), their derivatives (B, s, d) with respect to the coordinates ``z``
    (B, d) of ``names`` -- the values, or their logs where ``logs`` says -- and the failure
    flags (B,), over a batch of rollouts (``params`` leaves (B,), ``keys`` (B,)).

    The one derivative path of the local and the global analyses: forward mode
    (``jax.jacfwd``, which computes the metrics on the way), one compiled function per
    structure, names, metrics and coordinates, run ``batch`` rollouts at a time."""
    logs = tuple(bool(b) for b in (logs or [False] * len(names)))
    run = _compiled_jacobian(config, tuple(names), tuple(metrics), logs)
    J, F, failed = [], [], []
    for start in range(0, len(z), batch):
        sl = slice(start, start + batch)
        p = jax.tree.map(lambda x, sl=sl: jnp.asarray(x)[sl], params)
        jac, (value, fl) = run(jnp.asarray(z[sl]), p, keys[sl])
        J.append(np.asarray(jac))
        F.append(np.asarray(value))
        failed.append(np.asarray(fl))
    return np.concatenate(F), np.concatenate(J), np.concatenate(failed)


def metric_function(config: SimConfig, names: Sequence[str], metrics: Sequence[str]):
    """``f(v, params, key) -> (metrics (s,), failed)``, ``v`` the values of ``names``."""
    names, metrics = tuple(names), tuple(metrics)
    check_smooth(metrics)

    def f(v, params, key):
        m = metrics_of(config, params, key, {n: v[i] for i, n in enumerate(names)})
        return jnp.stack([getattr(m, k) for k in metrics]), m.failed

    return f


def local_sensitivities(
    controller: str | ControllerSpec,
    population: SweepDesign | None = None,
    names: Sequence[str] | None = None,
    metrics: Sequence[str] = DEFAULT_METRICS,
    batch: int = 32,
) -> pd.DataFrame:
    """Derivatives and elasticities of ``metrics`` w.r.t. ``names`` over ``population``.

    Args:
        controller: the controller (name or spec).
        population: the rollouts (default: the nominal scenario, 10 s, one seed).
        names: dotted parameter names (default: every gain and plant parameter).
        metrics: metric names (default :data:`DEFAULT_METRICS`).
        batch: rollouts per compiled call.

    Returns:
        One row per rollout, metric and name: the population's columns, ``metric``,
        ``name``, ``value`` (of the metric), ``derivative``, ``elasticity``, ``failed``.
    """
    spec = ControllerSpec.of(controller)
    population = population or SweepDesign(seeds=1)
    design = dataclasses.replace(population, controllers=(spec.name,))
    names = tuple(names or default_names(spec.name))
    for n in names:
        space.info(n, spec)  # unknown names fail here, in one line
    table = rollout_table(design)
    params = params_for_rows(design, spec, table)
    keys = row_keys(table)
    v0 = np.stack([np.asarray(space.get(params, n), float) * np.ones(len(table)) for n in names], 1)
    config = design.sim_config(spec, surrogates=True)
    F, J, failed = metric_jacobians(config, names, metrics, params, keys, v0, batch=batch)
    rows = []
    base = table.reset_index(drop=True)
    for mi, metric_name in enumerate(metrics):
        for ni, name in enumerate(names):
            with np.errstate(divide="ignore", invalid="ignore"):
                elasticity = J[:, mi, ni] * v0[:, ni] / F[:, mi]
            rows.append(
                base.assign(
                    metric=metric_name,
                    name=name,
                    value=F[:, mi],
                    derivative=J[:, mi, ni],
                    elasticity=elasticity,
                    failed=failed,
                )
            )
    return pd.concat(rows, ignore_index=True)
