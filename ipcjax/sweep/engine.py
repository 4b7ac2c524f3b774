"""Run a :class:`~ipcjax.sweep.design.SweepDesign`: chunked, sharded, resumable.

Per controller structure one function is compiled: ``shard_map`` over the devices of a
1-D mesh, each device running :func:`ipcjax.batch.metrics_in_lanes` on its share. A chunk
of rows is padded to a multiple of ``devices x lanes`` and its metrics are written to
``OUT/chunks/`` as soon as they are back, so an interruption loses at most the chunk in
flight; ``resume=True`` skips the chunks already on disk. The final table
``OUT/rollouts.parquet`` is written atomically (temporary file, then rename). Because every
device runs the same lane-block program, a rollout's numbers do not depend on the chunk
size or the number of devices.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import os
import platform
from collections.abc import Callable
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
from jax.sharding import Mesh, PartitionSpec

from ipcjax import __version__, space
from ipcjax.control.registry import ControllerSpec, make
from ipcjax.model.failure import FAILURE_REASONS
from ipcjax.model.scenarios import scenario as named_scenario
from ipcjax.sim.batch import metrics_in_lanes, pad_to_lanes
from ipcjax.sim.metrics import METRIC_NAMES
from ipcjax.sim.params import SimConfig, SimParams, n_steps_for
from ipcjax.sweep.design import Axis, SweepDesign, option_columns, rollout_table

__all__ = [
    "run_sweep",
    "evaluate",
    "evaluate_points",
    "read_rollouts",
    "chunk_runner",
    "params_for_rows",
    "ROLLOUTS_FILE",
]

ROLLOUTS_FILE = "rollouts.parquet"
_MANIFEST = "manifest.json"


def base_params(design: SweepDesign, spec: ControllerSpec) -> SimParams:
    """The parameters every rollout of ``spec`` starts from: its Table 2 gains, the
    design's scenario preset and ``dt``, and the design's fixed values."""
    base = SimParams(
        gains=spec.entry.gains(), scenario=named_scenario(design.scenario), dt=design.dt
    )
    base = space.update(base, design.values, {n: f"set {n}" for n in design.values})
    return space.update(base, design.gains.get(spec.name, {}))


def params_for_rows(design: SweepDesign, spec: ControllerSpec, rows: pd.DataFrame) -> SimParams:
    """Batched :class:`SimParams` of ``spec`` for a block of rows (leading axis = rows);
    each axis column is set by name (:func:`ipcjax.space.set`), checked as a whole."""
    n = len(rows)
    batch = jax.tree.map(
        lambda x: np.broadcast_to(np.asarray(x, float), (n,) + np.shape(x)),
        base_params(design, spec),
    )
    for axis in design.axes:
        batch = space.set(batch, axis.name, rows[axis.name].to_numpy(float), f"axis {axis.name}")
    return batch


def chunk_runner(config: SimConfig, devices, lanes: int) -> Callable:
    """``run(params, keys) -> Metrics`` for batches of a multiple of ``len(devices) * lanes``.

    One compiled function per structure, device set and lane width, kept for the life of
    the process: a second sweep of the same structure (a notebook does this all the time)
    does not compile again.
    """
    # The controller object is part of the key: re-registering a name makes a new one.
    return _chunk_runner(config, tuple(devices), lanes, make(config.controller))


@functools.lru_cache(maxsize=64)
def _chunk_runner(config: SimConfig, devices: tuple, lanes: int, controller) -> Callable:
    del controller
    mesh = Mesh(np.asarray(devices), ("batch",))
    spec = PartitionSpec("batch")

    def local(params, keys):
        return metrics_in_lanes(config, params, keys, lanes)

    # check_vma=False: the scan carries start from constants (zeros) and become per-device
    # values; every input and output is split along the batch axis, so nothing is replicated.
    return jax.jit(jax.shard_map(local, mesh=mesh, in_specs=spec, out_specs=spec, check_vma=False))


def _metrics_frame(m, n) -> pd.DataFrame:
    cols = {}
    for name, value in zip(METRIC_NAMES, m, strict=True):
        v = np.asarray(value)[:n]
        cols[name] = np.asarray(FAILURE_REASONS)[v] if name == "failure_reason" else v
    return pd.DataFrame(cols)


def _versions(devices, processes: int = 1) -> dict:
    import numpy
    import scipy

    return {
        "ipcjax": __version__,
        "jax": jax.__version__,
        "numpy": numpy.__version__,
        "scipy": scipy.__version__,
        "pandas": pd.__version__,
        "python": platform.python_version(),
        "platform": devices[0].platform,
        "devices": len(devices) * processes,
        "processes": processes,
    }


def _write_parquet(df: pd.DataFrame, path: Path, metadata: dict) -> pd.DataFrame:
    """Write ``df`` atomically; return it as it reads back (the types on disk)."""
    table = pa.Table.from_pandas(df, preserve_index=False)
    meta = dict(table.schema.metadata or {})
    meta[b"ipcjax"] = json.dumps(metadata).encode()
    tmp = path.with_name(path.name + ".tmp")
    pq.write_table(table.replace_schema_metadata(meta), tmp)
    os.replace(tmp, path)  # atomic: a reader sees the old file or the whole new one
    return table.to_pandas()


def read_rollouts(out: str | Path) -> tuple[pd.DataFrame, dict]:
    """The rollouts table of a finished sweep and its metadata (design, versions)."""
    path = Path(out) / ROLLOUTS_FILE
    if not path.exists():
        raise ValueError(f"{str(path)!r}: no such file (run the sweep first)")
    table = pq.read_table(path)
    meta = json.loads(table.schema.metadata[b"ipcjax"])
    return table.to_pandas(), meta


# Lane-block width of a sweep, per platform: wide enough to amortise the scan's per-step
# overhead (on 2 CPU cores 128 lanes run 3x faster than 8), a few thousand to fill a GPU.
# Any width of 2 or more gives the same numbers here (tests/test_sweep.py checks 8 against
# the sweep width), so a sweep row still equals ipcjax.simulate's rollout, which uses 8.
SWEEP_LANES = {"cpu": 128, "gpu": 4096, "cuda": 4096, "rocm": 4096, "tpu": 4096}


def sweep_lanes(devices) -> int:
    """The default lane width on these devices' platform."""
    return SWEEP_LANES.get(devices[0].platform, 128)


