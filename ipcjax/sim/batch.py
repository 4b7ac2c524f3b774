"""Batches of rollouts in fixed-width lane blocks: the numbers never depend on the batch.

XLA compiles a ``vmap`` differently for different batch sizes (vector width, remainder
loops, fused multiply-adds), and a sliding-mode loop amplifies a last-bit difference into a
visible one. So every batch is cut into blocks of exactly ``lanes`` rollouts (the last one
padded with copies of the final rollout, discarded afterwards) and ``lax.map`` runs one
compiled ``vmap`` of width ``lanes`` over the blocks. A rollout's metrics then depend only
on its own parameters and key -- not on the chunk it was in, its position there, or the
device it ran on -- for a given ``lanes`` (tests check chunk sizes 1, 7, 64 and 1 or 2
devices). Different widths can differ in the last bits, which a sliding-mode loop can
grow, so everything -- a single rollout, a batch, a sweep -- runs at one width per
platform (:data:`LANES`: 128 on CPU, 4 096 on a GPU): a single rollout then equals its
row in any sweep bit for bit.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ipcjax.errors import BadInput
from ipcjax.sim.loop import rollout
from ipcjax.sim.metrics import Metrics
from ipcjax.sim.params import SimConfig, SimParams

__all__ = [
    "LANES",
    "default_lanes",
    "batch_size",
    "pad_to_lanes",
    "metrics_in_lanes",
    "batch_metrics",
    "single_metrics",
]

# Lane-block width per platform: wide enough to amortise the scan's per-step overhead (on
# 2 CPU cores 128 lanes run 3x faster than 8), a few thousand to fill a GPU.
LANES = {"cpu": 128, "gpu": 4096, "cuda": 4096, "rocm": 4096, "tpu": 4096}


def default_lanes(platform: str | None = None) -> int:
    """The lane width of ``platform`` (default: JAX's default backend)."""
    return LANES.get(platform or jax.default_backend(), 128)


def batch_size(tree) -> int:
    return int(jax.tree_util.tree_leaves(tree)[0].shape[0])


def pad_to_lanes(tree, lanes: int):
    """Pad the leading axis to a multiple of ``lanes`` by repeating the last entry."""
    n = batch_size(tree)
    extra = (-n) % lanes
    if extra == 0:
        return tree
    return jax.tree.map(lambda x: jnp.concatenate([x, jnp.repeat(x[-1:], extra, axis=0)]), tree)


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

    def block(args):
        p, k = args
        return jax.vmap(lambda pi, ki: rollout(config, pi, ki).metrics)(p, k)

    n = keys.shape[0]
    blocks = jax.tree.map(lambda x: x.reshape(n // lanes, lanes, *x.shape[1:]), (params, keys))
    out = jax.lax.map(block, blocks)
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


def single_metrics(
    config: SimConfig, params: SimParams, key: jax.Array, lanes: int | None = None
) -> Metrics:
    """Metrics of one rollout, computed exactly as a sweep computes it."""
    batched = jax.tree.map(lambda x: jnp.asarray(x)[None], (params, key))
    return jax.tree.map(lambda x: x[0], batch_metrics(config, *batched, lanes))
