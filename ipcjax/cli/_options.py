"""Controller options on the command line, read from the controllers' declarations: a
flag per declared option (``--composition``, ``--n-hidden``, a plugin's own) and
``--option NAME=VALUE`` for any of them, on every command that runs a controller."""

from __future__ import annotations

import argparse

from ipcjax.errors import BadInput

__all__ = ["add_option_flags", "given_options", "controller_spec", "flag"]


def flag(dest: str) -> str:
    """The command-line flag of a name: ``n_hidden`` -> ``--n-hidden``."""
    return "--" + dest.replace("_", "-")


def _option_dest(option: str) -> str:
    return f"option__{option}"


def add_option_flags(p) -> None:
    """A flag per static option of the registered controllers (``--composition``,
    ``--n-hidden``, a plugin's own), read from their declarations, and ``--option
    NAME=VALUE`` for any of them."""
    from ipcjax.control.registry import option_names, options_named

    for option in option_names():
        owners = options_named(option)
        first = next(iter(owners.values()))
        choices = None
        if all(o.choices for o in owners.values()):
            choices = list(dict.fromkeys(str(c) for o in owners.values() for c in o.choices))
        help_text = (
            f"{first.doc or 'controller option'} (default {first.default}; "
            f"controllers: {', '.join(owners)})"
        )
        try:
            p.add_argument(
                flag(option),
                dest=_option_dest(option),
                metavar=None if choices else option.upper(),
                choices=choices,
                default=None,
                help=help_text.replace("%", "%%"),
            )
        except argparse.ArgumentError:  # a plugin option named like a flag: --option only
            continue
    p.add_argument(
        "--option",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="any static option of the controller (ipcjax params lists them)",
    )


def given_options(args) -> dict[str, tuple[str, str]]:
    """The options typed on the command line: name -> (the flag used, the text typed)."""
    from ipcjax.control.registry import option_names

    given = {}
    for option in option_names():
        value = getattr(args, _option_dest(option), None)
        if value is not None:
            given[option] = (flag(option), value)
    for item in getattr(args, "option", []):
        name, sep, value = item.partition("=")
        if not sep or not name.strip():
            raise BadInput(f"--option {item!r}: must be NAME=VALUE")
        name = name.strip()
        if name in given:
            raise BadInput(f"option {name}: given twice ({given[name][0]} and --option)")
        given[name] = ("--option", value.strip())
    return given


def controller_spec(args, controller: str | None = None):
    """The :class:`ControllerSpec` of ``controller`` (default ``--controller``) with the
    options typed for it."""
    from ipcjax.control.registry import ControllerSpec, entry

    controller = controller or args.controller
    takes = entry(controller).options
    options = {}
    for option, (used, text) in given_options(args).items():
        if option not in takes:
            typed = f"{used} {text}" if used != "--option" else f"--option {option}={text}"
            raise BadInput(
                f"{typed}: controller {controller} does not take it "
                f"(its options: {', '.join(takes) or 'none'})"
            )
        options[option] = takes[option].parse(option, text)
    return ControllerSpec(controller, **options)
