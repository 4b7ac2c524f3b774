"""``ipcjax sweep`` and ``ipcjax summarize``: Monte Carlo sweeps from a TOML design."""

from __future__ import annotations

import os
import shlex
import sys
from pathlib import Path

from ipcjax.cli._common import count, number, path_text, positive_int

__all__ = ["add_parsers", "check_output_folder", "coordinator", "CONFIRM_ROLLOUTS"]

# Designs larger than this need --yes: a typo in n_points should not start a day's run.
CONFIRM_ROLLOUTS = 10**6
# Rough closed-loop steps/s per CPU device for the estimate printed before a sweep starts
# (ELM-HNFTSM, the slowest structure, 4.5-6 M measured; benchmarks/RESULTS.md).
_STEPS_PER_S = {"cpu": 4e6}
# Seconds to compile one structure (2-3 s measured for ELM-HNFTSM, more under load).
_COMPILE_S = 3.0
# Seconds each chunk costs besides its closed-loop steps: building and checking its
# parameters, dispatching it, writing its Parquet file.
_CHUNK_S = 0.05
# How long a process of a distributed run waits for the others by default, s, and at most
# (a day: processes of one job start minutes apart at worst; beyond that it is a wrong
# address, not a slow queue).
CONNECT_TIMEOUT_S = 60.0
MAX_CONNECT_TIMEOUT_S = 86_400.0
# Where `ipcjax sweep X.toml` writes by default: results/sweep/X. The studies write
# results/<study>, and an example shares its study's name (mass_sweep).
DEFAULT_ROOT = Path("results") / "sweep"


def coordinator(text: str) -> str:
    """``HOST:PORT`` (``[::1]:PORT`` for an IPv6 address), the port in 1 ... 65535."""
    import argparse

    host, sep, port = text.rpartition(":")
    if not sep or not host.strip("[]") or not port.isdigit() or not 1 <= int(port) <= 65535:
        raise argparse.ArgumentTypeError(
            f"{text!r}: must be HOST:PORT with a port in 1 ... 65535 (e.g. node01:12345)"
        )
    return text


def connect_timeout(text: str) -> float:
    import argparse

    value = number(text)
    if not 1.0 <= value <= MAX_CONNECT_TIMEOUT_S:
        raise argparse.ArgumentTypeError(f"{text}: must be in 1 ... {MAX_CONNECT_TIMEOUT_S:.0f} s")
    return value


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
        "--out",
        type=path_text,
        default=None,
        help="output folder (default results/sweep/<config name>: apart from the studies' "
        "results/<study>, so that a study and the example of the same name both run)",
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
        type=count("chunk_size"),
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
    p.add_argument(
        "--coordinator",
        metavar="HOST:PORT",
        type=coordinator,
        help="with --distributed: process 0",
    )
    p.add_argument(
        "--num-processes", type=count("num_processes"), help="with --distributed: how many"
    )
    p.add_argument("--process-id", type=int, help="with --distributed: this one, 0 ... N-1")
    p.add_argument(
        "--connect-timeout",
        type=connect_timeout,
        default=None,
        metavar="S",
        help="with --distributed: how long to wait for the other processes, s "
        f"(default {CONNECT_TIMEOUT_S:g}; 1 ... {MAX_CONNECT_TIMEOUT_S:.0f})",
    )
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar, no estimate")
    p.set_defaults(func=run_sweep)
    s = sub.add_parser(
        "summarize",
        help="rebuild tables and figures of a finished sweep",
        description="Rebuild summary.csv/.md, worst.csv, margins.csv and figures/ of a "
        "finished sweep from its rollouts.parquet alone.",
    )
    s.add_argument(
        "dir", type=path_text, help="the --out folder of `ipcjax sweep` (holds rollouts.parquet)"
    )
    s.set_defaults(func=run_summarize)


