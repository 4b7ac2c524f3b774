"""Signed and absolute powers with finite values and finite gradients at zero (SPEC §3).

The terminal sliding surfaces use ``|a|^p`` and the signed power ``a^[p] = |a|^p sign(a)``
with exponents below one (``2 - zeta`` in the brackets, ``zeta - 1`` in ``psi``). Their true
derivative at ``a = 0`` is infinite, and the naive ``jnp.abs(a) ** p`` gives ``nan``
gradients there (``inf * 0``). A rollout starts with zero velocity errors, so every
gradient through the closed loop passes through ``a = 0`` at ``t = 0``.

Convention (both functions): values are exact everywhere; the derivative with respect to
``a`` is exact for ``|a| >= floor`` and uses ``|a| = floor`` below it, with
``floor = eps(dtype)**2`` (about 5e-32 in float64, 1e-14 in float32), so it stays finite;
the derivative with respect to ``p`` is exact and equals its limit, ``0``, at ``a = 0``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

__all__ = ["abs_power", "signed_power"]


def _floor(a: jax.Array) -> jax.Array:
    return jnp.asarray(jnp.finfo(a.dtype).eps ** 2, a.dtype)


def _abs_power_value(a: jax.Array, p: jax.Array) -> jax.Array:
    mag = jnp.abs(a)
    safe = jnp.where(mag > 0, mag, 1.0)
    return jnp.where(mag > 0, safe**p, 0.0)


def _promote(a, p):
    a = jnp.asarray(a)
    if not jnp.issubdtype(a.dtype, jnp.floating):
        a = a.astype(jnp.result_type(float))
    return a, jnp.asarray(p, a.dtype)


@jax.custom_jvp
def _abs_power(a, p):
    return _abs_power_value(a, p)


@_abs_power.defjvp
def _abs_power_jvp(primals, tangents):
    a, p = primals
    da, dp = tangents
    mag = jnp.abs(a)
    value = _abs_power_value(a, p)
    clamped = jnp.maximum(mag, _floor(a))
    d_da = p * clamped ** (p - 1.0) * jnp.sign(a)
    d_dp = value * jnp.log(jnp.where(mag > 0, mag, 1.0))
    return value, d_da * da + d_dp * dp


@jax.custom_jvp
def _signed_power(a, p):
    return jnp.sign(a) * _abs_power_value(a, p)


@_signed_power.defjvp
def _signed_power_jvp(primals, tangents):
    a, p = primals
    da, dp = tangents
    mag = jnp.abs(a)
    absval = _abs_power_value(a, p)
    clamped = jnp.maximum(mag, _floor(a))
    d_da = p * clamped ** (p - 1.0)
    d_dp = jnp.sign(a) * absval * jnp.log(jnp.where(mag > 0, mag, 1.0))
    return jnp.sign(a) * absval, d_da * da + d_dp * dp


def abs_power(a, p) -> jax.Array:
    """``|a|^p`` for ``p > 0``, with ``0^p = 0`` and finite gradients in ``a`` and ``p``."""
    return _abs_power(*_promote(a, p))


def signed_power(a, p) -> jax.Array:
    """The signed power ``a^[p] = |a|^p sign(a)`` (SPEC §3), odd in ``a``, finite gradients."""
    return _signed_power(*_promote(a, p))
