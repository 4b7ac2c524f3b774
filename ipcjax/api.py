"""One-call front door: build a validated configuration and run one rollout.

``simulate("elm-hnftsm", "shock")`` is what the command line and the studies call; code
that sweeps or differentiates uses :func:`build` and :func:`ipcjax.sim.loop`
directly, so that nothing is re-traced per parameter value.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Mapping

import jax
import numpy as np

from ipcjax import space
from ipcjax.control.registry import ControllerSpec, entry
from ipcjax.errors import BadInput
from ipcjax.model.plant import PlantParams
from ipcjax.model.scenarios import scenario as named_scenario
from ipcjax.setting import Setting
from ipcjax.sim.compile_options import rollout_compiler_options
from ipcjax.sim.loop import RolloutResult, rollout
from ipcjax.sim.params import SimConfig, SimParams, check_initial_state, check_seed

__all__ = ["build", "simulate", "run_one", "jit_rollout"]

_SCENARIO_FIELDS = tuple(f.name for f in dataclasses.fields(named_scenario("nominal")))


@functools.cache
def _scalar_program():
    # built on first use: the options depend on the backend, which must not start at import
    options = rollout_compiler_options(jax.default_backend())
    return jax.jit(rollout, static_argnums=0, compiler_options=options)


def jit_rollout(config: SimConfig, params: SimParams, key: jax.Array) -> RolloutResult:
    """:func:`ipcjax.sim.loop.rollout`, compiled once per :class:`SimConfig` (the scalar
    program, with :func:`ipcjax.sim.compile_options.rollout_compiler_options`)."""
    return _scalar_program()(config, params, key)


def build(
    controller: str | ControllerSpec = "elm-hnftsm",
    scenario: str = "nominal",
    *,
    T: float = 10.0,
    dt: float = 1e-3,
    gains=None,
    plant: PlantParams | None = None,
    values: Mapping[str, float] | None = None,
    integrator: str = "rk4",
    substeps: int = 1,
    disturbance_channel: str = "force",
    controller_knows_plant: bool = False,
    dtype: str = "float64",
    record: bool = False,
    surrogates: bool = False,
    theta_fail: float = 1.0,
    x_fail: float = float("inf"),
    **overrides,
) -> tuple[SimConfig, SimParams]:
    """Validated ``(SimConfig, SimParams)``.

    Args:
        controller: a registered name, or a :class:`ControllerSpec`.
        scenario: a preset of SPEC §7.
        T, dt: horizon and sample time, s.
        gains: the controller's gains pytree (default: its family's Table 2 values).
        plant: nominal plant (default Table 1).
        values: any named parameters, ``{"gains.k1": 12.0, "plant.L": 0.2}`` (see
            :mod:`ipcjax.space`), applied last.
        integrator, substeps, disturbance_channel, controller_knows_plant, dtype, record,
            surrogates: structure, see :class:`SimConfig`.
        theta_fail, x_fail: failure limits.
        **overrides: the controller's static options (``composition="paper"``,
            ``elm_law=...``, ``switching=...``, ``n_hidden=...``) and scenario fields or
            ``mass_scale`` by keyword (``cart_mass_scale=2.0``, ``shock_amplitude=12.0``).
    """
    if isinstance(controller, ControllerSpec):
        spec = controller
    else:
        options = {k: overrides.pop(k) for k in list(overrides) if k in entry(controller).options}
        spec = ControllerSpec(controller, **options)
    if values is not None and not isinstance(values, Mapping):
        raise BadInput(f"values = {values!r}: must be a mapping of names to numbers")
    if gains is not None and not isinstance(gains, spec.entry.gains):
        raise BadInput(
            f"gains = {gains!r}: must be a {spec.entry.gains.__name__} (controller "
            f"{spec.name}'s gains), or set single gains with values={{'gains.k1': ...}}"
        )
    if plant is not None and not isinstance(plant, PlantParams):
        raise BadInput(f"plant = {plant!r}: must be a PlantParams")
    named = {}
    for key in list(overrides):
        if key in _SCENARIO_FIELDS or key == "mass_scale":
            named[key] = overrides.pop(key)
    if overrides:
        key = sorted(overrides)[0]
        raise BadInput(
            f"{key} = {overrides[key]!r}: not an option of controller {spec.name} "
            f"(options: {', '.join(spec.entry.options) or 'none'}) nor a scenario field"
        )
    setting = Setting(
        spec,
        T=T,
        dt=dt,
        integrator=integrator,
        substeps=substeps,
        disturbance_channel=disturbance_channel,
        controller_knows_plant=controller_knows_plant,
        dtype=dtype,
        scenario=scenario,
        values={**named, **(values or {})},
        gains=gains,
        plant=plant,
        theta_fail=theta_fail,
        x_fail=x_fail,
    )
    config = setting.config(record=record, surrogates=surrogates)
    params = setting.params()
    check_initial_state(params)
    return config, params


def simulate(
    controller: str | ControllerSpec = "elm-hnftsm",
    scenario: str = "nominal",
    *,
    seed: int = 0,
    **kwargs,
) -> RolloutResult:
    """Run one rollout; ``seed`` draws the controller's random features (the ELM's,
    ``jax.random.key(seed)``). Keywords as :func:`build`.

    With ``record=True`` the trajectory comes with it (the same program computes both).
    """
    seed = check_seed(seed)
    config, params = build(controller, scenario, **kwargs)
    return run_one(config, params, jax.random.key(seed))


def run_one(config: SimConfig, params: SimParams, key: jax.Array) -> RolloutResult:
    """One rollout of a built configuration: the scalar program, compiled once per
    ``config`` (no padded lane block), with its trajectory if ``config.record``. A start
    outside the failure limits is refused (:func:`~ipcjax.sim.params.check_initial_state`).
    Its metrics agree with the same rollout's row in a sweep to rounding (see
    :mod:`ipcjax.sim.batch`)."""
    batched = [
        name
        for name, i in space.names(config.controller).items()
        if not i.sets and np.ndim(space.get(params, name))
    ]
    if batched:  # one rollout's program: a batch of values is a sweep (ipcjax.sweep)
        raise BadInput(
            f"{batched[0]}: a batch of values; one rollout takes one value of each "
            "parameter (a sweep runs a batch: ipcjax.sweep)"
        )
    check_initial_state(params)
    return jit_rollout(config, params, key)
