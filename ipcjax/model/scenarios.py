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

from ipcjax._elementary import sincos
from ipcjax._pytree import nonnegative, param, positive, pytree_dataclass
from ipcjax.errors import BadInput

__all__ = [
    "Scenario",
    "SCENARIOS",
    "scenario",
    "register_scenario",
    "disturbance",
    "shock_force",
    "initial_state",
]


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
        plausible=(1e-2, 1e2),
        log_scale=True,
    )
    pole_mass_scale: float = param(
        1.0,
        "x nominal",
        "true pendulum mass / nominal m",
        positive(),
        plausible=(1e-2, 1e2),
        log_scale=True,
    )
    length_scale: float = param(
        1.0,
        "x nominal",
        "true pendulum length / nominal L (the controller keeps L)",
        positive(),
        plausible=(1e-2, 1e2),
        log_scale=True,
    )
    shock_amplitude: float = param(
        0.0, "N", "force of the rectangular shock", plausible=(-1e4, 1e4)
    )
    shock_onset: float = param(5.0, "s", "start of the shock", nonnegative())
    shock_duration: float = param(
        1.0,
        "s",
        "length of the shock (active for onset <= t < onset + duration)",
        nonnegative(),
    )
    periodic_amplitude: float = param(
        0.0, "N", "amplitude A of the force A sin(omega t)", plausible=(-1e4, 1e4)
    )
    periodic_frequency: float = param(
        1.0,
        "rad/s",
        "angular frequency omega of the periodic force",
        nonnegative(),
        plausible=(0.0, 1e4),
    )
    theta0: float = param(-0.05, "rad", "initial pendulum angle (paper: -0.05)")
    x0: float = param(0.0, "m", "initial cart position", plausible=(-1e3, 1e3))
    x_ref: float = param(
        0.0, "m", "cart set-point (regulation to a constant; theta_d = 0)", plausible=(-1e3, 1e3)
    )


SCENARIOS: dict[str, Scenario] = {
    "nominal": Scenario(),
    "uncertainty": Scenario(cart_mass_scale=3.0, pole_mass_scale=3.0),
    "shock": Scenario(shock_amplitude=7.0, shock_onset=5.0, shock_duration=1.0),
    "periodic": Scenario(periodic_amplitude=1.0, periodic_frequency=1.0),
}


def register_scenario(name: str, preset: Scenario) -> Scenario:
    """Add a named preset (a plugin's own; ``docs/extending.md``): ``--scenario NAME`` and
    ``scenario = "NAME"`` in a design then start from it."""
    if not isinstance(preset, Scenario):
        raise BadInput(f"scenario {name!r}: {preset!r} is not a Scenario")
    if not (isinstance(name, str) and name) or name in SCENARIOS:
        raise BadInput(f"scenario {name!r}: must be a new, non-empty name")
    SCENARIOS[name] = preset
    return preset


def scenario(name: str, **overrides) -> Scenario:
    """A named preset (SPEC §7) with fields replaced: ``scenario("shock", shock_amplitude=12)``."""
    if name not in SCENARIOS:
        raise BadInput(f"scenario = {name!r}: must be one of {', '.join(SCENARIOS)}")
    return dataclasses.replace(SCENARIOS[name], **overrides)


def disturbance(sc: Scenario, t: jax.Array, edge_width: jax.Array | float = 1e-3) -> jax.Array:
    """Disturbance force ``d(t)``, N: the shock plus the sinusoid (SPEC §7).

    ``edge_width`` (s) shapes only the derivative of the shock with respect to its onset
    and duration (:func:`shock_force`); the rollout passes its sample time ``dt``.
    """
    shock = shock_force(sc.shock_amplitude, sc.shock_onset, sc.shock_duration, t, edge_width)
    return shock + sc.periodic_amplitude * sincos(sc.periodic_frequency * t)[0]


@jax.custom_jvp
def shock_force(amplitude, onset, duration, t, edge_width):
    """The rectangular shock ``amplitude`` for ``onset <= t < onset + duration``, else 0 (N).

    The value is the exact rectangle. Sampled at ``t = k dt`` and held (SPEC §2), it makes
    every rollout piecewise constant in the onset and the duration, so their exact
    derivative is zero almost everywhere, and a gradient search or a DGSM could not see
    them. The derivative is therefore that of the rectangle with logistic edges of width
    ``edge_width`` (``sigmoid((t - onset) / w) - sigmoid((t - onset - duration) / w)``):
    summed over samples ``dt = w`` apart, it is the derivative of the response to a shock
    that starts between two samples (a straight-through derivative). The values, and the
    derivatives with respect to the amplitude and to every gain and plant parameter, are
    those of the rectangle itself; ``t`` and ``edge_width`` get no derivative.
    """
    return jnp.where(_in_shock(onset, duration, t, edge_width), amplitude, 0.0)


def _in_shock(onset, duration, t, edge_width):
    # The sample times t = k dt and the end onset + duration are rounded; a sample that is
    # on an edge in decimal arithmetic must fall on the side SPEC §7 says (0.1 + 0.2 >
    # 0.3 in float64 would hold the shock one sample longer). A margin of 1e-6 samples
    # (edge_width is the sample time) is far above float64's rounding of t and far below
    # the spacing of the samples, so it moves no other sample.
    margin = 1e-6 * edge_width
    return (t + margin >= onset) & (t + margin < onset + duration)


@shock_force.defjvp
def _shock_force_jvp(primals, tangents):
    amplitude, onset, duration, t, w = primals
    d_amplitude, d_onset, d_duration, _, _ = tangents
    on = _in_shock(onset, duration, t, w)
    out = jnp.where(on, amplitude, 0.0)
    rise = _logistic_density((t - onset) / w) / w  # d/d onset of the rising edge, negated
    fall = _logistic_density((t - onset - duration) / w) / w
    edges = (fall - rise) * d_onset + fall * d_duration
    return out, jnp.where(on, d_amplitude, 0.0) + amplitude * edges


def _logistic_density(z):
    """``sigmoid'(z) = 1 / (4 cosh(z / 2)^2)``: 0, not NaN, far from the edge."""
    return 0.25 / jnp.cosh(0.5 * z) ** 2


def initial_state(sc: Scenario, dtype=None) -> jax.Array:
    """``[x0, 0, theta0, 0]`` (paper §4: ``theta0 = -0.05`` rad)."""
    zero = jnp.zeros((), dtype or jnp.result_type(float))
    return jnp.stack([zero + sc.x0, zero, zero + sc.theta0, zero])
