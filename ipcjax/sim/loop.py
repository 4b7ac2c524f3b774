"""The closed loop over control samples (SPEC §2): ``init`` / ``step`` / ``finish``.

Per sample ``k`` (time ``t_k = k dt``):

1. fold the state ``x_k`` into the metrics (``x_0`` always, even when it is already
   outside the limits: Python entry points refuse such a start as bad input, a traced one
   still reports the state it had);
2. the controller's ``step`` gives ``u_k`` from ``x_k`` (held over the sample) and its
   next state; ``d_k = d(t_k)``;
3. integrate the plant over ``[t_k, t_k + dt]`` (:func:`ipcjax.model.integrate`);
4. check ``x_(k+1)`` (:func:`ipcjax.model.failure`): a failure at ``t_(k+1)`` freezes the
   state at ``x_k``, the controller's state with it, and sets ``u = 0`` from then on, so
   nothing non-finite spreads through a batch.

The controller's state rides in the carry untouched by anything but its own ``step``.
After a failure a step changes nothing but the sample index, so a batch may stop as soon
as every rollout in it has failed (:mod:`ipcjax.sim.batch` does). :func:`rollout` runs
the samples in one ``lax.scan`` (differentiable); the smooth surrogate metrics are
accumulated only when ``config.surrogates`` asks for them.
Precision: importing :mod:`ipcjax` turns on ``jax_enable_x64`` (float64 by default);
``SimConfig(dtype="float32")`` casts every parameter and runs the loop in float32.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from ipcjax.control.base import Model
from ipcjax.control.registry import make
from ipcjax.model.failure import failure
from ipcjax.model.integrate import integrate
from ipcjax.model.scenarios import disturbance, initial_state
from ipcjax.sim import metrics as metrics_lib
from ipcjax.sim.params import SimConfig, SimParams

__all__ = [
    "Trajectory",
    "RolloutResult",
    "Carry",
    "cast",
    "init",
    "step",
    "finish",
    "rollout",
    "true_plant",
    "controller_model",
]


class Trajectory(NamedTuple):
    """Recorded samples ``k = 0 .. n-1`` (only with ``SimConfig(record=True)``)."""

    t: jax.Array  # shape=(n,), s
    state: jax.Array  # shape=(n, 4), [m, m/s, rad, rad/s]
    u: jax.Array  # shape=(n,), N
    d: jax.Array  # shape=(n,), N, true disturbance force
    info: Any  # the controller's info per sample (ControlInfo: S, d_hat), leaves shape=(n,)

    @property
    def S(self):
        return self.info.S

    @property
    def d_hat(self):
        return self.info.d_hat


class RolloutResult(NamedTuple):
    metrics: metrics_lib.Metrics
    trajectory: Trajectory | None


class Carry(NamedTuple):
    """The scan carry of one rollout, read by field name."""

    state: jax.Array  # shape=(4,)
    controller: Any  # the controller's own state
    acc: metrics_lib.Accumulator
    failed: jax.Array  # shape=(), bool
    failure_time: jax.Array  # shape=(), s
    failure_reason: jax.Array  # shape=(), int32
    k: jax.Array  # shape=(), int: the sample index (in the carry, so no array grows with n)


def true_plant(params: SimParams):
    """The plant the rollout integrates: the nominal one scaled by the scenario (SPEC §7)."""
    sc = params.scenario
    return params.plant.scaled(sc.cart_mass_scale, sc.pole_mass_scale, sc.length_scale)


def controller_model(config: SimConfig, params: SimParams) -> Model:
    """What the controller knows: nominal plant unless it knows the true one (SPEC §1)."""
    plant = true_plant(params) if config.controller_knows_plant else params.plant
    zero = jnp.zeros_like(params.dt)
    reference = jnp.stack([params.scenario.x_ref, zero, zero, zero])
    return Model(plant=plant, dt=params.dt, reference=reference)


def cast(config: SimConfig, params: SimParams) -> SimParams:
    """Every parameter in the rollout's precision (``config.dtype``)."""
    dtype = jnp.dtype(config.dtype)
    return jax.tree.map(lambda x: jnp.asarray(x, dtype), params)


def init(config: SimConfig, params: SimParams, key: jax.Array) -> Carry:
    """The carry at ``t = 0`` (``params`` already :func:`cast`)."""
    dtype = jnp.dtype(config.dtype)
    controller = make(config.controller)
    x0 = initial_state(params.scenario, dtype)
    failed0, reason0 = failure(x0, params.limits)
    return Carry(
        state=jnp.where(jnp.isfinite(x0), x0, 0.0),
        controller=controller.init(params.gains, controller_model(config, params), key),
        acc=metrics_lib.init(dtype, config.metrics, config.surrogates),
        failed=failed0,
        failure_time=jnp.zeros((), dtype),
        failure_reason=reason0,
        k=jnp.zeros((), jnp.int_),
    )


def _fold_state(config: SimConfig, params: SimParams, acc, alive, t, x):
    sample = metrics_lib.StateSample(
        alive=alive,
        t=t,
        e_x=x[0] - params.scenario.x_ref,
        e_theta=x[2],
        band_x=params.settling.band_x,
        band_theta=params.settling.band_theta,
        dt=params.dt,
        theta_fail=params.limits.theta_fail,
        surrogate=params.surrogate,
    )
    return metrics_lib.add_state(acc, config.metrics, sample)


