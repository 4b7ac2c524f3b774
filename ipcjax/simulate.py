"""The closed loop: one ``lax.scan`` over control samples (SPEC §2).

Structure (:class:`SimConfig`, static) is separate from parameters (:class:`SimParams`,
traced): everything a sweep may vary -- plant, gains, scenario, ``dt``, limits, the PRNG
key -- is an argument of :func:`rollout`, so ``jax.vmap`` and ``jax.grad`` apply without
re-tracing. Per sample ``k`` (time ``t_k = k dt``):

1. fold the state ``x_k`` into the metrics;
2. compute ``u_k`` from ``x_k`` (zero-order hold over the sample), ``d_k = d(t_k)``;
3. integrate the plant over ``[t_k, t_k + dt]`` (RK4, or Euler, ``substeps`` steps);
4. advance the ELM weights by one forward-Euler step;
5. check ``x_(k+1)``: non-finite, ``|theta| > theta_fail`` or ``|x| > x_fail`` fails the
   rollout at ``t_(k+1)``; from then on the state is frozen at ``x_k`` and ``u = 0``, so
   nothing non-finite spreads through a batch.

Precision: importing :mod:`ipcjax` turns on ``jax_enable_x64`` (float64 by default);
``SimConfig(dtype="float32")`` casts every parameter and runs the loop in float32.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Literal, NamedTuple

import jax
import jax.numpy as jnp

from ipcjax import elm
from ipcjax import metrics as metrics_lib
from ipcjax._validation import check, is_concrete, pytree_dataclass
from ipcjax.controllers import ControllerSpec, control
from ipcjax.gains import Gains
from ipcjax.lqr import lqr_gain
from ipcjax.plant import DisturbanceChannel, PlantParams, vector_field
from ipcjax.scenarios import Scenario, disturbance, initial_state

__all__ = [
    "SimConfig",
    "SimParams",
    "Trajectory",
    "RolloutResult",
    "rollout",
    "n_steps_for",
]

Integrator = Literal["rk4", "euler"]


@dataclasses.dataclass(frozen=True)
class SimConfig:
    """Static structure of a rollout (hashable; changing it re-traces).

    Attributes:
        controller: controller structure.
        n_steps: number of control samples ``n``; the horizon is ``T = n dt``.
        integrator: ``"rk4"`` (default) or ``"euler"`` (for comparison), SPEC §2.
        substeps: integration steps per control sample.
        disturbance_channel: ``"force"`` (SPEC §1 default) or ``"cart"`` (eq. 3).
        controller_knows_plant: give the controller the true (scaled) plant.
        dtype: ``"float64"`` or ``"float32"``.
        record: also return the full :class:`Trajectory` (memory grows with ``n``).
    """

    controller: ControllerSpec = ControllerSpec()
    n_steps: int = 10_000
    integrator: Integrator = "rk4"
    substeps: int = 1
    disturbance_channel: DisturbanceChannel = "force"
    controller_knows_plant: bool = False
    dtype: Literal["float64", "float32"] = "float64"
    record: bool = False

    def __post_init__(self):
        if not isinstance(self.controller, ControllerSpec):
            raise ValueError(f"controller = {self.controller!r}: must be a ControllerSpec")
        if not (isinstance(self.n_steps, int) and self.n_steps >= 1):
            raise ValueError(f"n_steps = {self.n_steps!r}: must be an integer >= 1 (T >= dt)")
        if self.integrator not in ("rk4", "euler"):
            raise ValueError(f"integrator = {self.integrator!r}: must be one of rk4, euler")
        if not (isinstance(self.substeps, int) and self.substeps >= 1):
            raise ValueError(f"substeps = {self.substeps!r}: must be an integer >= 1")
        if self.disturbance_channel not in ("force", "cart"):
            raise ValueError(
                f"disturbance_channel = {self.disturbance_channel!r}: must be one of force, cart"
            )
        if self.dtype not in ("float64", "float32"):
            raise ValueError(f"dtype = {self.dtype!r}: must be one of float64, float32")


@pytree_dataclass
class SimParams:
    """Traced inputs of a rollout.

    Attributes:
        plant: nominal plant (Table 1); the true plant is this scaled by the scenario.
        gains: controller gains (Table 2 defaults).
        scenario: disturbance, mass scales and initial condition (SPEC §7).
        dt: control sample time, s (> 0; default 1 ms).
        theta_fail: failure angle, rad (> 0; default 1.0).
        x_fail: failure cart position, m (> 0; default infinite).
        band_x: settling band of the cart error, m (> 0; default 0.01).
        band_theta: settling band of the angle error, rad (> 0; default 0.005).
    """

    plant: PlantParams = PlantParams()
    gains: Gains = Gains()
    scenario: Scenario = Scenario()
    dt: float = 1e-3
    theta_fail: float = 1.0
    x_fail: float = math.inf
    band_x: float = 0.01
    band_theta: float = 0.005

    def __post_init__(self):
        if not is_concrete((self.dt, self.theta_fail, self.band_x, self.band_theta)):
            return
        check("dt", self.dt, lambda v: v > 0, "> 0 s")
        check("theta_fail", self.theta_fail, lambda v: v > 0, "> 0 rad")
        if is_concrete(self.x_fail):
            import numpy as np

            if not np.all(np.asarray(self.x_fail, float) > 0):
                raise ValueError(f"x_fail = {self.x_fail}: must be > 0 m (or inf)")
        check("band_x", self.band_x, lambda v: v > 0, "> 0 m")
        check("band_theta", self.band_theta, lambda v: v > 0, "> 0 rad")


class Trajectory(NamedTuple):
    """Recorded samples ``k = 0 .. n-1`` (only with ``SimConfig(record=True)``)."""

    t: jax.Array  # shape=(n,), s
    state: jax.Array  # shape=(n, 4), [m, m/s, rad, rad/s]
    u: jax.Array  # shape=(n,), N
    S: jax.Array  # shape=(n,), second-level sliding variable
    d: jax.Array  # shape=(n,), N, true disturbance force
    d_hat: jax.Array  # shape=(n,), N, ELM estimate (0 without ELM)


class RolloutResult(NamedTuple):
    metrics: metrics_lib.Metrics
    trajectory: Trajectory | None


class _Carry(NamedTuple):
    state: jax.Array  # shape=(4,)
    elm: elm.ElmState
    acc: metrics_lib.Accumulator
    failed: jax.Array  # shape=(), bool
    failure_time: jax.Array  # shape=(), s
    failure_reason: jax.Array  # shape=(), int32


def n_steps_for(T: float, dt: float) -> int:
    """Number of samples for horizon ``T`` (s) at ``dt`` (s); ``T`` must be a multiple of ``dt``."""
    check("dt", dt, lambda v: v > 0, "> 0 s")
    check("T", T, lambda v: v >= dt, f">= dt = {dt:g} s")
    n = round(T / dt)
    if abs(n * dt - T) > 1e-9 * max(T, 1.0):
        raise ValueError(f"T = {T:g}: must be a whole number of samples dt = {dt:g} s")
    return int(n)


def _integrate(config: SimConfig, plant, state, u, d, dt):
    h = dt / config.substeps

    def field(x):
        return vector_field(plant, x, u, d, config.disturbance_channel)

    def rk4(x, _):
        k1 = field(x)
        k2 = field(x + 0.5 * h * k1)
        k3 = field(x + 0.5 * h * k2)
        k4 = field(x + h * k3)
        return x + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4), None

    def euler(x, _):
        return x + h * field(x), None

    step = rk4 if config.integrator == "rk4" else euler
    if config.substeps == 1:
        return step(state, None)[0]
    return jax.lax.scan(step, state, None, length=config.substeps)[0]


def _failure(state, theta_fail, x_fail):
    """``(failed, reason)`` for one state (reason codes in :data:`metrics.FAILURE_REASONS`)."""
    nonfinite = ~jnp.all(jnp.isfinite(state))
    angle = jnp.abs(state[2]) > theta_fail
    position = jnp.abs(state[0]) > x_fail
    reason = jnp.where(nonfinite, 1, jnp.where(angle, 2, jnp.where(position, 3, 0)))
    return nonfinite | angle | position, reason.astype(jnp.int32)


def rollout(config: SimConfig, params: SimParams, key: jax.Array) -> RolloutResult:
    """Simulate one closed-loop rollout and return its SPEC §8 metrics.

    Args:
        config: static structure.
        params: traced parameters (every leaf may be batched with ``vmap``).
        key: PRNG key of this rollout (draws the ELM features; unused without ELM).

    Returns:
        :class:`RolloutResult`; ``trajectory`` is ``None`` unless ``config.record``.
    """
    dtype = jnp.dtype(config.dtype)
    params = jax.tree.map(lambda x: jnp.asarray(x, dtype), params)
    spec = config.controller
    sc = params.scenario
    dt = params.dt
    plant = params.plant.scaled(sc.cart_mass_scale, sc.pole_mass_scale)
    model = plant if config.controller_knows_plant else params.plant

    if spec.uses_elm:
        features, elm_state = elm.init(key, spec.n_hidden, 4, dtype)
    else:
        features = elm.ElmFeatures(
            jnp.zeros((spec.n_hidden, 4), dtype), jnp.zeros(spec.n_hidden, dtype)
        )
        elm_state = elm.ElmState(jnp.zeros(spec.n_hidden, dtype))
    if spec.name == "lqr":
        lqr_k = lqr_gain(model, params.gains.lqr_q, params.gains.lqr_r, dtype)
    else:
        lqr_k = jnp.zeros(4, dtype)

    x0 = initial_state(sc, dtype)
    failed0, reason0 = _failure(x0, params.theta_fail, params.x_fail)
    carry = _Carry(
        state=jnp.where(jnp.isfinite(x0), x0, 0.0),
        elm=elm_state,
        acc=metrics_lib.init(dtype),
        failed=failed0,
        failure_time=jnp.zeros((), dtype),
        failure_reason=reason0,
    )

    def step(carry: _Carry, k):
        t = k.astype(dtype) * dt
        alive = ~carry.failed
        x = carry.state
        acc = metrics_lib.add_state(
            carry.acc, alive, t, x[0] - sc.x_ref, x[2], params.band_x, params.band_theta
        )
        out = control(spec, params.gains, model, x, sc.x_ref, features, carry.elm, lqr_k)
        u = jnp.where(alive, out.u, 0.0)
        d = disturbance(sc, t)
        acc = metrics_lib.add_control(acc, alive, u, out.d_hat - d)

        candidate = _integrate(config, plant, x, u, d, dt)
        bad, reason = _failure(candidate, params.theta_fail, params.x_fail)
        fails_now = alive & bad
        keep = carry.failed | fails_now
        beta = elm.update(carry.elm, out.H, out.elm_rate, dt).beta
        new = _Carry(
            state=jnp.where(keep, x, candidate),
            elm=elm.ElmState(jnp.where(keep, carry.elm.beta, beta)),
            acc=acc,
            failed=keep,
            failure_time=jnp.where(fails_now, t + dt, carry.failure_time),
            failure_reason=jnp.where(fails_now, reason, carry.failure_reason),
        )
        record = Trajectory(t, x, u, out.S, d, out.d_hat) if config.record else None
        return new, record

    steps = jnp.arange(config.n_steps)
    carry, trajectory = jax.lax.scan(step, carry, steps)
    t_end = jnp.asarray(config.n_steps, dtype) * dt
    acc = metrics_lib.add_state(
        carry.acc,
        ~carry.failed,
        t_end,
        carry.state[0] - sc.x_ref,
        carry.state[2],
        params.band_x,
        params.band_theta,
    )
    m = metrics_lib.finalize(
        acc, dt, carry.failed, carry.failure_time, carry.failure_reason, spec.uses_elm
    )
    return RolloutResult(m, trajectory)
