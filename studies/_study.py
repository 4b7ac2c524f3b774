"""Shared command line of the sweep studies: run a design, write the report, print it."""

from __future__ import annotations

import sys
import time

from ipcjax.cli._common import Parser, file_error, positive_int

# `import ipcjax` makes one XLA host device per core, so a sweep fills every core.


def run(description: str, name: str, make_design, argv=None) -> int:
    """``make_design(full: bool, args) -> SweepDesign``; returns an exit status."""
    parser = Parser(prog=name, description=description)
    parser.add_argument("--full", action="store_true", help="the large version")
    parser.add_argument(
        "--out",
        default=f"results/{name}",
        help="output folder (a rerun replaces the study's earlier results there)",
    )
    parser.add_argument(
        "--chunk-size",
        type=positive_int,
        default=None,
        help="rollouts per chunk: the unit of writing, and all an interruption can lose "
        "(default: devices x lane width, 2048 on two CPU cores)",
    )
    parser.add_argument(
        "--resume", action="store_true", help="continue an interrupted run: keep finished chunks"
    )
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    import pyarrow.parquet as pq

    from ipcjax.report import write_report
    from ipcjax.sweep.engine import run_sweep
    from ipcjax.sweep.interrupt import Interrupted
    from ipcjax.sweep.store import rollouts_dataset

    try:
        design = make_design(args.full, args)
        start = time.perf_counter()
        run_sweep(
            design,
            args.out,
            chunk_size=args.chunk_size,
            resume=args.resume,
            overwrite=not args.resume,  # a study's folder is its own: a rerun replaces it
            quiet=args.quiet,
            load=False,
        )
        print(write_report(args.out))
        path, meta = rollouts_dataset(args.out)
        n = pq.ParquetFile(path).metadata.num_rows
    except ValueError as exc:
        print(f"{name}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"{name}: error: {file_error(exc)}", file=sys.stderr)
        return 2
    except Interrupted as exc:
        exc.resume_hint = f"python {sys.argv[0]} {' '.join(argv or sys.argv[1:])} --resume"
        print(f"{name}: {exc}", file=sys.stderr)
        return exc.exit_status
    print(
        f"{n} rollouts in {time.perf_counter() - start:.1f} s on "
        f"{meta['versions']['devices']} {meta['versions']['platform']} device(s); "
        f"wrote {args.out}/ (rollouts.parquet, summary.csv/.md, figures/)"
    )
    return 0


def run_variants(description: str, name: str, variants, make_design, argv=None) -> int:
    """Run ``make_design(variant, full, args)`` for each variant into ``OUT/variant``
    (``OUT`` from ``--out``, default ``results/name``); stops at the first failing one."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parent = f"results/{name}"
    if "--out" in argv and argv.index("--out") + 1 < len(argv):
        i = argv.index("--out")
        parent = argv[i + 1]
        argv = argv[:i] + argv[i + 2 :]
    for variant in variants:
        status = run(
            description,
            f"{name}/{variant}",
            lambda full, args, v=variant: make_design(v, full, args),
            argv + ["--out", f"{parent}/{variant}"],
        )
        if status:
            return status
    return 0
