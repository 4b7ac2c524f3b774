"""Reading a TOML file the way every command does: one-line errors that name the file."""

from __future__ import annotations

import tomllib
from pathlib import Path

from ipcjax.errors import BadInput

__all__ = ["read_toml"]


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
