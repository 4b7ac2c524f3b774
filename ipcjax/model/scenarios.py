"""Test scenarios as data (SPEC §7).

One :class:`Scenario` pytree covers all four of the paper's scenarios and everything in
between: mass scales, a rectangular shock, a sinusoid and the initial angle are all traced
numbers, so a sweep over any of them is a ``vmap``, never a re-trace. The named presets are
just values of it.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from ipcjax._pytree import nonnegative, param, positive, pytree_dataclass
from ipcjax.errors import BadInput

__all__ = ["Scenario", "SCENARIOS", "scenario", "disturbance", "initial_state"]


@pytree_dataclass
class Scenario:
    """Plant variation, disturbance force and initial condition of one rollout.

    Its fields are named without a prefix in the parameter space (``shock_amplitude``,
    ``theta0`` ...), as the paper names them; ``mass_scale`` sets both mass scales.
    """

    cart_mass_scale: float = param(
        1.0,
        "x nominal",
        "true cart mass / nominal M (x3 in the paper's uncertainty case)",
        positive(),
    )
    pole_mass_scale: float = param(1.0, "x nominal", "true pendulum mass / nominal m", positive())
    length_scale: float = param(
        1.0, "x nominal", "true pendulum length / nominal L (the controller keeps L)", positive()
    )
    shock_amplitude: float = param(0.0, "N", "force of the rectangular shock")
    shock_onset: float = param(5.0, "s", "start of the shock", nonnegative())
    shock_duration: float = param(
        1.0,
        "s",
        "length of the shock (active for onset <= t < onset + duration)",
        nonnegative(),
    )
    periodic_amplitude: float = param(0.0, "N", "amplitude A of the force A sin(omega t)")
    periodic_frequency: float = param(
        1.0, "rad/s", "angular frequency omega of the periodic force", nonnegative()
    )
    theta0: float = param(-0.05, "rad", "initial pendulum angle (paper: -0.05)")
    x0: float = param(0.0, "m", "initial cart position")
    x_ref: float = param(0.0, "m", "cart set-point (regulation to a constant; theta_d = 0)")


SCENARIOS: dict[str, Scenario] = {
    "nominal": Scenario(),
    "uncertainty": Scenario(cart_mass_scale=3.0, pole_mass_scale=3.0),
    "shock": Scenario(shock_amplitude=7.0, shock_onset=5.0, shock_duration=1.0),
    "periodic": Scenario(periodic_amplitude=1.0, periodic_frequency=1.0),
}


def scenario(name: str, **overrides) -> Scenario:
    """A named preset (SPEC §7) with fields replaced: ``scenario("shock", shock_amplitude=12)``."""
    if name not in SCENARIOS:
        raise BadInput(f"scenario = {name!r}: must be one of {', '.join(SCENARIOS)}")
    return dataclasses.replace(SCENARIOS[name], **overrides)


def disturbance(sc: Scenario, t: jax.Array) -> jax.Array:
    """Disturbance force ``d(t)``, N: the shock plus the sinusoid (SPEC §7)."""
    in_shock = (t >= sc.shock_onset) & (t < sc.shock_onset + sc.shock_duration)
    shock = jnp.where(in_shock, sc.shock_amplitude, 0.0)
    return shock + sc.periodic_amplitude * jnp.sin(sc.periodic_frequency * t)


def initial_state(sc: Scenario, dtype=None) -> jax.Array:
    """``[x0, 0, theta0, 0]`` (paper §4: ``theta0 = -0.05`` rad)."""
    zero = jnp.zeros((), dtype or jnp.result_type(float))
    return jnp.stack([zero + sc.x0, zero, zero + sc.theta0, zero])
