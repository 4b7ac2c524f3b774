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

Evaluation: ``|a|^p = exp(p log|a|)``, with the vectorised ``log`` of
:mod:`ipcjax._elementary`. A surface raises the same error to several exponents
(``e^[Lambda]`` and ``|e|^(Lambda-1)``, ``edot^[zeta]`` and ``edot^[2-zeta]``), and XLA
computes the shared ``log|a|`` once; ``pow`` would take about five times as long per
call. The result agrees with ``pow`` to about ``|p log|a|| eps`` relative (a few ulp
here).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from ipcjax._elementary import log

__all__ = ["abs_power", "signed_power"]


def _floor(a: jax.Array) -> jax.Array:
    return jnp.asarray(jnp.finfo(a.dtype).eps ** 2, a.dtype)


def _log_abs(a: jax.Array) -> jax.Array:
    """``log|a|``, and ``0`` at ``a = 0`` (where only the limit of the power is used)."""
    mag = jnp.abs(a)
    return log(jnp.where(mag > 0, mag, 1.0))


def _abs_power_value(a: jax.Array, p: jax.Array) -> jax.Array:
    return jnp.where(a != 0, jnp.exp(p * _log_abs(a)), 0.0)


def _clamped_power(a: jax.Array, q: jax.Array) -> jax.Array:
    """``max(|a|, floor)^q``: the derivative's power, finite at ``a = 0``."""
    return jnp.exp(q * log(jnp.maximum(jnp.abs(a), _floor(a))))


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
    value = _abs_power_value(a, p)
    d_da = p * _clamped_power(a, p - 1.0) * jnp.sign(a)
    d_dp = value * _log_abs(a)
    return value, d_da * da + d_dp * dp


@jax.custom_jvp
def _signed_power(a, p):
    return jnp.copysign(_abs_power_value(a, p), a)


@_signed_power.defjvp
def _signed_power_jvp(primals, tangents):
    a, p = primals
    da, dp = tangents
    absval = _abs_power_value(a, p)
    d_da = p * _clamped_power(a, p - 1.0)
    value = jnp.copysign(absval, a)
    return value, d_da * da + value * _log_abs(a) * dp


# Traced once per input type and inlined (the same program): the surfaces raise four
# errors to powers per step.
@functools.partial(jax.jit, inline=True)
def abs_power(a, p) -> jax.Array:
    """``|a|^p`` for ``p > 0``, with ``0^p = 0`` and finite gradients in ``a`` and ``p``."""
    return _abs_power(*_promote(a, p))


@functools.partial(jax.jit, inline=True)
def signed_power(a, p) -> jax.Array:
    """The signed power ``a^[p] = |a|^p sign(a)`` (SPEC §3), odd in ``a``, finite gradients."""
    return _signed_power(*_promote(a, p))
