"""The named parameter space: every traced number of a rollout by a stable dotted name.

- ``plant.m``, ``plant.M``, ``plant.L``, ``plant.g``: the nominal plant (Table 1),
  :class:`~ipcjax.model.plant.PlantParams`;
- ``gains.<field>`` (``gains.k1``, ``gains.zeta2``, ``gains.eta`` ...): the controller's
  gains, declared by its family in :mod:`ipcjax.control.gains`;
- ``cart_mass_scale``, ``shock_amplitude``, ``theta0`` ...: the scenario (SPEC §7),
  :class:`~ipcjax.model.scenarios.Scenario`; ``mass_scale`` (derived) sets both mass
  scales;
- ``dt``: the sample time; ``limits.theta_fail``, ``limits.x_fail``: failure limits
  (SPEC §2); ``settling.band_x``, ``settling.band_theta``: settling bands (SPEC §8).

Each name is declared once, on its pytree field (:func:`ipcjax._pytree.param`: unit, range,
description); the command line (``--set NAME=VALUE``, ``ipcjax params``), sweep axes, the
columns of the rollout tables and the axis labels of the figures all read it from here.
Setting a value never re-traces: :func:`set` replaces a leaf, which may be a traced value
or a batch (a sweep sets whole columns at once).
"""

from __future__ import annotations

import contextlib
import contextvars
import dataclasses
import difflib
import functools
import types
from collections.abc import Mapping

import jax
import numpy as np

from ipcjax._pytree import Range, check, is_concrete, param_specs, positive
from ipcjax.control.registry import ControllerSpec, entry, registered
from ipcjax.errors import BadInput
from ipcjax.model.failure import Limits
from ipcjax.model.plant import PlantParams
from ipcjax.model.scenarios import Scenario
from ipcjax.sim.params import Settling, SimParams, Surrogates

__all__ = [
    "ParamInfo",
    "names",
    "info",
    "label",
    "get",
    "set",
    "update",
    "sets_of",
    "check_distinct",
    "implausible_allowed",
]


@dataclasses.dataclass(frozen=True)
class ParamInfo:
    """One named number."""

    name: str
    unit: str
    default: float
    range: Range
    doc: str
    group: str  # plant | gains | scenario | sample | limits | settling | surrogate | derived
    path: tuple[str, ...]  # attributes from SimParams to the leaf; () for a derived name
    sets: tuple[str, ...] = ()  # a derived name: the names it sets
    plausible: Range | None = None  # where a study makes sense (None: all of ``range``)
    log_scale: bool = False  # a ratio: log axes and geometric grids (declared, not guessed)

    @property
    def allowed(self) -> str:
        return self.range.text(self.unit)

    def check(self, value, label: str | None = None) -> None:
        """Refuse a concrete ``value`` (or batch) outside ``range``, or outside
        ``plausible`` unless :func:`implausible_allowed` is on; one line naming both."""
        check(label or self.name, value, self.range.contains, self.allowed)
        self.check_plausible(value, label)

    def check_plausible(self, value, label: str | None = None) -> None:
        """The ``plausible`` half of :meth:`check`."""
        if self.plausible is not None and not _ALLOW_IMPLAUSIBLE.get():
            check(
                label or self.name,
                value,
                self.plausible.contains,
                f"{self.plausible.text(self.unit)}, the plausible range of {self.name} "
                f"(widen it with --allow-implausible, or allow_implausible = true in a "
                f"design file, to anything {self.allowed})",
            )

    @property
    def label(self) -> str:
        """``"name (unit)"``, for axis labels."""
        return f"{self.name} ({self.unit})" if self.unit and self.unit != "1" else self.name


@functools.lru_cache(maxsize=256)
def _group(cls, group: str, path: tuple[str, ...]) -> Mapping[str, ParamInfo]:
    # Cached per class (a declaration never changes once its class exists; a re-registered
    # controller brings a new class): building these is most of what a lookup costs, and
    # a design file or a slider move looks names up hundreds of times.
    out = {}
    defaults = {f.name: f.default for f in dataclasses.fields(cls)}
    for field, spec in param_specs(cls).items():
        name = cls.prefix + field
        out[name] = ParamInfo(
            name,
            spec.unit,
            defaults[field],
            spec.range,
            spec.doc,
            group,
            path + (field,),
            plausible=spec.plausible,
            log_scale=spec.log_scale,
        )
    return types.MappingProxyType(out)


