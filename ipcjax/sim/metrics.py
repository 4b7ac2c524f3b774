"""Per-rollout metrics (SPEC §8): each declared once, accumulated online in the scan carry.

A :class:`Metric` is a name, a unit, a description, its direction (lower is better, or not
an ordering), whether it is smooth (a gradient may use it), and its :class:`Reduction`: how
it folds one sample into a fixed-size carry and what it reports at the end. Everything
else reads the declarations -- the rollout's carry, the sweep table's columns, the
summaries, the reports, the figures' labels, the tuning objective, the worst-case
severities and ``ipcjax metrics``. :func:`register` adds one (``docs/extending.md``).

Memory does not grow with the horizon: each sample folds into the carry, and
:func:`finalize` turns it into :class:`Metrics`.

Conventions:
- State metrics (RMS, maxima, settling) cover the samples ``t = 0, dt, ..., T``
  (``n + 1`` samples, ``t = 0`` included, eq. 54); control metrics cover the ``n`` held
  inputs ``u_0 ... u_(n-1)``.
- A failed rollout's metrics cover the samples before its failure (its frozen tail is not
  averaged in: a frozen-state convention, holding the last state to ``T``, would give RMS
  values several times larger); the maxima ``max_abs_theta`` and ``max_abs_x`` also count
  the failing sample itself (:class:`Crossing`), so an angle-limit failure reports a
  maximum beyond the limit. Statistics treat a failed rollout as a failure, never as a
  number.
- Settling time is the last sample time at which the error was outside its band; a rollout
  still outside at ``T``, or failed, is *not settled* (``nan``, censored).
- Missing values are ``nan``: settling time of an unsettled rollout, ``estimation_rms``
  for a controller that estimates no disturbance, ``failure_time`` of a rollout that did not
  fail, the smooth surrogates of a rollout that did not ask for them
  (``SimConfig(surrogates=True)``: tuning, sensitivities and the worst-case search do).
  Each declaration says what its ``nan`` means to a limit state (:attr:`Metric.nan`,
  :attr:`Metric.requires`): a value not reached by ``T`` is above every threshold, a
  metric the controller does not have is an error, any other ``nan`` is a failure.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterator, Mapping
from typing import Any, Literal, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ipcjax.errors import BadInput
from ipcjax.model.failure import FAILURE_REASONS

__all__ = [
    "Metric",
    "Reduction",
    "StateSample",
    "ControlSample",
    "Crossing",
    "Final",
    "Accumulator",
    "Metrics",
    "FAILURE_REASONS",
    "register",
    "unregister",
    "declared",
    "metric",
    "metric_names",
    "table_metric_names",
    "surrogate_names",
    "smooth_names",
    "summary_names",
    "state_sum",
    "control_sum",
    "init",
    "add_state",
    "add_control",
    "add_crossing",
    "finalize",
    "to_dict",
]


# -- what a reduction sees ----------------------------------------------------------------


class StateSample(NamedTuple):
    """One state sample ``x_k`` at ``t`` (s): the errors and the settings metrics use."""

    alive: jax.Array  # bool: the rollout had not failed before this sample
    t: jax.Array  # s
    e_x: jax.Array  # m, cart position error x - x_ref
    e_theta: jax.Array  # rad, angle error
    band_x: jax.Array  # m, settling band
    band_theta: jax.Array  # rad, settling band
    dt: jax.Array  # s, sample time
    theta_fail: jax.Array  # rad, failure angle
    surrogate: Any  # ipcjax.sim.params.Surrogates (beta_theta, warn_fraction, eps_u)


class ControlSample(NamedTuple):
    """One held input ``u_k`` (N) and the disturbance estimation error ``d_hat - d`` (N)."""

    alive: jax.Array  # bool
    first: jax.Array  # bool: u_0, which has no predecessor
    u: jax.Array  # N
    prev_u: jax.Array  # N, u_(k-1) (0 before the first)
    est_error: jax.Array  # N
    dt: jax.Array  # s
    surrogate: Any


class Crossing(NamedTuple):
    """The sample that failed (the loop keeps the state before it)."""

    fails_now: jax.Array  # bool
    e_x: jax.Array  # m
    e_theta: jax.Array  # rad


class Final(NamedTuple):
    """What the end of a rollout gives every metric."""

    dt: jax.Array  # s
    n_states: jax.Array  # state samples folded in (at least 1)
    n_controls: jax.Array  # control samples folded in (at least 1)
    failed: jax.Array  # bool
    failure_time: jax.Array  # s
    failure_reason: jax.Array  # int, index into FAILURE_REASONS
    estimates_disturbance: bool  # static: the controller estimates d
    surrogate: Any
    nan: jax.Array  # nan in the rollout's precision


def _zero(dtype):
    return jnp.zeros((), dtype)


def _final_carry(carry, f: Final):
    return carry


@dataclasses.dataclass(frozen=True)
class Reduction:
    """How a metric is computed online: ``init(dtype) -> carry``, then ``state`` (each of the
    ``n + 1`` state samples), ``control`` (each of the ``n`` inputs) and ``crossing`` (the
    failing sample, if any) fold into the carry -- each may be ``None`` (not used) -- and
    ``final(carry, Final)`` is the metric's value. The carry is any pytree of scalars."""

    init: Callable[[Any], Any] = _zero
    state: Callable[[Any, StateSample], Any] | None = None
    control: Callable[[Any, ControlSample], Any] | None = None
    crossing: Callable[[Any, Crossing], Any] | None = None
    final: Callable[[Any, Final], jax.Array] = _final_carry

    @property
    def online(self) -> bool:
        """Whether it folds samples (else ``final`` alone gives the value, from ``Final``)."""
        return any(f is not None for f in (self.state, self.control, self.crossing))


