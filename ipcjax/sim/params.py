"""What a rollout is made of: static structure and traced parameters (STYLE habit 1).

:class:`SimConfig` is the structure -- which controller with which options, the
integrator, the number of samples, the precision -- hashable and fixed before tracing.
:class:`SimParams` is everything a user may vary -- plant, gains, scenario, sample time,
limits, settling bands -- as a pytree of scalar leaves, each one named in the parameter
space (:mod:`ipcjax.space`), so ``vmap`` over any of them and ``grad`` with respect to any
of them need no re-trace.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Literal

import jax
import numpy as np

from ipcjax._pytree import check, interval, param, positive, pytree_dataclass
from ipcjax.control.registry import ControllerSpec
from ipcjax.counts import check_count
from ipcjax.errors import BadInput
from ipcjax.model.failure import Limits
from ipcjax.model.integrate import INTEGRATORS, Integrator
from ipcjax.model.plant import DisturbanceChannel, PlantParams
from ipcjax.model.scenarios import Scenario
from ipcjax.sim.metrics import Metric, declared

__all__ = [
    "SimConfig",
    "SimParams",
    "Settling",
    "Surrogates",
    "n_steps_for",
    "check_initial_state",
    "DTYPES",
    "CHANNELS",
    "MAX_STEPS",
    "MAX_RECORDED_STEPS",
    "MAX_SEED",
    "check_seed",
]

DTYPES = ("float64", "float32")
# Samples per rollout: 10^9 is 11.6 days of simulated time at dt = 1 ms and about three
# minutes of one core's time per rollout; beyond it a horizon is a typo, not an experiment.
MAX_STEPS = 10**9
# A recorded trajectory keeps about 80 bytes per sample: 10^7 samples is 0.8 GB.
MAX_RECORDED_STEPS = 10**7
# PRNG seeds: jax.random.key takes a signed 64-bit integer (ipcjax runs with 64-bit types).
MAX_SEED = 2**63 - 1
CHANNELS = ("force", "cart")


@dataclasses.dataclass(frozen=True)
class SimConfig:
    """Static structure of a rollout (hashable; changing it re-traces).

    Attributes:
        controller: controller name and options.
        n_steps: number of control samples ``n``; the horizon is ``T = n dt``.
        integrator: ``"rk4"`` (default) or ``"euler"`` (for comparison), SPEC §2.
        substeps: integration steps per control sample.
        disturbance_channel: ``"force"`` (SPEC §1 default) or ``"cart"`` (eq. 3).
        controller_knows_plant: give the controller the true (scaled) plant.
        dtype: ``"float64"`` or ``"float32"``.
        record: also return the full trajectory (memory grows with ``n``).
        checkpoint: rematerialise each sample in the backward pass (``jax.checkpoint``):
            reverse-mode memory per rollout shrinks to the scan carry per sample, for about
            one more forward pass of compute. Forward values are unchanged.
        surrogates: also accumulate the smooth surrogate metrics (soft maximum, failure
            barrier, smooth chattering, settling centroid) that gradient-based tools
            optimise; off, they are ``nan`` and not computed.
        metrics: the declared metrics a rollout computes (default: every metric declared
            when the configuration is made, :func:`ipcjax.sim.metrics.declared`).
    """

    controller: ControllerSpec = dataclasses.field(default_factory=ControllerSpec)
    n_steps: int = 10_000
    integrator: Integrator = "rk4"
    substeps: int = 1
    disturbance_channel: DisturbanceChannel = "force"
    controller_knows_plant: bool = False
    dtype: Literal["float64", "float32"] = "float64"
    record: bool = False
    checkpoint: bool = False
    surrogates: bool = False
    metrics: tuple[Metric, ...] = dataclasses.field(default_factory=declared, repr=False)

    def __post_init__(self):
        if not isinstance(self.controller, ControllerSpec):
            raise BadInput(f"controller = {self.controller!r}: must be a ControllerSpec")
        if not (isinstance(self.n_steps, int) and self.n_steps >= 1):
            raise BadInput(f"n_steps = {self.n_steps!r}: must be an integer >= 1 (T >= dt)")
        if self.integrator not in INTEGRATORS:
            raise BadInput(
                f"integrator = {self.integrator!r}: must be one of {', '.join(INTEGRATORS)}"
            )
        if self.record and self.n_steps > MAX_RECORDED_STEPS:
            raise BadInput(
                f"n_steps = {self.n_steps}: a recorded trajectory (a plot) keeps every sample, "
                f"at most {MAX_RECORDED_STEPS:.0e}; shorten T or do not record"
            )
        if not isinstance(self.substeps, int) or isinstance(self.substeps, bool):
            raise BadInput(f"substeps = {self.substeps!r}: must be an integer >= 1")
        check_count("substeps", self.substeps)
        if self.n_steps * self.substeps > MAX_STEPS:  # the work is in integration steps
            raise BadInput(
                f"substeps = {self.substeps}: {self.n_steps:,} samples x {self.substeps:,} "
                f"substeps = {self.n_steps * self.substeps:.3g} integration steps; at most "
                f"{MAX_STEPS:.0e} per rollout (shorten T or use fewer substeps)"
            )
        if self.disturbance_channel not in CHANNELS:
            raise BadInput(
                f"disturbance_channel = {self.disturbance_channel!r}: must be one of "
                f"{', '.join(CHANNELS)}"
            )
        if self.dtype not in DTYPES:
            raise BadInput(f"dtype = {self.dtype!r}: must be one of {', '.join(DTYPES)}")
        if self.dtype == "float64" and not jax.config.jax_enable_x64:
            raise BadInput(
                "dtype = 'float64' needs 64-bit types in JAX, which are off "
                '(jax.config.update("jax_enable_x64", True), or dtype = "float32")'
            )


@pytree_dataclass
class Settling:
    """Settling bands (SPEC §8): settled once the error stays inside for good."""

    prefix = "settling."

    band_x: float = param(0.01, "m", "settling band of the cart error", positive())
    band_theta: float = param(0.005, "rad", "settling band of the angle error", positive())


@pytree_dataclass
class Surrogates:
    """Settings of the smooth surrogate metrics (SPEC §8 extension, for gradients)."""

    prefix = "surrogate."

    beta_theta: float = param(
        100.0, "1/rad", "sharpness of the soft maximum of |theta| (log-sum-exp)", positive()
    )
    warn_fraction: float = param(
        0.5,
        "1",
        "failure barrier starts at this fraction of theta_fail",
        interval(0.0, 1.0, closed=False),
    )
    eps_u: float = param(0.01, "N", "smoothing of |du| in the smooth chattering", positive())


@pytree_dataclass
class SimParams:
    """Traced inputs of a rollout.

    Attributes:
        gains: the controller's gains pytree (its family's Table 2 defaults).
        plant: nominal plant (Table 1); the true plant is this scaled by the scenario.
        scenario: disturbance, mass scales and initial condition (SPEC §7).
        dt: control sample time, s.
        limits: failure limits (SPEC §2).
        settling: settling bands (SPEC §8).
        surrogate: settings of the smooth surrogate metrics.
    """

    gains: Any
    plant: PlantParams = PlantParams()
    scenario: Scenario = Scenario()
    dt: float = param(
        1e-3,
        "s",
        "control sample time, the zero-order-hold period (SPEC §2)",
        positive(),
        plausible=(1e-6, 0.1),
    )
    limits: Limits = Limits()
    settling: Settling = Settling()
    surrogate: Surrogates = Surrogates()


def check_seed(seed, label: str = "seed") -> int:
    """``seed`` as an int if it is a whole number in 0 ... 2^63 - 1 (what
    ``jax.random.key`` and NumPy's ``SeedSequence`` both take), else one-line
    :class:`~ipcjax.errors.BadInput`. ``True`` and ``1.5`` are not seeds; ``3.0`` is 3."""
    if isinstance(seed, bool) or not isinstance(seed, (int, float, np.integer, np.floating)):
        raise BadInput(f"{label} = {seed!r}: must be an integer in 0 ... 2^63 - 1")
    whole = float(seed).is_integer() if isinstance(seed, (float, np.floating)) else True
    if not whole or not 0 <= int(seed) <= MAX_SEED:  # the value as written: 1e+30, not 10...
        shown = float(seed) if isinstance(seed, (float, np.floating)) else int(seed)
        raise BadInput(f"{label} = {shown!r}: must be an integer in 0 ... 2^63 - 1")
    return int(seed)


def n_steps_for(T: float, dt: float) -> int:
    """Number of samples for horizon ``T`` (s) at ``dt`` (s); ``T`` must be a multiple of ``dt``.

    ``dt`` is checked against its declared range and plausible range (1 us ... 0.1 s, the
    ``dt`` field of :class:`SimParams`; :func:`ipcjax.space.implausible_allowed` widens it):
    one zero-order-hold period of 0.5 s lets the pendulum fall between two samples.
    """
    from ipcjax import space  # space reads this module's declarations

    for name, value in (("T", T), ("dt", dt)):
        if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
            raise BadInput(f"{name} = {value!r}: must be a number of seconds")
    space.info("dt").check(dt)
    check("T", T, lambda v: (v >= dt) & (v < float("inf")), f">= dt = {dt:g} s and finite")
    if T / dt > MAX_STEPS:
        raise BadInput(
            f"T = {T:g} s: {T / dt:.3g} samples of dt = {dt:g} s; at most {MAX_STEPS:.0e} "
            "per rollout"
        )
    n = round(T / dt)
    if abs(n * dt - T) > 1e-9 * max(T, 1.0):
        raise BadInput(f"T = {T:g}: must be a whole number of samples dt = {dt:g} s")
    return int(n)


def check_initial_state(params: SimParams, labels: dict | None = None) -> None:
    """Refuse a start outside the failure limits (SPEC §2): ``|theta0| <= theta_fail`` and
    ``|x0| <= x_fail``, for every row of a batch. Such a rollout would "fail" at ``t = 0``
    and say nothing about the controller. Traced values are not checked (they have no value
    yet); ``labels`` maps a name to what the user typed (``--theta0``, ``axis theta0``).
    """
    labels = labels or {}
    sc, lim = params.scenario, params.limits
    leaves = (sc.theta0, sc.x0, lim.theta_fail, lim.x_fail)
    if any(isinstance(v, jax.core.Tracer) for v in leaves):
        return
    for name, start, limit, limit_name, unit in (
        ("theta0", sc.theta0, lim.theta_fail, "limits.theta_fail", "rad"),
        ("x0", sc.x0, lim.x_fail, "limits.x_fail", "m"),
    ):
        start, limit = np.broadcast_arrays(np.asarray(start, float), np.asarray(limit, float))
        bad = ~(np.abs(start) <= limit)  # nan and inf starts are bad too
        if bad.any():
            i = np.flatnonzero(bad.ravel())[0]
            v, lim_v = start.ravel()[i], limit.ravel()[i]
            raise BadInput(
                f"{labels.get(name, name)} = {v:g}: the initial state must be inside the "
                f"failure limits, |{name}| <= {limit_name} = {lim_v:g} {unit}"
            )
