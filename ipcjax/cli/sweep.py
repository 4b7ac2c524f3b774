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
        help="devices of this process to shard over (default all: on CPU, one per core)",
    )
    p.add_argument("--csv", action="store_true", help="also write rollouts.csv")
    p.add_argument(
        "--distributed",
        action="store_true",
        help="one of several processes (jax.distributed.initialize: SLURM, cloud TPU and the "
        "usual environment variables are detected; or give the three options below); every "
        "process needs the same --out on a shared file system",
    )
    p.add_argument("--coordinator", metavar="HOST:PORT", help="with --distributed: process 0")
    p.add_argument("--num-processes", type=positive_int, help="with --distributed: how many")
    p.add_argument("--process-id", type=int, help="with --distributed: this one, 0 ... N-1")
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


def _initialize(args) -> None:
    """``jax.distributed.initialize`` before JAX's backend starts (gloo collectives on CPU,
    so that the processes can meet at a barrier)."""
    import jax

    given = [args.coordinator, args.num_processes, args.process_id]
    if any(v is not None for v in given) and not args.distributed:
        raise ValueError("--coordinator, --num-processes and --process-id need --distributed")
    if not args.distributed:
        return
    if any(v is not None for v in given) and not all(v is not None for v in given):
        raise ValueError(
            "--distributed: give all of --coordinator, --num-processes, --process-id, or none "
            "(to detect them from SLURM or the environment)"
        )
    if args.process_id is not None and not 0 <= args.process_id < args.num_processes:
        raise ValueError(
            f"--process-id {args.process_id}: must be in 0 ... {args.num_processes - 1}"
        )
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    kw = {}
    if args.coordinator:
        kw = {
            "coordinator_address": args.coordinator,
            "num_processes": args.num_processes,
            "process_id": args.process_id,
        }
    try:
        jax.distributed.initialize(**kw)
    except (RuntimeError, ValueError) as exc:
        raise ValueError(f"--distributed: could not start: {str(exc).splitlines()[0]}") from None


def run_sweep(args) -> int:
    import jax

    from ipcjax.report import write_report
    from ipcjax.sweep.design import load_design
    from ipcjax.sweep.engine import read_rollouts, run_sweep

    design = load_design(args.config)  # checked before anything is written
    _initialize(args)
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
    if jax.process_index() > 0:
        print(f"process {jax.process_index()}: chunks written to {out}/chunks; process 0 writes")
        return 0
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
