"""A sweep's folder on disk: chunk files, the manifest, the final table, and reading it.

``OUT/chunks/NAME.parquet`` holds each finished chunk (written atomically: a reader sees
nothing or the whole file); ``OUT/manifest.json`` the design, chunk size and lane width;
``OUT/rollouts.parquet`` the final table, streamed from the chunks in rollout order
(:func:`write_final`) with the design and software versions in its Parquet metadata. A
folder holding one sweep is never mixed with another (:func:`prepare_folder`).
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from ipcjax.errors import BadInput

__all__ = [
    "ROLLOUTS_FILE",
    "MANIFEST_FILE",
    "SWEEP_OUTPUTS",
    "write_parquet",
    "write_text",
    "write_final",
    "read_chunk",
    "rollouts_dataset",
    "read_rollouts",
    "check_folder",
    "prepare_folder",
]

ROLLOUTS_FILE = "rollouts.parquet"
MANIFEST_FILE = "manifest.json"


def write_parquet(df: pd.DataFrame, path: Path, metadata: dict) -> pd.DataFrame:
    """Write ``df`` atomically; return it as it reads back (the types on disk)."""
    table = pa.Table.from_pandas(df, preserve_index=False)
    meta = dict(table.schema.metadata or {})
    meta[b"ipcjax"] = json.dumps(metadata).encode()
    tmp = path.with_name(path.name + ".tmp")
    pq.write_table(table.replace_schema_metadata(meta), tmp)
    os.replace(tmp, path)  # atomic: a reader sees the old file or the whole new one
    return table.to_pandas()


# What every ipcjax table has had; a metric column a table lacks (an older ipcjax, or a
# metric declared since) is n/a in its summaries, and the summary says so.
REQUIRED_COLUMNS = ("rollout", "controller", "seed", "failed", "failure_time")


def rollouts_dataset(out: str | Path) -> tuple[Path, dict]:
    """``(path, metadata)`` of a finished sweep's table, checked without reading its rows:
    a Parquet file written by ipcjax, with every column the summaries use."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise BadInput(f"{str(out)!r}: is a file; give the sweep's output folder")
    path = out / ROLLOUTS_FILE
    if not path.exists():
        raise BadInput(f"{str(path)!r}: no such file (run the sweep first)")
    try:
        schema = pq.read_schema(path)
    except (pa.ArrowException, OSError) as exc:
        raise BadInput(
            f"{str(path)!r}: not a readable Parquet file ({str(exc).splitlines()[0][:120]}); "
            "run the sweep again"
        ) from None
    raw = (schema.metadata or {}).get(b"ipcjax")
    if raw is None:
        raise BadInput(
            f"{str(path)!r}: not written by ipcjax (no ipcjax metadata: design, versions)"
        )
    try:
        meta = json.loads(raw)
        axes = [a["name"] for a in meta["design"]["axes"]]
    except (ValueError, KeyError, TypeError):
        raise BadInput(f"{str(path)!r}: damaged ipcjax metadata; run the sweep again") from None
    missing = [c for c in (*REQUIRED_COLUMNS, *axes) if c not in schema.names]
    if missing:
        raise BadInput(
            f"{str(path)!r}: column {missing[0]!r} is missing; this is not a complete ipcjax "
            "rollouts table"
        )
    return path, meta


def read_rollouts(out: str | Path) -> tuple[pd.DataFrame, dict]:
    """The rollouts table of a finished sweep and its metadata (design, versions)."""
    path, meta = rollouts_dataset(out)
    try:
        return pq.read_table(path).to_pandas(), meta
    except (pa.ArrowException, OSError) as exc:
        raise BadInput(
            f"{str(path)!r}: unreadable ({str(exc).splitlines()[0][:120]}); run the sweep again"
        ) from None


