"""Inverted pendulum on a cart: parameters and continuous-time dynamics (SPEC §1).

State ``x = [x, xdot, theta, thetadot]`` (m, m/s, rad, rad/s), ``theta = 0`` upright,
signs as in the paper's eq. (1). Input ``u`` and disturbance ``d`` are horizontal forces on
the cart (N). Everything here is pure and jittable; :class:`PlantParams` is passed into
every call so that ``vmap`` over masses and ``grad`` over lengths just work.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Literal, NamedTuple

import jax
import jax.numpy as jnp

from ipcjax._elementary import sincos
from ipcjax._pytree import param, positive, pytree_dataclass

__all__ = [
    "PlantParams",
    "AffineTerms",
    "affine_terms",
    "accelerations",
    "vector_field",
    "energy",
    "DisturbanceChannel",
]

DisturbanceChannel = Literal["force", "cart"]


@pytree_dataclass
class PlantParams:
    """Physical parameters (Table 1). Derived quantities are computed where used, never stored.

    Attributes:
        m: pendulum mass, kg (> 0).
        M: cart mass, kg (> 0).
        L: pendulum length, m (> 0).
        g: gravitational acceleration, m/s^2 (> 0).
    """

    prefix = "plant."

    m: float = param(0.14, "kg", "pendulum mass (Table 1)", positive(), plausible=(1e-3, 1e3))
    M: float = param(1.0, "kg", "cart mass (Table 1)", positive(), plausible=(1e-3, 1e3))
    L: float = param(
        0.125,
        "m",
        "pendulum length, pivot to point mass (Table 1)",
        positive(),
        plausible=(1e-3, 1e2),
    )
    g: float = param(
        9.8, "m/s^2", "gravitational acceleration (Table 1)", positive(), plausible=(0.1, 100.0)
    )

    def scaled(self, cart_mass_scale=1.0, pole_mass_scale=1.0, length_scale=1.0) -> PlantParams:
        """The same plant with ``M``, ``m`` and ``L`` multiplied by the given factors
        (traced-safe)."""
        return dataclasses.replace(
            self,
            m=self.m * pole_mass_scale,
            M=self.M * cart_mass_scale,
            L=self.L * length_scale,
        )


class AffineTerms(NamedTuple):
    """Control-affine form ``xddot = f1 + g1 F``, ``thetaddot = f2 + g2 F`` (eqs. 4-7)."""

    f1: jax.Array  # m/s^2
    g1: jax.Array  # 1/kg
    f2: jax.Array  # rad/s^2
    g2: jax.Array  # rad/(kg m)


# Traced once per input type and inlined (XLA sees the same program): a step evaluates the
# plant five times, and tracing it each time was a third of the tracing of a lane block.
@functools.partial(jax.jit, inline=True)
def affine_terms(params: PlantParams, state: jax.Array) -> AffineTerms:
    """``f1, g1, f2, g2`` of SPEC §1 (eq. 1 solved for the accelerations).

    Args:
        params: plant parameters.
        state: ``[x, xdot, theta, thetadot]``, shape ``(4,)``.
    """
    m, M, L, g = params.m, params.M, params.L, params.g
    theta, thetadot = state[2], state[3]
    s, c = sincos(theta)  # one shared range reduction, vectorised (ipcjax._elementary)
    # D: determinant of the mass matrix of eq. (4), divided by m L^2; one division by it
    inv_D = 1.0 / (M + m * s**2)
    inv_LD = inv_D / L
    centripetal = m * L * thetadot**2 * s
    f1 = (centripetal - m * g * s * c) * inv_D
    f2 = ((M + m) * g * s - centripetal * c) * inv_LD
    return AffineTerms(f1=f1, g1=inv_D, f2=f2, g2=-c * inv_LD)


def accelerations(
    params: PlantParams,
    state: jax.Array,
    u: jax.Array,
    d: jax.Array,
    channel: DisturbanceChannel = "force",
) -> tuple[jax.Array, jax.Array]:
    """``(xddot, thetaddot)`` for control force ``u`` and disturbance force ``d`` (N).

    ``channel="force"`` (default): ``d`` acts on the cart like ``u`` and so reaches both rows.
    ``channel="cart"``: the paper's eq. (3), ``thetaddot = f2 + g2 u`` (``d`` dropped there).
    """
    t = affine_terms(params, state)
    xddot = t.f1 + t.g1 * (u + d)
    pole_force = u + d if channel == "force" else u
    return xddot, t.f2 + t.g2 * pole_force


def vector_field(params, state, u, d, channel: DisturbanceChannel = "force") -> jax.Array:
    """``dx/dt`` of the state, shape ``(4,)``."""
    xddot, thetaddot = accelerations(params, state, u, d, channel)
    return jnp.stack([state[1], xddot, state[3], thetaddot])


def energy(params: PlantParams, state: jax.Array) -> jax.Array:
    """Total mechanical energy, J (conserved when ``u = d = 0``; potential zero at the pivot).

    The pendulum is a point mass ``m`` at distance ``L`` from the pivot, which is what
    eq. (1) describes (its rotational inertia about the pivot is ``m L^2``).
    """
    m, M, L, g = params.m, params.M, params.L, params.g
    xdot, theta, thetadot = state[1], state[2], state[3]
    vx = xdot + L * thetadot * jnp.cos(theta)
    vy = -L * thetadot * jnp.sin(theta)
    kinetic = 0.5 * M * xdot**2 + 0.5 * m * (vx**2 + vy**2)
    return kinetic + m * g * L * jnp.cos(theta)