Kind = Literal["float", "bool", "reason"]
NanMeaning = Literal["failure", "inf"]
NAN_MEANINGS = ("failure", "inf")  # Metric.nan


@dataclasses.dataclass(frozen=True)
class Metric:
    """One per-rollout metric, declared once.

    Attributes:
        name: column name (a Python identifier).
        unit: its unit (``"1"``: dimensionless, ``""``: a flag or a reason).
        description: one line, with the equation or SPEC section that defines it.
        reduce: how it is accumulated (:class:`Reduction`).
        lower_is_better: ``True`` for an error or a cost, ``False`` for a margin, ``None``
            where it is no ordering (a flag, a reason, a time of failure).
        smooth: differentiable in the parameters (a gradient may use it: tuning objectives,
            local sensitivities).
        surrogate: accumulated only with ``SimConfig(surrogates=True)`` (a smooth stand-in
            that only gradient methods need); ``nan`` otherwise, and not in sweep tables.
        summary: summaries give its median and quartiles per design cell.
        kind: ``"float"``, ``"bool"`` (``failed``) or ``"reason"`` (``failure_reason``).
        label: a short label for figures (default: the name).
        nan: what a ``nan`` value of this metric means where a limit state bounds it
            (``limit = "METRIC > VALUE"``, docs/reliability.md "Metrics that can be nan"):
            ``"inf"``: a value not reached within the horizon (a rollout not settled by
            ``T``, one that did not fail: its time is later than any threshold), so it is
            above every threshold; ``"failure"``: no value exists, and the rollout counts
            as a failure, never as safe.
        requires: the :class:`~ipcjax.control.base.Controller` attribute without which
            the metric does not exist at all (``estimation_rms``:
            ``"estimates_disturbance"``): a limit on it for such a controller is an error,
            not a column of ``nan``.
    """

    name: str
    unit: str
    description: str
    reduce: Reduction = Reduction()
    lower_is_better: bool | None = True
    smooth: bool = False
    surrogate: bool = False
    summary: bool = False
    kind: Kind = "float"
    label: str = ""
    nan: NanMeaning = "failure"
    requires: str | None = None

    def __post_init__(self):
        if not self.name.isidentifier():
            raise BadInput(f"metric name {self.name!r}: must be a Python identifier")
        if self.kind not in ("float", "bool", "reason"):
            raise BadInput(f"metric {self.name}: kind {self.kind!r} must be float, bool or reason")
        if self.nan not in NAN_MEANINGS:
            raise BadInput(
                f"metric {self.name}: nan = {self.nan!r}: must be one of {', '.join(NAN_MEANINGS)}"
            )

    def exists_for(self, controller) -> bool:
        """Whether ``controller`` (a :class:`~ipcjax.control.base.Controller`) has this
        metric at all (:attr:`requires`)."""
        return self.requires is None or bool(getattr(controller, self.requires, False))

    def limit_value(self, v, xp):
        """``v`` (an array of this metric) as a limit state reads it: ``nan`` becomes
        ``+inf`` where it means a value not reached (:attr:`nan` ``"inf"``) and stays
        ``nan`` otherwise, for the limit state to count as a failure. ``xp``: ``numpy``
        or ``jax.numpy``."""
        if self.nan == "inf":
            return xp.where(xp.isnan(v), xp.inf, v)
        return v

    @property
    def axis_label(self) -> str:
        """``label (unit)`` for a figure axis."""
        text = self.label or self.name
        return f"{text} ({self.unit})" if self.unit not in ("", "1") else text

    def as_dict(self) -> dict:
        return {
            "name": self.name,
            "unit": self.unit,
            "description": self.description,
            "lower_is_better": self.lower_is_better,
            "smooth": self.smooth,
            "surrogate": self.surrogate,
            "summary": self.summary,
            "kind": self.kind,
            "label": self.label or self.name,
            "nan": self.nan,
            "requires": self.requires,
        }