_DERIVED = {
    "mass_scale": ParamInfo(
        "mass_scale",
        "x nominal",
        1.0,
        positive(),
        "scales the cart and the pendulum mass together (the paper's 'up to 300 %')",
        "derived",
        (),
        sets=("cart_mass_scale", "pole_mass_scale"),
        plausible=Range(1e-2, 1e2, low_open=False, high_open=False),
        log_scale=True,
    )
}

# Off: values outside a name's plausible range are refused (see ParamInfo.check).
_ALLOW_IMPLAUSIBLE: contextvars.ContextVar[bool] = contextvars.ContextVar(
    "ipcjax_allow_implausible", default=False
)


@contextlib.contextmanager
def implausible_allowed(allow: bool = True):
    """Inside, :func:`set` accepts any value in a name's ``range``, not only its
    ``plausible`` one: for a user who means a mass scale of 10^4."""
    token = _ALLOW_IMPLAUSIBLE.set(bool(allow) or _ALLOW_IMPLAUSIBLE.get())
    try:
        yield
    finally:
        _ALLOW_IMPLAUSIBLE.reset(token)


def _common() -> dict[str, ParamInfo]:
    out = {}
    out.update(_group(PlantParams, "plant", ("plant",)))
    out.update(_group(Scenario, "scenario", ("scenario",)))
    out.update(_DERIVED)
    out.update(_group(SimParams, "sample", ()))
    out.update(_group(Limits, "limits", ("limits",)))
    out.update(_group(Settling, "settling", ("settling",)))
    out.update(_group(Surrogates, "surrogate", ("surrogate",)))
    return out


def _gains_cls(controller) -> type:
    name = controller.name if isinstance(controller, ControllerSpec) else controller
    return entry(name).gains


def names(controller: str | ControllerSpec | None = None) -> dict[str, ParamInfo]:
    """Every name a rollout of ``controller`` has, in a stable order (its gains first).

    Without a controller: every name but the gains.
    """
    common = _common()
    if controller is None:
        return common
    return {**_group(_gains_cls(controller), "gains", ("gains",)), **common}