def _hold(keep: jax.Array, old: jax.Array, new: jax.Array) -> jax.Array:
    """``jnp.where(keep, old, new)`` for one leaf of the controller's state (``keep`` a
    scalar flag), bit for bit and with the same derivative.

    A float array (the ELM's ``beta_hat``) is blended by bit masks instead of a select:
    XLA:CPU emits a select between arrays under one rollout's flag as a branch per
    rollout, and LLVM then left the node loop of the whole update kernel scalar
    (docs/performance.md measures the difference).
    """
    if new is old:  # a leaf the step did not change (the ELM's features): nothing to hold
        return new
    if new.ndim == 0 or not jnp.issubdtype(new.dtype, jnp.floating):
        return jnp.where(keep, old, new)
    return _blend(keep, old, new)


@jax.custom_jvp
def _blend(keep, old, new):
    bits = jnp.dtype(f"int{8 * new.dtype.itemsize}")
    mask = -keep.astype(bits)  # all ones where keep
    old_bits = jax.lax.bitcast_convert_type(old, bits)
    new_bits = jax.lax.bitcast_convert_type(new, bits)
    return jax.lax.bitcast_convert_type((old_bits & mask) | (new_bits & ~mask), new.dtype)


@_blend.defjvp
def _blend_jvp(primals, tangents):
    keep, old, new = primals
    _, d_old, d_new = tangents
    return _blend(keep, old, new), jnp.where(keep, d_old, d_new)


def step(config: SimConfig, params: SimParams, carry: Carry) -> tuple[Carry, Trajectory | None]:
    """One control sample (the contract at the top of this module); the recorded sample
    too when ``config.record``."""
    controller = make(config.controller)
    sc, dt = params.scenario, params.dt
    k = carry.k
    t = k.astype(dt.dtype) * dt
    alive = ~carry.failed
    x = carry.state
    # x_0 always counts: a rollout that fails at t = 0 reports the state it had
    acc = _fold_state(config, params, carry.acc, alive | (k == 0), t, x)
    u, ctrl, info = controller.step(
        params.gains, controller_model(config, params), carry.controller, x, t
    )
    u = jnp.where(alive, u, 0.0)
    d = disturbance(sc, t, dt)
    d_hat = info.d_hat if controller.estimates_disturbance else jnp.zeros_like(d)
    acc = metrics_lib.add_control(acc, config.metrics, alive, u, d_hat - d, dt, params.surrogate)

    candidate = integrate(
        true_plant(params),
        x,
        u,
        d,
        dt,
        method=config.integrator,
        substeps=config.substeps,
        channel=config.disturbance_channel,
    )
    bad, reason = failure(candidate, params.limits)
    fails_now = alive & bad
    keep = carry.failed | fails_now
    crossing = metrics_lib.Crossing(fails_now, candidate[0] - params.scenario.x_ref, candidate[2])
    acc = metrics_lib.add_crossing(acc, config.metrics, crossing)  # the maxima count it
    new = Carry(
        state=jnp.where(keep, x, candidate),
        controller=jax.tree.map(lambda old, new: _hold(keep, old, new), carry.controller, ctrl),
        acc=acc,
        failed=keep,
        failure_time=jnp.where(fails_now, t + dt, carry.failure_time),
        failure_reason=jnp.where(fails_now, reason, carry.failure_reason),
        k=k + 1,
    )
    return new, (Trajectory(t, x, u, d, info) if config.record else None)


def finish(
    config: SimConfig, params: SimParams, carry: Carry, n_steps: jax.Array | None = None
) -> metrics_lib.Metrics:
    """The metrics of a finished rollout: the state at ``T`` folded in, SPEC §8.

    ``n_steps``: the horizon in samples, traced or not (default ``config.n_steps``).
    """
    dt = params.dt
    t_end = jnp.asarray(config.n_steps if n_steps is None else n_steps, dt.dtype) * dt
    acc = _fold_state(config, params, carry.acc, ~carry.failed, t_end, carry.state)
    return metrics_lib.finalize(
        acc,
        config.metrics,
        dt,
        carry.failed,
        carry.failure_time,
        carry.failure_reason,
        make(config.controller).estimates_disturbance,
        params.surrogate,
    )


def rollout(config: SimConfig, params: SimParams, key: jax.Array) -> RolloutResult:
    """Simulate one closed-loop rollout and return its SPEC §8 metrics.

    A ``lax.scan`` over the ``config.n_steps`` samples: differentiable in forward and
    reverse mode (``config.checkpoint`` rematerialises each sample in the backward pass).
    Batches run :func:`init` / :func:`step` / :func:`finish` in lane blocks instead
    (:mod:`ipcjax.sim.batch`), with the same numbers to rounding.

    Args:
        config: static structure.
        params: traced parameters (every leaf may be batched with ``vmap``).
        key: PRNG key of this rollout (the ELM draws its features from it; unused by
            controllers that take no key).

    Returns:
        :class:`RolloutResult`; ``trajectory`` is ``None`` unless ``config.record``.
    """
    params = cast(config, params)

    def body(carry, _):
        return step(config, params, carry)

    if config.checkpoint:
        body = jax.checkpoint(body)
    carry, trajectory = jax.lax.scan(body, init(config, params, key), None, length=config.n_steps)
    return RolloutResult(finish(config, params, carry), trajectory)
