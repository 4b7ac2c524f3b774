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

A batch runs as two compiled programs: the start program (:func:`start_in_lanes`, the
initial carries: the ELM's features, the LQR gain) and the run program
(:func:`run_in_lanes`, the steps and the metrics), which takes the horizon as an input.
Neither depends on ``T``, so a structure compiles once for every horizon. The start
program of a controller with ``quick_init`` is compiled for speed of compilation
(:mod:`ipcjax.sim.compile_options`; its carries are the same bits). The two programs'
numbers agree with those of one program (:func:`metrics_in_lanes`) to rounding, with the
same flags, reasons and failure times (tests/test_sweep.py states the tolerances). Every
batch and sweep runs the two programs.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, PartitionSpec

from ipcjax.control.base import Controller
from ipcjax.control.registry import make
from ipcjax.errors import BadInput
from ipcjax.sim import loop
from ipcjax.sim.compile_options import run_compiler_options, start_compiler_options
from ipcjax.sim.metrics import Metrics
from ipcjax.sim.params import SimConfig, SimParams

__all__ = [
    "LANES",
    "default_lanes",
    "lanes_for",
    "NARROW_LANES",
    "batch_size",
    "pad_to_lanes",
    "block_start",
    "block_run",
    "block_metrics",
    "start_in_lanes",
    "run_in_lanes",
    "metrics_in_lanes",
    "without_horizon",
    "lane_runner",
    "batch_metrics",
]

# Lane-block width per platform. On a CPU a step is a few dozen small XLA kernels, each with
# a fixed dispatch cost, so wide blocks pay (docs/performance.md measures it); a few
# thousand lanes fill a GPU.
LANES = {"cpu": 1024, "gpu": 4096, "cuda": 4096, "rocm": 4096, "tpu": 4096}
# Rollouts whose initial carries are computed together (see block_metrics).
_INIT_GROUP = 128


def default_lanes(platform: str | None = None) -> int:
    """The lane width of ``platform`` (default: JAX's default backend)."""
    return LANES.get(platform or jax.default_backend(), 1024)


NARROW_LANES = 128  # the width of a small batch's blocks


def lanes_for(n: int, platform: str | None = None) -> int:
    """The lane width for a batch of ``n`` rollouts that is evaluated on its own (the
    reliability methods' points, the explorer's strip): the platform's width for at least
    two of its blocks, else :data:`NARROW_LANES`, so that a few hundred points do not run
    mostly padding. It depends on ``n`` and the platform alone, never on the number of
    devices, so the same points give the same numbers on one device or eight."""
    wide = default_lanes(platform)
    return wide if n >= 2 * wide else min(NARROW_LANES, wide)


def batch_size(tree) -> int:
    return int(jax.tree_util.tree_leaves(tree)[0].shape[0])


def pad_to_lanes(tree, lanes: int):
    """Pad the leading axis to a multiple of ``lanes`` by repeating the last entry (NumPy
    arrays on the host, with NumPy: JAX would compile a program for each operation)."""
    n = batch_size(tree)
    extra = (-n) % lanes
    if extra == 0:
        return tree

    def pad(x):
        xp = np if isinstance(x, np.ndarray) else jnp
        return xp.concatenate([x, xp.repeat(x[-1:], extra, axis=0)])

    return jax.tree.map(pad, tree)


def block_start(config: SimConfig, params: SimParams, keys: jax.Array) -> loop.Carry:
    """The initial carries of one block of rollouts (traceable).

    Args:
        config: static structure.
        params: every leaf with a leading batch axis ``B``.
        keys: PRNG keys, shape ``(B,)`` (typed, or raw ``(B, 2)`` uint32), or the integer
            seeds they come from, shape ``(B,)`` (``jax.random.key(seed)``, computed here:
            a sweep passes its seeds).
    """
    if jnp.issubdtype(keys.dtype, jnp.integer) and keys.ndim == 1:
        keys = jax.vmap(jax.random.key)(keys)
    params = jax.vmap(functools.partial(loop.cast, config))(params)
    if make(config.controller).quick_init:  # no solve in its init: the whole block at once
        return jax.vmap(functools.partial(loop.init, config))(params, keys)
    # Otherwise in groups of 128: a controller's init may call LAPACK (the LQR gain), and
    # batched LAPACK calls of 512 or more per device deadlock XLA:CPU when two host devices
    # run them at once (jax 0.10.2); 128 is the width that always ran. (The loop costs
    # compilation time, about 0.05 s of XLA for the ELM's start program.)
    return jax.lax.map(
        lambda pk: loop.init(config, *pk), (params, keys), batch_size=min(_INIT_GROUP, len(keys))
    )


def block_run(
    config: SimConfig,
    params: SimParams,
    carry: loop.Carry,
    n_steps: jax.Array | None = None,
    platform: str | None = None,
) -> Metrics:
    """Metrics of one block of rollouts stepped together from their initial carries
    (traceable, forward only; ``params`` and ``carry`` with a leading batch axis).

    ``n_steps``: the horizon in samples, a traced integer scalar (default: the static
    ``config.n_steps``). The run program takes it as an input, so that one compiled program
    serves every horizon of a structure; the numbers are the same either way.
    ``platform``: the platform the block is compiled for (default: JAX's default backend),
    which the layout of its plant state depends on (:func:`_state_by_component`).
    """
    n = config.n_steps if n_steps is None else jnp.asarray(n_steps, carry.k.dtype)
    params = jax.vmap(functools.partial(loop.cast, config))(params)
    by_component = _state_by_component(config, platform or jax.default_backend())
    # Every lane is at the same sample, so the block carries one sample index, not one per
    # lane: XLA converted a per-lane int64 index to the time t_k in every kernel that read
    # it, and int64 -> float has no AVX2 instruction (those kernels ran at half the
    # float32 vector width). The numbers are the same: k converts exactly.
    carry = carry._replace(k=carry.k[0])
    if by_component:
        carry = carry._replace(state=tuple(carry.state.T))
    axes = jax.tree.map(lambda _: 0, carry)._replace(k=None)  # vmap's, over the lanes
    layout = make(config.controller).block_layout
    if layout is not None:  # the controller's own layout of its state in a block
        state, state_axes = layout(carry.controller)
        carry, axes = carry._replace(controller=state), axes._replace(controller=state_axes)

    def rollout_carry(c: loop.Carry) -> loop.Carry:  # what loop.step and loop.finish take
        return c._replace(state=jnp.stack(c.state)) if by_component else c

    def block_carry(c: loop.Carry) -> loop.Carry:
        return c._replace(state=tuple(c.state)) if by_component else c

    def running(c: loop.Carry):
        return (c.k < n) & ((c.k == 0) | ~jnp.all(c.failed))

    def advance(c: loop.Carry):
        def one(p, ci):
            return block_carry(loop.step(config, p, rollout_carry(ci))[0])

        return jax.vmap(one, in_axes=(0, axes), out_axes=axes)(params, c)

    carry = jax.lax.while_loop(running, advance, carry)
    finish = functools.partial(loop.finish, config, n_steps=n)
    return jax.vmap(lambda p, ci: finish(p, rollout_carry(ci)), in_axes=(0, axes))(params, carry)


def _state_by_component(config: SimConfig, platform: str) -> bool:
    """Whether a block on ``platform`` carries the plant state as four lane vectors
    (``x``, ``xdot``, ``theta``, ``thetadot``) rather than one ``(lanes, 4)`` array: in
    float32, and in float64 too where the run program uses 512-bit vectors (a CPU with
    AVX-512, :func:`ipcjax.sim.compile_options.run_compiler_options`; not a GPU behind
    such a host).

    A speed choice; the numbers agree to rounding (XLA fuses the two differently). The
    kernels that read one component of the state (the metrics, the failure test) read it
    strided from a ``(lanes, 4)`` array, which costs float32's 8-wide vectors more than
    float64's 4-wide ones; as four vectors, XLA instead fuses the next state's RK4 sum into
    each of those kernels, which costs float64 more; with 512-bit vectors float64 gains
    from it too (docs/performance.md has the measurements).
    """
    wide = run_compiler_options(platform).get("xla_cpu_prefer_vector_width") == 512
    return jnp.dtype(config.dtype) == jnp.float32 or wide


def block_metrics(config: SimConfig, params: SimParams, keys: jax.Array) -> Metrics:
    """Metrics of one block of rollouts: :func:`block_start` then :func:`block_run`
    (traceable, forward only; ``config.record`` must be off)."""
    return block_run(config, params, block_start(config, params, keys))


def _in_blocks(f, lanes: int, *trees):
    """``f`` over the ``lanes``-wide blocks of batched trees (``lax.map``, one block at a
    time), the results joined back along the batch axis."""
    n = batch_size(trees[0])
    blocks = jax.tree.map(lambda x: x.reshape(n // lanes, lanes, *x.shape[1:]), trees)
    out = jax.lax.map(lambda b: f(*b), blocks)
    return jax.tree.map(lambda x: x.reshape(n, *x.shape[2:]), out)


def _check_lanes(config: SimConfig, lanes: int | None) -> int:
    if config.record:
        raise BadInput("record = True: batches return metrics only (memory flat in T)")
    return default_lanes() if lanes is None else lanes


def start_in_lanes(
    config: SimConfig, params: SimParams, keys: jax.Array, lanes: int | None = None
) -> loop.Carry:
    """The initial carries of a batch whose leading axis is a multiple of ``lanes``
    (traceable; the first half of :func:`metrics_in_lanes`)."""
    lanes = _check_lanes(config, lanes)
    return _in_blocks(functools.partial(block_start, config), lanes, params, keys)


def run_in_lanes(
    config: SimConfig,
    params: SimParams,
    carry: loop.Carry,
    lanes: int | None = None,
    horizon: jax.Array | None = None,
    platform: str | None = None,
) -> Metrics:
    """The metrics of a batch from its initial carries (traceable; the second half of
    :func:`metrics_in_lanes`).

    ``horizon``: the horizon in samples of each rollout, shape ``(B,)``, all equal (default:
    ``config.n_steps``, static). Given, it replaces ``config.n_steps``: an input split over
    the devices like the others, so the compiled program does not depend on it.
    ``platform``: the one it is compiled for (:func:`block_run`).
    """
    lanes = _check_lanes(config, lanes)
    if horizon is None:
        return _in_blocks(
            lambda p, c: block_run(config, p, c, platform=platform), lanes, params, carry
        )
    return _in_blocks(
        lambda p, c, n: block_run(config, p, c, n[0], platform), lanes, params, carry, horizon
    )


def metrics_in_lanes(
    config: SimConfig, params: SimParams, keys: jax.Array, lanes: int | None = None
) -> Metrics:
    """Metrics of a batch whose leading axis is a multiple of ``lanes`` (traceable).

    Args:
        config: static structure (``record`` must be off).
        params: every leaf with a leading batch axis ``B`` (``B % lanes == 0``).
        keys: PRNG keys, shape ``(B,)``.
    """
    lanes = _check_lanes(config, lanes)
    return _in_blocks(functools.partial(block_metrics, config), lanes, params, keys)


def without_horizon(config: SimConfig) -> SimConfig:
    """``config`` with its horizon left out (``n_steps = 1``): the key of both compiled
    programs. The initial carries do not depend on the horizon, and the run program takes
    it as an input, so one pair of programs serves every ``T`` of a structure."""
    return dataclasses.replace(config, n_steps=1)


def _compiled(f, devices: tuple | None, options: dict):
    """``f(params, *xs)`` jitted with XLA ``options``: on the default device (``devices``
    None), or under ``shard_map`` with every input and output split along the batch axis
    over ``devices``."""
    if devices is not None:
        mesh = Mesh(np.asarray(devices), ("batch",))
        spec = PartitionSpec("batch")
        # check_vma=False: the carries start from constants (zeros) and become per-device
        # values; every input and output is split along the batch axis, so nothing is
        # replicated.
        f = jax.shard_map(f, mesh=mesh, in_specs=spec, out_specs=spec, check_vma=False)
    return jax.jit(f, compiler_options=options)


def _platform(devices: tuple | None) -> str:
    return devices[0].platform if devices else jax.default_backend()


# The controller is part of each key: re-registering a name makes a new one.
@functools.lru_cache(maxsize=64)
def _start_program(config: SimConfig, lanes: int, devices: tuple | None, controller: Controller):
    return _compiled(
        lambda params, keys: start_in_lanes(config, params, keys, lanes),
        devices,
        start_compiler_options(_platform(devices), controller),
    )


@functools.lru_cache(maxsize=64)
def _run_program(config: SimConfig, lanes: int, devices: tuple | None, controller: Controller):
    del controller
    platform = _platform(devices)
    return _compiled(
        lambda params, carry, horizon: run_in_lanes(
            config, params, carry, lanes, horizon, platform
        ),
        devices,
        run_compiler_options(platform),
    )


def lane_runner(config: SimConfig, lanes: int, devices: tuple | None = None):
    """``run(params, keys) -> Metrics`` for batches of a multiple of ``lanes`` (times
    ``len(devices)``; ``keys`` PRNG keys or their integer seeds): the start program, then
    the run program, each compiled once per structure without its horizon
    (:func:`without_horizon`) and kept for the life of the process, so another ``T``
    compiles nothing. ``devices``: shard the batch over them; default: the default
    device."""
    controller = make(config.controller)
    key = without_horizon(config)
    start = _start_program(key, lanes, devices, controller)
    run = _run_program(key, lanes, devices, controller)
    int_ = jax.dtypes.canonicalize_dtype(np.int64)  # the sample index's dtype

    def run_batch(params, keys):
        horizon = np.full(len(keys), config.n_steps, int_)  # on the host: nothing compiles
        return run(params, start(params, keys), horizon)

    return run_batch


def batch_metrics(
    config: SimConfig, params: SimParams, keys: jax.Array, lanes: int | None = None
) -> Metrics:
    """Metrics of a batch of any size ``B`` (compiled once per config, lanes and padded size,
    the start program once per config without its horizon; ``lanes`` default: the
    platform's, :data:`LANES`)."""
    n = keys.shape[0]
    lanes = _check_lanes(config, lanes)
    padded_params, padded_keys = pad_to_lanes((params, keys), lanes)
    out = lane_runner(config, lanes)(padded_params, padded_keys)
    return jax.tree.map(lambda x: x[:n], out)