def _check_sizes(chunk_size, lanes):
    if not (isinstance(chunk_size, int) and chunk_size >= 1):
        raise ValueError(f"chunk_size = {chunk_size!r}: must be an integer >= 1")
    if not (isinstance(lanes, int) and lanes >= 1):
        raise ValueError(f"lanes = {lanes!r}: must be an integer >= 1")


def _devices(devices: int | None) -> list:
    available = jax.local_devices()  # this process's own (all of them in a single process)
    n_dev = len(available) if devices is None else devices
    if not (isinstance(n_dev, int) and 1 <= n_dev <= len(available)):
        raise ValueError(
            f"devices = {devices!r}: must be between 1 and the {len(available)} "
            "device(s) this process has (on CPU ipcjax makes one per core; "
            "IPCJAX_CPU_DEVICES=N before starting chooses another number)"
        )
    return available[:n_dev]


def _structures(design: SweepDesign, table: pd.DataFrame):
    """``(index, spec, rows)`` for each controller structure of the design."""
    option_cols = option_columns(design.structures())
    for s_idx, spec in enumerate(design.structures()):
        taken = spec.option_dict()
        mask = table.controller == spec.name
        for col in option_cols:
            same = table[col].isna() if col not in taken else table[col].eq(taken[col])
            mask &= same.fillna(False).astype(bool)
        yield s_idx, spec, table[mask]


def _chunk(design, spec, block: pd.DataFrame, devs, lanes) -> pd.DataFrame:
    """The rows of one chunk with their metrics (one call of the compiled runner)."""
    config = SimConfig(
        controller=spec, n_steps=n_steps_for(design.T, design.dt), dtype=design.dtype
    )
    runner = chunk_runner(config, devs, lanes)
    params = params_for_rows(design, spec, block)
    keys = jax.vmap(jax.random.key)(jnp.asarray(block.seed.to_numpy()))
    params, keys = pad_to_lanes((params, keys), len(devs) * lanes)
    m = runner(params, keys)
    return pd.concat([block.reset_index(drop=True), _metrics_frame(m, len(block))], axis=1)


def evaluate(
    design: SweepDesign,
    *,
    chunk_size: int = 4096,
    devices: int | None = None,
    lanes: int | None = None,
) -> pd.DataFrame:
    """Every rollout of ``design``, in memory, nothing written: the same numbers as
    :func:`run_sweep` (for analyses that build their own designs: sensitivities)."""
    devs = _devices(devices)
    lanes = sweep_lanes(devs) if lanes is None else lanes
    _check_sizes(chunk_size, lanes)
    table = rollout_table(design)
    parts = [
        _chunk(design, spec, rows.iloc[start : start + chunk_size], devs, lanes)
        for _, spec, rows in _structures(design, table)
        for start in range(0, len(rows), chunk_size)
    ]
    frame = pd.concat(parts, ignore_index=True).sort_values("rollout", ignore_index=True)
    return pa.Table.from_pandas(frame, preserve_index=False).to_pandas()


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
    spec = controller if isinstance(controller, ControllerSpec) else ControllerSpec(controller)
    names = [c for c in points.columns if c != "seed"]
    for name in names:
        space.info(name, spec)  # a name this controller does not have fails here
    design = dataclasses.replace(base, controllers=(spec.name,), axes=base.axes)
    table = points.reset_index(drop=True).copy()
    if "seed" not in table:
        table["seed"] = base.first_seed
    table.insert(0, "rollout", np.arange(len(table)))
    devs = _devices(devices)
    lanes = sweep_lanes(devs) if lanes is None else lanes
    _check_sizes(chunk_size, lanes)
    design = _with_axes(design, names)
    parts = [
        _chunk(design, spec, table.iloc[s : s + chunk_size], devs, lanes)
        for s in range(0, len(table), chunk_size)
    ]
    frame = pd.concat(parts, ignore_index=True) if parts else table
    return pa.Table.from_pandas(frame, preserve_index=False).to_pandas()


