"""When a rollout has failed (SPEC §2): a non-finite state, or a limit crossed.

A rollout fails when its state stops being finite, ``|theta| > theta_fail`` or
``|x| > x_fail``. The simulator freezes a failed rollout (:mod:`ipcjax.sim.loop`); this
module only decides.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from ipcjax._pytree import param, positive, pytree_dataclass

__all__ = ["Limits", "FAILURE_REASONS", "failure"]

# failure_reason codes, in the order failure() tests them.
FAILURE_REASONS = ("none", "non-finite state", "angle limit", "position limit")


@pytree_dataclass
class Limits:
    """Failure limits (SPEC §2)."""

    prefix = "limits."

    theta_fail: float = param(1.0, "rad", "a rollout fails when |theta| exceeds this", positive())
    x_fail: float = param(
        math.inf,
        "m",
        "a rollout fails when |x| exceeds this (inf: never)",
        positive(allow_inf=True),
    )


def failure(state: jax.Array, limits: Limits) -> tuple[jax.Array, jax.Array]:
    """``(failed, reason)`` of one state; ``reason`` indexes :data:`FAILURE_REASONS`."""
    nonfinite = ~jnp.all(jnp.isfinite(state))
    angle = jnp.abs(state[2]) > limits.theta_fail
    position = jnp.abs(state[0]) > limits.x_fail
    reason = jnp.where(nonfinite, 1, jnp.where(angle, 2, jnp.where(position, 3, 0)))
    return nonfinite | angle | position, reason.astype(jnp.int32)
