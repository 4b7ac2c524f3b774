"""The controllers by name: each name, its factory, its static options and its gains.

A :class:`ControllerSpec` (a name and its static options, hashable) is what a
:class:`~ipcjax.sim.params.SimConfig` holds; :func:`make` turns it into the
:class:`~ipcjax.control.base.Controller` the simulator runs. Everything that depends on
*which* controller it is -- its gains family, whether it draws from a PRNG key, which
options it takes -- is looked up here, and nowhere else.

Adding a controller takes one module and one call::

    ipcjax.register("pdi", make_pdi, gains=PdiGains, description="PD with integral action")
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from typing import Any

from ipcjax.control.base import Controller
from ipcjax.control.gains import (
    ElmHnftsmGains,
    ElmHntsmGains,
    HnftsmGains,
    HntsmGains,
    HsmcGains,
    LqrGains,
)
from ipcjax.control.lqr import lqr
from ipcjax.control.smc import COMPOSITIONS, ELM_LAWS, SWITCHINGS, hierarchical_smc
from ipcjax.counts import COUNTS
from ipcjax.errors import BadInput

__all__ = [
    "Option",
    "Entry",
    "ControllerSpec",
    "register",
    "unregister",
    "registered",
    "entry",
    "option_names",
    "options_named",
    "spec_label",
    "make",
    "CONTROLLERS",
]


@dataclasses.dataclass(frozen=True)
class Option:
    """A static option of a controller factory: its default, and the allowed values
    (``choices``) or a check with the text of the allowed range."""

    default: Any
    choices: tuple | None = None
    check: Callable[[Any], bool] | None = None
    allowed: str = ""
    doc: str = ""

    def parse(self, name: str, text: str):
        """A command-line string as a value, typed like the default (an integer, a
        number, true/false, or text)."""
        if isinstance(self.default, bool):
            if text.lower() not in ("true", "false"):
                raise BadInput(f"{name} = {text!r}: must be true or false")
            return text.lower() == "true"
        for kind, what in ((int, "an integer"), (float, "a number")):
            if isinstance(self.default, kind):
                try:
                    return kind(text)
                except ValueError:
                    raise BadInput(f"{name} = {text!r}: must be {what}") from None
        return text

    def validate(self, name: str, value) -> None:
        if self.choices is not None and value not in self.choices:
            shown = ", ".join(str(c) for c in self.choices)
            raise BadInput(f"{name} = {value!r}: must be one of {shown}")
        if self.check is not None and not self.check(value):
            raise BadInput(f"{name} = {value!r}: must be {self.allowed}")


@dataclasses.dataclass(frozen=True)
class Entry:
    """A registered controller."""

    name: str
    factory: Callable[..., Controller]
    gains: type
    options: dict[str, Option]
    uses_key: bool
    description: str


_REGISTRY: dict[str, Entry] = {}


def register(
    name: str,
    factory: Callable[..., Controller],
    *,
    gains: type,
    options: dict[str, Option] | None = None,
    uses_key: bool = False,
    description: str = "",
) -> Entry:
    """Make ``name`` a controller that sweeps, the command line and the tuner can use.

    Args:
        name: the controller's name (``--controller NAME``).
        factory: ``factory(**options) -> Controller``.
        gains: its parameter pytree class (its defaults are the default gains; every field
            is named ``gains.<field>`` in the parameter space).
        options: static options of the factory, by keyword.
        uses_key: whether ``init`` draws from the rollout's PRNG key (sweeps then run
            several seeds per point).
        description: one line for ``ipcjax params`` and ``--help``.
    """
    if name in _REGISTRY:
        raise BadInput(f"controller {name!r} is already registered")
    e = Entry(name, factory, gains, dict(options or {}), uses_key, description)
    _REGISTRY[name] = e
    return e


def unregister(name: str) -> None:
    """Remove a controller registered with :func:`register` (tests use this)."""
    _REGISTRY.pop(name, None)
    make.cache_clear()


def _with_installed() -> dict[str, Entry]:
    """The registry, after loading the installed plugins (entry points) once."""
    from ipcjax import plugins

    plugins.load_installed()
    return _REGISTRY


def registered() -> tuple[str, ...]:
    """Every controller name, in registration order (installed plugins included)."""
    return tuple(_with_installed())


def option_names() -> tuple[str, ...]:
    """Every static option any registered controller takes (the option columns of tables)."""
    out: list[str] = []
    for e in _with_installed().values():
        out.extend(k for k in e.options if k not in out)
    return tuple(out)


def options_named(option: str) -> dict[str, Option]:
    """Controller name -> its declaration of ``option``, for the controllers that take it."""
    return {n: e.options[option] for n, e in _with_installed().items() if option in e.options}


def _present(value) -> bool:
    """False for the missing values a table holds: None, NaN, pandas.NA."""
    if value is None:
        return False
    try:
        return bool(value == value)
    except TypeError:  # pandas.NA refuses to be a bool
        return False


def spec_label(name: str, options: dict) -> str:
    """Legend text for a controller and its options (missing options skipped); works for
    names no longer registered, as a saved table may hold them."""
    # a table column mixing missing and integer values (n_hidden) holds them as floats
    given = {
        k: int(v) if isinstance(v, float) and v.is_integer() else v
        for k, v in options.items()
        if _present(v)
    }
    try:
        return ControllerSpec(name, **given).label
    except ValueError:
        shown = ", ".join(f"{k} {v}" for k, v in given.items())
        return name + (f" ({shown})" if shown else "")


def entry(name: str) -> Entry:
    if name not in _REGISTRY and name not in _with_installed():
        raise BadInput(
            f"controller = {name!r}: must be one of {', '.join(_REGISTRY)} (a controller of "
            "your own: --plugin MODULE, or plugins = [...] in the file)"
        )
    return _REGISTRY[name]


class ControllerSpec:
    """A controller's static structure: its name and every option (defaults filled in).

    Hashable, so it can sit in a jit-static :class:`~ipcjax.sim.params.SimConfig`; options
    read as attributes (``spec.composition``). Options a controller does not take are
    refused, so a spec never carries a setting that does nothing.
    """

    __slots__ = ("name", "options")

    def __init__(self, name: str = "elm-hnftsm", **options):
        e = entry(name)
        for key in options:
            if key not in e.options:
                takes = ", ".join(e.options) or "none"
                raise BadInput(f"controller {name} has no option {key!r} (its options: {takes})")
        filled = {}
        for key, opt in e.options.items():
            value = options.get(key, opt.default)
            opt.validate(key, value)
            filled[key] = value
        object.__setattr__(self, "name", name)
        object.__setattr__(self, "options", tuple(filled.items()))

    def __setattr__(self, key, value):
        raise AttributeError("ControllerSpec is immutable")

    def __getattr__(self, key):
        for k, v in object.__getattribute__(self, "options"):
            if k == key:
                return v
        raise AttributeError(f"controller {self.name} has no option {key!r}")

    @classmethod
    def of(cls, controller: str | ControllerSpec) -> ControllerSpec:
        """``controller`` itself if it is a spec, else the named controller with its
        default options (what every function taking either calls first)."""
        return controller if isinstance(controller, cls) else cls(controller)

    def __eq__(self, other):
        return isinstance(other, ControllerSpec) and (self.name, self.options) == (
            other.name,
            other.options,
        )

    def __hash__(self):
        return hash((self.name, self.options))

    def __repr__(self):
        opts = "".join(f", {k}={v!r}" for k, v in self.options)
        return f"ControllerSpec({self.name!r}{opts})"

    def __reduce__(self):
        return (_spec_from_items, (self.name, self.options))

    @property
    def entry(self) -> Entry:
        return entry(self.name)

    @property
    def uses_key(self) -> bool:
        return self.entry.uses_key

    def option_dict(self) -> dict:
        return dict(self.options)

    def replace(self, **options) -> ControllerSpec:
        return ControllerSpec(self.name, **{**self.option_dict(), **options})

    @property
    def label(self) -> str:
        """The name, with the options that differ from their defaults (for legends)."""
        e = self.entry
        changed = [f"{k} {v}" for k, v in self.options if v != e.options[k].default]
        return self.name + (f" ({', '.join(changed)})" if changed else "")


def _spec_from_items(name, options):
    return ControllerSpec(name, **dict(options))


@functools.cache
def make(spec: ControllerSpec) -> Controller:
    """The :class:`Controller` of a spec (one object per spec, so jit caches are shared).

    A controller of a user's own (registered from outside :mod:`ipcjax`) comes checked:
    what its ``init`` and ``step`` raise, and a ``step`` whose outputs the loop cannot
    carry, is bad input naming the controller and its module (:func:`_checked`).
    """
    e = spec.entry
    controller = e.factory(**spec.option_dict())
    if not _is_ours(e):
        controller = _checked(controller, e)
    return controller


def _is_ours(e: Entry) -> bool:
    return getattr(e.factory, "__module__", "").startswith("ipcjax.")


def _checked(controller: Controller, e: Entry) -> Controller:
    """``controller`` whose functions name it when they fail, and whose ``step`` outputs
    are checked when first traced (shapes are static: the check costs nothing per sample).

    The loop needs ``u`` a scalar force of a floating type (one rollout's ``step`` sees one
    state ``x`` of shape (4,); sweeps ``vmap`` it), the next state of the same structure,
    shapes and types as the state it was given (the scan carries it), and ``info.d_hat`` a
    scalar where the controller estimates the disturbance (SPEC §8, ``estimation_rms``).
    """
    import jax
    import jax.numpy as jnp

    who = f"controller {e.name!r} (from {getattr(e.factory, '__module__', '?')})"

    def blamed(part, fn, *args):
        from ipcjax.interrupt import Interrupted

        try:
            return fn(*args)
        except Interrupted:  # a signal, not the controller's failure
            raise
        except BadInput as exc:  # the controller's own check, or ipcjax's on what it built
            raise BadInput(exc if who in str(exc) else f"{who}: {exc}") from None
        except SystemExit as exc:
            raise BadInput(f"{who}: its {part} called sys.exit({exc.code!r})") from None
        except Exception as exc:  # noqa: BLE001 - the user's code failed: say whose
            first = (str(exc).splitlines() or [""])[0][:200]
            raise BadInput(f"{who}: its {part} raised {type(exc).__name__}: {first}") from None

    def shapes(tree):
        return jax.tree.structure(tree), [
            (jnp.shape(x), jnp.result_type(x)) for x in jax.tree.leaves(tree)
        ]

    def init(gains, model, key):
        return blamed("init", controller.init, gains, model, key)

    def step(gains, model, state, x, t):
        out = blamed("step", controller.step, gains, model, state, x, t)
        if not (isinstance(out, tuple) and len(out) == 3):
            raise BadInput(
                f"{who}: its step must return (u, state, info), not {type(out).__name__}"
            )
        u, new_state, info = out
        if jnp.shape(u) != () or not jnp.issubdtype(jnp.result_type(u), jnp.floating):
            raise BadInput(
                f"{who}: its step returned u of shape {jnp.shape(u)} and type "
                f"{jnp.result_type(u)}; u must be one force (shape (), a float), N"
            )
        if shapes(new_state) != shapes(state):
            raise BadInput(
                f"{who}: its step returned a state {shapes(new_state)[1]} unlike the state "
                f"it was given {shapes(state)[1]}; the loop carries one structure"
            )
        if controller.estimates_disturbance and jnp.shape(getattr(info, "d_hat", None)) != ():
            raise BadInput(
                f"{who}: estimates_disturbance is set, so info.d_hat must be a scalar force"
            )
        return out

    return controller._replace(init=init, step=step)


# --- the paper's five controllers (SPEC §6) and the LQR baseline --------------------------

_COMPOSITION = Option(
    "hierarchical", COMPOSITIONS, doc="SPEC §4 law, or eqs. (27)-(29), (34) as printed"
)
_SWITCHING = Option("sat", SWITCHINGS, doc="sat(S/phi) (Remark 2) or sign(S) (eq. 34)")
_ELM_LAW = Option("lyapunov", ELM_LAWS, doc="SPEC §5 law, or eqs. (37), (38), (41) as printed")
_N_HIDDEN = Option(
    20,
    check=lambda n: (
        isinstance(n, int) and not isinstance(n, bool) and 1 <= n <= COUNTS["n_hidden"].maximum
    ),
    allowed=f"an integer in 1 ... {COUNTS['n_hidden'].maximum:,} ({COUNTS['n_hidden'].why})",
    doc="ELM hidden nodes N (paper: 20)",
)
_SMC_OPTIONS = {"composition": _COMPOSITION, "switching": _SWITCHING}
_ELM_OPTIONS = {**_SMC_OPTIONS, "elm_law": _ELM_LAW, "n_hidden": _N_HIDDEN}

register(
    "hsmc",
    hierarchical_smc,
    gains=HsmcGains,
    options=_SMC_OPTIONS,
    description="hierarchical SMC, linear surfaces (eq. 55)",
)
register(
    "hntsm",
    hierarchical_smc,
    gains=HntsmGains,
    options=_SMC_OPTIONS,
    description="hierarchical nonsingular terminal SMC (eq. 56, SPEC §3)",
)
register(
    "elm-hntsm",
    hierarchical_smc,
    gains=ElmHntsmGains,
    options=_ELM_OPTIONS,
    uses_key=True,
    description="HNTSM with the ELM disturbance estimator (SPEC §5)",
)
register(
    "hnftsm",
    hierarchical_smc,
    gains=HnftsmGains,
    options=_SMC_OPTIONS,
    description="hierarchical nonsingular fast terminal SMC (eqs. 23-24)",
)
register(
    "elm-hnftsm",
    hierarchical_smc,
    gains=ElmHnftsmGains,
    options=_ELM_OPTIONS,
    uses_key=True,
    description="the paper's proposed controller: HNFTSM with the ELM estimator",
)
register(
    "lqr",
    lqr,
    gains=LqrGains,
    description="LQR on the linearisation at upright, nominal model (baseline, SPEC §6)",
)

# The names registered by the library itself, in SPEC §6 order.
CONTROLLERS = tuple(_REGISTRY)  # the built-in ones (SPEC §6 and the LQR baseline)
