"""Free gains as an unconstrained vector, so that eq. (25) holds at every iterate.

Each free gain is a smooth map of one real number ``theta_j``, chosen from its declared
range (:mod:`ipcjax.control.gains`) and the optional user bounds:

- a bounded interval ``(lo, hi)`` (``zeta_i`` in ``(1, 2)``, or user bounds):
  ``lo + (hi - lo) sigmoid(theta)``, or ``lo (hi / lo)^sigmoid(theta)`` for a bound
  declared logarithmic (a gain tuned over decades);
- ``> lo`` (the positive gains): ``lo + exp(theta)``, steps are relative changes;
- ``Lambda_i > zeta_i`` (a declared :class:`~ipcjax._pytree.Constraint`): the lower end is
  ``zeta_i``'s current value, free or fixed, so the rule holds by construction.

No projection, no clipping: every ``theta`` gives gains that pass the eq. (25) checks, and
the gradient is never cut off at a bound.
"""

from __future__ import annotations

import dataclasses
import math
from typing import ClassVar

import jax.numpy as jnp
import numpy as np

from ipcjax._pytree import param_specs
from ipcjax.control.registry import entry
from ipcjax.errors import BadInput
from ipcjax.uncertain import Uncertain

__all__ = ["Parametrization", "make_parametrization", "Bound"]


class Bound(Uncertain):
    """A user's bound on a free gain: the package's one uncertain-parameter type, here a
    range ``[low, high]``, linear or (``log=True``) logarithmic. Messages call it a bound."""

    ROLE: ClassVar[str] = "bounds"
    ENDS_ALLOWED: ClassVar[bool] = True

    def __post_init__(self):
        super().__post_init__()
        if not self.bounded or self.dist not in (None, "uniform", "loguniform"):
            raise BadInput(f"bounds {self.name}: needs a range, low and high (and log = true)")

    @classmethod
    def of(cls, name: str, value) -> Bound:
        """A bound from an :class:`Uncertain` range or a ``(low, high)`` pair."""
        if isinstance(value, Uncertain):
            return (
                value if isinstance(value, cls) else cls(name, value.low, value.high, log=value.log)
            )
        try:
            lo, hi = (float(b) for b in value)
        except (TypeError, ValueError):
            raise BadInput(f"bounds {name} = {value!r}: must be [low, high]") from None
        if not lo < hi:
            raise BadInput(f"bounds {name} = [{lo:g}, {hi:g}]: must have low < high")
        return cls(name, lo, hi)


@dataclasses.dataclass(frozen=True)
class _Map:
    name: str  # gains.<field>
    low: float  # -inf when unbounded below
    high: float  # inf when unbounded above
    above: str | None  # another gain this one must exceed (its current value is the lower end)
    log: bool = False  # a bounded interval mapped in log(value)


