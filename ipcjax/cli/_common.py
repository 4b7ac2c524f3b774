"""Pieces every command shares: a parser that fails on one line, number types, and the
mapping of flags to names of the parameter space."""

from __future__ import annotations

import argparse
import math

from ipcjax.sim.params import MAX_SEED  # one seed limit for every entry point

__all__ = [
    "Parser",
    "number",
    "positive_int",
    "count",
    "path_text",
    "seed",
    "name_value",
    "add_set_option",
    "add_implausible_option",
    "add_setting_flags",
    "setting_of",
    "file_error",
    "first_paragraph",
    "MAX_SEED",
]


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Shows ``(default: X)`` where there is a default worth showing (not None or False)
    and the help does not already give it."""

    def _get_help_string(self, action):
        text = action.help or ""
        if action.default in (None, False, argparse.SUPPRESS) or "default" in text:
            return text
        return super()._get_help_string(action)


class Parser(argparse.ArgumentParser):
    """argparse that reports errors on one line (no usage dump), exits 2, and shows
    defaults in ``--help``."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", HelpFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message}\n")


class LazyChoices:
    """argparse ``choices`` computed when first asked for: ``names()`` may import what
    only its own command needs (the worst-case severities import SciPy and pandas, 1.4 s
    that every other command would pay at start). argparse only tests membership and
    iterates (help, error messages)."""

    def __init__(self, names):
        self._names = names
        self._cached = None

    def _get(self) -> tuple:
        if self._cached is None:
            self._cached = tuple(self._names())
        return self._cached

    def __contains__(self, value) -> bool:
        return value in self._get()

    def __iter__(self):
        return iter(self._get())

    def __len__(self) -> int:
        return len(self._get())


def first_paragraph(doc: str) -> str:
    """A module docstring's first paragraph as one line (a command's ``--help`` text)."""
    return " ".join(doc.strip().split("\n\n")[0].split())


def file_error(exc: OSError) -> str:
    """One line for a file-system error: which file, what went wrong, what to do."""
    name = exc.filename if exc.filename is not None else ""
    what = exc.strerror or str(exc).splitlines()[0]
    return f"{str(name)!r}: {what} (check the path, its folder and its permissions)"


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


def count(what: str):
    """An argparse type for the count ``what`` of :data:`ipcjax.counts.COUNTS`: a whole
    number inside its declared range, refused before any work is done."""
    from ipcjax.counts import COUNTS, check_count
    from ipcjax.errors import BadInput

    COUNTS[what]  # a typo in a parser fails when the parser is built, not when used

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        try:
            return check_count(what, value)
        except BadInput as exc:  # "n_hidden = 10: must be ..." -> "10: must be ..."
            raise argparse.ArgumentTypeError(str(exc).split(" = ", 1)[1]) from None

    parse.__name__ = what  # argparse names the type in "invalid <name> value"
    return parse


def path_text(text: str) -> str:
    """A file or folder path: not empty (``--out ""`` would silently mean the default)."""
    if not text.strip():
        raise argparse.ArgumentTypeError(f"{text!r}: an empty path; give a file or folder name")
    return text


def seed(text: str) -> int:
    """A PRNG seed: an integer in 0 ... 2^63 - 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if not 0 <= value <= MAX_SEED:
        raise argparse.ArgumentTypeError(f"{value}: a seed must be in 0 ... 2^63 - 1")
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
    add_implausible_option(p)


def add_implausible_option(p) -> None:
    p.add_argument(
        "--allow-implausible",
        action="store_true",
        help="accept values outside a parameter's plausible range (`ipcjax params` lists "
        "both ranges), e.g. a mass scale of 1000",
    )


def add_setting_flags(p) -> None:
    """``--integrator``, ``--substeps``, ``--disturbance-channel``, ``--known-plant``: how
    each rollout is integrated and what its controller knows, with the same names in every
    command (a file's keys: ``integrator``, ``substeps``, ``disturbance_channel``,
    ``controller_knows_plant``). Not given, they are None: the file's value, else the
    default (rk4, 1, force, off)."""
    from ipcjax.model.integrate import INTEGRATORS
    from ipcjax.sim.params import CHANNELS

    p.add_argument(
        "--integrator",
        choices=INTEGRATORS,
        default=None,
        help="plant integrator over each sample (SPEC §2; euler for comparison only; default rk4)",
    )
    p.add_argument(
        "--substeps",
        type=count("substeps"),
        default=None,
        help="integration steps per control sample (default 1)",
    )
    p.add_argument(
        "--disturbance-channel",
        choices=CHANNELS,
        default=None,
        help="force: d acts on the cart like u (SPEC §1, the default); cart: eq. (3) as printed",
    )
    p.add_argument(
        "--known-plant",
        action="store_true",
        default=None,
        help="give the controller the true plant parameters",
    )


_SETTING_FLAGS = {
    "integrator": "integrator",
    "substeps": "substeps",
    "disturbance_channel": "disturbance_channel",
    "known_plant": "controller_knows_plant",
}


def setting_of(args) -> dict:
    """The setting flags given on the command line, by their file keys (and
    :func:`ipcjax.build` keywords)."""
    return {
        key: getattr(args, dest)
        for dest, key in _SETTING_FLAGS.items()
        if getattr(args, dest, None) is not None
    }
