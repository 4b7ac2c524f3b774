"""Run a :class:`~ipcjax.sweep.design.SweepDesign`: chunked, sharded, resumable.

The engine does what an engine does -- chunks, devices, processes, resume and the files --
around the population evaluator (:mod:`ipcjax.sweep.population`), which computes each
chunk: per controller structure two compiled programs (:func:`ipcjax.sim.batch.lane_runner`),
``shard_map`` over the devices of a 1-D mesh, each device running its share. A chunk
of rows is padded to a multiple of ``devices x lanes`` and its metrics are written to
``OUT/chunks/`` as soon as they are back (the folder's files: :mod:`ipcjax.sweep.store`),
so an interruption loses at most the chunk in flight; ``resume=True`` skips the chunks
already on disk. The final table ``OUT/rollouts.parquet`` is streamed from the chunks.
Because every device runs the same lane-block program, a rollout's numbers do not depend
on the chunk size or the number of devices.
"""

from __future__ import annotations

import json
import os
import platform
import sys
from collections.abc import Callable
from pathlib import Path

import jax
import pandas as pd
import pyarrow.parquet as pq

from ipcjax import __version__
from ipcjax.errors import BadInput
from ipcjax.interrupt import (
    Interrupted,
    deferred_interrupts,
    raise_if_interrupted,
    wait_for,
)
from ipcjax.sweep.design import SweepDesign, rollout_table
from ipcjax.sweep.population import (  # the evaluator the engine adds files around
    check_points,
    check_sizes,
    chunk_runner,
    dispatch,
    evaluate,
    evaluate_points,
    frame,
    local_devices,
    params_for_rows,
    structures,
    sweep_lanes,
)
from ipcjax.sweep.store import (
    MANIFEST_FILE,
    ROLLOUTS_FILE,
    check_folder,
    prepare_folder,
    read_chunk,
    read_rollouts,
    write_final,
    write_parquet,
    write_text,
)

__all__ = [
    "run_sweep",
    "evaluate",
    "evaluate_points",
    "read_rollouts",
    "check_design",
    "check_size",
    "check_points",
    "prepare_folder",
    "chunk_runner",
    "params_for_rows",
    "ROLLOUTS_FILE",
]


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


def _barrier(name: str) -> None:
    """Wait for every process of a multi-process run (a JAX multihost barrier)."""
    if jax.process_count() > 1:
        from jax.experimental import multihost_utils

        multihost_utils.sync_global_devices(name)


# Closed-loop steps per sweep above which a design is a typo, not an experiment: 10^13 is
# about a month at the ~5 M steps/s of two CPU cores.
MAX_SWEEP_STEPS = 10**13
_CHECK_ROWS = 65_536  # rows validated per block (bounded memory for any design size)


def check_design(design: SweepDesign) -> int:
    """Check everything a sweep of ``design`` will use, before anything is written: the
    horizon (a whole number of samples), the total work, and every row's parameters
    (ranges, initial state inside the failure limits). Returns the number of rollouts."""
    return len(_checked_table(design))


# Memory of one row of the design's table while it is built and checked (measured: 257
# bytes per row in the finished table, 1.1 M rows of two controllers; twice that for the
# copies pandas makes on the way).
_ROW_BYTES = 600


def _memory_bytes() -> int | None:
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):  # not POSIX: no check
        return None


def check_size(design: SweepDesign) -> int:
    """The limits on a design's work, checked from its counts alone (before any row is
    built): total closed-loop steps, and memory for the row table. Returns the number of
    rollouts."""
    n_steps = design.n_steps
    n = design.n_rollouts()
    if n * n_steps > MAX_SWEEP_STEPS:
        raise BadInput(
            f"{n:,} rollouts x {n_steps:,} samples = {n * n_steps:.3g} "
            f"closed-loop steps: at most {MAX_SWEEP_STEPS:.0e} per sweep (weeks of compute); "
            "shorten T or use fewer points or seeds"
        )
    memory = _memory_bytes()
    if memory is not None and n * _ROW_BYTES > memory / 2:
        raise BadInput(
            f"{n:,} rollouts: the design's row table needs about "
            f"{n * _ROW_BYTES / 2**30:.1f} GiB, more than half of this machine's "
            f"{memory / 2**30:.0f} GiB; use fewer points or seeds, or split the design into "
            "several (first_seed sets where each one's seeds start)"
        )
    return n


