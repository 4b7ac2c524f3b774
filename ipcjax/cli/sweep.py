"""``ipcjax sweep`` and ``ipcjax summarize``: Monte Carlo sweeps from a TOML design."""

from __future__ import annotations

import os
import shlex
import sys
from pathlib import Path

from ipcjax.cli._common import path_text, positive_int

__all__ = ["add_parsers", "check_output_folder", "CONFIRM_ROLLOUTS"]

# Designs larger than this need --yes: a typo in n_points should not start a day's run.
CONFIRM_ROLLOUTS = 10**6
# Rough closed-loop steps/s per CPU device for the estimate printed before a sweep starts
# (ELM-HNFTSM, the slowest structure, 4.5-6 M measured; benchmarks/RESULTS.md).
_STEPS_PER_S = {"cpu": 4e6}
# Seconds to compile one structure (2-3 s measured for ELM-HNFTSM, more under load).
_COMPILE_S = 3.0


def add_parsers(sub) -> None:
    p = sub.add_parser(
        "sweep",
        help="run a Monte Carlo sweep described by a TOML file",
        description="Run a Monte Carlo sweep described by a TOML design (see examples/). "
        "Axes may name any parameter: mass_scale, shock_amplitude, gains.eta, plant.L ... "
        "Everything is checked before anything is written; Ctrl-C stops after the chunk in "
        "flight and prints the --resume command.",
    )
    p.add_argument("config", help="design file (TOML), see examples/")
    p.add_argument(
        "--out", type=path_text, default=None, help="output folder (default results/<config name>)"
    )
    p.add_argument(
        "--resume", action="store_true", help="continue the sweep in --out: keep finished chunks"
    )
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="replace a sweep already in --out (its tables, chunks and figures are removed)",
    )
    p.add_argument(
        "--chunk-size",
        type=positive_int,
        default=None,
        help="rollouts per chunk: the unit of writing, and all an interruption can lose "
        "(default: devices x lane width, 2048 on two CPU cores)",
    )
    p.add_argument(
        "--devices",
        type=positive_int,
        default=None,
        help="devices of this process to shard over (default all: on CPU, one per core)",
    )
    p.add_argument("--csv", action="store_true", help="also write rollouts.csv")
    p.add_argument(
        "--yes",
        action="store_true",
        help=f"start a design of more than {CONFIRM_ROLLOUTS:,} rollouts without asking",
    )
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
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar, no estimate")
    p.set_defaults(func=run_sweep)
    s = sub.add_parser(
        "summarize",
        help="rebuild tables and figures of a finished sweep",
        description="Rebuild summary.csv/.md, worst.csv, margins.csv and figures/ of a "
        "finished sweep from its rollouts.parquet alone.",
    )
    s.add_argument("dir", help="the --out folder of `ipcjax sweep` (holds rollouts.parquet)")
    s.set_defaults(func=run_summarize)


def _initialize(args) -> None:
    """``jax.distributed.initialize`` before JAX's backend starts (gloo collectives on CPU,
    so that the processes can meet at a barrier)."""
    import jax

    from ipcjax.errors import BadInput

    given = [args.coordinator, args.num_processes, args.process_id]
    if any(v is not None for v in given) and not args.distributed:
        raise BadInput("--coordinator, --num-processes and --process-id need --distributed")
    if not args.distributed:
        return
    if any(v is not None for v in given) and not all(v is not None for v in given):
        raise BadInput(
            "--distributed: give all of --coordinator, --num-processes, --process-id, or none "
            "(to detect them from SLURM or the environment)"
        )
    if args.process_id is not None and not 0 <= args.process_id < args.num_processes:
        raise BadInput(f"--process-id {args.process_id}: must be in 0 ... {args.num_processes - 1}")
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
        raise BadInput(f"--distributed: could not start: {str(exc).splitlines()[0]}") from None


