"""Parameter pytrees whose every field is declared once: unit, valid range, description.

A parameter class is a frozen dataclass registered as a JAX pytree (every field a traced
leaf). Each field is made with :func:`param`, which records its unit, its allowed
:class:`Range` and a one-line description; cross-field rules (eq. 25's ``Lambda_i >
zeta_i``) are :class:`Constraint` values listed in the class's ``constraints``. The named
parameter space (:mod:`ipcjax.space`), the command line, sweep axes, table columns and
figure labels all read these declarations, so nothing is listed twice.

Checks run only on concrete values: inside ``jit``/``vmap``/``grad`` the leaves are
tracers and JAX, not a user, is rebuilding the pytree (STYLE habit 5: validate once, at the
boundary). Concrete batches (NumPy arrays, as a sweep builds them) are checked element by
element. Messages name the value and the allowed range, on one line.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import numpy as np

from ipcjax.errors import BadInput

__all__ = [
    "Range",
    "Constraint",
    "ParamSpec",
    "PLAUSIBLE_MAGNITUDE",
    "plausible_default",
    "param",
    "positive",
    "nonnegative",
    "interval",
    "finite",
    "is_concrete",
    "check",
    "format_value",
    "pytree_dataclass",
    "param_specs",
    "validate",
]


@dataclasses.dataclass(frozen=True)
class Range:
    """An interval of allowed values; ``inf`` ends are allowed only with ``allow_inf``."""

    low: float = -math.inf
    high: float = math.inf
    low_open: bool = True
    high_open: bool = True
    allow_inf: bool = False
    note: str = ""

    def contains(self, v):
        v = np.asarray(v, dtype=float)
        with np.errstate(invalid="ignore"):
            lo = v > self.low if self.low_open else v >= self.low
            open_high = self.high_open and not (self.allow_inf and self.high == math.inf)
            hi = v < self.high if open_high else v <= self.high
            if self.allow_inf:  # inf is a switch (x_fail = inf: never), whatever the bounds
                hi = hi | np.isposinf(v)
            finite = ~np.isnan(v) if self.allow_inf else np.isfinite(v)
        return finite & lo & hi

    def text(self, unit: str = "") -> str:
        u = f" {unit}" if unit and unit != "1" else ""
        note = f" ({self.note})" if self.note else ""
        if math.isinf(self.low) and math.isinf(self.high):
            return f"finite{f' ({unit})' if u else ''}{note}"
        if math.isinf(self.high):
            inf = " (or inf)" if self.allow_inf else ""
            return f"{'>' if self.low_open else '>='} {self.low:g}{u}{inf}{note}"
        if math.isinf(self.low):
            return f"{'<' if self.high_open else '<='} {self.high:g}{u}{note}"
        left, right = "(" if self.low_open else "[", ")" if self.high_open else "]"
        inf = " (or inf)" if self.allow_inf else ""
        return f"in {left}{self.low:g}, {self.high:g}{right}{u}{inf}{note}"


def positive(note: str = "", allow_inf: bool = False) -> Range:
    return Range(low=0.0, allow_inf=allow_inf, note=note)


def nonnegative(note: str = "") -> Range:
    return Range(low=0.0, low_open=False, note=note)


def interval(low: float, high: float, note: str = "", closed: bool = False) -> Range:
    return Range(low=low, high=high, low_open=not closed, high_open=not closed, note=note)


def finite(note: str = "") -> Range:
    return Range(note=note)


# Where no plausible range is declared: magnitudes up to 10^6 in the declared unit.
PLAUSIBLE_MAGNITUDE = 1e6


@dataclasses.dataclass(frozen=True)
class ParamSpec:
    """What a parameter field declares: ``range`` is where the model is defined (a mass
    must be > 0); ``plausible`` is where a robustness question lives (a mass scale of
    10^308 is a typo), refused at the boundary unless the user widens it explicitly."""

    unit: str
    doc: str
    range: Range
    plausible: Range
    log_scale: bool = False  # a ratio (x nominal): log axes, geometric grids and midpoints


def plausible_default(range: Range) -> Range:
    """``range`` cut to magnitudes of at most :data:`PLAUSIBLE_MAGNITUDE`."""
    low = max(range.low, -PLAUSIBLE_MAGNITUDE)
    high = min(range.high, PLAUSIBLE_MAGNITUDE)
    return Range(
        low=low,
        high=high,
        low_open=range.low_open and low == range.low,
        high_open=range.high_open and high == range.high,
        allow_inf=range.allow_inf,  # inf is a switch (x_fail = inf: never), not a magnitude
    )


def param(
    default,
    unit: str,
    doc: str,
    range: Range | None = None,
    plausible: tuple[float, float] | None = None,
    log_scale: bool = False,
):
    """A dataclass field declaring a traced parameter (``unit`` may be ``""``).

    ``plausible``: the closed interval ``(low, high)`` where a study of this number makes
    sense (default: ``range`` cut to magnitudes <= :data:`PLAUSIBLE_MAGNITUDE`).
    ``log_scale``: the number is a ratio, naturally seen on a log scale (figures, default
    boundary grids); declared here, never guessed from the name.
    """
    range = range or finite()
    if plausible is None:
        sensible = plausible_default(range)
    else:
        sensible = Range(low=plausible[0], high=plausible[1], low_open=False, high_open=False)
    spec = ParamSpec(unit=unit, doc=doc, range=range, plausible=sensible, log_scale=log_scale)
    return dataclasses.field(default=default, metadata={"param": spec})


@dataclasses.dataclass(frozen=True)
class Constraint:
    """``field > other`` between two fields of one parameter class (eq. 25's
    ``Lambda_i > zeta_i``). Declared, not coded, so that a tuner can keep it true by
    construction (``field = other + positive``)."""

    field: str
    other: str
    note: str = ""

    @property
    def fields(self) -> tuple[str, str]:
        return (self.field, self.other)

    def ok(self, value, other):
        return value > other

    def allowed(self, prefix: str, value, other) -> str:
        del value
        note = f" ({self.note})" if self.note else ""
        return f"> {prefix}{self.other} = {other:g}{note}"


def is_concrete(value) -> bool:
    """True for Python numbers, NumPy values and non-traced JAX arrays (and nests of them)."""
    leaves = jax.tree_util.tree_leaves(value)
    return bool(leaves) and all(
        isinstance(x, (int, float, np.ndarray, np.generic))
        or (isinstance(x, jax.Array) and not isinstance(x, jax.core.Tracer))
        for x in leaves
    )


def format_value(value) -> str:
    arr = np.asarray(value, dtype=float)
    if arr.size == 1:
        return f"{float(arr.ravel()[0]):g}"
    return np.array2string(arr.ravel()[:3], precision=6)


def check(name: str, value, ok, allowed: str) -> None:
    """Raise ``ValueError("<name> = <value>: must be <allowed>")`` unless ``ok(value)``.

    ``value`` may be a batch (an array of candidate values); every element must pass, and
    the message shows the first failing ones.
    """
    arr = np.asarray(value, dtype=float)
    with np.errstate(invalid="ignore"):
        good = np.asarray(ok(arr), dtype=bool)
    if not np.all(good):
        bad = arr[~good] if arr.ndim else arr
        raise BadInput(f"{name} = {format_value(bad)}: must be {allowed}")


def param_specs(cls) -> dict[str, ParamSpec]:
    """Field name -> declaration, in field order."""
    return {f.name: f.metadata["param"] for f in dataclasses.fields(cls) if "param" in f.metadata}


def validate(obj, prefix: str | None = None) -> None:
    """Check every declared field and every constraint of a concrete parameter object."""
    prefix = type(obj).prefix if prefix is None else prefix
    for name, spec in param_specs(type(obj)).items():
        value = getattr(obj, name)
        if is_concrete(value):
            check(prefix + name, value, spec.range.contains, spec.range.text(spec.unit))
    for c in getattr(type(obj), "constraints", ()):
        values = [getattr(obj, f) for f in c.fields]
        if not is_concrete(values):
            continue
        arrays = np.broadcast_arrays(*(np.asarray(v, float) for v in values))
        with np.errstate(invalid="ignore"):
            good = np.asarray(c.ok(*arrays), bool)
        if not np.all(good):
            i = np.flatnonzero(~np.broadcast_to(good, arrays[0].shape))[0] if good.ndim else ()
            shown = [float(a.ravel()[i]) if a.ndim else float(a) for a in arrays]
            raise BadInput(
                f"{prefix}{c.fields[0]} = {shown[0]:g}: must be {c.allowed(prefix, *shown)}"
            )


def pytree_dataclass(cls):
    """Freeze ``cls`` as a dataclass, register every field as a pytree child, and check
    declared fields (:func:`validate`) whenever a user constructs one with concrete values.

    Unflattening bypasses ``__init__`` (JAX rebuilds these with tracers and placeholders),
    so nothing is checked inside traced code. A class may set ``prefix`` (the dotted name
    of its fields in the parameter space, e.g. ``"plant."``) and ``constraints``.
    """
    own_post_init = cls.__dict__.get("__post_init__")

    def __post_init__(self):
        if own_post_init is not None:
            own_post_init(self)
        validate(self)

    cls.__post_init__ = __post_init__
    if not hasattr(cls, "prefix"):
        cls.prefix = ""
    cls = dataclasses.dataclass(frozen=True)(cls)
    names = tuple(f.name for f in dataclasses.fields(cls))

    def flatten(obj):
        return tuple(getattr(obj, n) for n in names), None

    def unflatten(_, children):
        obj = object.__new__(cls)
        for n, c in zip(names, children, strict=True):
            object.__setattr__(obj, n, c)
        return obj

    jax.tree_util.register_pytree_node(cls, flatten, unflatten)
    return cls
