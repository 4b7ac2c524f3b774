"""Plugins: a user's controllers (and metrics) loaded by module name or by entry point.

A plugin is a Python module that, when imported, registers what it brings
(:func:`ipcjax.register` for a controller, :func:`ipcjax.register_metric` for a metric).
It is loaded

- by ``--plugin MODULE`` on any command, or ``plugins = ["MODULE"]`` in a design, tuning
  or box file (a module file beside that TOML file is found too): :func:`load`;
- by its installed package: an entry point in the group ``ipcjax.controllers`` (the
  Python packaging convention; ``docs/extending.md``) names the module, or a
  ``module:function`` that registers when called. Installed plugins load the first time
  the controllers are listed or looked up: :func:`load_installed`.

A plugin named on the command line or in a file that cannot be imported is bad input (one
line naming it); an installed one that fails to load is reported on stderr and skipped, so
one broken package does not stop every command.
"""

from __future__ import annotations

import importlib
import sys
from importlib import metadata
from pathlib import Path

from ipcjax.errors import BadInput

__all__ = ["GROUP", "load", "load_all", "load_installed", "installed"]

GROUP = "ipcjax.controllers"
_loaded_installed = False


def _first_line(exc: BaseException) -> str:
    return (str(exc).splitlines() or [type(exc).__name__])[0][:160]


def load(module: str, beside: str | Path | None = None) -> None:
    """Import ``module`` (its import registers its controllers and metrics).

    ``beside``: a folder searched too (the folder of the TOML file that named it).
    """
    if not isinstance(module, str) or not module.strip():
        raise BadInput(f"plugin {module!r}: must be a module name, e.g. my_controller")
    if beside is not None:
        folder = str(Path(beside).resolve())
        if folder not in sys.path:
            sys.path.append(folder)
    try:
        importlib.import_module(module)
    except BadInput as exc:  # ipcjax refused what the plugin registers: its message says why
        raise BadInput(f"plugin {module!r}: {exc}") from None
    except SystemExit as exc:  # a plugin does not decide that a command ends
        raise BadInput(f"plugin {module!r}: called sys.exit({exc.code!r}) on import") from None
    except Exception as exc:  # the plugin's own failure, whatever it is: say which
        raise BadInput(
            f"plugin {module!r}: cannot be imported ({type(exc).__name__}: {_first_line(exc)})"
        ) from None


def load_all(modules, beside: str | Path | None = None) -> None:
    """:func:`load` each of ``modules`` (a list of names, as ``plugins = [...]`` holds)."""
    if not isinstance(modules, list | tuple) or not all(isinstance(m, str) for m in modules):
        raise BadInput(f"plugins = {modules!r}: must be a list of module names")
    for m in modules:
        load(m, beside)


def installed() -> tuple[metadata.EntryPoint, ...]:
    """The entry points of the group ``ipcjax.controllers`` of the installed packages."""
    return tuple(metadata.entry_points(group=GROUP))


def load_installed() -> None:
    """Load every installed plugin, once per process."""
    global _loaded_installed
    if _loaded_installed or not hasattr(sys.modules.get("ipcjax"), "__all__"):
        return  # loaded already, or ipcjax itself is still being imported: later
    _loaded_installed = True  # first: a plugin that lists the controllers must not recurse
    for ep in installed():
        try:
            obj = ep.load()
            if callable(obj):  # "module:function": the function registers
                obj()
        except (Exception, SystemExit) as exc:  # a broken package must not stop every command
            print(
                f"ipcjax: installed plugin {ep.name!r} ({ep.value}) was not loaded: "
                f"{type(exc).__name__}: {_first_line(exc)}",
                file=sys.stderr,
            )
