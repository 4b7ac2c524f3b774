"""What a slider of the explorer covers: an :class:`~ipcjax.uncertain.Uncertain` range of a
named parameter, by default read off the name's declaration (:mod:`ipcjax.space`).

The declaration gives the unit, the allowed and plausible ranges and whether the number is
a ratio (``log_scale``: a logarithmic slider). A plausible range is often far wider than a
useful slider (a gain is plausible up to 1e6), so the default range is:

- a narrow declared range (both ends finite, the high end at most 100 times the low one, or
  a signed range at most 100 units wide): that range, its open ends moved in by 0.1 % of
  its width (``gains.zeta1`` in (1, 2));
- a ratio (declared ``log_scale``): a tenth of the value to ten times it, logarithmic
  (``mass_scale`` 0.1 .. 10);
- another positive number: a tenth of the value to five times it, linear (``gains.k1`` =
  10 gives 1 .. 50);
- a signed number: the value plus or minus ten times its size, at least 1 unit
  (``shock_amplitude`` = 7 N gives -63 .. 77 N);

each cut to the plausible range. A caller who wants another range passes an ``Uncertain``
(``Uncertain("theta0", -0.3, 0.3)``) instead of the name.
"""

from __future__ import annotations

import math

from ipcjax import space
from ipcjax.control.registry import ControllerSpec
from ipcjax.errors import BadInput
from ipcjax.sim.params import SimParams
from ipcjax.uncertain import Uncertain

__all__ = ["default_names", "slider_range", "slider_ranges"]


def default_names(spec: ControllerSpec) -> tuple[str, ...]:
    """The sliders an explorer opens with: the controller's gains and ``mass_scale``."""
    gains = [n for n, i in space.names(spec).items() if i.group == "gains"]
    return (*gains, "mass_scale")


def _inside(low: float, high: float, r) -> tuple[float, float]:
    """``[low, high]`` cut to the range ``r``, kept off its open ends."""
    width = (min(high, r.high) - max(low, r.low)) if math.isfinite(r.high - r.low) else None
    nudge = 1e-3 * width if width else 0.0
    if low <= r.low:
        low = r.low + (nudge or 1e-3 * abs(high - r.low)) if r.low_open else r.low
    if high >= r.high:
        high = r.high - (nudge or 1e-3 * abs(r.high - low)) if r.high_open else r.high
    return low, high


def slider_range(name: str, value: float, spec: ControllerSpec) -> Uncertain:
    """The default range of ``name``'s slider around its current ``value`` (module
    docstring)."""
    decl = space.info(name, spec)
    r = decl.plausible or decl.range
    finite = math.isfinite(r.low) and math.isfinite(r.high)
    narrow = finite and (
        (r.low > 0 and r.high <= 100 * r.low) or (r.low <= 0 and r.high - r.low <= 100)
    )
    if narrow:
        low, high = r.low, r.high
    elif value > 0 and r.low >= 0:
        low, high = value / 10, value * (10 if decl.log_scale else 5)
    else:
        half = max(10 * abs(value), 1.0)
        low, high = value - half, value + half
    low, high = _inside(low, high, r)
    return Uncertain(name, low, high, log=decl.log_scale and low > 0)


def slider_ranges(params, spec: ControllerSpec, base: SimParams) -> dict[str, Uncertain]:
    """``{name: range}`` for the caller's ``params`` (names or ``Uncertain`` ranges; None:
    :func:`default_names`), around their values in ``base``. Names ``spec`` does not have
    (another controller's gains) are left out."""
    if isinstance(params, str | Uncertain):  # one slider
        params = (params,)
    wanted = default_names(spec) if params is None else tuple(params)
    out = {}
    for p in wanted:
        if isinstance(p, Uncertain):
            if p.low is None or p.high is None or p.dist is not None:
                raise BadInput(f"explore {p.name}: a slider needs a range, low and high")
            name, given = p.name, p
        elif isinstance(p, str):
            name, given = p, None
        else:
            raise BadInput(f"explore params: {p!r} is neither a name nor an Uncertain range")
        try:
            space.info(name, spec)
        except ValueError:
            if name.startswith("gains."):
                continue  # a gain of another controller: no slider for this one
            raise
        if name in out:
            raise BadInput(f"explore params: {name} is given twice")
        out[name] = given or slider_range(name, float(space.get(base, name)), spec)
    return out