def _unknown(name: str, known) -> BadInput:
    close = difflib.get_close_matches(name, list(known), n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    return BadInput(f"parameter {name!r}: unknown{hint}; `ipcjax params` lists every name")


def info(name: str, controller: str | ControllerSpec | None = None) -> ParamInfo:
    """The declaration of ``name``. A ``gains.*`` name without a controller is looked up in
    every registered controller's gains (the first that has it)."""
    if controller is not None:
        known = names(controller)
        if name in known:
            return known[name]
        if name.startswith("gains."):
            cls = _gains_cls(controller)
            takes = ", ".join(cls.prefix + f for f in param_specs(cls))
            cname = controller.name if isinstance(controller, ControllerSpec) else controller
            raise BadInput(f"{name}: controller {cname} has no such gain (its gains: {takes})")
        raise _unknown(name, known)
    common = _common()
    if name in common:
        return common[name]
    every = dict(common)
    for c in registered():
        for n, i in _group(entry(c).gains, "gains", ("gains",)).items():
            every.setdefault(n, i)
    if name in every:
        return every[name]
    raise _unknown(name, every)


def label(name: str, controllers=()) -> str:
    """Axis label ``"name (unit)"``; a gain whose unit differs between the given
    controllers' families shows each unit."""
    units = []
    for c in controllers or (None,):
        try:
            u = info(name, c).unit
        except ValueError:
            continue
        if u not in units:
            units.append(u)
    units = [u for u in units if u and u != "1"]
    return f"{name} ({' | '.join(units)})" if units else name


def _leaf(params: SimParams, path):
    obj = params
    for attr in path:
        obj = getattr(obj, attr)
    return obj


def _replace(obj, path, value):
    if len(path) == 1:
        return dataclasses.replace(obj, **{path[0]: value})
    child = getattr(obj, path[0])
    return dataclasses.replace(obj, **{path[0]: _replace(child, path[1:], value)})


def _resolve(params: SimParams, name: str) -> ParamInfo:
    if name.startswith("gains."):
        cls = type(params.gains)
        field = name[len("gains.") :]
        specs = param_specs(cls)
        if field not in specs:
            takes = ", ".join(cls.prefix + f for f in specs)
            owners = [c for c in registered() if entry(c).gains is cls]
            whose = f"controller {owners[0]}" if owners else cls.__name__
            raise BadInput(f"{name}: {whose} has no such gain (its gains: {takes})")
        return _group(cls, "gains", ("gains",))[name]
    common = _common()
    if name not in common:
        return info(name)  # raises with a hint, or finds it among other gains
    return common[name]


def get(params: SimParams, name: str):
    """The value of ``name`` in ``params`` (for ``mass_scale``: the common scale)."""
    i = _resolve(params, name)
    if i.sets:
        values = [get(params, n) for n in i.sets]
        if is_concrete(values) and not all(np.array_equal(values[0], v) for v in values[1:]):
            raise BadInput(f"{name} is not defined here: {', '.join(i.sets)} differ")
        return values[0]
    return _leaf(params, i.path)


def set(params: SimParams, name: str, value, label: str | None = None) -> SimParams:
    """``params`` with ``name`` set to ``value`` (a number, an array of a batch, a tracer).

    A concrete value is checked against the name's declared range; the message names
    ``label`` (what the user typed: ``--mass-scale``, a TOML key) or else ``name``.
    """
    i = _resolve(params, name)
    _check_numeric(value, label or name)
    if is_concrete(value):
        i.check(value, label)
    if i.sets:
        for n in i.sets:
            params = set(params, n, value, label or name)
        return params
    return _replace(params, i.path, value)


def _check_numeric(value, label: str) -> None:
    """Refuse what is not a number, an array of numbers or a tracer: a string (``"2"``,
    which NumPy would read as 2.0 and JAX refuses deep inside a trace), a bool (a mass
    scale of ``True``), ``None``."""
    for leaf in jax.tree_util.tree_leaves(value, is_leaf=lambda x: x is None):
        if isinstance(leaf, jax.core.Tracer):
            continue
        numeric = isinstance(leaf, (int, float, np.ndarray, np.generic, jax.Array))
        if numeric and not isinstance(leaf, (bool, np.bool_)):
            numeric = np.asarray(leaf).dtype.kind in "iuf"
        if not numeric or isinstance(leaf, (bool, np.bool_)):
            raise BadInput(
                f"{label} = {leaf!r}: must be a number or an array of numbers "
                f"(not a {type(leaf).__name__})"
            )


def sets_of(name: str) -> frozenset[str]:
    """The numbers ``name`` sets: itself, or a derived name's (``mass_scale``: both mass
    scales). Two names overlap where these meet."""
    return frozenset(info(name).sets or (name,))


def check_distinct(names, labels: Mapping[str, str] | None = None) -> None:
    """Refuse two names that set the same number (``mass_scale`` with
    ``cart_mass_scale``): which one wins would depend on their order.
    ``labels``: name -> what the user typed, for the message."""
    labels = labels or {}
    names = list(names)
    sets = {n: sets_of(n) for n in names}
    for k, a in enumerate(names):
        for b in names[k + 1 :]:
            common = sets[a] & sets[b]
            if common:
                raise BadInput(
                    f"{labels.get(a, a)} and {labels.get(b, b)} both set "
                    f"{sorted(common)[0]}: use one"
                )


def update(params: SimParams, values: Mapping[str, object], labels=None) -> SimParams:
    """:func:`set` for each ``name: value`` (``labels``: name -> what the user typed)."""
    labels = labels or {}
    for name, value in values.items():
        params = set(params, name, value, labels.get(name))
    return params
