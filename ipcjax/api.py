"""One-call front door: build a validated configuration and run one rollout.

``simulate("elm-hnftsm", "shock")`` is what the command line and the studies call; code
that sweeps or differentiates uses :func:`build` and :func:`ipcjax.simulate.rollout`
directly, so that nothing is re-traced per parameter value.
"""

from __future__ import annotations

import dataclasses
import functools

import jax

from ipcjax.batch import single_metrics
from ipcjax.controllers import ControllerSpec
from ipcjax.gains import Gains
from ipcjax.plant import PlantParams
from ipcjax.scenarios import scenario as named_scenario
from ipcjax.simulate import RolloutResult, SimConfig, SimParams, n_steps_for, rollout

__all__ = ["build", "simulate", "jit_rollout"]


@functools.partial(jax.jit, static_argnums=0)
def jit_rollout(config: SimConfig, params: SimParams, key: jax.Array) -> RolloutResult:
    """:func:`ipcjax.simulate.rollout`, compiled once per :class:`SimConfig`."""
    return rollout(config, params, key)


def build(
    controller: str = "elm-hnftsm",
    scenario: str = "nominal",
    *,
    composition: str = "hierarchical",
    elm_law: str = "lyapunov",
    switching: str = "sat",
    n_hidden: int = 20,
    T: float = 10.0,
    dt: float = 1e-3,
    gains: Gains | None = None,
    plant: PlantParams | None = None,
    integrator: str = "rk4",
    substeps: int = 1,
    disturbance_channel: str = "force",
    controller_knows_plant: bool = False,
    dtype: str = "float64",
    record: bool = False,
    theta_fail: float = 1.0,
    x_fail: float = float("inf"),
    **scenario_overrides,
) -> tuple[SimConfig, SimParams]:
    """Validated ``(SimConfig, SimParams)``; any :class:`~ipcjax.scenarios.Scenario` field
    (``cart_mass_scale=2.0``, ``shock_amplitude=12.0`` ...) can be overridden by keyword."""
    spec = ControllerSpec(controller, composition, elm_law, switching, n_hidden)
    config = SimConfig(
        controller=spec,
        n_steps=n_steps_for(T, dt),
        integrator=integrator,
        substeps=substeps,
        disturbance_channel=disturbance_channel,
        controller_knows_plant=controller_knows_plant,
        dtype=dtype,
        record=record,
    )
    params = SimParams(
        plant=plant if plant is not None else PlantParams(),
        gains=gains if gains is not None else Gains(),
        scenario=named_scenario(scenario, **scenario_overrides),
        dt=dt,
        theta_fail=theta_fail,
        x_fail=x_fail,
    )
    return config, params


def simulate(
    controller: str = "elm-hnftsm", scenario: str = "nominal", *, seed: int = 0, **kwargs
) -> RolloutResult:
    """Run one rollout; ``seed`` draws the ELM features (``jax.random.key(seed)``).

    With ``record=True`` the trajectory comes from the scalar program, whose numbers can
    differ from the returned metrics' in the last bits (see :mod:`ipcjax.batch`).
    """
    config, params = build(controller, scenario, **kwargs)
    key = jax.random.key(seed)
    # The metrics are computed as a sweep computes them (lane blocks, ipcjax.batch), so a
    # single rollout and the same rollout inside a sweep agree to the last bit.
    metrics = single_metrics(dataclasses.replace(config, record=False), params, key)
    trajectory = jit_rollout(config, params, key).trajectory if config.record else None
    return RolloutResult(metrics, trajectory)
