"""Axis ticks that read at a glance: mass scales as x0.25 ... x4, not 3x10^-1."""

from __future__ import annotations

import matplotlib.ticker as mticker
import numpy as np

from ipcjax import space

__all__ = ["scale_axis", "is_scale"]

_SCALE_TICKS = (0.1, 0.25, 0.5, 1.0, 2.0, 4.0, 8.0, 16.0)


def is_scale(name: str) -> bool:
    """A ratio to nominal (``mass_scale``, ``length_scale`` ...: declared ``log_scale`` in
    the parameter space), drawn on a log axis."""
    try:
        return space.info(name).log_scale
    except ValueError:  # a column that is no parameter (a table of someone else's)
        return False


def _times(v, _pos=None) -> str:
    return f"\u00d7{v:g}"


def scale_axis(ax, low: float, high: float, which: str = "x") -> None:
    """Log axis with major ticks ``x0.25, x0.5, x1, x2, x4`` inside ``[low, high]`` and no
    minor labels."""
    axis = ax.xaxis if which == "x" else ax.yaxis
    (ax.set_xscale if which == "x" else ax.set_yscale)("log")
    ticks = [t for t in _SCALE_TICKS if low * 0.999 <= t <= high * 1.001]
    if len(ticks) < 2:
        ticks = list(np.unique(np.round(np.geomspace(low, high, 4), 2)))
    axis.set_major_locator(mticker.FixedLocator(ticks))
    axis.set_major_formatter(mticker.FuncFormatter(_times))
    axis.set_minor_formatter(mticker.NullFormatter())