# -- reductions the built-in metrics are made of -------------------------------------------


def _live_sum(term):
    """The fold ``carry + alive * term(sample)``, for state samples and inputs alike."""

    def fold(c, s):
        return c + s.alive.astype(c.dtype) * term(s)

    return fold


def state_sum(term: Callable[[StateSample], jax.Array], final=_final_carry) -> Reduction:
    """``sum over live state samples of term(sample)``, then ``final(sum, Final)``."""
    return Reduction(state=_live_sum(term), final=final)


def control_sum(term: Callable[[ControlSample], jax.Array], final=_final_carry) -> Reduction:
    """``sum over live inputs of term(sample)``, then ``final(sum, Final)``."""
    return Reduction(control=_live_sum(term), final=final)


def _differences(term: Callable[[ControlSample], jax.Array]) -> Reduction:
    """``sum over live inputs after the first of term(sample)`` (a sum of changes)."""

    def fold(c, s: ControlSample):
        return c + jnp.where(s.first, 0.0, s.alive.astype(c.dtype) * term(s))

    return Reduction(control=fold)


def _rms_over_states(signal) -> Reduction:
    return state_sum(lambda s: signal(s) ** 2, lambda c, f: jnp.sqrt(c / f.n_states))


def _peak(signal, at: Literal["state", "control"]) -> Reduction:
    """Largest ``|signal|`` over live samples; a state peak also counts the failing sample."""

    def fold(c, s):
        return jnp.where(s.alive, jnp.maximum(c, jnp.abs(signal(s))), c)

    def crossing(c, s: Crossing):
        v = jnp.abs(signal(s))  # a non-finite error is not a magnitude (failure_reason says so)
        return jnp.where(s.fails_now & jnp.isfinite(v), jnp.maximum(c, v), c)

    if at == "state":
        return Reduction(state=fold, crossing=crossing)
    return Reduction(control=fold)


def _settling(error, band) -> Reduction:
    """The last sample time outside ``|error| <= band``; ``nan`` if outside at ``T`` or
    failed. The carry is ``(last time outside or -1, outside at the last sample)``."""

    def init(dtype):
        return jnp.full((), -1.0, dtype), jnp.zeros((), bool)

    def fold(c, s: StateSample):
        last_out, out_at_last = c
        out = jnp.abs(error(s)) > band(s)
        return jnp.where(s.alive & out, s.t, last_out), jnp.where(s.alive, out, out_at_last)

    def final(c, f: Final):
        last_out, out_at_end = c
        settled = ~f.failed & ~out_at_end
        return jnp.where(settled, jnp.maximum(last_out, 0.0), f.nan)

    return Reduction(init=init, state=fold, final=final)


def _soft_max_abs_theta() -> Reduction:
    """``(1/beta) log mean exp(beta |theta|)``, a log-sum-exp stabilised by its running
    maximum: the carry is ``(max of beta |theta|, sum of exp(beta |theta| - max))``."""

    def init(dtype):
        return jnp.zeros((), dtype), jnp.zeros((), dtype)

    def fold(c, s: StateSample):
        lse_max, lse_sum = c
        v = s.surrogate.beta_theta * jnp.abs(s.e_theta)
        new_max = jnp.maximum(lse_max, v)
        new_sum = lse_sum * jnp.exp(lse_max - new_max) + jnp.exp(v - new_max)
        return jnp.where(s.alive, new_max, lse_max), jnp.where(s.alive, new_sum, lse_sum)

    def final(c, f: Final):
        lse_max, lse_sum = c
        lse = lse_max + jnp.log(jnp.maximum(lse_sum, 1.0)) - jnp.log(f.n_states)
        return lse / f.surrogate.beta_theta

    return Reduction(init=init, state=fold, final=final)


