"""An uncertainty model: random inputs with distributions, fixed settings beside them, and
the limit state whose negative side is failure.

A model file (TOML) has the keys of a sweep design for one controller (``controller``,
``scenario``, ``T``, ``dt``, ``[set]``, ``[options]``, ``gains``, ``plugins``, ``dtype``,
``integrator``, ``substeps``, ``disturbance_channel``, ``controller_knows_plant``),
the ELM ``seed`` (the limit state is a deterministic function of the inputs, so one seed
is fixed; run another seed as another model), the ``limit`` and one ``[inputs.NAME]``
table per random input, each a distribution of :class:`~ipcjax.uncertain.Uncertain`::

    controller = "hntsm"
    scenario = "nominal"
    T = 10.0
    limit = "failure"          # or a metric threshold: "rms_theta > 0.02"
    [inputs.mass_scale]
    dist = "lognormal"         # log(mass_scale) ~ Normal(mu, sigma)
    mu = 0.0
    sigma = 0.3
    [inputs.shock_amplitude]
    dist = "normal"
    mu = 0.0
    sigma = 2.0

Each distribution's central 99.9 % (:data:`CENTRAL`) must lie in its name's plausible
range (``ipcjax params``), unless ``allow_implausible = true`` or ``--allow-implausible``
says the value is meant; a limit on a metric the controller does not have is refused
(:class:`Limit` says how a metric that can be ``nan`` is read).

The inputs are independent unless ``[[correlation]]`` tables join them by a Gaussian
copula (the Nataf model)::

    [[correlation]]
    between = ["mass_scale", "length_scale"]
    rho = 0.5                  # correlation of their normal scores (of the logs here)

``rho`` is the correlation of the inputs' *normal scores* ``z_i = Phi^-1(F_i(x_i))`` (for a
log-normal input, of ``log(x)``), not of the values themselves; the marginals stay as
given. The reliability methods work in independent standard-normal coordinates ``u``,
``z = A u`` with ``A`` the lower Cholesky factor of the correlation matrix (``A = I``
without correlations), and ``x_i = F_i^-1(Phi(z_i))``: ``u_1`` is the first input's
score, ``u_k`` the part of the ``k``-th input's score the earlier ones do not explain (so
FORM's importance factors are in that order).
"""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path
from typing import ClassVar

import numpy as np

from ipcjax import space
from ipcjax._toml import check_keys, read_toml
from ipcjax.errors import BadInput
from ipcjax.setting import SETTING_KEYS
from ipcjax.sim import metrics as metrics_lib
from ipcjax.sim.params import check_seed
from ipcjax.sweep.design import SweepDesign, design_from_dict, flatten_tables
from ipcjax.uncertain import TABLE_KEYS, Uncertain, from_table, is_number

__all__ = [
    "RandomInput",
    "Limit",
    "ReliabilityModel",
    "correlation_matrix",
    "mixing_matrix",
    "load_model",
    "model_from_dict",
]

_LIMIT = re.compile(r"^\s*([A-Za-z_][\w.]*)\s*([<>])\s*(\S+)\s*$")


class RandomInput(Uncertain):
    """An uncertain input with a distribution (messages call it a random input)."""

    ROLE: ClassVar[str] = "random input"

    def __post_init__(self):
        super().__post_init__()
        if self.dist is None:
            raise BadInput(
                f"random input {self.name}: needs dist = one of uniform, loguniform, normal, "
                "lognormal, truncnormal (a bare range or a set of values has no probability)"
            )