# What a sweep writes into its folder; --overwrite removes exactly these.
SWEEP_OUTPUTS = (
    "chunks",
    MANIFEST_FILE,
    ROLLOUTS_FILE,
    "rollouts.csv",
    "summary.csv",
    "summary.md",
    "worst.csv",
    "margins.csv",
    "figures",
)


def _holds_sweep(out: Path) -> bool:
    return any((out / name).exists() for name in (MANIFEST_FILE, ROLLOUTS_FILE, "chunks"))


def check_folder(out: Path, *, resume: bool, overwrite: bool) -> None:
    """Refuse to mix two sweeps in one folder: an existing sweep is kept only with
    ``resume``, replaced only with ``overwrite``. Writes nothing."""
    if out.exists() and not out.is_dir():
        raise BadInput(f"out {str(out)!r}: is a file, not a folder; choose another --out")
    if resume and overwrite:
        raise BadInput("resume and overwrite: choose one (continue the sweep, or replace it)")
    if _holds_sweep(out) and not (resume or overwrite):
        raise BadInput(
            f"out {str(out)!r}: holds a sweep already; add --resume to continue it, "
            "--overwrite to replace it, or choose another --out"
        )


def prepare_folder(out: Path, *, resume: bool, overwrite: bool) -> None:
    """:func:`check_folder`, then, with ``overwrite``, remove the old sweep's outputs."""
    check_folder(out, resume=resume, overwrite=overwrite)
    if not _holds_sweep(out) or resume:
        return
    import shutil

    for name in SWEEP_OUTPUTS:
        path = out / name
        if path.is_dir():
            shutil.rmtree(path)
        elif path.exists():
            path.unlink()


def read_chunk(path: Path, block: pd.DataFrame) -> pa.Table | None:
    """A finished chunk's table, or ``None`` (with a note) when it is unreadable or does not
    hold the rows it should: then it is computed again."""
    try:
        table = pq.read_table(path)
        ids = table.column("rollout").to_numpy()
        if len(ids) == len(block) and np.array_equal(ids, block.rollout.to_numpy()):
            return table
        why = "it holds other rows"
    except (pa.ArrowException, OSError, KeyError) as exc:
        why = str(exc).splitlines()[0][:120]
    print(f"ipcjax: chunk {path.name} is unreadable ({why}): computing it again", file=sys.stderr)
    return None


def _unified_schema(paths: list[Path]) -> pa.Schema:
    """The schema of the whole table: what ``pd.concat`` of every chunk would give, read
    from one row of each chunk (a column empty in one chunk and not in another, such as an
    option that only some controllers take, gets the type of the filled one)."""
    # one batch of one row per file: no chunk is read whole twice
    first_rows = [next(pq.ParquetFile(p).iter_batches(batch_size=1)).to_pandas() for p in paths]
    proto = pd.concat(first_rows, ignore_index=True)
    return pa.Table.from_pandas(proto, preserve_index=False).schema


def write_final(paths: list[Path], out_file: Path, metadata: dict) -> int:
    """Stream the chunks, in rollout order, into one Parquet file (atomically): memory is
    one chunk, whatever the number of rollouts. Returns the number of rows."""
    schema = _unified_schema(paths)
    meta = dict(schema.metadata or {})
    meta[b"ipcjax"] = json.dumps(metadata).encode()
    schema = schema.with_metadata(meta)
    tmp = out_file.with_name(out_file.name + ".tmp")
    rows, last = 0, -1
    with pq.ParquetWriter(tmp, schema) as writer:
        for path in paths:
            table = pq.read_table(path).select(schema.names).cast(schema)
            ids = table.column("rollout").to_numpy()
            if len(ids) and ids[0] <= last:  # chunks are contiguous runs of rollout ids
                raise RuntimeError(f"chunk {path.name}: rollouts out of order")
            last = ids[-1] if len(ids) else last
            writer.write_table(table)
            rows += len(ids)
    os.replace(tmp, out_file)  # atomic: a reader sees the old file or the whole new one
    return rows


def write_text(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)
