"""First-level sliding surfaces, their brackets and equivalent controls (SPEC §3).

For each law, ``ds_i/dt = psi_i * (eddot_i - a_i)`` with ``psi_i > 0`` away from
``edot_i = 0``: the bracket ``a_i`` is the error acceleration that holds ``s_i`` still,
and ``ueq_i = (a_i - f_i + yddot_d,i) / g_i`` is the input that produces it (eq. 33).
Subsystem ``i = 0`` is the cart (paper index 1), ``i = 1`` the pendulum (paper index 2).
"""

from __future__ import annotations

from typing import Literal, NamedTuple

import jax

from ipcjax.gains import Gains
from ipcjax.powers import abs_power, signed_power

__all__ = ["SurfaceLaw", "Surface", "surface", "equivalent_control", "psi"]

SurfaceLaw = Literal["hsmc", "hntsm", "hnftsm"]


class Surface(NamedTuple):
    s: jax.Array  # sliding variable s_i (units of e_i)
    a: jax.Array  # bracket: eddot_i that makes ds_i/dt = 0 (units of e_i / s^2)


def surface(law: SurfaceLaw, gains: Gains, i: int, e, edot) -> Surface:
    """Sliding variable and bracket of subsystem ``i`` for error ``e`` and its rate ``edot``.

    - ``hsmc``, eq. (55): ``s = edot + c e``, ``a = -c edot``.
    - ``hntsm``, eq. (56) corrected (SPEC §3): ``s = e + sigma edot^[zeta]``,
      ``a = -edot^[2-zeta] / (sigma zeta)``.
    - ``hnftsm``, eqs. (23)-(24), (33): ``s = e + delta e^[Lambda] + sigma edot^[zeta]``,
      ``a = -(1 + delta Lambda |e|^(Lambda-1)) edot^[2-zeta] / (sigma zeta)``.
    """
    if law == "hsmc":
        c = gains.c[i]
        return Surface(s=edot + c * e, a=-c * edot)
    zeta, sigma = gains.zeta[i], gains.sigma[i]
    velocity_term = sigma * signed_power(edot, zeta)
    reaching = -signed_power(edot, 2.0 - zeta) / (sigma * zeta)
    if law == "hntsm":
        return Surface(s=e + velocity_term, a=reaching)
    if law == "hnftsm":
        delta, lam = gains.delta[i], gains.Lambda[i]
        s = e + delta * signed_power(e, lam) + velocity_term
        return Surface(s=s, a=(1.0 + delta * lam * abs_power(e, lam - 1.0)) * reaching)
    raise ValueError(f"surface law = {law!r}: must be one of 'hsmc', 'hntsm', 'hnftsm'")


def psi(law: SurfaceLaw, gains: Gains, i: int, edot) -> jax.Array:
    """``psi_i`` of eqs. (39)-(40): ``ds_i/dt = psi_i (eddot_i - a_i)`` (1 for HSMC).

    Printed as ``sigma_i zeta_i e_i^(zeta_i - 1)``; the derivative of ``sigma edot^[zeta]``
    gives ``|edot_i|`` (SPEC §5), which is what is used.
    """
    if law == "hsmc":
        return jax.numpy.ones_like(edot)
    zeta = gains.zeta[i]
    return gains.sigma[i] * zeta * abs_power(edot, zeta - 1.0)


def equivalent_control(a, f, g, yddot_d=0.0) -> jax.Array:
    """``ueq_i = (a_i - f_i + yddot_d,i) / g_i`` (eq. 33), N."""
    return (a - f + yddot_d) / g