def _checked_table(design: SweepDesign) -> pd.DataFrame:
    """:func:`check_design`, returning the design's row table."""
    check_size(design)
    table = rollout_table(design)
    for _, spec, rows in structures(design, table):
        for start in range(0, len(rows), _CHECK_ROWS):
            params_for_rows(design, spec, rows.iloc[start : start + _CHECK_ROWS])
    return table


class _Progress:
    """The progress bar of a sweep, which is truthful while it compiles.

    The first chunk of each structure compiles its programs first (seconds, more than
    the chunk itself on a small sweep). Until the first computed chunk is back the line
    says ``compiling ...``, not a bar at 0 % whose rate, and so its time left, counts
    the compilation as work; the bar then starts from the rows already done, and its
    rate (hence its ETA) comes from the chunks after that one."""

    def __init__(self, total: int, disable: bool):
        self.total, self.disable = total, disable
        self.done, self.bar, self.waiting = 0, None, False

    def computing(self, spec, first_of_structure: bool) -> None:
        if self.disable:
            return
        if self.bar is None and not self.waiting:
            self.waiting = True
            print(
                f"sweep: compiling {spec.label} and running its first chunk ...",
                file=sys.stderr,
                flush=True,
            )
        elif self.bar is not None and first_of_structure:
            self.bar.set_postfix_str(f"compiling {spec.label}", refresh=True)

    def update(self, n: int) -> None:
        self.done += n
        if self.disable:
            return
        if self.bar is None:
            if not self.waiting:  # rows found on disk (resume): nothing compiled yet
                return
            from tqdm import tqdm  # a text bar: no widget needed in a notebook

            self.bar = tqdm(total=self.total, initial=self.done, unit="rollout", smoothing=0.1)
            return
        if self.bar.postfix:
            self.bar.set_postfix_str("", refresh=False)
        self.bar.update(n)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def run_sweep(
    design: SweepDesign,
    out: str | Path,
    *,
    chunk_size: int | None = None,
    devices: int | None = None,
    lanes: int | None = None,
    resume: bool = False,
    overwrite: bool = False,
    quiet: bool = False,
    csv: bool = False,
    load: bool = True,
    on_chunk: Callable[[str], None] | None = None,
    on_start: Callable[[int, int, list], None] | None = None,
) -> pd.DataFrame | None:
    """Run every rollout of ``design`` and return the tidy table (one row per rollout).

    Everything is checked (:func:`check_design`) before the folder is touched. Each chunk is
    written to ``out/chunks/`` as soon as it is computed, and the final
    ``out/rollouts.parquet`` is streamed from them, so memory does not grow with the number
    of rollouts (beyond the row table of the design). Ctrl-C or SIGTERM stops the sweep
    within seconds with :class:`~ipcjax.interrupt.Interrupted` (the chunk in flight
    is kept if it ends within ``GRACE_S`` of the signal, else given up); the
    chunks on disk stay valid and ``resume=True`` continues from them (an unreadable chunk
    is computed again, with a note).

    In a multi-process run (``jax.distributed.initialize`` called before, every process
    given the same ``out`` on a shared file system) each process computes every
    ``process_count``-th chunk on its own devices and writes it to ``out/chunks/``;
    process 0 then waits for all of them (a multihost barrier), writes the final table and
    returns it, the others return ``None``. A rollout's numbers do not depend on which
    process, device or chunk ran it.

    Args:
        design: the experiment.
        out: output folder (``chunks/``, ``manifest.json``, ``rollouts.parquet``).
        chunk_size: rollouts per chunk (>= 1): the unit of writing and of loss on interrupt
            (default: one lane block per device, ``devices x lanes``; a smaller chunk is
            padded to that anyway).
        devices: how many of this process's devices to shard over (default all).
        lanes: lane-block width (see :mod:`ipcjax.sim.batch`; default per platform,
            :data:`SWEEP_LANES`).
        resume: keep the chunks already in ``out`` (the design must be the same).
        overwrite: replace a sweep already in ``out`` (without it, and without ``resume``,
            such a folder is refused).
        quiet: no progress bar.
        csv: also write ``rollouts.csv``.
        load: return the table (read back from ``rollouts.parquet``); ``False`` returns
            ``None`` and keeps memory bounded for any size.
        on_chunk: called with each chunk's name after it is computed (tests, logging).
        on_start: called with ``(rollouts, samples per rollout, devices)`` once the design
            is checked and before the folder is touched (to announce the run, or refuse
            it by raising).
    """
    devs = local_devices(devices)
    lanes = sweep_lanes(devs) if lanes is None else lanes
    chunk_size = len(devs) * lanes if chunk_size is None else chunk_size
    check_sizes(chunk_size, lanes)
    table = _checked_table(design)
    total = len(table)
    out = Path(out)
    rank, n_proc = jax.process_index(), jax.process_count()
    if rank == 0:  # the others would see process 0's new folder as "a sweep already"
        check_folder(out, resume=resume, overwrite=overwrite)  # before the announcement
    chunk_dir = out / "chunks"
    manifest = {"design": design.to_dict(), "chunk_size": chunk_size, "lanes": lanes}
    manifest_path = out / MANIFEST_FILE
    if resume and manifest_path.exists():
        old = json.loads(manifest_path.read_text())
        # a key an older version did not write had its default then: the same sweep
        defaults = json.loads(json.dumps(SweepDesign().to_dict()))
        if isinstance(old.get("design"), dict):
            old["design"] = {**defaults, **old["design"]}
        if old != json.loads(json.dumps(manifest)):  # tuples come back as lists
            raise BadInput(
                f"--resume: {str(out)!r} holds a different sweep (design, chunk "
                "size or lanes differ); use a new --out, or --overwrite instead of --resume "
                "to replace it"
            )
    if on_start is not None:
        on_start(total, design.n_steps, devs)
    if rank == 0:
        prepare_folder(out, resume=resume, overwrite=overwrite)
        chunk_dir.mkdir(parents=True, exist_ok=True)
        write_text(manifest_path, json.dumps(manifest, indent=1))
    _barrier("ipcjax-sweep-start")  # nobody computes before the folder is clean

    progress = _Progress(total, disable=quiet or rank > 0)
    paths, g, saved = [], 0, 0
    with deferred_interrupts() as flag:
        try:  # the bar ends its line first, so that a message starts on its own
            for s_idx, spec, rows in structures(design, table):
                for c_idx, start in enumerate(range(0, len(rows), chunk_size)):
                    block = rows.iloc[start : start + chunk_size]
                    path = chunk_dir / f"s{s_idx:02d}-c{c_idx:06d}.parquet"
                    paths.append(path)
                    mine, g = g % n_proc == rank, g + 1
                    done = resume and path.exists() and read_chunk(path, block) is not None
                    if mine and not done:
                        progress.computing(spec, first_of_structure=c_idx == 0)
                        m = dispatch(design, spec, block, devs, lanes)
                        if not wait_for(m, flag):  # a signal, and the chunk is still running
                            raise Interrupted(
                                flag.signum, saved, total, chunk_dir, lost=len(block),
                                in_flight=True,
                            )  # fmt: skip
                        write_parquet(frame(design, block, m), path, {"chunk": path.stem})
                        if on_chunk is not None:
                            on_chunk(path.stem)
                    saved += len(block) if mine else 0
                    progress.update(len(block))
                    raise_if_interrupted(flag, saved, total, chunk_dir)
        except BadInput:  # refused at its first trace (a plugin's shapes): leave no husk
            if rank == 0 and not resume and not any(chunk_dir.iterdir()):
                manifest_path.unlink(missing_ok=True)
                chunk_dir.rmdir()
                if not any(out.iterdir()):
                    out.rmdir()
            raise
        finally:
            progress.close()
        _barrier("ipcjax-sweep-chunks")  # every chunk is on disk
        if rank > 0:
            return None
        metadata = {
            "design": design.to_dict(),
            "versions": _versions(devs, n_proc),
            "chunk_size": chunk_size,
            "lanes": lanes,
        }
        write_final(paths, out / ROLLOUTS_FILE, metadata)
        if csv:
            tmp = out / "rollouts.csv.tmp"
            first = True
            for batch in pq.ParquetFile(out / ROLLOUTS_FILE).iter_batches(batch_size=65_536):
                rows = batch.to_pandas()
                rows.to_csv(tmp, index=False, header=first, mode="w" if first else "a")
                first = False
            os.replace(tmp, out / "rollouts.csv")
        # A signal while the final table was written: it is complete, but say so and stop.
        raise_if_interrupted(flag, total, total, out, done_hint=f"{ROLLOUTS_FILE} is complete")
    return read_rollouts(out)[0] if load else None
