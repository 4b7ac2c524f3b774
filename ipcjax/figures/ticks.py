"""Axis ticks that read at a glance: mass scales as x0.25 ... x4, not 3x10^-1; plain
numbers (0.02, 0.05, 0.1), never an offset or "9.999x10^-1"; labels that do not collide."""

from __future__ import annotations

import matplotlib.ticker as mticker
import numpy as np

from ipcjax import space

__all__ = [
    "scale_axis",
    "is_scale",
    "plain_axis",
    "log_axis",
    "PlainFormatter",
    "overlapping_ticklabels",
]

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


def _axis(ax, which: str):
    if which not in ("x", "y"):
        raise ValueError(f"which = {which!r}: must be 'x' or 'y'")
    return ax.xaxis if which == "x" else ax.yaxis


def plain_axis(ax, which: str = "y") -> None:
    """A linear axis without an offset (no "+9.999e-1" in the corner: each label is the
    value itself); powers of ten only beyond 10^-4 ... 10^5, written as x10^n."""
    fmt = mticker.ScalarFormatter(useOffset=False, useMathText=True)
    fmt.set_powerlimits((-4, 5))
    _axis(ax, which).set_major_formatter(fmt)


def _fixed(v: float, decimals: int) -> str:
    text = f"{v:.{decimals}f}"
    text = text.rstrip("0").rstrip(".") if "." in text else text
    return "0" if text in ("-0", "") else text


class PlainFormatter(mticker.Formatter):
    """Tick values as plain numbers (0.005, 0.02, 1, 20, 10000, 0.01025; ``%g`` below
    10^-4 and from 10^6 on), with as few digits as write each tick exactly (to a millionth
    of the tick spacing) and keep neighbours apart: 0.9995, 1, 1.0005, never 9.995x10^-1;
    0.01025, never a rounded 0.0103."""

    def format_ticks(self, values):
        values = [float(v) for v in values]
        finite = sorted(v for v in values if np.isfinite(v))
        gaps = np.diff(finite)
        gaps = gaps[gaps > 0]
        scale = max((abs(v) for v in finite), default=1.0) or 1.0
        tol = 1e-6 * (gaps.min() if gaps.size else scale)
        plain = all(v == 0 or 1e-4 <= abs(v) < 1e6 for v in finite)
        for digits in range(0 if plain else 1, 17):
            # fixed point in the plain range (10000, not 1e+04), trailing zeros dropped
            text = [_fixed(v, digits) if plain else f"{v:.{digits}g}" for v in values]
            exact = all(
                not np.isfinite(v) or abs(float(t) - v) <= tol
                for t, v in zip(text, values, strict=True)
            )
            if exact and len(set(text)) == len(set(values)):
                return text
        return [f"{v:.17g}" for v in values]

    def __call__(self, x, pos=None):
        return f"{x:.6g}"


def log_axis(ax, low: float, high: float, which: str = "x") -> None:
    """Log axis over ``[low, high]`` (both > 0) labelled in plain numbers
    (:class:`PlainFormatter`): ticks at 1, 2, 5 x 10^n over up to three decades, at the
    powers of ten beyond; over less than a factor of 2.5, where a log axis would label one
    tick or none, about four ticks at round values between. No minor labels."""
    if not (0 < low <= high and np.isfinite(high)):
        raise ValueError(f"log_axis: [{low!r}, {high!r}] must be finite and > 0")
    axis = _axis(ax, which)
    (ax.set_xscale if which == "x" else ax.set_yscale)("log")
    if high / low > 1e3:
        locator = mticker.LogLocator(base=10.0, subs=(1.0,), numticks=12)
    elif high / low >= 2.5:
        locator = mticker.LogLocator(base=10.0, subs=(1.0, 2.0, 5.0), numticks=12)
    else:
        locator = mticker.MaxNLocator(nbins=4, steps=[1, 2, 2.5, 5, 10])
    axis.set_major_locator(locator)
    axis.set_major_formatter(PlainFormatter())
    axis.set_minor_formatter(mticker.NullFormatter())


def overlapping_ticklabels(ax, which: str = "x", pad: float = 1.0) -> list[tuple[str, str]]:
    """Pairs of neighbouring visible tick labels of ``ax``'s ``which`` axis whose drawn
    boxes overlap (or come within ``pad`` pixels), after a draw of the figure: what a
    reader sees as labels running together. Empty when every label stands apart. A figure
    without a drawing canvas (closed by pyplot) is given an Agg one to draw on."""
    fig = ax.figure
    if not hasattr(fig.canvas, "get_renderer"):
        from matplotlib.backends.backend_agg import FigureCanvasAgg

        FigureCanvasAgg(fig)
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    axis = _axis(ax, which)
    lo, hi = sorted(axis.get_view_interval())
    slack = 1e-9 * (abs(hi) + abs(lo))
    labels = [  # only the labels drawn: ticks outside the view are not
        t
        for t in axis.get_ticklabels(which="both")
        if t.get_visible()
        and t.get_text()
        and lo - slack <= t.get_position()[0 if which == "x" else 1] <= hi + slack
    ]
    boxes = [(t.get_text(), t.get_window_extent(renderer)) for t in labels]
    key = (lambda b: b[1].x0) if which == "x" else (lambda b: b[1].y0)
    boxes.sort(key=key)
    out = []
    for (ta, a), (tb, b) in zip(boxes, boxes[1:], strict=False):
        if a.padded(pad / 2).overlaps(b.padded(pad / 2)):
            out.append((ta, tb))
    return out
