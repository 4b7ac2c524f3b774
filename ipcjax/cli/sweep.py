"""``ipcjax sweep`` and ``ipcjax summarize``: Monte Carlo sweeps from a TOML design."""

from __future__ import annotations

from pathlib import Path

from ipcjax.cli._common import positive_int

__all__ = ["add_parsers"]


def add_parsers(sub) -> None:
    p = sub.add_parser(
        "sweep",
        help="run a Monte Carlo sweep described by a TOML file",
        description="Run a Monte Carlo sweep described by a TOML design (see examples/). "
        "Axes may name any parameter: mass_scale, shock_amplitude, gains.eta, plant.L ...",
    )
    p.add_argument("config", help="design file (TOML), see examples/")
    p.add_argument("--out", default=None, help="output folder (default results/<config name>)")
    p.add_argument("--resume", action="store_true", help="keep finished chunks in --out")
    p.add_argument(
        "--chunk-size",
        type=positive_int,
        default=1024,
        help="rollouts per chunk: the unit of writing, and all an interruption can lose",
    )
    p.add_argument(
        "--devices",
        type=positive_int,
        default=None,
        help="devices to shard over (default all; on CPU this also sets "
        "XLA_FLAGS=--xla_force_host_platform_device_count=N)",
    )
    p.add_argument("--csv", action="store_true", help="also write rollouts.csv")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run_sweep)
    s = sub.add_parser(
        "summarize",
        help="rebuild tables and figures of a finished sweep",
        description="Rebuild summary.csv/.md, worst.csv, margins.csv and figures/ of a "
        "finished sweep from its rollouts.parquet alone.",
    )
    s.add_argument("dir", help="the sweep's output folder (holds rollouts.parquet)")
    s.set_defaults(func=run_summarize)


def run_sweep(args) -> int:
    from ipcjax.report import write_report
    from ipcjax.sweep.design import load_design
    from ipcjax.sweep.engine import read_rollouts, run_sweep

    design = load_design(args.config)  # checked before anything is written
    out = Path(args.out or Path("results") / Path(args.config).stem)
    run_sweep(
        design,
        out,
        chunk_size=args.chunk_size,
        devices=args.devices,
        resume=args.resume,
        quiet=args.quiet,
        csv=args.csv,
    )
    df, meta = read_rollouts(out)
    print(write_report(df, meta, out))
    print(f"wrote {out}")
    return 0


def run_summarize(args) -> int:
    from ipcjax.report import write_report
    from ipcjax.sweep.engine import read_rollouts

    df, meta = read_rollouts(args.dir)
    print(write_report(df, meta, args.dir))
    return 0
