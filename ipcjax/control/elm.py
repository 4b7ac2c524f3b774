"""Extreme learning machine disturbance estimator (SPEC §5; paper eqs. 11-16, 35-41).

A single hidden layer of ``N`` sigmoid nodes (eq. 35) with random, fixed input weights
``gamma ~ U[-1, 1]^(N x 4)`` and biases ``alpha ~ U[0, 1]^N`` drawn from the rollout's own
PRNG key; only the output weights ``beta_hat`` adapt, online, by forward Euler once per
sample. Pure ``init`` / ``update`` pair in the optax manner: settings are arguments, the
state is a NamedTuple (it is the ELM controllers' state in the scan carry).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

__all__ = ["ElmState", "IDLE_BIAS", "init", "padded_nodes", "hidden", "estimate", "update"]

# The bias of an idle node. With zero weights its sigmoid is (1 + tanh(-5 000)) / 2, and
# XLA's tanh is exactly -1 below about -8 in float32 and -20 in float64: the output is
# exactly 0, so the node adds nothing to the estimate and its beta_hat stays 0 (tested),
# and no kernel that reads H has to mask it (float32 ELM-HNFTSM ran 4-5 % faster than with
# the mask, docs/performance.md, "Fifth round"). Its gradient, 1 - tanh^2, is exactly 0 too.
IDLE_BIAS = -1.0e4


class ElmState(NamedTuple):
    """The network: random fixed features and adapted output weights."""

    gamma: jax.Array  # shape=(4, N): input weights, U[-1, 1], fixed; row q weighs input q
    alpha: jax.Array  # shape=(N,): biases, U[0, 1], fixed
    beta: jax.Array  # shape=(N,): output weights beta_hat, start at 0, adapted


def padded_nodes(n_hidden: int, dtype) -> int:
    """``n_hidden`` rounded up to a whole number of 256-bit vectors of ``dtype`` (8 float32,
    4 float64): the width at which XLA:CPU vectorises the node loop of a lane block.

    With 20 float32 nodes LLVM chose 4-wide vectors (20 is not a multiple of 8); 24 nodes,
    4 of them idle, ran the ELM-HNFTSM step faster (docs/performance.md, "Fourth round").
    """
    per_vector = 32 // jnp.dtype(dtype).itemsize
    return -(-n_hidden // per_vector) * per_vector


def init(
    key: jax.Array, n_hidden: int = 20, n_inputs: int = 4, dtype=None, n_stored: int | None = None
) -> ElmState:
    """Draw the features from ``key`` and start ``beta_hat(0) = 0``.

    ``n_stored >= n_hidden`` pads the arrays with idle nodes after the ``n_hidden`` drawn
    ones, which do not change with it: zero weights, ``beta_hat`` zero and the bias
    :data:`IDLE_BIAS`, so that an idle node's output is exactly 0 without a mask.
    """
    dtype = dtype or jnp.result_type(float)
    n_stored = n_hidden if n_stored is None else n_stored
    if n_stored < n_hidden:
        raise ValueError(f"n_stored = {n_stored}: must be at least n_hidden = {n_hidden}")
    k_gamma, k_alpha = jax.random.split(key)
    gamma = jax.random.uniform(k_gamma, (n_hidden, n_inputs), dtype, -1.0, 1.0)
    alpha = jax.random.uniform(k_alpha, (n_hidden,), dtype, 0.0, 1.0)
    idle = n_stored - n_hidden
    gamma = jnp.concatenate([gamma, jnp.zeros((idle, n_inputs), dtype)])
    alpha = jnp.concatenate([alpha, jnp.full(idle, IDLE_BIAS, dtype)])
    # stored input-major: under vmap each input's N weights are contiguous per rollout
    return ElmState(gamma.T, alpha, jnp.zeros(n_stored, dtype))


def hidden(state: ElmState, x: jax.Array) -> jax.Array:
    """Hidden-layer output ``H = sigmoid(gamma x + alpha)`` (eq. 35), shape ``(N,)``;
    exactly 0 for idle nodes (:data:`IDLE_BIAS`).

    The sigmoid is evaluated as ``(1 + tanh(z/2)) / 2``, the same function to a few ulp:
    XLA vectorises ``tanh``, while its ``logistic`` costs about three times as much here.
    """
    z = state.alpha
    for q in range(state.gamma.shape[0]):  # four elementwise adds, left to right
        z = z + state.gamma[q] * x[q]
    return 0.5 + 0.5 * jnp.tanh(0.5 * z)


def estimate(state: ElmState, H: jax.Array) -> jax.Array:
    """Network output ``H . beta_hat`` (eq. 36).

    A reduction, not :func:`~ipcjax._ordered.ordered_sum`: a chain of adds reads the ``N``
    columns of the lane block one by one (strided); the reduction made ELM-HNFTSM 8-15 %
    faster in one-device A/Bs (docs/performance.md). Its order may depend on the array's
    shape, but every sweep and batch runs the platform's one lane width
    (:data:`ipcjax.sim.batch.LANES`), so a rollout's numbers still do not depend on the
    chunk it runs in. The scalar program of one rollout (``ipcjax.simulate``) reduces in
    its own order and agrees with its sweep row to rounding (about 1e-13).
    """
    return jnp.sum(H * state.beta, axis=-1)


def update(state: ElmState, H: jax.Array, rate: jax.Array, dt) -> ElmState:
    """One forward-Euler step of ``beta_hat_dot = rate * H`` over ``dt`` (s).

    ``rate`` is ``eta (g1 + mu g2) S`` for the Lyapunov law and ``eta psi1 |S|`` for the
    paper's eq. (41) (see :mod:`ipcjax.control.smc`).
    """
    return state._replace(beta=state.beta + dt * _own_kernel(rate) * H)


def _own_kernel(x: jax.Array) -> jax.Array:
    """``x``, bit for bit (``x + 0``; ``-0`` becomes ``+0``, which ``beta_hat`` cannot
    tell), computed as a reduction so that XLA:CPU gives it a kernel of its own.

    Otherwise XLA fuses the whole control law behind ``rate`` into the ``(lanes, N)``
    update kernel and computes it once per rollout in scalar code, where its own kernel
    computes it once per rollout in vector code (float32 ELM-HNFTSM 7.2 -> 9.5-9.7 M
    steps/s, docs/performance.md, "Sixth round"). XLA keeps no optimisation barrier on
    the CPU, and it does not fuse a reduction into a later elementwise kernel.
    """
    return jnp.sum(jnp.stack([x, jnp.zeros_like(x)]), axis=0)
