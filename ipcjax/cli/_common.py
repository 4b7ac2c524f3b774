"""Pieces every command shares: a parser that fails on one line, number types, and the
mapping of flags to names of the parameter space."""

from __future__ import annotations

import argparse
import math

__all__ = ["Parser", "number", "positive_int", "name_value", "add_set_option"]


class Parser(argparse.ArgumentParser):
    """argparse that reports errors on one line (no usage dump) and exits 2."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message}\n")


def number(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if math.isnan(value):
        raise argparse.ArgumentTypeError(f"{text!r} is not a number")
    return value


def positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value} must be >= 1")
    return value


def name_value(text: str) -> tuple[str, float]:
    """``NAME=VALUE`` of ``--set``."""
    name, sep, value = text.partition("=")
    if not sep or not name.strip():
        raise argparse.ArgumentTypeError(f"{text!r}: must be NAME=VALUE, e.g. gains.k1=12")
    try:
        return name.strip(), number(value.strip())
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(f"{text!r}: {value.strip()!r} is not a number") from None


def add_set_option(p) -> None:
    p.add_argument(
        "--set",
        dest="values",
        metavar="NAME=VALUE",
        type=name_value,
        action="append",
        default=[],
        help="set any named parameter (repeatable), e.g. --set gains.k1=12 --set plant.L=0.2; "
        "`ipcjax params` lists the names",
    )
