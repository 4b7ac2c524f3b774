"""Reading a file the way every command does: one-line errors that name the file, and
one check of its keys (:func:`check_keys`) for every kind of file."""

from __future__ import annotations

import tomllib
from pathlib import Path

from ipcjax.errors import BadInput

__all__ = ["read_toml", "check_keys"]


def read_toml(path: str | Path, where: str) -> dict:
    """The parsed file; ``where`` names it in messages (``config 'x.toml'``)."""
    try:
        return tomllib.loads(Path(path).read_text())
    except FileNotFoundError:
        raise BadInput(f"{where}: no such file") from None
    except IsADirectoryError:
        raise BadInput(f"{where}: is a folder, not a TOML file") from None
    except UnicodeDecodeError:
        raise BadInput(f"{where}: not a text file") from None
    except tomllib.TOMLDecodeError as exc:
        raise BadInput(f"{where}: malformed TOML: {exc}") from None


def check_keys(table, allowed, where: str = "", hint: str = "") -> None:
    """Refuse a key of ``table`` that is not in ``allowed``: one line naming ``where``
    (``config 'd.toml'``, ``axis mass_scale``), the first unknown key and every allowed
    one, and ``hint`` if given. A typo (``gain``, ``nmu``) would otherwise be dropped
    without a word."""
    unknown = sorted(set(table) - set(allowed))
    if unknown:
        text = f"unknown key {unknown[0]!r}: allowed keys are {', '.join(sorted(allowed))}"
        raise BadInput((f"{where}: " if where else "") + text + (f" ({hint})" if hint else ""))