@dataclasses.dataclass(frozen=True)
class Parametrization:
    """``theta`` (shape ``(len(free),)``) <-> the controller's gains.

    Attributes:
        controller: the controller's name.
        free: the free gains, dotted names, in ``theta`` order.
        start: every gain's value at the start (Table 2, or a gains file).
        maps: how each free gain is made from its ``theta_j``.
    """

    controller: str
    free: tuple[str, ...]
    start: dict
    maps: tuple[_Map, ...]

    def values(self, theta) -> dict:
        """``{"gains.<field>": value}`` for every gain (traced-safe)."""
        out = {n: jnp.asarray(v) for n, v in self.start.items()}
        for j in self._order():
            m = self.maps[j]
            low = out[m.above] if m.above is not None else m.low
            if m.above is not None and math.isfinite(m.low):
                low = jnp.maximum(low, m.low)
            th = theta[j]
            if math.isfinite(m.high) and m.log:
                out[m.name] = low * (m.high / low) ** _sigmoid(th)
            elif math.isfinite(m.high):
                out[m.name] = low + (m.high - low) * _sigmoid(th)
            elif m.above is not None or math.isfinite(m.low):
                out[m.name] = low + jnp.exp(th)
            else:
                out[m.name] = th
        return out

    def gains(self, theta):
        """The controller's gains pytree (traced-safe; checked when ``theta`` is concrete)."""
        cls = entry(self.controller).gains
        return cls(**{n[len("gains.") :]: v for n, v in self.values(theta).items()})

    def theta(self, values: dict | None = None) -> np.ndarray:
        """The ``theta`` of given gain values (default: the start)."""
        values = {**self.start, **(values or {})}
        out = np.zeros(len(self.free))
        for j in self._order():
            m = self.maps[j]
            v = float(values[m.name])
            low = float(values[m.above]) if m.above is not None else m.low
            if m.above is not None and math.isfinite(m.low):
                low = max(low, m.low)
            if math.isfinite(m.high):
                if m.log:
                    u = math.log(v / low) / math.log(m.high / low) if v > 0 else -1.0
                else:
                    u = (v - low) / (m.high - low)
                if not 0 < u < 1:
                    raise BadInput(
                        f"{m.name} = {v:g}: the start must lie inside ({low:g}, {m.high:g})"
                    )
                out[j] = math.log(u / (1 - u))
            elif m.above is not None or math.isfinite(m.low):
                if not v > low:
                    raise BadInput(f"{m.name} = {v:g}: the start must be > {low:g}")
                out[j] = math.log(v - low)
            else:
                out[j] = v
        return out

    def _order(self):
        """Free gains whose lower end is another free gain come after it."""
        pos = {m.name: j for j, m in enumerate(self.maps)}
        done, order = set(), []

        def visit(j):
            if j in done:
                return
            m = self.maps[j]
            if m.above in pos:
                visit(pos[m.above])
            done.add(j)
            order.append(j)

        for j in range(len(self.maps)):
            visit(j)
        return order


def _sigmoid(x):
    return 1.0 / (1.0 + jnp.exp(-x))


def make_parametrization(
    controller: str,
    free: tuple[str, ...] | None = None,
    start: dict | None = None,
    bounds: dict | None = None,
) -> Parametrization:
    """The parametrization of ``controller``'s gains.

    Args:
        controller: a registered controller.
        free: dotted gain names to tune (default: every gain of the controller).
        start: starting values of some gains (default Table 2 for the rest).
        bounds: optional ``{name: Bound}`` (an :class:`~ipcjax.uncertain.Uncertain` range,
            linear or log) or ``{name: (low, high)}``, inside the declared ranges.
    """
    cls = entry(controller).gains
    specs = param_specs(cls)
    names = [f"gains.{f}" for f in specs]
    free = tuple(names if free is None else free)
    if not free:
        raise BadInput("free: name at least one gain to tune")
    for n in free:
        if n not in names:
            raise BadInput(
                f"free {n}: controller {controller} has no such gain (its gains: "
                f"{', '.join(names)})"
            )
    if len(set(free)) != len(free):
        raise BadInput(f"free = {list(free)}: each gain may appear once")
    bounds = {n: Bound.of(n, b) for n, b in dict(bounds or {}).items()}
    for n in bounds:
        if n not in free:
            raise BadInput(f"bounds {n}: only free gains take bounds (free: {', '.join(free)})")
    defaults = cls()
    values = {n: float(getattr(defaults, n[len("gains.") :])) for n in names}
    values.update({k: float(v) for k, v in (start or {}).items()})
    cls(**{n[len("gains.") :]: v for n, v in values.items()})  # the start itself is valid
    above = {c.field: c.other for c in getattr(cls, "constraints", ())}
    maps = []
    for n in free:
        field = n[len("gains.") :]
        r = specs[field].range
        low, high, log = r.low, r.high, False
        if n in bounds:
            lo, hi, log = bounds[n].low, bounds[n].high, bounds[n].log
            if not (r.contains(lo) or lo == r.low) or not (r.contains(hi) or hi == r.high):
                raise BadInput(
                    f"bounds {n} = [{lo:g}, {hi:g}]: must lie in the declared range "
                    f"{r.text(specs[field].unit)}"
                )
            low, high = max(low, lo), min(high, hi)
        other = above.get(field)
        maps.append(_Map(n, low, high, f"gains.{other}" if other else None, log))
    p = Parametrization(controller, free, values, tuple(maps))
    p.theta()  # raises if the start is not strictly inside its map's range
    return p
