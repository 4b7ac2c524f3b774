"""Batches of rollouts in fixed-width lane blocks: the numbers never depend on the batch.

XLA compiles a ``vmap`` differently for different batch sizes (vector width, remainder
loops, fused multiply-adds), and a sliding-mode loop amplifies a last-bit difference into a
visible one. So every batch is cut into blocks of exactly ``lanes`` rollouts (the last one
padded with copies of the final rollout, discarded afterwards) and ``lax.map`` runs one
compiled block program of width ``lanes`` over the blocks. A rollout's metrics then depend
only on its own parameters and key -- not on the chunk it was in, its position there, or
the device it ran on -- for a given ``lanes`` (tests check chunk sizes 1, 7, 64 and 1 or 2
devices). One width per platform (:data:`LANES`) serves every batch and sweep.

A block steps its lanes together (:func:`ipcjax.sim.loop.step` under ``vmap``) in a
``lax.while_loop`` that ends at the horizon or as soon as every lane has failed (a failed
rollout's numbers no longer change, SPEC §2). The block program is forward-only; gradients
go through :func:`ipcjax.sim.loop.rollout`. A single rollout (``ipcjax.simulate``) runs
that scalar program, width 1, with no padding: its numbers agree with its row in a batch
to rounding (the two are compiled differently), within the tolerances stated in
``tests/test_simulate.py``.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from ipcjax.errors import BadInput
from ipcjax.sim import loop
from ipcjax.sim.metrics import Metrics
from ipcjax.sim.params import SimConfig, SimParams

__all__ = [
    "LANES",
    "default_lanes",
    "batch_size",
    "pad_to_lanes",
    "block_metrics",
    "metrics_in_lanes",
    "batch_metrics",
]

# Lane-block width per platform. On a CPU a step is about 40-50 small XLA kernels, each with a
# fixed dispatch cost, so wide blocks pay: 1 024 lanes run 1.3-1.6x faster than 128 on the
# 2-core CI machine (docs/performance.md). A few thousand fill a GPU.
LANES = {"cpu": 1024, "gpu": 4096, "cuda": 4096, "rocm": 4096, "tpu": 4096}
# Rollouts whose initial carries are computed together (see block_metrics).
_INIT_GROUP = 128


def default_lanes(platform: str | None = None) -> int:
    """The lane width of ``platform`` (default: JAX's default backend)."""
    return LANES.get(platform or jax.default_backend(), 1024)


def batch_size(tree) -> int:
    return int(jax.tree_util.tree_leaves(tree)[0].shape[0])


def pad_to_lanes(tree, lanes: int):
    """Pad the leading axis to a multiple of ``lanes`` by repeating the last entry."""
    n = batch_size(tree)
    extra = (-n) % lanes
    if extra == 0:
        return tree
    return jax.tree.map(lambda x: jnp.concatenate([x, jnp.repeat(x[-1:], extra, axis=0)]), tree)


def block_metrics(config: SimConfig, params: SimParams, keys: jax.Array) -> Metrics:
    """Metrics of one block of rollouts stepped together (traceable, forward only).

    Args:
        config: static structure (``record`` must be off).
        params: every leaf with a leading batch axis ``B``.
        keys: PRNG keys, shape ``(B,)``.
    """
    n = config.n_steps
    params = jax.vmap(functools.partial(loop.cast, config))(params)
    # Initial carries in groups of 128: a controller's init may call LAPACK (the LQR gain),
    # and batched LAPACK calls of 512 or more per device deadlock XLA:CPU when two host
    # devices run them at once (jax 0.10.2); 128 is the width that always ran.
    carry = jax.lax.map(
        lambda pk: loop.init(config, *pk), (params, keys), batch_size=min(_INIT_GROUP, len(keys))
    )

    def running(c: loop.Carry):
        k = c.k[0]  # every lane is at the same sample
        return (k < n) & ((k == 0) | ~jnp.all(c.failed))

    def advance(c: loop.Carry):
        return jax.vmap(lambda p, ci: loop.step(config, p, ci)[0])(params, c)

    carry = jax.lax.while_loop(running, advance, carry)
    return jax.vmap(functools.partial(loop.finish, config))(params, carry)


def metrics_in_lanes(
    config: SimConfig, params: SimParams, keys: jax.Array, lanes: int | None = None
) -> Metrics:
    """Metrics of a batch whose leading axis is a multiple of ``lanes`` (traceable).

    Args:
        config: static structure (``record`` must be off).
        params: every leaf with a leading batch axis ``B`` (``B % lanes == 0``).
        keys: PRNG keys, shape ``(B,)``.
    """
    if config.record:
        raise BadInput("record = True: batches return metrics only (memory flat in T)")
    lanes = default_lanes() if lanes is None else lanes
    n = keys.shape[0]
    blocks = jax.tree.map(lambda x: x.reshape(n // lanes, lanes, *x.shape[1:]), (params, keys))
    out = jax.lax.map(lambda b: block_metrics(config, *b), blocks)
    return jax.tree.map(lambda x: x.reshape(n, *x.shape[2:]), out)


_jit_metrics_in_lanes = jax.jit(metrics_in_lanes, static_argnums=(0, 3))


def batch_metrics(
    config: SimConfig, params: SimParams, keys: jax.Array, lanes: int | None = None
) -> Metrics:
    """Metrics of a batch of any size ``B`` (compiled once per config, lanes and padded size;
    ``lanes`` default: the platform's, :data:`LANES`)."""
    n = keys.shape[0]
    lanes = default_lanes() if lanes is None else lanes
    padded_params, padded_keys = pad_to_lanes((params, keys), lanes)
    out = _jit_metrics_in_lanes(config, padded_params, padded_keys, lanes)
    return jax.tree.map(lambda x: x[:n], out)
