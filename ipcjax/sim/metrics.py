"""Per-rollout metrics (SPEC §8), accumulated online in the scan carry.

Memory does not grow with the horizon: each sample folds into a fixed-size
:class:`Accumulator`, and :func:`finalize` turns it into :class:`Metrics`.

Conventions:
- State metrics (RMS, maxima, settling) cover the samples ``t = 0, dt, ..., T``
  (``n + 1`` samples, ``t = 0`` included, eq. 54); control metrics cover the ``n`` held
  inputs ``u_0 ... u_(n-1)``.
- A failed rollout's metrics cover the samples before its failure (its frozen tail is not
  averaged in: a frozen-state convention, holding the last state to ``T``, would give RMS
  values several times larger); the maxima ``max_abs_theta`` and ``max_abs_x`` also count
  the failing sample itself (:func:`add_crossing`), so an angle-limit failure reports a
  maximum beyond the limit. Statistics treat a failed rollout as a failure, never as a
  number.
- Settling time is the last sample time at which the error was outside its band; a rollout
  still outside at ``T``, or failed, is *not settled* (``nan``, censored).
- Missing values are ``nan``: settling time of an unsettled rollout, ``estimation_rms``
  for a controller that estimates no disturbance, ``failure_time`` of a rollout that did not
  fail, the smooth surrogates of a rollout that did not ask for them
  (``SimConfig(surrogates=True)``: tuning, sensitivities and the worst-case search do).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ipcjax.model.failure import FAILURE_REASONS

__all__ = [
    "Accumulator",
    "Metrics",
    "METRIC_NAMES",
    "SPEC_METRIC_NAMES",
    "SURROGATE_NAMES",
    "FAILURE_REASONS",
    "init",
    "add_state",
    "add_control",
    "add_crossing",
    "finalize",
    "to_dict",
]


class Accumulator(NamedTuple):
    n_states: jax.Array  # shape=(), state samples folded in
    n_controls: jax.Array  # shape=(), control samples folded in
    sum_sq_x: jax.Array  # m^2
    sum_sq_theta: jax.Array  # rad^2
    max_abs_x: jax.Array  # m
    max_abs_theta: jax.Array  # rad
    last_out_x: jax.Array  # s; -1 when never outside the band
    last_out_theta: jax.Array  # s
    out_at_last_x: jax.Array  # bool: outside the band at the last sample folded in
    out_at_last_theta: jax.Array  # bool
    max_abs_u: jax.Array  # N
    sum_sq_u: jax.Array  # N^2; times dt at the end (fewer roundings per sample)
    chattering: jax.Array  # N
    prev_u: jax.Array  # N
    sum_sq_est: jax.Array  # N^2, (d_hat - d)^2
    # smooth surrogates (for gradients: tuning, sensitivities, worst-case search)
    lse_max: jax.Array  # running max of beta |theta| (stabilises the log-sum-exp)
    lse_sum: jax.Array  # sum of exp(beta |theta| - lse_max)
    barrier: jax.Array  # s, sum of dt * hinge(|theta| near theta_fail)^2
    chattering_smooth: jax.Array  # N, sum of sqrt(du^2 + eps^2) - eps
    sum_t_sq_theta: jax.Array  # rad^2 s, sum of t theta^2


class Metrics(NamedTuple):
    rms_x: jax.Array  # m, eq. (54)
    rms_theta: jax.Array  # rad, eq. (54)
    settling_time_x: jax.Array  # s, nan if not settled
    settling_time_theta: jax.Array  # s, nan if not settled
    max_abs_u: jax.Array  # N
    control_energy: jax.Array  # N^2 s, int u^2 dt
    chattering: jax.Array  # N, sum |u_k - u_(k-1)|
    max_abs_theta: jax.Array  # rad
    max_abs_x: jax.Array  # m
    failed: jax.Array  # bool
    failure_time: jax.Array  # s, nan if not failed
    estimation_rms: jax.Array  # N, nan for controllers that estimate no disturbance
    failure_reason: jax.Array  # int, index into FAILURE_REASONS
    # smooth surrogates: differentiable stand-ins for the maxima, failure and settling
    soft_max_abs_theta: jax.Array  # rad, (1/beta) log mean exp(beta |theta|) <= max
    failure_barrier: jax.Array  # s, int hinge((|theta|/theta_fail - w) / (1 - w))^2 dt
    chattering_smooth: jax.Array  # N, sum sqrt((u_k - u_(k-1))^2 + eps^2) - eps
    settling_surrogate_theta: jax.Array  # s, sum t theta^2 / sum theta^2 (centroid time)


METRIC_NAMES = Metrics._fields
# The smooth surrogates: what a gradient should see in place of the step-like metrics.
SURROGATE_NAMES = (
    "soft_max_abs_theta",
    "failure_barrier",
    "chattering_smooth",
    "settling_surrogate_theta",
)
# SPEC §8's metrics: what a sweep table holds.
SPEC_METRIC_NAMES = tuple(n for n in METRIC_NAMES if n not in SURROGATE_NAMES)


def init(dtype) -> Accumulator:
    z = jnp.zeros((), dtype)
    never = jnp.full((), -1.0, dtype)
    no = jnp.zeros((), bool)
    return Accumulator(z, z, z, z, z, z, never, never, no, no, z, z, z, z, z, z, z, z, z, z)


def add_state(
    acc: Accumulator,
    alive,
    t,
    e_x,
    e_theta,
    band_x,
    band_theta,
    surrogate=None,
    dt=None,
    theta_fail=None,
) -> Accumulator:
    """Fold in one state sample at time ``t`` (errors ``e_x`` m, ``e_theta`` rad).

    ``surrogate`` (a :class:`~ipcjax.sim.params.Surrogates`), ``dt`` and ``theta_fail``
    feed the smooth surrogates; without them those stay at zero.
    """
    w = alive.astype(e_x.dtype)
    if surrogate is not None:
        v = surrogate.beta_theta * jnp.abs(e_theta)
        new_max = jnp.maximum(acc.lse_max, v)
        lse_sum = acc.lse_sum * jnp.exp(acc.lse_max - new_max) + jnp.exp(v - new_max)
        warn = surrogate.warn_fraction
        near = jnp.maximum(jnp.abs(e_theta) / theta_fail - warn, 0.0) / (1.0 - warn)
        acc = acc._replace(
            lse_max=jnp.where(alive, new_max, acc.lse_max),
            lse_sum=jnp.where(alive, lse_sum, acc.lse_sum),
            barrier=acc.barrier + w * dt * near**2,
            sum_t_sq_theta=acc.sum_t_sq_theta + w * t * e_theta**2,
        )
    out_x = jnp.abs(e_x) > band_x
    out_theta = jnp.abs(e_theta) > band_theta
    return acc._replace(
        n_states=acc.n_states + w,
        sum_sq_x=acc.sum_sq_x + w * e_x**2,
        sum_sq_theta=acc.sum_sq_theta + w * e_theta**2,
        max_abs_x=jnp.where(alive, jnp.maximum(acc.max_abs_x, jnp.abs(e_x)), acc.max_abs_x),
        max_abs_theta=jnp.where(
            alive, jnp.maximum(acc.max_abs_theta, jnp.abs(e_theta)), acc.max_abs_theta
        ),
        last_out_x=jnp.where(alive & out_x, t, acc.last_out_x),
        last_out_theta=jnp.where(alive & out_theta, t, acc.last_out_theta),
        out_at_last_x=jnp.where(alive, out_x, acc.out_at_last_x),
        out_at_last_theta=jnp.where(alive, out_theta, acc.out_at_last_theta),
    )


def add_crossing(acc: Accumulator, fails_now, e_x, e_theta) -> Accumulator:
    """Fold the failing sample's errors into the maxima only: a rollout that fails on
    the angle limit reports ``max_abs_theta`` beyond it, the value that failed. A
    non-finite error is not a magnitude (``failure_reason`` says non-finite) and is left
    out. The RMS values keep the samples before the failure (module docstring)."""

    def peak(old, e):
        v = jnp.abs(e)
        return jnp.where(fails_now & jnp.isfinite(v), jnp.maximum(old, v), old)

    return acc._replace(
        max_abs_x=peak(acc.max_abs_x, e_x), max_abs_theta=peak(acc.max_abs_theta, e_theta)
    )


def add_control(acc: Accumulator, alive, u, est_error, eps_u=None) -> Accumulator:
    """Fold in one held input ``u`` (N) and the estimation error ``d_hat - d`` (N);
    ``eps_u`` (N) smooths the surrogate chattering."""
    w = alive.astype(u.dtype)
    first = acc.n_controls == 0
    if eps_u is not None:
        du = u - acc.prev_u
        smooth = jnp.sqrt(du**2 + eps_u**2) - eps_u
        acc = acc._replace(
            chattering_smooth=acc.chattering_smooth + jnp.where(first, 0.0, w * smooth)
        )
    return acc._replace(
        n_controls=acc.n_controls + w,
        max_abs_u=jnp.where(alive, jnp.maximum(acc.max_abs_u, jnp.abs(u)), acc.max_abs_u),
        sum_sq_u=acc.sum_sq_u + w * u**2,
        chattering=acc.chattering + jnp.where(first, 0.0, w * jnp.abs(u - acc.prev_u)),
        prev_u=jnp.where(alive, u, acc.prev_u),
        sum_sq_est=acc.sum_sq_est + w * est_error**2,
    )


def finalize(
    acc: Accumulator,
    dt,
    failed,
    failure_time,
    failure_reason,
    estimates_disturbance: bool,
    beta_theta=1.0,
    surrogates: bool = True,
) -> Metrics:
    """The metrics of an accumulator; the surrogates are ``nan`` unless ``surrogates``
    (static: they were accumulated)."""
    nan = jnp.full((), jnp.nan, acc.sum_sq_x.dtype)

    def settling(last_out, out_at_end):
        settled = ~failed & ~out_at_end
        return jnp.where(settled, jnp.maximum(last_out, 0.0), nan)

    n_states = jnp.maximum(acc.n_states, 1.0)
    n_controls = jnp.maximum(acc.n_controls, 1.0)
    metrics = Metrics(
        rms_x=jnp.sqrt(acc.sum_sq_x / n_states),
        rms_theta=jnp.sqrt(acc.sum_sq_theta / n_states),
        settling_time_x=settling(acc.last_out_x, acc.out_at_last_x),
        settling_time_theta=settling(acc.last_out_theta, acc.out_at_last_theta),
        max_abs_u=acc.max_abs_u,
        control_energy=acc.sum_sq_u * dt,
        chattering=acc.chattering,
        max_abs_theta=acc.max_abs_theta,
        max_abs_x=acc.max_abs_x,
        failed=failed,
        failure_time=jnp.where(failed, failure_time, nan),
        estimation_rms=jnp.sqrt(acc.sum_sq_est / n_controls) if estimates_disturbance else nan,
        failure_reason=failure_reason,
        soft_max_abs_theta=(
            acc.lse_max + jnp.log(jnp.maximum(acc.lse_sum, 1.0)) - jnp.log(n_states)
        )
        / beta_theta,
        failure_barrier=acc.barrier,
        chattering_smooth=acc.chattering_smooth,
        # the centroid time of theta^2: where the angle error sits in time (0 if none)
        settling_surrogate_theta=acc.sum_t_sq_theta
        / jnp.where(acc.sum_sq_theta > 0, acc.sum_sq_theta, 1.0),
    )
    if surrogates:
        return metrics
    return metrics._replace(**{name: nan for name in SURROGATE_NAMES})


def to_dict(metrics: Metrics) -> dict:
    """Plain Python values for one rollout: floats, ``None`` where a value does not exist."""
    out = {}
    for name, value in zip(METRIC_NAMES, metrics, strict=True):
        v = np.asarray(value)
        if name == "failed":
            out[name] = bool(v)
        elif name == "failure_reason":
            out[name] = FAILURE_REASONS[int(v)]
        else:
            out[name] = float(v) if np.isfinite(v) else None
    return out