@dataclasses.dataclass(frozen=True)
class Limit:
    """Where a rollout fails: ``"failure"`` (the simulator's flag, SPEC §2), or a metric
    beyond a threshold (``"rms_theta > 0.02"``: failure when the metric exceeds 0.02; a
    rollout that fails in the simulator's sense counts as a failure too).

    The limit state ``g`` is negative exactly on failures, and informative away from them:

    - on a rollout that did not fail, ``g = min(theta_fail - softmax|theta|,
      x_fail - max|x - x_ref|)``: the failure angle minus the soft maximum of
      ``|theta|`` (``soft_max_abs_theta``). It is positive, because the soft maximum is a
      lower bound of the maximum, which stays below ``theta_fail``; and it varies with
      the whole trajectory, whereas the exact maximum of a rollout that does not fail is
      most often its initial angle (``theta_fail - max|theta| = 0.95`` for every safe
      mass of HNTSM: no guidance for subset simulation's levels or FORM's gradient);
    - on a rollout that failed, ``g = min(theta_fail - max|theta|, x_fail -
      max|x - x_ref|)`` over the samples, the failing sample included, which is negative
      (``-inf`` for a non-finite state).

    So ``g < 0`` if and only if the flag is set (tested on every rollout of the tests);
    ``g`` is smooth on each side and jumps at the failure boundary, where FORM measures
    distances by bisection of the flag, not of ``g``. With a metric threshold, ``g`` is
    ``min(c - metric, ...)`` (``metric > c``) or ``min(metric - c, ...)`` (``metric <
    c``) on the rollouts that did not fail.

    A metric that can be ``nan`` is read by its declaration's rule
    (:attr:`~ipcjax.sim.metrics.Metric.nan`): a value not reached by ``T`` (an unsettled
    rollout's settling time) is ``+inf``, above every threshold, so it fails ``> c`` and
    passes ``< c``; any other ``nan`` makes ``g = -inf``, a failure. A metric the
    controller does not have (:attr:`~ipcjax.sim.metrics.Metric.requires`) is refused
    when the model is built.
    """

    metric: str | None = None  # None: the failure flag alone
    above: bool = True  # failure when the metric is above the threshold
    threshold: float = 0.0

    @classmethod
    def parse(cls, text) -> Limit:
        if not isinstance(text, str):
            raise BadInput(f'limit = {text!r}: must be "failure" or "METRIC > VALUE"')
        if text.strip() == "failure":
            return cls()
        match = _LIMIT.match(text)
        if not match:
            raise BadInput(
                f'limit = {text!r}: must be "failure" or "METRIC > VALUE" / "METRIC < VALUE", '
                'e.g. "rms_theta > 0.02"'
            )
        name, op, value = match.groups()
        if name not in metrics_lib.metric_names():
            raise BadInput(
                f"limit = {text!r}: unknown metric {name!r}; metrics: "
                f"{', '.join(metrics_lib.metric_names())} (ipcjax metrics)"
            )
        metric = metrics_lib.metric(name)
        if metric.kind != "float":
            raise BadInput(f"limit = {text!r}: {name} is a {metric.kind}, not a number to bound")
        try:
            threshold = float(value)
        except ValueError:
            raise BadInput(f"limit = {text!r}: {value!r} is not a number") from None
        if not math.isfinite(threshold):
            raise BadInput(f"limit = {text!r}: the threshold must be finite")
        return cls(name, op == ">", threshold)

    @property
    def text(self) -> str:
        if self.metric is None:
            return "failure"
        return f"{self.metric} {'>' if self.above else '<'} {self.threshold:g}"

    @property
    def metrics(self) -> tuple[str, ...]:
        """The metrics ``g`` reads."""
        extra = () if self.metric is None else (self.metric,)
        return ("soft_max_abs_theta", "max_abs_theta", "max_abs_x", "failed") + extra

    @property
    def smooth(self) -> bool:
        """Whether a gradient of ``g`` means something (FORM, SORM, importance sampling)."""
        return self.metric is None or self.metric in metrics_lib.smooth_names()

    def margin(self, m, theta_fail, x_fail, xp):
        """``g`` from metrics ``m`` (a mapping of arrays), in the array namespace ``xp``."""
        position = x_fail - m["max_abs_x"]
        safe = xp.minimum(theta_fail - m["soft_max_abs_theta"], position)
        if self.metric is not None:
            v = metrics_lib.metric(self.metric).limit_value(m[self.metric], xp)
            side = self.threshold - v if self.above else v - self.threshold
            # a nan the declaration gives no value for: a failure, never silently safe
            safe = xp.minimum(safe, xp.where(xp.isnan(side), -xp.inf, side))
        exact = xp.minimum(theta_fail - m["max_abs_theta"], position)
        # a non-finite state fails with no usable maximum: as far from safe as it gets
        failed = xp.where(exact < 0, exact, -xp.inf)
        return xp.where(m["failed"], failed, safe)


