"""First-level sliding surfaces, their brackets and equivalent controls (SPEC §3).

For each law, ``ds_i/dt = psi_i * (eddot_i - a_i)`` with ``psi_i > 0`` away from
``edot_i = 0``: the bracket ``a_i`` is the error acceleration that holds ``s_i`` still,
and ``ueq_i = (a_i - f_i + yddot_d,i) / g_i`` is the input that produces it (eq. 33).
The functions take one subsystem's error, its rate and its gains; which law a controller
uses is fixed by its gains class (:mod:`ipcjax.control.gains`).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from ipcjax.control.powers import abs_power, signed_power

__all__ = ["Surface", "hsmc", "hntsm", "hnftsm", "terminal_psi", "hsmc_psi", "equivalent_control"]


class Surface(NamedTuple):
    s: jax.Array  # sliding variable s_i (units of e_i, or of edot_i for HSMC)
    a: jax.Array  # bracket: eddot_i that makes ds_i/dt = 0 (units of e_i / s^2)


def hsmc(e, edot, c) -> Surface:
    """Eq. (55): ``s = edot + c e``, ``a = -c edot``."""
    return Surface(s=edot + c * e, a=-c * edot)


def hntsm(e, edot, zeta, sigma) -> Surface:
    """Eq. (56), corrected (SPEC §3): ``s = e + sigma edot^[zeta]``,
    ``a = -edot^[2-zeta] / (sigma zeta)``."""
    velocity_term = sigma * signed_power(edot, zeta)
    reaching = -signed_power(edot, 2.0 - zeta) / (sigma * zeta)
    return Surface(s=e + velocity_term, a=reaching)


def hnftsm(e, edot, zeta, sigma, delta, Lambda) -> Surface:
    """Eqs. (23)-(24), (33): ``s = e + delta e^[Lambda] + sigma edot^[zeta]``,
    ``a = -(1 + delta Lambda |e|^(Lambda-1)) edot^[2-zeta] / (sigma zeta)``."""
    velocity_term = sigma * signed_power(edot, zeta)
    reaching = -signed_power(edot, 2.0 - zeta) / (sigma * zeta)
    s = e + delta * signed_power(e, Lambda) + velocity_term
    return Surface(s=s, a=(1.0 + delta * Lambda * abs_power(e, Lambda - 1.0)) * reaching)


def terminal_psi(edot, zeta, sigma) -> jax.Array:
    """``psi_i`` of eqs. (39)-(40) for the terminal surfaces: ``ds_i/dt = psi_i (eddot_i - a_i)``.

    Printed as ``sigma_i zeta_i e_i^(zeta_i - 1)``; the derivative of ``sigma edot^[zeta]``
    gives ``|edot_i|`` (SPEC §5), which is what is used.
    """
    return sigma * zeta * abs_power(edot, zeta - 1.0)


def equivalent_control(a, f, g, yddot_d=0.0) -> jax.Array:
    """``ueq_i = (a_i - f_i + yddot_d,i) / g_i`` (eq. 33), N."""
    return (a - f + yddot_d) / g


def hsmc_psi(edot) -> jax.Array:
    """``psi_i = 1`` for the linear surface of eq. (55)."""
    return jnp.ones_like(edot)
