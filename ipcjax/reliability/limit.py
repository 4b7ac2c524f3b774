"""Limit states in standard-normal space: ``g(u)`` on batches of points, ``g < 0`` failing.

Every reliability method (``mc``, ``form``, ``importance``, ``subset``) sees only this
interface:

- :meth:`LimitState.values`: ``g`` and the failure flags of a batch of points ``u``
  ``(n, d)`` -- one batch, one call of the population evaluator for the pendulum;
- :meth:`LimitState.gradients`: ``g`` and ``dg/du`` (forward-mode autodiff through the
  closed loop and the inputs' maps to standard-normal space);
- :meth:`LimitState.hessians`: also ``d^2 g / du^2`` (forward over forward).

Each call counts the rollouts it ran (``rollouts``, ``gradient_rollouts``,
``hessian_rollouts``), so a method reports its cost. :class:`PendulumLimitState` is the
closed loop of a :class:`~ipcjax.reliability.model.ReliabilityModel`;
:class:`FunctionLimitState` is any JAX function of ``u`` (the known-answer tests, a
user's surrogate model).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd

from ipcjax import space
from ipcjax.errors import BadInput
from ipcjax.reliability.model import Limit, ReliabilityModel, mixing_matrix
from ipcjax.sim.batch import lanes_for
from ipcjax.sim.params import SimConfig
from ipcjax.sweep.population import base_params, evaluate_points, metrics_of

__all__ = ["LimitState", "FunctionLimitState", "PendulumLimitState"]


class LimitState:
    """The interface (module docstring) and its rollout counters."""

    names: tuple[str, ...]
    has_gradient: bool = True
    # whether g is continuous across the failure boundary, so that its level set there is
    # the failure surface (SORM may then take curvatures from its Hessian)
    continuous: bool = True

    def __init__(self):
        self.rollouts = 0  # forward evaluations
        self.gradient_rollouts = 0  # rollouts run with first derivatives
        self.hessian_rollouts = 0  # rollouts run with second derivatives

    @property
    def dim(self) -> int:
        return len(self.names)

    @property
    def cost(self) -> dict:
        return {
            "rollouts": self.rollouts + self.gradient_rollouts + self.hessian_rollouts,
            "forward": self.rollouts,
            "with_gradient": self.gradient_rollouts,
            "with_hessian": self.hessian_rollouts,
        }

    def counting_from(self, earlier=None) -> dict:
        """The counter a method measures its cost from: now, less the cost of an
        ``earlier`` estimate it builds on (so that estimate's rollouts count in it too)."""
        now = self.cost
        if earlier is None:
            return now
        return {k: now[k] - earlier.cost.get(k, 0) for k in now}

    def spent(self, since: dict) -> dict:
        """The cost run since ``since`` (an earlier :attr:`cost`)."""
        now = self.cost
        return {k: now[k] - since[k] for k in now}

    def values(self, u) -> tuple[np.ndarray, np.ndarray]:
        """``(g (n,), failed (n,))`` at points ``u`` ``(n, d)``."""
        raise NotImplementedError

    def gradients(self, u) -> tuple[np.ndarray, np.ndarray]:
        """``(g (n,), dg/du (n, d))``."""
        raise NotImplementedError

    def hessians(self, u) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(g (n,), dg/du (n, d), d2g/du2 (n, d, d))``."""
        raise NotImplementedError

    def physical(self, u) -> pd.DataFrame:
        """The points in the inputs' own values (one column per name)."""
        u = np.atleast_2d(np.asarray(u, float))
        return pd.DataFrame({n: u[:, i] for i, n in enumerate(self.names)})

    def _points(self, u) -> np.ndarray:
        u = np.atleast_2d(np.asarray(u, float))
        if u.ndim != 2 or u.shape[1] != self.dim:
            raise BadInput(f"points of shape {u.shape}: must be (n, {self.dim})")
        return u


class FunctionLimitState(LimitState):
    """``g(u)`` given as a JAX function of one point ``u`` ``(d,)``; failure is
    ``g <= 0``. Compiled once per instance."""

    def __init__(self, fn: Callable, dim: int, names=None):
        super().__init__()
        self.names = tuple(names or (f"u{i + 1}" for i in range(dim)))
        if len(self.names) != dim:
            raise BadInput(f"names {self.names}: must be {dim}")
        self._value = jax.jit(jax.vmap(fn))
        self._grad = jax.jit(jax.vmap(jax.value_and_grad(fn)))
        self._hess = jax.jit(jax.vmap(jax.hessian(fn)))

    def values(self, u):
        u = self._points(u)
        self.rollouts += len(u)
        g = np.asarray(self._value(_padded(u)))[: len(u)]
        return g, g <= 0

    def gradients(self, u):
        u = self._points(u)
        self.gradient_rollouts += len(u)
        g, dg = self._grad(jnp.asarray(u))
        return np.asarray(g), np.asarray(dg)

    def hessians(self, u):
        u = self._points(u)
        self.hessian_rollouts += len(u)
        g, dg = self._grad(jnp.asarray(u))
        return np.asarray(g), np.asarray(dg), np.asarray(self._hess(jnp.asarray(u)))


def _padded(u: np.ndarray) -> jax.Array:
    """``u`` padded to a power of two rows (at least 8): a few compiled shapes, not one
    per batch size (subset simulation's chain steps move a different number each)."""
    n = max(8, 1 << (len(u) - 1).bit_length())
    return jnp.asarray(np.concatenate([u, np.zeros((n - len(u), u.shape[1]))]))


class PendulumLimitState(LimitState):
    """The closed loop of a model: ``g`` of :class:`~ipcjax.reliability.model.Limit` at
    the inputs ``x_i = F_i^-1(Phi(u_i))``.

    Values run through the population evaluator (the lane-block program of every sweep:
    a rollout's flag here is its flag in any sweep); derivatives through the scalar
    rollout program under ``vmap`` and forward-mode autodiff, ``batch`` points at a time.
    """

    def __init__(self, model: ReliabilityModel, lanes: int | None = None, batch: int = 64):
        super().__init__()
        self.model, self.lanes, self.batch = model, lanes, batch
        self.names = model.names
        self.spec = model.structure
        # g reads the soft maximum of |theta|, a surrogate metric (module docstring); the
        # tails of a distribution reach beyond a name's plausible range (the model checked
        # its central 99.9 %): improbable values, not typos
        self.design = dataclasses.replace(model.design, surrogates=True, allow_implausible=True)
        self.base = base_params(self.design, self.spec)
        self.theta_fail = float(self.base.limits.theta_fail)
        self.x_fail = float(self.base.limits.x_fail)
        if math.isfinite(self.x_fail) and float(space.get(self.base, "x_ref")) != 0.0:
            raise BadInput(
                "a finite limits.x_fail with x_ref != 0: the failure margin reads |x - x_ref| "
                "and the flag |x|; set x_ref = 0 or x_fail = inf"
            )
        self.has_gradient = model.limit.smooth
        self.continuous = False  # g jumps from the soft margin to the exact one (Limit)

    def physical(self, u) -> pd.DataFrame:
        z = self.model.scores(np.atleast_2d(np.asarray(u, float)))
        return pd.DataFrame(
            {inp.name: inp.from_normal(z[:, i]) for i, inp in enumerate(self.model.inputs)}
        )

    def values(self, u):
        u = self._points(u)
        self.rollouts += len(u)
        x = self.physical(u)
        out = evaluate_points(self.design, self.spec, x, lanes=self._lanes(len(u)))
        m = {k: out[k].to_numpy() for k in self.model.limit.metrics}
        m["failed"] = m["failed"].astype(bool)
        # the failure limits may be random inputs themselves: each rollout's own (as the
        # derivatives' g reads them, and as its flag was set)
        theta_fail = x["limits.theta_fail"].to_numpy() if "limits.theta_fail" in x else None
        x_fail = x["limits.x_fail"].to_numpy() if "limits.x_fail" in x else None
        with np.errstate(invalid="ignore"):
            g = self.model.limit.margin(
                m,
                self.theta_fail if theta_fail is None else theta_fail,
                self.x_fail if x_fail is None else x_fail,
                np,
            )
        return g, (g < 0) | m["failed"]

    def _lanes(self, n: int) -> int:
        """The given lane width, or :func:`ipcjax.sim.batch.lanes_for` the batch: a subset
        level's chain steps (a few hundred points) would otherwise run mostly padding
        (docs/reliability.md). It never depends on the number of devices, so a seed gives
        the same numbers on any of them."""
        if self.lanes is not None:
            return self.lanes
        return lanes_for(n, jax.local_devices()[0].platform)

    def _derivatives(self, u, order: int):
        if not self.has_gradient:
            raise BadInput(
                f"limit {self.model.limit.text!r}: {self.model.limit.metric} is not smooth, "
                "it has no useful derivative: use --method mc or subset"
            )
        u = self._points(u)
        config = self.design.sim_config(self.spec)
        run = _compiled(config, self.model.inputs, self.model.limit, order, self.model.correlation)
        key = jax.random.key(self.model.seed)
        params = jax.tree.map(jnp.asarray, self.base)
        outs = [
            run(jnp.asarray(u[s : s + self.batch]), params, key)
            for s in range(0, len(u), self.batch)
        ]
        return [np.concatenate([np.asarray(o[i]) for o in outs]) for i in range(order + 1)]

    def gradients(self, u):
        g, dg = self._derivatives(u, 1)
        self.gradient_rollouts += len(g)
        return g, dg

    def hessians(self, u):
        g, dg, h = self._derivatives(u, 2)
        self.hessian_rollouts += len(g)
        return g, dg, h


@functools.lru_cache(maxsize=32)
def _compiled(config: SimConfig, inputs: tuple, limit: Limit, order: int, correlation=None):
    """``run(u (B, d), params, key)``: ``g`` and its first ``order`` derivatives in ``u``,
    compiled once per structure, inputs, limit, order and correlation (the copula's)."""
    mixing = None if correlation is None else jnp.asarray(mixing_matrix(correlation, len(inputs)))

    def g_of_u(u, params, key):
        z = u if mixing is None else mixing @ u  # the inputs' normal scores
        values = {inp.name: inp.from_normal(z[i]) for i, inp in enumerate(inputs)}
        p = space.update(params, values)  # the limits may be random inputs too
        m = metrics_of(config, p, key)
        m = {k: m[k] for k in limit.metrics}
        return limit.margin(m, p.limits.theta_fail, p.limits.x_fail, jnp)

    def with_grad(u, params, key):  # one primal pass: the value rides along as aux
        def f(v):
            g = g_of_u(v, params, key)
            return g, g

        dg, g = jax.jacfwd(f, has_aux=True)(u)
        return g, dg

    def with_hess(u, params, key):
        def f(v):
            g, dg = with_grad(v, params, key)
            return dg, (g, dg)

        h, (g, dg) = jax.jacfwd(f, has_aux=True)(u)
        return g, dg, h

    fn = with_grad if order == 1 else with_hess
    return jax.jit(jax.vmap(fn, in_axes=(0, None, None)))
