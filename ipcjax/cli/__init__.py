"""Command line: ``ipcjax simulate | sweep | summarize | params | tune | worst-case |
boundary`` (also ``python -m ipcjax``).

Bad input never produces a traceback: every error is one line on stderr and exit status 2.
"""

from __future__ import annotations

import os
import sys

from ipcjax.cli._common import Parser

__all__ = ["main", "build_parser"]


def build_parser() -> Parser:
    from ipcjax.cli import params, simulate, sweep, tune, worstcase

    parser = Parser(
        prog="ipcjax",
        description="JAX-vectorised Monte Carlo robustness analysis of inverted-pendulum "
        "controllers.",
    )
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)
    simulate.add_parser(sub)
    sweep.add_parsers(sub)
    params.add_parser(sub)
    tune.add_parser(sub)
    worstcase.add_parsers(sub)
    return parser


def main(argv=None) -> int:
    import matplotlib

    matplotlib.use("Agg")  # the command line writes figures to files; it never shows one
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except BrokenPipeError:  # `ipcjax params | head`: the reader left; say nothing more
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except (ValueError, OSError) as exc:
        print(f"ipcjax: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