@dataclasses.dataclass(frozen=True)
class ReliabilityModel:
    """Random inputs, the fixed settings of the rollouts, and the limit state.

    Attributes:
        inputs: the random inputs, each a :class:`RandomInput`.
        design: the fixed settings: a one-controller :class:`SweepDesign` without axes
            (scenario, horizon, ``dt``, fixed values, gains, options, ``dtype``); its
            ``first_seed`` is the ELM seed.
        limit: the :class:`Limit`.
        correlation: the Gaussian copula's correlation matrix of the inputs' normal
            scores, in the inputs' order (module docstring); None: independent.
    """

    inputs: tuple[RandomInput, ...]
    design: SweepDesign
    limit: Limit = Limit()
    correlation: tuple[tuple[float, ...], ...] | None = None  # of the normal scores

    def __post_init__(self):
        object.__setattr__(self, "inputs", tuple(self.inputs))
        if self.correlation is not None:
            R = np.asarray(self.correlation, float)
            _check_correlation(R, [i.name for i in self.inputs])
            object.__setattr__(self, "correlation", tuple(map(tuple, R.tolist())))
        if not self.inputs:
            raise BadInput("inputs: name at least one random input ([inputs.NAME] with dist)")
        names = [i.name for i in self.inputs]
        if len(set(names)) != len(names):
            raise BadInput(f"inputs {names}: each name may appear once")
        if len(self.design.structures()) != 1:
            raise BadInput(
                "a reliability model is for one controller structure: give one controller "
                "and one value per option"
            )
        if self.design.axes:
            raise BadInput("a reliability model has random inputs, not sweep axes")
        spec = self.structure
        for inp in self.inputs:
            space.info(inp.name, spec)  # a name this controller does not have fails here
            if inp.name == "dt":  # n_steps = T / dt: one per model
                raise BadInput(
                    "random input dt: the sample time fixes the number of samples T / dt of "
                    "every rollout; give dt = ... as a fixed setting"
                )
        labels = {n: f"random input {n}" for n in names} | {
            v: f"[set] {v}" for v in self.design.values
        }
        # an input that is also a fixed value (or sets the same number): which one wins
        # would depend on the order they are applied in
        space.check_distinct(names + [v for v in self.design.values if v not in names], labels)
        both = sorted(set(names) & set(self.design.values))
        if both:
            raise BadInput(f"{both[0]} is both a random input and a fixed value ([set]): use one")
        if self.limit.metric is not None:
            from ipcjax.control.registry import make

            decl = metrics_lib.metric(self.limit.metric)
            if not decl.exists_for(make(spec)):
                raise BadInput(
                    f"limit {self.limit.text!r}: {spec.name} has no {decl.name}, which only a "
                    f"controller with {decl.requires} has; bound another metric (ipcjax metrics)"
                )
        if not self.design.allow_implausible:  # --allow-implausible: check_plausible's
            for inp in self.inputs:
                _check_plausible(inp)

    @property
    def structure(self):
        return self.design.structures()[0]

    @property
    def mixing(self) -> np.ndarray:
        """``A`` (d, d), lower triangular: the normal scores are ``z = A u``."""
        return mixing_matrix(self.correlation, len(self.inputs))

    def scores(self, u):
        """The inputs' normal scores ``z = A u`` of points ``u`` (..., d); numpy or traced
        (``jax.numpy`` arrays stay traced)."""
        if self.correlation is None:
            return u
        return u @ self.mixing.T

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(i.name for i in self.inputs)

    @property
    def seed(self) -> int:
        return self.design.first_seed

    def describe(self) -> dict:
        """The model as a record (a result's JSON, a study's manifest)."""
        d = self.design
        return {
            "controller": self.structure.name,
            "options": dict(self.structure.options),
            "scenario": d.scenario,
            "T": d.T,
            "dt": d.dt,
            "seed": d.first_seed,
            "set": dict(d.values),
            "limit": self.limit.text,
            **({"correlation": [list(r) for r in self.correlation]} if self.correlation else {}),
            "inputs": {
                i.name: {
                    k: v
                    for k, v in i.as_dict().items()
                    if k != "name" and v is not None and v is not False
                }
                for i in self.inputs
            },
        }


