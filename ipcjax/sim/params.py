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

from ipcjax._pytree import check, interval, param, positive, pytree_dataclass
from ipcjax.control.registry import ControllerSpec
from ipcjax.model.failure import Limits
from ipcjax.model.integrate import INTEGRATORS, Integrator
from ipcjax.model.plant import DisturbanceChannel, PlantParams
from ipcjax.model.scenarios import Scenario

__all__ = ["SimConfig", "SimParams", "Settling", "Surrogates", "n_steps_for", "DTYPES", "CHANNELS"]

DTYPES = ("float64", "float32")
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

    def __post_init__(self):
        if not isinstance(self.controller, ControllerSpec):
            raise ValueError(f"controller = {self.controller!r}: must be a ControllerSpec")
        if not (isinstance(self.n_steps, int) and self.n_steps >= 1):
            raise ValueError(f"n_steps = {self.n_steps!r}: must be an integer >= 1 (T >= dt)")
        if self.integrator not in INTEGRATORS:
            raise ValueError(
                f"integrator = {self.integrator!r}: must be one of {', '.join(INTEGRATORS)}"
            )
        if not (isinstance(self.substeps, int) and self.substeps >= 1):
            raise ValueError(f"substeps = {self.substeps!r}: must be an integer >= 1")
        if self.disturbance_channel not in CHANNELS:
            raise ValueError(
                f"disturbance_channel = {self.disturbance_channel!r}: must be one of "
                f"{', '.join(CHANNELS)}"
            )
        if self.dtype not in DTYPES:
            raise ValueError(f"dtype = {self.dtype!r}: must be one of {', '.join(DTYPES)}")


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
        1e-3, "s", "control sample time, the zero-order-hold period (SPEC §2)", positive()
    )
    limits: Limits = Limits()
    settling: Settling = Settling()
    surrogate: Surrogates = Surrogates()


def n_steps_for(T: float, dt: float) -> int:
    """Number of samples for horizon ``T`` (s) at ``dt`` (s); ``T`` must be a multiple of ``dt``."""
    check("dt", dt, lambda v: v > 0, "> 0 s")
    check("T", T, lambda v: (v >= dt) & (v < float("inf")), f">= dt = {dt:g} s and finite")
    n = round(T / dt)
    if abs(n * dt - T) > 1e-9 * max(T, 1.0):
        raise ValueError(f"T = {T:g}: must be a whole number of samples dt = {dt:g} s")
    return int(n)