def _barrier() -> Reduction:
    """``sum dt hinge^2`` past ``warn_fraction`` of the failure angle."""

    def fold(c, s: StateSample):
        warn = s.surrogate.warn_fraction
        near = jnp.maximum(jnp.abs(s.e_theta) / s.theta_fail - warn, 0.0) / (1.0 - warn)
        # (w dt) near^2, in this order: the rounding the reference tables were made with
        return c + s.alive.astype(c.dtype) * s.dt * near**2

    return Reduction(state=fold)


def _centroid_time() -> Reduction:
    """``sum t theta^2 / sum theta^2``: where the angle error sits in time (0 if none)."""

    def init(dtype):
        return jnp.zeros((), dtype), jnp.zeros((), dtype)

    def fold(c, s: StateSample):
        w = s.alive.astype(s.e_theta.dtype)
        return c[0] + w * s.t * s.e_theta**2, c[1] + w * s.e_theta**2

    def final(c, f: Final):
        return c[0] / jnp.where(c[1] > 0, c[1], 1.0)

    return Reduction(init=init, state=fold, final=final)


def _estimation_rms(c, f: Final):
    return jnp.sqrt(c / f.n_controls) if f.estimates_disturbance else f.nan


_BUILT_IN = (
    Metric(
        "rms_x",
        "m",
        "RMS of the cart position error over the samples t = 0 .. T (eq. 54)",
        _rms_over_states(lambda s: s.e_x),
        smooth=True,
        summary=True,
        label="position RMS",
    ),
    Metric(
        "rms_theta",
        "rad",
        "RMS of the pendulum angle over the samples t = 0 .. T (eq. 54)",
        _rms_over_states(lambda s: s.e_theta),
        smooth=True,
        summary=True,
        label="angle RMS",
    ),
    Metric(
        "settling_time_x",
        "s",
        "last sample time with |x - x_ref| above its band; nan if not settled (SPEC §8)",
        _settling(lambda s: s.e_x, lambda s: s.band_x),
        nan="inf",  # not settled by T: later than any settling threshold
        label="position settling time",
    ),
    Metric(
        "settling_time_theta",
        "s",
        "last sample time with |theta| above its band; nan if not settled (SPEC §8)",
        _settling(lambda s: s.e_theta, lambda s: s.band_theta),
        nan="inf",  # not settled by T: later than any settling threshold
        label="angle settling time",
    ),
    Metric(
        "max_abs_u",
        "N",
        "largest |u| over the held inputs",
        _peak(lambda s: s.u, "control"),
        label="peak force",
    ),
    Metric(
        "control_energy",
        "N^2 s",
        "integral of u^2 dt over the horizon (SPEC §8)",
        control_sum(lambda s: s.u**2, lambda c, f: c * f.dt),  # times dt once, at the end
        smooth=True,
        summary=True,
        label="control energy",
    ),
    Metric(
        "chattering",
        "N",
        "total variation of the input, sum |u_k - u_(k-1)| (SPEC §8)",
        _differences(lambda s: jnp.abs(s.u - s.prev_u)),
        summary=True,
        label="chattering",
    ),
    Metric(
        "max_abs_theta",
        "rad",
        "largest |theta|, the failing sample included",
        _peak(lambda s: s.e_theta, "state"),
        label="peak angle",
    ),
    Metric(
        "max_abs_x",
        "m",
        "largest |x - x_ref|, the failing sample included",
        _peak(lambda s: s.e_x, "state"),
        label="peak position error",
    ),
    Metric(
        "failed",
        "",
        "the rollout left the failure limits or became non-finite (SPEC §2)",
        Reduction(final=lambda c, f: f.failed),
        lower_is_better=None,
        kind="bool",
    ),
    Metric(
        "failure_time",
        "s",
        "time of the first sample outside the limits; nan if it did not fail",
        Reduction(final=lambda c, f: jnp.where(f.failed, f.failure_time, f.nan)),
        lower_is_better=None,
        nan="inf",  # did not fail within T: later than any time threshold
        label="failure time",
    ),
    Metric(
        "estimation_rms",
        "N",
        "RMS of d_hat - d over the inputs; nan for controllers that estimate no disturbance",
        control_sum(lambda s: s.est_error**2, _estimation_rms),
        requires="estimates_disturbance",  # nan for every rollout of any other controller
        label="estimation RMS",
    ),
    Metric(
        "failure_reason",
        "",
        "why it failed: " + ", ".join(FAILURE_REASONS),
        Reduction(final=lambda c, f: f.failure_reason),
        lower_is_better=None,
        kind="reason",
    ),
    # smooth surrogates: differentiable stand-ins for the maxima, failure and settling
    Metric(
        "soft_max_abs_theta",
        "rad",
        "(1/beta) log mean exp(beta |theta|), a smooth lower bound of max |theta|",
        _soft_max_abs_theta(),
        smooth=True,
        surrogate=True,
        label="soft peak angle",
    ),
    Metric(
        "failure_barrier",
        "s",
        "integral of hinge((|theta|/theta_fail - w) / (1 - w))^2 dt: time spent near failure",
        _barrier(),
        smooth=True,
        surrogate=True,
        label="failure barrier",
    ),
    Metric(
        "chattering_smooth",
        "N",
        "sum sqrt((u_k - u_(k-1))^2 + eps^2) - eps, a smooth total variation",
        _differences(
            lambda s: jnp.sqrt((s.u - s.prev_u) ** 2 + s.surrogate.eps_u**2) - s.surrogate.eps_u
        ),
        smooth=True,
        surrogate=True,
        label="chattering (smooth)",
    ),
    Metric(
        "settling_surrogate_theta",
        "s",
        "sum t theta^2 / sum theta^2, the centroid time of the angle error",
        _centroid_time(),
        smooth=True,
        surrogate=True,
        label="settling (centroid time)",
    ),
)