CENTRAL = 0.999  # the share of a distribution that must lie in its name's plausible range


def _check_plausible(inp: RandomInput) -> None:
    """Refuse a distribution whose central :data:`CENTRAL` share (between its 0.05 % and
    99.95 % quantiles) leaves its name's plausible range: a log-normal mass scale with
    ``mu = 700`` is a typo, not a question. Its tails may go further (a mass scale of
    200 at ``u = 10`` for ``sigma = 0.5``): improbable, not impossible, and the limit
    state evaluates them (``allow_implausible`` there)."""
    decl = space.info(inp.name)
    lo, hi = inp.central(CENTRAL)
    try:
        for v in (lo, hi):
            decl.check_plausible(v)
    except BadInput:
        params = ", ".join(
            f"{k} = {getattr(inp, k):g}"
            for k in ("mu", "sigma", "low", "high")
            if getattr(inp, k) is not None
        )
        raise BadInput(
            f"random input {inp.name}: dist = {inp.dist!r} ({params}) puts its central "
            f"{100 * CENTRAL:g} % at [{lo:.3g}, {hi:.3g}], outside the plausible range "
            f"{decl.plausible.text(decl.unit)} of {inp.name} (allow_implausible = true in the "
            "model file or --allow-implausible accepts it)"
        ) from None


def mixing_matrix(correlation, d: int) -> np.ndarray:
    """Lower ``A`` (d, d) with ``A A^T = R`` for the correlation matrix ``R`` (None: the
    identity), positive *semi*-definite allowed: a column whose pivot is zero (a
    correlation of +-1) is left zero, that score follows the earlier ones."""
    if correlation is None:
        return np.eye(d)
    R = np.asarray(correlation, float)
    A = np.zeros((d, d))
    for j in range(d):
        pivot = R[j, j] - A[j, :j] @ A[j, :j]
        if pivot > 1e-12:
            A[j, j] = math.sqrt(pivot)
            A[j + 1 :, j] = (R[j + 1 :, j] - A[j + 1 :, :j] @ A[j, :j]) / A[j, j]
    return A


def _check_correlation(R: np.ndarray, names) -> None:
    d = len(names)
    if R.shape != (d, d) or not np.all(np.isfinite(R)):
        raise BadInput(f"correlation: must be a finite {d} x {d} matrix (one row per input)")
    if not np.allclose(R, R.T, atol=0) or not np.allclose(np.diag(R), 1.0, atol=0):
        raise BadInput("correlation: must be symmetric with ones on the diagonal")
    if np.any(np.abs(R) > 1):
        raise BadInput("correlation: every rho must be in [-1, 1]")
    low = float(np.linalg.eigvalsh(R)[0])
    if low < -1e-9:
        raise BadInput(
            f"correlation of {', '.join(names)}: not a correlation matrix (an eigenvalue "
            f"{low:.3g} < 0: the pairs' rho contradict each other)"
        )


