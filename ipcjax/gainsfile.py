"""Gains as JSON files: what ``ipcjax tune`` writes and ``simulate --gains``, sweep designs
(``gains = "FILE"``) and ``tune --start`` read.

Format::

    {"controller": "elm-hnftsm",
     "gains": {"gains.k1": 12.5, "gains.zeta1": 1.31, ...},
     "provenance": {...}}             # optional: how the numbers were made

Names are the parameter space's (``ipcjax params``; the ``gains.`` prefix may be left
out). A file may give some gains only: the rest keep their Table 2 values. Every file is
checked like any gains (declared ranges, eq. 25) when it is read, and a problem is one line
naming the file.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from ipcjax._pytree import param_specs
from ipcjax._toml import check_keys
from ipcjax.control.registry import entry
from ipcjax.errors import BadInput

__all__ = ["read_gains", "write_gains", "gains_from_values", "gain_name"]


def gain_name(name: str) -> str:
    """The dotted name of a gain, ``k1`` or ``gains.k1`` -> ``gains.k1`` (the one place the
    prefix is added: gains files, designs, tuning files and ``--free``)."""
    name = name.strip()
    return name if name.startswith("gains.") else f"gains.{name}"


def gains_from_values(controller: str, values: dict[str, float], where: str = ""):
    """The controller's gains pytree with ``values`` (``{"gains.k1": 12.0}``) set, checked."""
    cls = entry(controller).gains
    specs = param_specs(cls)
    fields = {}
    for name, value in values.items():
        field = gain_name(name)[len("gains.") :]
        if field not in specs:
            takes = ", ".join(f"gains.{f}" for f in specs)
            raise BadInput(
                f"{where}gains.{field}: controller {controller} has no such gain "
                f"(its gains: {takes})"
            )
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise BadInput(f"{where}gains.{field} = {value!r}: must be a number")
        fields[field] = float(value)
    try:
        return cls(**fields)
    except ValueError as exc:
        raise BadInput(f"{where}{exc}") from None


_TOP_KEYS = {"controller", "gains", "provenance"}  # what write_gains writes


def read_gains(path: str | Path, controller: str | None = None) -> tuple[str, dict[str, float]]:
    """``(controller, {"gains.<field>": value})`` from a gains file, checked.

    Args:
        path: the JSON file.
        controller: if given, the file must be for this controller.
    """
    path = Path(path)
    where = f"gains file {str(path)!r}: "
    try:
        raw = json.loads(path.read_text())
    except FileNotFoundError:
        raise BadInput(f"{where}no such file") from None
    except IsADirectoryError:
        raise BadInput(f"{where}is a folder, not a JSON file") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise BadInput(f"{where}malformed JSON: {exc}") from None
    if not isinstance(raw, dict) or not isinstance(raw.get("gains"), dict):
        raise BadInput(f'{where}must be an object with "controller" and a "gains" object')
    check_keys(raw, _TOP_KEYS, where.rstrip(": "))
    name = raw.get("controller")
    if not isinstance(name, str):
        raise BadInput(f'{where}"controller" must name a controller')
    try:
        entry(name)
    except ValueError as exc:
        raise BadInput(f"{where}{exc}") from None
    if controller is not None and name != controller:
        raise BadInput(f"{where}holds gains of {name}, not of {controller}")
    gains = gains_from_values(name, raw["gains"], where)
    values = {f"gains.{f}": float(getattr(gains, f)) for f in param_specs(type(gains))}
    given = {gain_name(n) for n in raw["gains"]}
    return name, {n: v for n, v in values.items() if n in given}


def write_gains(path: str | Path, controller: str, gains, provenance: dict | None = None):
    """Write every gain of ``gains`` (a gains pytree or a ``{name: value}`` mapping)."""
    if not isinstance(gains, dict):
        gains = {f"gains.{f}": float(getattr(gains, f)) for f in param_specs(type(gains))}
    gains = {gain_name(n): float(v) for n, v in gains.items()}
    for n, v in gains.items():
        if not math.isfinite(v):
            raise BadInput(f"{n} = {v}: a gains file holds finite numbers only")
    gains_from_values(controller, gains)  # never write what could not be read back
    body = {"controller": controller, "gains": gains}
    if provenance:
        body["provenance"] = provenance
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(body, indent=1) + "\n")
    tmp.replace(path)