_REGISTRY: dict[str, Metric] = {m.name: m for m in _BUILT_IN}


# -- the registry --------------------------------------------------------------------------


def register(m: Metric, *, replace: bool = False) -> Metric:
    """Declare a metric: from now on rollouts accumulate it (for configurations made after
    this call), sweep tables hold it (unless a surrogate), summaries summarise it (with
    ``summary=True``) and tuning objectives may weigh it (with ``smooth=True``)."""
    if not isinstance(m, Metric):
        raise BadInput(f"register: {m!r} is not a Metric")
    if m.name in _REGISTRY and not replace:
        raise BadInput(f"metric {m.name!r}: already declared (replace=True replaces it)")
    _REGISTRY[m.name] = m
    return m


def unregister(name: str) -> None:
    """Remove a metric that :func:`register` added (built-in ones stay)."""
    if name in {m.name for m in _BUILT_IN}:
        raise BadInput(f"metric {name!r}: built in, cannot be removed")
    _REGISTRY.pop(name, None)


def declared() -> tuple[Metric, ...]:
    """Every declared metric, in table order."""
    return tuple(_REGISTRY.values())


def metric(name: str) -> Metric:
    """The declaration of ``name``; a clear error naming the known metrics otherwise."""
    try:
        return _REGISTRY[name]
    except KeyError:
        raise BadInput(
            f"metric {name!r}: unknown; known: {', '.join(_REGISTRY)} (ipcjax metrics)"
        ) from None


def metric_names() -> tuple[str, ...]:
    return tuple(_REGISTRY)


def table_metric_names() -> tuple[str, ...]:
    """The metrics a sweep table holds (SPEC §8's and any registered non-surrogate)."""
    return tuple(m.name for m in _REGISTRY.values() if not m.surrogate)


def surrogate_names() -> tuple[str, ...]:
    return tuple(m.name for m in _REGISTRY.values() if m.surrogate)


def smooth_names() -> tuple[str, ...]:
    """The metrics a gradient may use."""
    return tuple(m.name for m in _REGISTRY.values() if m.smooth)


def summary_names() -> tuple[str, ...]:
    """The metrics summaries give medians and quartiles of."""
    return tuple(m.name for m in _REGISTRY.values() if m.summary)


# -- the values ----------------------------------------------------------------------------


@jax.tree_util.register_pytree_node_class
class Metrics(Mapping):
    """A rollout's (or a batch's) metrics by name: ``m.rms_theta`` or ``m["rms_theta"]``.

    A pytree (``vmap``, ``jit`` and ``grad`` see its values), ordered as the declarations.
    """

    __slots__ = ("_values",)

    def __init__(self, values: Mapping[str, Any]):
        object.__setattr__(self, "_values", dict(values))

    def __getattr__(self, name):
        try:
            return self._values[name]
        except KeyError:
            raise AttributeError(f"no metric {name!r}; known: {', '.join(self._values)}") from None

    def __getitem__(self, name):
        return self._values[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._values)

    def __len__(self) -> int:
        return len(self._values)

    def __repr__(self) -> str:
        return f"Metrics({self._values!r})"

    @property
    def _fields(self) -> tuple[str, ...]:
        return tuple(self._values)

    def _replace(self, **values) -> Metrics:
        unknown = set(values) - set(self._values)
        if unknown:
            raise ValueError(f"no metric {sorted(unknown)[0]!r}")
        return Metrics({**self._values, **values})

    def tree_flatten(self):
        names = tuple(self._values)
        return tuple(self._values[n] for n in names), names

    @classmethod
    def tree_unflatten(cls, names, children):
        return cls(dict(zip(names, children, strict=True)))


