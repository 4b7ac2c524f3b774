"""The population evaluator: a table of points (named values, seeds, one controller
structure) in, their metrics out, in the platform's lane blocks.

Everything that runs a set of rollouts forward goes through here: a sweep's chunks
(:mod:`ipcjax.sweep.engine` adds files, resume and processes around them), the tuning
baselines and held-out evaluations, the sensitivity analyses, the worst-case confirmations
and boundaries. A row's numbers do not depend on the chunk it is in or the number of
devices: every device runs the same compiled lane-block program
(:func:`ipcjax.sim.batch.lane_runner`: the start program, then the run program) under
``shard_map`` on a 1-D mesh.

- :func:`evaluate`: every rollout of a design, in memory;
- :func:`evaluate_points`: one rollout per row of a table of points on a base design;
- :func:`params_for_rows`: the batched parameters of rows (what gradient paths vmap over);
- :func:`metrics_of`: the gradient mode -- one rollout's metrics as a traceable function of
  named values, which every derivative (tuning, the worst-case ascent, the sensitivities,
  the reliability methods) takes through ``jax.vmap`` and ``jax.grad`` / ``jax.jacfwd``;
- :func:`check_points`: the same checks, computing nothing.

The forward lane blocks and the gradient mode compute the same rollout (SPEC §2), compiled
differently: a ``while_loop`` that stops when every lane has failed, and a ``lax.scan``
that autodiff can go through. Their metrics agree to rounding (tests/test_simulate.py).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd
import pyarrow as pa

from ipcjax import space
from ipcjax.control.registry import ControllerSpec
from ipcjax.counts import check_count
from ipcjax.errors import BadInput
from ipcjax.model.failure import FAILURE_REASONS
from ipcjax.sim import metrics as metrics_lib
from ipcjax.sim.batch import LANES, default_lanes, lane_runner, pad_to_lanes
from ipcjax.sim.loop import rollout
from ipcjax.sim.params import SimConfig, SimParams, check_initial_state
from ipcjax.sweep.design import Axis, SweepDesign, option_columns, rollout_table

__all__ = [
    "evaluate",
    "evaluate_points",
    "metrics_of",
    "row_keys",
    "check_points",
    "params_for_rows",
    "base_params",
    "chunk_runner",
    "sweep_lanes",
    "SWEEP_LANES",
    "local_devices",
    "check_sizes",
    "structures",
    "dispatch",
    "frame",
    "chunk",
    "metrics_frame",
]


def base_params(design: SweepDesign, spec: ControllerSpec) -> SimParams:
    """The parameters every rollout of ``spec`` starts from: its Table 2 gains, the
    design's scenario preset and ``dt``, and the design's fixed values."""
    return design.setting(spec).params({n: f"set {n}" for n in design.values})


def params_for_rows(
    design: SweepDesign, spec: ControllerSpec, rows: pd.DataFrame, label: str = "axis"
) -> SimParams:
    """Batched :class:`SimParams` of ``spec`` for a block of rows (leading axis = rows);
    each axis column is set by name (:func:`ipcjax.space.set`), checked as a whole
    (a message names ``"<label> <name>"``)."""
    n = len(rows)
    batch = jax.tree.map(
        lambda x: np.broadcast_to(np.asarray(x, float), (n,) + np.shape(x)),
        base_params(design, spec),
    )
    labels = {n: f"set {n}" for n in design.values}
    with space.implausible_allowed(design.allow_implausible):
        for axis in design.axes:
            labels[axis.name] = f"{label} {axis.name}"
            batch = space.set(batch, axis.name, rows[axis.name].to_numpy(float), labels[axis.name])
    check_initial_state(batch, labels)
    return batch


def metrics_of(config: SimConfig, params: SimParams, key: jax.Array, values=None):
    """One rollout's :class:`~ipcjax.sim.metrics.Metrics`, with the named ``values``
    (``{"gains.k1": x}``, traced or not) set on ``params`` first: the evaluator's gradient
    mode. Traceable; ``jax.vmap`` over rows and ``jax.grad`` or ``jax.jacfwd`` over the
    values go through it (it runs :func:`ipcjax.sim.loop.rollout`, not the lane blocks)."""
    p = space.update(params, values) if values else params
    return rollout(config, p, key).metrics


def chunk_runner(config: SimConfig, devices, lanes: int) -> Callable:
    """``run(params, keys) -> Metrics`` for batches of a multiple of ``len(devices) * lanes``,
    sharded over ``devices`` (:func:`ipcjax.sim.batch.lane_runner`).

    Its two compiled programs are kept for the life of the process: a second sweep of the
    same structure (a notebook does this all the time) compiles nothing, and one with
    another horizon nothing (neither program depends on T).
    """
    return lane_runner(config, lanes, tuple(devices))


def metrics_frame(m, n, surrogates: bool) -> pd.DataFrame:
    """The metrics of the first ``n`` rows: SPEC §8's, and the surrogates if computed."""
    cols = {}
    for name, value in m.items():
        metric = metrics_lib.metric(name)
        if metric.surrogate and not surrogates:
            continue
        v = np.asarray(value)[:n]
        cols[name] = np.asarray(FAILURE_REASONS)[v] if metric.kind == "reason" else v
    return pd.DataFrame(cols)


# The lane width per platform is one for every batch and sweep (ipcjax.sim.batch.LANES), so
# a rollout's row is the same, bit for bit, in any sweep of any chunk size.
SWEEP_LANES = LANES


def sweep_lanes(devices) -> int:
    """The default lane width on these devices' platform."""
    return default_lanes(devices[0].platform)


