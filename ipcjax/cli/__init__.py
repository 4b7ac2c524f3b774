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


def _force_host_devices(argv):
    """``--devices N`` on CPU needs N host devices, fixed before JAX starts its backend."""
    argv = list(sys.argv[1:] if argv is None else argv)
    for i, arg in enumerate(argv):
        value = (
            arg.split("=", 1)[1]
            if arg.startswith("--devices=")
            else (argv[i + 1] if arg == "--devices" and i + 1 < len(argv) else None)
        )
        if value and value.isdigit() and int(value) > 1:
            flags = os.environ.get("XLA_FLAGS", "")
            if "xla_force_host_platform_device_count" not in flags:
                os.environ["XLA_FLAGS"] = (
                    f"{flags} --xla_force_host_platform_device_count={value}"
                ).strip()


def main(argv=None) -> int:
    import matplotlib

    matplotlib.use("Agg")  # the command line writes figures to files; it never shows one
    _force_host_devices(argv)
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