class Accumulator(NamedTuple):
    """The metrics' part of the scan carry: shared counts and each metric's own carry."""

    n_states: jax.Array  # state samples folded in
    n_controls: jax.Array  # control samples folded in
    prev_u: jax.Array  # N, the last live input (for sums of changes)
    carries: dict  # metric name -> its Reduction's carry (only the metrics accumulated)


def _accumulated(metrics: tuple[Metric, ...], surrogates: bool) -> tuple[Metric, ...]:
    return tuple(m for m in metrics if m.reduce.online and (surrogates or not m.surrogate))


def init(dtype, metrics: tuple[Metric, ...] | None = None, surrogates: bool = False) -> Accumulator:
    """The carry before the first sample; ``metrics`` default: every declared one."""
    metrics = declared() if metrics is None else metrics
    z = jnp.zeros((), dtype)
    carries = {m.name: m.reduce.init(dtype) for m in _accumulated(metrics, surrogates)}
    return Accumulator(z, z, z, carries)


def _fold(acc: Accumulator, metrics, which: str, sample) -> dict:
    by_name = {m.name: m for m in metrics}
    out = {}
    for name, carry in acc.carries.items():
        fold = getattr(by_name[name].reduce, which)
        out[name] = carry if fold is None else fold(carry, sample)
    return out


def add_state(acc: Accumulator, metrics, s: StateSample) -> Accumulator:
    """Fold in one state sample."""
    return acc._replace(
        n_states=acc.n_states + s.alive.astype(acc.n_states.dtype),
        carries=_fold(acc, metrics, "state", s),
    )


def add_control(acc: Accumulator, metrics, alive, u, est_error, dt, surrogate) -> Accumulator:
    """Fold in one held input ``u`` (N) and the estimation error ``d_hat - d`` (N)."""
    s = ControlSample(alive, acc.n_controls == 0, u, acc.prev_u, est_error, dt, surrogate)
    return acc._replace(
        n_controls=acc.n_controls + alive.astype(u.dtype),
        prev_u=jnp.where(alive, u, acc.prev_u),
        carries=_fold(acc, metrics, "control", s),
    )


def add_crossing(acc: Accumulator, metrics, s: Crossing) -> Accumulator:
    """Fold in the failing sample (the maxima count it; module docstring)."""
    return acc._replace(carries=_fold(acc, metrics, "crossing", s))


def finalize(
    acc: Accumulator,
    metrics: tuple[Metric, ...],
    dt,
    failed,
    failure_time,
    failure_reason,
    estimates_disturbance: bool,
    surrogate,
) -> Metrics:
    """The metrics of an accumulator; a metric it did not accumulate is ``nan``."""
    nan = jnp.full((), jnp.nan, acc.n_states.dtype)
    f = Final(
        dt=dt,
        n_states=jnp.maximum(acc.n_states, 1.0),
        n_controls=jnp.maximum(acc.n_controls, 1.0),
        failed=failed,
        failure_time=failure_time,
        failure_reason=failure_reason,
        estimates_disturbance=estimates_disturbance,
        surrogate=surrogate,
        nan=nan,
    )
    values = {}
    for m in metrics:
        if m.name in acc.carries:
            values[m.name] = m.reduce.final(acc.carries[m.name], f)
        elif m.reduce.online:  # not accumulated: a surrogate nobody asked for
            values[m.name] = nan
        else:  # the loop's own flag, time or reason
            values[m.name] = m.reduce.final(None, f)
    return Metrics(values)


def to_dict(metrics: Metrics) -> dict:
    """Plain Python values for one rollout: floats, ``None`` where a value does not exist."""
    kinds = {m.name: m.kind for m in declared()}
    out = {}
    for name, value in metrics.items():
        v = np.asarray(value)
        if kinds.get(name) == "bool":
            out[name] = bool(v)
        elif kinds.get(name) == "reason":
            out[name] = FAILURE_REASONS[int(v)]
        else:
            out[name] = float(v) if np.isfinite(v) else None
    return out