def check_output_folder(path: Path, flag: str) -> None:
    """Refuse, before any work, an output path that cannot be written: a file where a
    folder should be, or a read-only folder."""
    from ipcjax.errors import BadInput

    existing = path
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        raise BadInput(f"{flag} {path}: {str(existing)!r} is a file, not a folder")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise BadInput(f"{flag} {path}: {str(existing)!r} is not writable (read-only?)")


def _estimate(design, devices) -> str:
    """``N rollouts x n samples = S closed-loop steps; about t s on D devices``: compiling
    each structure, then every lane block (a chunk is padded to ``devices x lanes``)."""
    import math

    from ipcjax.sim.batch import default_lanes
    from ipcjax.sim.params import n_steps_for

    n_steps = n_steps_for(design.T, design.dt)
    n_rollouts = design.n_rollouts()
    steps = n_rollouts * n_steps
    head = f"{n_rollouts:,} rollouts x {n_steps:,} samples = {steps:.3g} closed-loop steps"
    rate = _STEPS_PER_S.get(devices[0].platform)
    if rate is None:
        return head
    width = len(devices) * default_lanes(devices[0].platform)
    padded = sum(math.ceil(n / width) * width for n in design.rollouts_per_structure())
    s = _COMPILE_S * len(design.structures()) + padded * n_steps / (rate * len(devices))
    if s < 120:
        when = f"about {s:.0f} s"
    else:
        when = f"about {s / 60:.0f} min" if s < 7200 else f"about {s / 3600:.1f} h"
    return f"{head}; {when} on {len(devices)} {devices[0].platform} device(s)"


def _resume_command(args, out: Path) -> str:
    words = ["ipcjax", "sweep", args.config, "--out", str(out), "--resume"]
    if args.chunk_size:
        words += ["--chunk-size", str(args.chunk_size)]
    if args.devices:
        words += ["--devices", str(args.devices)]
    return shlex.join(words)


def run_sweep(args) -> int:
    import jax

    from ipcjax.errors import BadInput
    from ipcjax.interrupt import Interrupted
    from ipcjax.report import write_report
    from ipcjax.sweep.design import load_design, sobol_warning
    from ipcjax.sweep.engine import check_size, run_sweep

    design = load_design(args.config)
    out = Path(args.out or Path("results") / Path(args.config).stem)
    check_output_folder(out, "--out")
    _initialize(args)
    n = check_size(design)  # from the counts alone: milliseconds for any size
    if n > CONFIRM_ROLLOUTS and not args.yes:
        devs = jax.local_devices()[: args.devices] if args.devices else jax.local_devices()
        raise BadInput(
            f"{_estimate(design, devs)}: more than {CONFIRM_ROLLOUTS:,} rollouts; "
            "add --yes to start"
        )

    def announce(n: int, n_steps: int, devs) -> None:
        """After every row is checked, before anything is written."""
        if not args.quiet and jax.process_index() == 0:
            print(f"sweep: {_estimate(design, devs)}", file=sys.stderr)
        warning = sobol_warning(design)
        if warning:
            print(f"ipcjax: warning: {warning}", file=sys.stderr)

    try:
        run_sweep(
            design,
            out,
            chunk_size=args.chunk_size,
            devices=args.devices,
            resume=args.resume,
            overwrite=args.overwrite,
            quiet=args.quiet,
            csv=args.csv,
            load=False,
            on_start=announce,
        )
    except Interrupted as exc:
        exc.resume_hint = _resume_command(args, out)
        summarize = shlex.join(["ipcjax", "summarize", str(out)])
        exc.done_hint = f"rollouts.parquet is complete; make the report with: {summarize}"
        raise
    if jax.process_index() > 0:
        print(f"process {jax.process_index()}: chunks written to {out}/chunks; process 0 writes")
        return 0
    print(write_report(out))
    print(f"wrote {out}")
    return 0


def run_summarize(args) -> int:
    from ipcjax.report import write_report

    print(write_report(args.dir))
    return 0
