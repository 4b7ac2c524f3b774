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

__all__ = ["ElmState", "ElmLanes", "init", "hidden", "estimate", "update", "lanes_last"]


class ElmState(NamedTuple):
    """The network: random fixed features and adapted output weights."""

    gamma: jax.Array  # shape=(4, N): input weights, U[-1, 1], fixed; row q weighs input q
    alpha: jax.Array  # shape=(N,): biases, U[0, 1], fixed
    beta: jax.Array  # shape=(N,): output weights beta_hat, start at 0, adapted


class ElmLanes(ElmState):
    """An :class:`ElmState` of a lane block stored with the lanes innermost: ``gamma``
    ``(4, N, lanes)``, ``alpha`` and ``beta`` ``(N, lanes)`` (:func:`lanes_last`).

    Inside the block's ``vmap`` each rollout sees the shapes of :class:`ElmState`, and
    :func:`hidden`, :func:`estimate` and :func:`update` compute on it by their own batching
    rules. JAX's would move the lanes to the front wherever a node array meets a per-lane
    scalar, so XLA read every node array strided; with the lanes innermost, each of the
    ``N`` nodes is a contiguous vector over the lanes, at full vector width in either
    precision (docs/performance.md measures it).
    Forward only: these rules have no reverse mode (the lane blocks are not
    differentiated; gradients go through the rollout layout).
    """

    __slots__ = ()


def init(key: jax.Array, n_hidden: int = 20, n_inputs: int = 4, dtype=None) -> ElmState:
    """Draw the features from ``key`` and start ``beta_hat(0) = 0``."""
    dtype = dtype or jnp.result_type(float)
    k_gamma, k_alpha = jax.random.split(key)
    gamma = jax.random.uniform(k_gamma, (n_hidden, n_inputs), dtype, -1.0, 1.0)
    alpha = jax.random.uniform(k_alpha, (n_hidden,), dtype, 0.0, 1.0)
    # stored input-major: under vmap each input's N weights are contiguous per rollout
    return ElmState(gamma.T, alpha, jnp.zeros(n_hidden, dtype))


def lanes_last(block: ElmState) -> tuple[ElmLanes, ElmLanes]:
    """A lane block's ELM states (leaves with a leading lane axis) with the lanes moved
    innermost, and the ``vmap`` axes of that layout."""
    return ElmLanes(*(jnp.moveaxis(a, 0, -1) for a in block)), ElmLanes(2, 1, 1)


def hidden(state: ElmState, x: jax.Array) -> jax.Array:
    """Hidden-layer output ``H = sigmoid(gamma x + alpha)`` (eq. 35), shape ``(N,)``.

    The sigmoid is evaluated as ``(1 + tanh(z/2)) / 2``, the same function to a few ulp:
    XLA vectorises ``tanh``, while its ``logistic`` costs about three times as much here.
    """
    if isinstance(state, ElmLanes):
        return _hidden_in_lanes(state.gamma, state.alpha, x)
    return _hidden(state.gamma, state.alpha, x)


def _hidden(gamma, alpha, x):
    z = alpha
    for q in range(gamma.shape[0]):  # four elementwise adds, left to right
        z = z + gamma[q] * x[q]
    return 0.5 + 0.5 * jnp.tanh(0.5 * z)


def estimate(state: ElmState, H: jax.Array) -> jax.Array:
    """Network output ``H . beta_hat`` (eq. 36).

    A reduction, not :func:`~ipcjax._ordered.ordered_sum`: a chain of adds read the ``N``
    columns of a node-innermost lane block one by one (strided), and the reduction is
    faster (docs/performance.md). Its order may
    depend on the array's shape, but every sweep and batch runs the platform's one lane
    width (:data:`ipcjax.sim.batch.LANES`), so a rollout's numbers still do not depend on
    the chunk it runs in. The scalar program of one rollout (``ipcjax.simulate``) reduces
    in its own order and agrees with its sweep row to rounding (about 1e-13).
    """
    if isinstance(state, ElmLanes):
        return _estimate_in_lanes(state.beta, H)
    return _estimate(state.beta, H)


def _estimate(beta, H, axis=-1):
    return jnp.sum(H * beta, axis=axis)


def update(state: ElmState, H: jax.Array, rate: jax.Array, dt) -> ElmState:
    """One forward-Euler step of ``beta_hat_dot = rate * H`` over ``dt`` (s).

    ``rate`` is ``eta (g1 + mu g2) S`` for the Lyapunov law and ``eta psi1 |S|`` for the
    paper's eq. (41) (see :mod:`ipcjax.control.smc`).
    """
    rate = _own_kernel(rate)
    if isinstance(state, ElmLanes):
        return state._replace(beta=_update_in_lanes(state.beta, H, rate, dt))
    return state._replace(beta=_update(state.beta, H, rate, dt))


def _update(beta, H, rate, dt):
    return beta + dt * rate * H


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


# The lanes-innermost batching rules of ElmLanes. Each gets its arguments with the lane
# axis at the front (custom_vmap moves it there); moving it back innermost undoes that
# move, and XLA removes the pair of transposes, so the kernels read the carried arrays as
# they are. Per-lane scalars broadcast along the node axis as whole vectors.
def _lanes_inner(args, batched, size):
    """Each argument with its lane axis innermost (an unbatched one broadcast)."""
    return [
        jnp.moveaxis(a, 0, -1) if b else jnp.broadcast_to(a, (*jnp.shape(a), size))
        for a, b in zip(args, batched, strict=True)
    ]


@jax.custom_batching.custom_vmap
def _hidden_in_lanes(gamma, alpha, x):
    return _hidden(gamma, alpha, x)


@_hidden_in_lanes.def_vmap
def _(size, batched, gamma, alpha, x):
    return _hidden(*_lanes_inner((gamma, alpha, x), batched, size)).T, True


@jax.custom_batching.custom_vmap
def _estimate_in_lanes(beta, H):
    return _estimate(beta, H)


@_estimate_in_lanes.def_vmap
def _(size, batched, beta, H):
    return _estimate(*_lanes_inner((beta, H), batched, size), axis=0), True


@jax.custom_batching.custom_vmap
def _update_in_lanes(beta, H, rate, dt):
    return _update(beta, H, rate, dt)


@_update_in_lanes.def_vmap
def _(size, batched, beta, H, rate, dt):
    return _update(*_lanes_inner((beta, H, rate, dt), batched, size)).T, True
