"""Shared command line of the sweep studies: run a design, write the report, print it."""

from __future__ import annotations

import argparse
import sys
import time

# `import ipcjax` makes one XLA host device per core, so a sweep fills every core.


def run(description: str, name: str, make_design, argv=None) -> int:
    """``make_design(full: bool, args) -> SweepDesign``; returns an exit status."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--full", action="store_true", help="the large version")
    parser.add_argument("--out", default=f"results/{name}")
    parser.add_argument("--chunk-size", type=int, default=1024)
    parser.add_argument("--resume", action="store_true", help="keep finished chunks")
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    from ipcjax.report import write_report
    from ipcjax.sweep.engine import read_rollouts, run_sweep

    try:
        design = make_design(args.full, args)
        start = time.perf_counter()
        run_sweep(
            design, args.out, chunk_size=args.chunk_size, resume=args.resume, quiet=args.quiet
        )
        df, meta = read_rollouts(args.out)
        print(write_report(df, meta, args.out))
    except ValueError as exc:
        print(f"{name}: error: {exc}", file=sys.stderr)
        return 2
    print(
        f"{len(df)} rollouts in {time.perf_counter() - start:.1f} s on "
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
