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

from ipcjax._validation import check, is_concrete, pytree_dataclass

__all__ = ["Scenario", "SCENARIOS", "scenario", "disturbance", "initial_state"]


@pytree_dataclass
class Scenario:
    """Plant variation, disturbance force and initial condition of one rollout.

    Attributes:
        cart_mass_scale: true cart mass / nominal (x3 in the paper's uncertainty case), > 0.
        pole_mass_scale: true pendulum mass / nominal, > 0.
        shock_amplitude: force of the rectangular shock, N.
        shock_onset: start of the shock, s (>= 0).
        shock_duration: length of the shock, s (>= 0); active for ``onset <= t < onset+duration``.
        periodic_amplitude: amplitude of ``A sin(omega t)``, N.
        periodic_frequency: ``omega``, rad/s (>= 0).
        theta0: initial pendulum angle, rad (paper: -0.05).
        x0: initial cart position, m.
        x_ref: cart set-point, m (regulation to a constant; ``theta_d = 0``).
    """

    cart_mass_scale: float = 1.0
    pole_mass_scale: float = 1.0
    shock_amplitude: float = 0.0
    shock_onset: float = 5.0
    shock_duration: float = 1.0
    periodic_amplitude: float = 0.0
    periodic_frequency: float = 1.0
    theta0: float = -0.05
    x0: float = 0.0
    x_ref: float = 0.0

    def __post_init__(self):
        values = tuple(getattr(self, f.name) for f in dataclasses.fields(self))
        if not is_concrete(values):
            return
        check("cart_mass_scale", self.cart_mass_scale, lambda v: v > 0, "> 0")
        check("pole_mass_scale", self.pole_mass_scale, lambda v: v > 0, "> 0")
        check("shock_onset", self.shock_onset, lambda v: v >= 0, ">= 0 s")
        check("shock_duration", self.shock_duration, lambda v: v >= 0, ">= 0 s")
        check("periodic_frequency", self.periodic_frequency, lambda v: v >= 0, ">= 0 rad/s")
        for name in ("shock_amplitude", "periodic_amplitude", "theta0", "x0", "x_ref"):
            check(name, getattr(self, name), lambda v: v == v, "a finite number")


SCENARIOS: dict[str, Scenario] = {
    "nominal": Scenario(),
    "uncertainty": Scenario(cart_mass_scale=3.0, pole_mass_scale=3.0),
    "shock": Scenario(shock_amplitude=7.0, shock_onset=5.0, shock_duration=1.0),
    "periodic": Scenario(periodic_amplitude=1.0, periodic_frequency=1.0),
}


def scenario(name: str, **overrides) -> Scenario:
    """A named preset (SPEC §7) with fields replaced: ``scenario("shock", shock_amplitude=12)``."""
    if name not in SCENARIOS:
        raise ValueError(f"scenario = {name!r}: must be one of {', '.join(SCENARIOS)}")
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