def correlation_matrix(tables, names) -> tuple[tuple[float, ...], ...] | None:
    """The matrix of ``[[correlation]]`` tables (``between = [A, B]``, ``rho``) over the
    inputs ``names``; None when there are none."""
    if tables is None or tables == []:
        return None
    if not isinstance(tables, list) or not all(isinstance(t, dict) for t in tables):
        raise BadInput("correlation: must be [[correlation]] tables (between = [A, B], rho)")
    R = np.eye(len(names))
    seen = set()
    for t in tables:
        check_keys(t, ("between", "rho"), "correlation")
        pair, rho = t.get("between"), t.get("rho")
        if not (
            isinstance(pair, list) and len(pair) == 2 and all(isinstance(n, str) for n in pair)
        ):
            raise BadInput(f"correlation: between = {pair!r}: must name two inputs")
        for n in pair:
            if n not in names:
                raise BadInput(
                    f"correlation: {n!r} is not a random input (inputs: {', '.join(names)})"
                )
        a, b = (names.index(n) for n in pair)
        if a == b:
            raise BadInput(f"correlation: between = {pair!r}: two different inputs")
        if frozenset(pair) in seen:
            raise BadInput(f"correlation: {pair[0]} and {pair[1]} are given twice")
        seen.add(frozenset(pair))
        if not (is_number(rho) and -1 <= float(rho) <= 1):
            raise BadInput(f"correlation {pair[0]} - {pair[1]}: rho = {rho!r}: must be in [-1, 1]")
        R[a, b] = R[b, a] = float(rho)
    return tuple(map(tuple, R.tolist()))


_MODEL_KEYS = {
    "controller",
    "scenario",
    "T",
    "dt",
    "set",
    "gains",
    "options",
    "plugins",
    "dtype",
    "seed",
    "limit",
    "inputs",
    "correlation",
    "allow_implausible",
    *SETTING_KEYS,
}


def model_from_dict(raw: dict, base: Path | None = None, where: str = "model") -> ReliabilityModel:
    """A model from a parsed TOML mapping (module docstring); ``base`` is the folder that
    relative gains-file and plugin paths start from."""
    if not isinstance(raw, dict):
        raise BadInput(f"{where}: must be a table")
    check_keys(raw, _MODEL_KEYS, where)
    controller = raw.get("controller")
    if not isinstance(controller, str):
        raise BadInput(f'{where}: name the controller (controller = "...")')
    seed = raw.get("seed", 0)
    seed = check_seed(seed, f"{where}: seed")  # the ELM seed
    design_raw = {
        k: v
        for k, v in raw.items()
        if k not in ("controller", "seed", "limit", "inputs", "correlation")
    }
    design_raw.update(controllers=[controller], seeds=1, first_seed=seed)
    design = design_from_dict(design_raw, base)
    inputs_raw = raw.get("inputs", {})
    if not isinstance(inputs_raw, dict):
        raise BadInput(f"{where}: inputs must be [inputs.NAME] tables")
    flat = flatten_tables(
        inputs_raw, lambda v: isinstance(v, dict) and bool(set(v) & set(TABLE_KEYS)), "input"
    )
    inputs = [
        from_table(
            n, spec, "random input", keys=("dist", "mu", "sigma", "low", "high"), cls=RandomInput
        )
        for n, spec in flat.items()
    ]
    names = [i.name for i in inputs]
    return ReliabilityModel(
        inputs=tuple(inputs),
        design=design,
        limit=Limit.parse(raw.get("limit", "failure")),
        correlation=correlation_matrix(raw.get("correlation"), names),
    )


def load_model(path: str | Path) -> ReliabilityModel:
    """Read and check a model file."""
    path = Path(path)
    where = f"model {str(path)!r}"
    raw = read_toml(path, where)
    try:
        return model_from_dict(raw, path.parent, where)
    except BadInput as exc:
        text = str(exc)
        raise BadInput(text if text.startswith(where) else f"{where}: {text}") from None