def _with_axes(design: SweepDesign, names) -> SweepDesign:
    """``design`` with axes over ``names`` (values irrelevant: rows carry them)."""
    axes = tuple(Axis(n, values=(float(space.info(n).default),)) for n in names)
    return dataclasses.replace(design, axes=axes or design.axes, kind="grid")


def _barrier(name: str) -> None:
    """Wait for every process of a multi-process run (a JAX multihost barrier)."""
    if jax.process_count() > 1:
        from jax.experimental import multihost_utils

        multihost_utils.sync_global_devices(name)


def run_sweep(
    design: SweepDesign,
    out: str | Path,
    *,
    chunk_size: int = 1024,
    devices: int | None = None,
    lanes: int | None = None,
    resume: bool = False,
    quiet: bool = False,
    csv: bool = False,
    on_chunk: Callable[[str], None] | None = None,
) -> pd.DataFrame | None:
    """Run every rollout of ``design`` and return the tidy table (one row per rollout).

    In a multi-process run (``jax.distributed.initialize`` called before, every process
    given the same ``out`` on a shared file system) each process computes every
    ``process_count``-th chunk on its own devices and writes it to ``out/chunks/``;
    process 0 then waits for all of them (a multihost barrier), writes the final table and
    returns it, the others return ``None``. A rollout's numbers do not depend on which
    process, device or chunk ran it.

    Args:
        design: the experiment.
        out: output folder (``chunks/``, ``manifest.json``, ``rollouts.parquet``).
        chunk_size: rollouts per chunk (>= 1): the unit of writing and of loss on interrupt.
        devices: how many of this process's devices to shard over (default all).
        lanes: lane-block width (see :mod:`ipcjax.sim.batch`; default per platform,
            :data:`SWEEP_LANES`).
        resume: keep the chunks already in ``out`` (the design must be the same).
        quiet: no progress bar.
        csv: also write ``rollouts.csv``.
        on_chunk: called with each chunk's name after it is computed (tests, logging).
    """
    devs = _devices(devices)
    lanes = sweep_lanes(devs) if lanes is None else lanes
    _check_sizes(chunk_size, lanes)
    rank, n_proc = jax.process_index(), jax.process_count()
    out = Path(out)
    chunk_dir = out / "chunks"
    manifest = {"design": design.to_dict(), "chunk_size": chunk_size, "lanes": lanes}
    manifest_path = out / _MANIFEST
    if resume and manifest_path.exists():
        old = json.loads(manifest_path.read_text())
        if old != json.loads(json.dumps(manifest)):  # tuples come back as lists
            raise ValueError(
                f"--resume: {str(out)!r} holds a different sweep (design, chunk "
                "size or lanes differ); use a new --out or drop --resume"
            )
    if rank == 0:
        if not resume and chunk_dir.exists() and any(chunk_dir.iterdir()):
            for stale in chunk_dir.glob("*.parquet"):
                stale.unlink()
        chunk_dir.mkdir(parents=True, exist_ok=True)
        _write_text(manifest_path, json.dumps(manifest, indent=1))
    _barrier("ipcjax-sweep-start")  # nobody computes before the folder is clean

    table = rollout_table(design)
    from tqdm import tqdm  # a text bar: no widget needed in a notebook

    bar = tqdm(total=len(table), unit="rollout", disable=quiet or rank > 0, smoothing=0.1)
    parts, names, g = [], [], 0
    for s_idx, spec, rows in _structures(design, table):
        for c_idx, start in enumerate(range(0, len(rows), chunk_size)):
            block = rows.iloc[start : start + chunk_size]
            name = f"s{s_idx:02d}-c{c_idx:06d}"
            names.append(name)
            mine, g = g % n_proc == rank, g + 1
            path = chunk_dir / f"{name}.parquet"
            if not mine:
                pass
            elif resume and path.exists():
                parts.append(pq.read_table(path).to_pandas())
            else:
                frame = _chunk(design, spec, block, devs, lanes)
                parts.append(_write_parquet(frame, path, {"chunk": name}))
                if on_chunk is not None:
                    on_chunk(name)
            bar.update(len(block))
    bar.close()
    _barrier("ipcjax-sweep-chunks")  # every chunk is on disk
    if rank > 0:
        return None
    if n_proc > 1:  # the other processes' chunks, from the shared folder
        parts = [pq.read_table(chunk_dir / f"{n}.parquet").to_pandas() for n in names]
    result = pd.concat(parts, ignore_index=True).sort_values("rollout", ignore_index=True)
    metadata = {
        "design": design.to_dict(),
        "versions": _versions(devs, n_proc),
        "chunk_size": chunk_size,
        "lanes": lanes,
    }
    result = _write_parquet(result, out / ROLLOUTS_FILE, metadata)
    if csv:
        tmp = out / "rollouts.csv.tmp"
        result.to_csv(tmp, index=False)
        os.replace(tmp, out / "rollouts.csv")
    return result


def _write_text(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)
