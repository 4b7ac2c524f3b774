"""Shared command line of the sweep studies: run a design, write the report, print it."""

from __future__ import annotations

import ipcjax.interrupt  # first: the imports below take seconds

ipcjax.interrupt.quit_while_importing()  # a signal meanwhile: one line, not a traceback

import sys
import time
from pathlib import Path

from ipcjax.cli._common import Parser, count, file_error, first_paragraph, path_text

# `import ipcjax` makes one XLA host device per core, so a sweep fills every core.


def _parser(doc: str, name: str, variants=()) -> Parser:
    where = (
        f"one subfolder per variant ({', '.join(variants)}); a rerun replaces them"
        if variants
        else "a rerun replaces the study's earlier results there"
    )
    parser = Parser(prog=f"python studies/{name}.py", description=first_paragraph(doc))
    parser.add_argument("--full", action="store_true", help="the large version")
    parser.add_argument(
        "--out", type=path_text, default=f"results/{name}", help=f"output folder ({where})"
    )
    parser.add_argument(
        "--chunk-size",
        type=count("chunk_size"),
        default=None,
        help="rollouts per chunk: the unit of writing, and all an interruption can lose "
        "(default: devices x lane width, 2048 on two CPU cores)",
    )
    parser.add_argument(
        "--resume", action="store_true", help="continue an interrupted run: keep finished chunks"
    )
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    return parser


def run(doc: str, name: str, make_design, argv=None) -> int:
    """``make_design(full: bool, args) -> SweepDesign``; returns an exit status."""
    args = _parser(doc, name).parse_args(argv)
    return _run_one(name, make_design, args, Path(args.out), argv)


def run_variants(doc: str, name: str, variants, make_design, argv=None) -> int:
    """Run ``make_design(variant, full, args)`` for each variant into ``OUT/variant``
    (``OUT`` from ``--out``, default ``results/name``); stops at the first failing one."""
    args = _parser(doc, name, variants).parse_args(argv)
    for variant in variants:
        status = _run_one(
            f"{name}/{variant}",
            lambda full, a, v=variant: make_design(v, full, a),
            args,
            Path(args.out) / variant,
            argv,
        )
        if status:
            return status
    return 0


def _run_one(name: str, make_design, args, out: Path, argv) -> int:
    import pyarrow.parquet as pq

    from ipcjax.interrupt import Interrupted, report_and_exit, terminate_like_ctrl_c
    from ipcjax.report import write_report
    from ipcjax.sweep.engine import run_sweep
    from ipcjax.sweep.store import rollouts_dataset

    terminate_like_ctrl_c()
    try:
        design = make_design(args.full, args)
        start = time.perf_counter()
        run_sweep(
            design,
            out,
            chunk_size=args.chunk_size,
            resume=args.resume,
            overwrite=not args.resume,  # a study's folder is its own: a rerun replaces it
            quiet=args.quiet,
            load=False,
        )
        print(write_report(out))
        path, meta = rollouts_dataset(out)
        n = pq.ParquetFile(path).metadata.num_rows
    except ValueError as exc:
        print(f"{name}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"{name}: error: {file_error(exc)}", file=sys.stderr)
        return 2
    except Interrupted as exc:
        again = [a for a in (sys.argv[1:] if argv is None else argv) if a != "--resume"]
        exc.resume_hint = f"python {sys.argv[0]} {' '.join(again + ['--resume'])}"
        exc.done_hint = (
            f"rollouts.parquet is complete; make the report with: ipcjax summarize {out}"
        )
        return report_and_exit(exc, name)
    except KeyboardInterrupt as exc:  # SIGTERM too (terminate_like_ctrl_c)
        return report_and_exit(exc, name)
    print(
        f"{n} rollouts in {time.perf_counter() - start:.1f} s on "
        f"{meta['versions']['devices']} {meta['versions']['platform']} device(s); "
        f"wrote {out}/ (rollouts.parquet, summary.csv/.md, figures/)"
    )
    return 0