def _initialize(args) -> None:
    """``jax.distributed.initialize`` before JAX's backend starts (gloo collectives on CPU,
    so that the processes can meet at a barrier).

    It waits for every process, up to ``--connect-timeout`` seconds. It runs on a
    thread of its own: the call blocks in C++ (a connection to an address where nobody
    listens waits until its deadline), and only the main thread takes signals, so Ctrl-C
    and SIGTERM stop the wait within a poll (0.1 s)."""
    import signal
    import threading
    import time

    import jax

    from ipcjax.errors import BadInput
    from ipcjax.interrupt import Interrupted

    given = [args.coordinator, args.num_processes, args.process_id]
    if any(v is not None for v in [*given, args.connect_timeout]) and not args.distributed:
        raise BadInput(
            "--coordinator, --num-processes, --process-id and --connect-timeout need --distributed"
        )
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
    timeout = args.connect_timeout or CONNECT_TIMEOUT_S
    # JAX's own deadline ends the process with a C++ abort and a stack dump (measured,
    # jax 0.10): ours comes first, and JAX's is only the backstop.
    kw = {"initialization_timeout": round(timeout) + 60}
    if args.coordinator:
        kw |= {
            "coordinator_address": args.coordinator,
            "num_processes": args.num_processes,
            "process_id": args.process_id,
        }
        who = (
            f"process {args.process_id} of {args.num_processes}: waiting up to {timeout:g} s "
            f"for the {'other processes' if args.process_id == 0 else 'coordinator'} at "
            f"{args.coordinator}"
        )
    else:
        who = f"waiting up to {timeout:g} s for the other processes (found by the environment)"
    if not args.quiet:
        print(f"sweep: {who} (--connect-timeout) ...", file=sys.stderr, flush=True)
    failed: list[BaseException] = []

    def connect():
        try:
            jax.distributed.initialize(**kw)
        except Exception as exc:  # noqa: BLE001 - handed to the main thread, named there
            failed.append(exc)

    thread = threading.Thread(target=connect, name="ipcjax-distributed-start", daemon=True)
    thread.start()
    deadline = time.monotonic() + timeout
    try:
        while thread.is_alive() and time.monotonic() < deadline:
            thread.join(0.1)
    except KeyboardInterrupt as exc:  # SIGTERM too (terminate_like_ctrl_c)
        signum = getattr(exc, "signum", signal.SIGINT)
        raise Interrupted(
            signum, 0, 0, None, text=f"while {who}; nothing was computed or written",
            in_flight=True,  # the connecting thread cannot be stopped: end the process now
        ) from None  # fmt: skip
    if thread.is_alive():
        # The thread is blocked in XLA's connect and cannot be stopped; the interpreter's
        # teardown would wait for it, or JAX's deadline abort the process: end it now.
        print(
            f"ipcjax: error: --distributed: no answer within {timeout:g} s "
            f"({who.split(': ', 1)[-1].replace('waiting up to', 'waited')}); start every "
            "process with the same --coordinator and --num-processes, or raise "
            "--connect-timeout",
            file=sys.stderr,
            flush=True,
        )
        sys.stdout.flush()
        os._exit(2)
    if failed:
        exc = failed[0]
        first = (str(exc).splitlines() or [type(exc).__name__])[0][:200]
        raise BadInput(f"--distributed: could not start: {first}") from None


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


def _estimate(design, devices, chunk_size: int | None = None) -> str:
    """``N rollouts x n samples = S closed-loop steps; about t s on D devices``.

    The time is the engine's work, modelled as it runs (:mod:`ipcjax.sweep.engine`):
    compiling each structure (:data:`_COMPILE_S`), then each structure's rows in chunks of
    ``chunk_size`` (default one lane block per device), every chunk padded to a multiple
    of ``devices x lanes`` rows that all run the full horizon, plus :data:`_CHUNK_S` per
    chunk. A small ``--chunk-size`` thus costs a whole padded block per chunk. It leaves
    out starting Python and JAX and writing the report and figures (seconds), and rollouts
    that all fail early (a block stops when its last lane fails)."""
    import math

    from ipcjax.sim.batch import default_lanes

    n_steps = design.n_steps
    n_rollouts = design.n_rollouts()
    steps = n_rollouts * n_steps
    head = f"{n_rollouts:,} rollouts x {n_steps:,} samples = {steps:.3g} closed-loop steps"
    rate = _STEPS_PER_S.get(devices[0].platform)
    if rate is None:
        return head
    width = len(devices) * default_lanes(devices[0].platform)
    chunk = chunk_size or width
    padded, chunks = 0, 0
    for n in design.rollouts_per_structure():
        full, rest = divmod(n, chunk)
        padded += full * math.ceil(chunk / width) * width
        padded += math.ceil(rest / width) * width
        chunks += full + (rest > 0)
    s = (
        _COMPILE_S * len(design.structures())
        + padded * n_steps / (rate * len(devices))
        + _CHUNK_S * chunks
    )
    if s < 120:
        when = f"about {s:.0f} s"
    else:
        when = f"about {s / 60:.0f} min" if s < 7200 else f"about {s / 3600:.1f} h"
    what = (
        f"compiling {len(design.structures())} structure(s), then {chunks:,} chunk(s) of up "
        f"to {chunk:,} rollouts, each padded to a multiple of {width:,}; not the report"
    )
    return f"{head}; {when} on {len(devices)} {devices[0].platform} device(s) ({what})"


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
    from ipcjax.report import report_interrupts, write_report
    from ipcjax.sweep.design import load_design, sobol_warning
    from ipcjax.sweep.engine import check_size, run_sweep

    design = load_design(args.config)
    out = Path(args.out or DEFAULT_ROOT / Path(args.config).stem)
    check_output_folder(out, "--out")
    _initialize(args)
    n = check_size(design)  # from the counts alone: milliseconds for any size
    if n > CONFIRM_ROLLOUTS and not args.yes:
        devs = jax.local_devices()[: args.devices] if args.devices else jax.local_devices()
        raise BadInput(
            f"{_estimate(design, devs, args.chunk_size)}: more than {CONFIRM_ROLLOUTS:,} rollouts; "
            "add --yes to start"
        )

    def announce(n: int, n_steps: int, devs) -> None:
        """After every row is checked, before anything is written."""
        if not args.quiet and jax.process_index() == 0:
            print(f"sweep: {_estimate(design, devs, args.chunk_size)}", file=sys.stderr)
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
    with report_interrupts(out):  # from here on the table is complete: a signal says so
        text = write_report(out)
    print(text)
    print(f"wrote {out}")
    return 0


def run_summarize(args) -> int:
    from ipcjax.report import write_report

    print(write_report(args.dir))
    return 0