def check_sizes(chunk_size, lanes):
    if isinstance(chunk_size, bool) or not isinstance(chunk_size, int):
        raise BadInput(f"chunk_size = {chunk_size!r}: must be an integer >= 1")
    check_count("chunk_size", chunk_size)
    if not (isinstance(lanes, int) and lanes >= 1):
        raise BadInput(f"lanes = {lanes!r}: must be an integer >= 1")


def local_devices(devices: int | None) -> list:
    available = jax.local_devices()  # this process's own (all of them in a single process)
    n_dev = len(available) if devices is None else devices
    if not (isinstance(n_dev, int) and 1 <= n_dev <= len(available)):
        raise BadInput(
            f"devices = {devices!r}: must be between 1 and the {len(available)} "
            "device(s) this process has (on CPU ipcjax makes one per core; "
            "IPCJAX_CPU_DEVICES=N before starting chooses another number)"
        )
    return available[:n_dev]


def structures(design: SweepDesign, table: pd.DataFrame):
    """``(index, spec, rows)`` for each controller structure of the design."""
    option_cols = option_columns(design.structures())
    for s_idx, spec in enumerate(design.structures()):
        taken = spec.option_dict()
        mask = table.controller == spec.name
        for col in option_cols:
            same = table[col].isna() if col not in taken else table[col].eq(taken[col])
            mask &= same.fillna(False).astype(bool)
        yield s_idx, spec, table[mask]


def chunk(design, spec, block: pd.DataFrame, devs, lanes) -> pd.DataFrame:
    """The rows of one chunk with their metrics (one call of the compiled runner)."""
    return frame(design, block, dispatch(design, spec, block, devs, lanes))


def frame(design, block: pd.DataFrame, m) -> pd.DataFrame:
    """The rows of a chunk beside their computed metrics ``m`` (waits for them)."""
    return pd.concat(
        [block.reset_index(drop=True), metrics_frame(m, len(block), design.surrogates)], axis=1
    )


def row_keys(rows: pd.DataFrame) -> jax.Array:
    """The PRNG key of each row, from its ``seed`` column."""
    return jax.vmap(jax.random.key)(jnp.asarray(rows.seed.to_numpy()))


def dispatch(design, spec, block: pd.DataFrame, devs, lanes):
    """Start the metrics of one chunk (JAX returns at once; the arrays fill in later)."""
    runner = chunk_runner(design.sim_config(spec), devs, lanes)
    params = params_for_rows(design, spec, block)
    # the seeds, not their keys: the start program makes the keys (on the host, the
    # padding and the keys would each compile a small program of their own)
    seeds = block.seed.to_numpy()
    params, seeds = pad_to_lanes((params, seeds), len(devs) * lanes)
    return runner(params, seeds)


def evaluate(
    design: SweepDesign,
    *,
    chunk_size: int = 4096,
    devices: int | None = None,
    lanes: int | None = None,
) -> pd.DataFrame:
    """Every rollout of ``design``, in memory, nothing written: the same numbers as
    :func:`run_sweep` (for analyses that build their own designs: sensitivities)."""
    devs = local_devices(devices)
    lanes = sweep_lanes(devs) if lanes is None else lanes
    check_sizes(chunk_size, lanes)
    table = rollout_table(design)
    parts = [
        chunk(design, spec, rows.iloc[start : start + chunk_size], devs, lanes)
        for _, spec, rows in structures(design, table)
        for start in range(0, len(rows), chunk_size)
    ]
    out = pd.concat(parts, ignore_index=True).sort_values("rollout", ignore_index=True)
    return pa.Table.from_pandas(out, preserve_index=False).to_pandas()


def evaluate_points(
    base: SweepDesign,
    controller: str | ControllerSpec,
    points: pd.DataFrame,
    *,
    chunk_size: int = 4096,
    devices: int | None = None,
    lanes: int | None = None,
) -> pd.DataFrame:
    """One rollout per row of ``points`` (columns: parameter names, and optionally
    ``seed``; default ``base.first_seed``), on ``base``'s scenario, horizon and fixed
    values: the rows with their metrics, the same numbers as a sweep gives them."""
    spec = ControllerSpec.of(controller)
    names = [c for c in points.columns if c != "seed"]
    for name in names:
        space.info(name, spec)  # a name this controller does not have fails here
    design = dataclasses.replace(base, controllers=(spec.name,), axes=base.axes)
    table = points.reset_index(drop=True).copy()
    if "seed" not in table:
        table["seed"] = base.first_seed
    table.insert(0, "rollout", np.arange(len(table)))
    devs = local_devices(devices)
    lanes = sweep_lanes(devs) if lanes is None else lanes
    check_sizes(chunk_size, lanes)
    design = with_axes(design, names)
    parts = [
        chunk(design, spec, table.iloc[s : s + chunk_size], devs, lanes)
        for s in range(0, len(table), chunk_size)
    ]
    out = pd.concat(parts, ignore_index=True) if parts else table
    return pa.Table.from_pandas(out, preserve_index=False).to_pandas()


def check_points(
    base: SweepDesign, controller: str | ControllerSpec, points: pd.DataFrame, label="point"
) -> None:
    """Check that every row of ``points`` makes a valid rollout of ``controller`` on
    ``base`` (ranges, initial state), computing nothing."""
    spec = ControllerSpec.of(controller)
    names = [c for c in points.columns if c != "seed"]
    for name in names:
        space.info(name, spec)
    design = with_axes(dataclasses.replace(base, controllers=(spec.name,)), names)
    params_for_rows(design, spec, points.reset_index(drop=True), label)


def with_axes(design: SweepDesign, names) -> SweepDesign:
    """``design`` with axes over ``names`` and no other (values irrelevant: rows carry
    them; points with a seed column alone run the base design's one point)."""
    axes = tuple(Axis(n, values=(float(space.info(n).default),)) for n in names)
    return dataclasses.replace(design, axes=axes, kind="grid")
