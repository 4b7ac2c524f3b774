"""Command line: ``ipcjax simulate | sweep | summarize | params | metrics | tune |
worst-case | boundary | reliability`` (also ``python -m ipcjax``).

Bad input never produces a traceback: a :class:`~ipcjax.errors.BadInput` or a file-system
error is one line on stderr and exit status 2. Anything else is a bug of ours: one line
saying so, exit status 1, and the traceback in a log file for the report. An interrupt
(Ctrl-C, SIGTERM) is one line too, exit status 128 + the signal number (130 for Ctrl-C).
"""

from __future__ import annotations

import os
import re
import sys

from ipcjax.cli._common import Parser, file_error

__all__ = ["main", "build_parser"]


def build_parser() -> Parser:
    from ipcjax.cli import metrics, params, reliability, simulate, sweep, tune, worstcase

    parser = Parser(
        prog="ipcjax",
        description="JAX-vectorised Monte Carlo robustness analysis of inverted-pendulum "
        "controllers. `ipcjax COMMAND --help` describes each command.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    simulate.add_parser(sub)
    sweep.add_parsers(sub)
    params.add_parser(sub)
    metrics.add_parser(sub)
    tune.add_parser(sub)
    worstcase.add_parsers(sub)
    reliability.add_parser(sub)
    for command in sub.choices.values():  # every command takes a user's plugins
        command.add_argument(
            "--plugin",
            action="append",
            default=[],
            metavar="MODULE",
            help="import MODULE first: it registers its own controllers and metrics "
            "(repeatable; installed plugins load by themselves, docs/extending.md)",
        )
    return parser


def _plugin_modules(argv) -> list[str]:
    """The ``--plugin MODULE`` values, read before the parser exists: the parser's choices
    (controllers, options) must include what the plugins register."""
    pre = Parser(prog="ipcjax", add_help=False)  # one-line errors, as the full parser's
    pre.add_argument("--plugin", action="append", default=[])
    return pre.parse_known_args(argv)[0].plugin


def _internal_error(exc: BaseException) -> int:
    """Say it is our bug, keep the traceback in a log file for the report."""
    import tempfile
    import time
    import traceback

    log = os.path.join(
        tempfile.gettempdir(), f"ipcjax-error-{time.strftime('%Y%m%d-%H%M%S')}-{os.getpid()}.log"
    )
    try:
        with open(log, "w") as f:
            f.write(f"ipcjax {' '.join(sys.argv[1:])}\n\n")
            traceback.print_exception(exc, file=f)
        where = f"traceback in {log}"
    except OSError:
        where = "no log file could be written"
    first = (str(exc).splitlines() or [""])[0][:200]
    print(
        f"ipcjax: internal error, please report ({type(exc).__name__}: {first}; {where})",
        file=sys.stderr,
    )
    return 1


def main(argv=None) -> int:
    from ipcjax.interrupt import Interrupted, report_and_exit, terminate_like_ctrl_c

    terminate_like_ctrl_c()  # SIGTERM outside a sweep's chunks: a message and 143, as Ctrl-C
    try:
        return _run(sys.argv[1:] if argv is None else list(argv))
    except BrokenPipeError:  # `ipcjax params | head`: the reader left; say nothing more
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except (Interrupted, KeyboardInterrupt) as exc:  # SIGTERM too (terminate_like_ctrl_c)
        return report_and_exit(exc, "ipcjax")


def _negative_ranges(argv: list) -> list:
    """``--range -1:1`` as ``--range=-1:1``: argparse reads a value that starts with ``-``
    and is not a plain number as the next option, and would say "expected one argument"."""
    out = []
    for token in argv:
        if out and out[-1] in ("--range", "--range2") and re.match(r"-[\d.]", str(token)):
            out[-1] = f"{out[-1]}={token}"
        else:
            out.append(token)
    return out


def _run(argv) -> int:
    """Parse and run one command; bad input and our own bugs become one line each."""
    import matplotlib

    from ipcjax import plugins, space
    from ipcjax.errors import BadInput
    from ipcjax.interrupt import Interrupted

    matplotlib.use("Agg")  # the command line writes figures to files; it never shows one
    try:
        plugins.load_all(_plugin_modules(argv), beside=os.getcwd())
    except BadInput as exc:
        print(f"ipcjax: error: {exc}", file=sys.stderr)
        return 2
    parser = build_parser()
    args = parser.parse_args(_negative_ranges(argv))
    if args.command is None:  # a bare `ipcjax`: what can I type?
        parser.print_help(sys.stderr)
        return 2
    try:
        with space.implausible_allowed(getattr(args, "allow_implausible", False)):
            return args.func(args)
    except BadInput as exc:
        print(f"ipcjax: error: {exc}", file=sys.stderr)
        return 2
    except (BrokenPipeError, Interrupted):
        raise  # main's: not bad input, not a bug
    except OSError as exc:
        print(f"ipcjax: error: {file_error(exc)}", file=sys.stderr)
        return 2
    except Exception as exc:  # noqa: BLE001 - everything else is our bug: say so
        return _internal_error(exc)


if __name__ == "__main__":
    sys.exit(main())
