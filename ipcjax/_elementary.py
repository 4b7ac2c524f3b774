"""``sin``/``cos`` and ``log`` as polynomials that XLA vectorises.

XLA:CPU lowers ``jnp.sin``, ``jnp.cos`` and the float64 ``jnp.log`` to one scalar library
call per element (about 2 ns each on the 2-core CI machine, against 0.2 ns for a
vectorised multiply-add chain), and a closed-loop step needs a dozen of them per lane.
The same functions written as range reduction plus polynomial are plain arithmetic, which
XLA fuses and vectorises with the rest of the step. The reductions and coefficients are
FDLIBM's (``k_sin.c``, ``k_cos.c``, ``e_log.c``, Sun Microsystems 1993) for float64 and
Cephes' ``sinf``/``cosf``/``logf`` for float32.

Accuracy (tested against NumPy in ``tests/test_elementary.py``):

- :func:`sincos`: absolute error at most 1 eps for ``|x| <= 1e5`` rad in float64 and
  ``|x| <= 1e3`` rad in float32 (measured: 0.5 and 0.8 eps), and at most 2 ulp of
  ``sin x`` for ``|x| < 0.5``. The reduction ``x - k pi/2`` uses a three-part Cody-Waite
  split of ``pi/2``, exact for ``|k| < 2^20`` in float64; beyond the tested ranges the
  accuracy is not checked, and a pendulum there has long since failed (SPEC §2 fails a
  rollout at ``|theta| > theta_fail``). Non-finite input gives ``nan``.
- :func:`log`: at most 2 ulp for positive normal numbers (measured: 1 ulp);
  ``log(0) = -inf``, ``log(inf) = inf``, ``nan`` for negative or ``nan`` input.
  Subnormal input counts as 0 (XLA:CPU flushes subnormals to zero).

Derivatives are JAX's own through the arithmetic (so they agree with ``cos``, ``-sin``
and ``1/x`` to the same accuracy); callers that need a rule at a singular point define it
themselves (:mod:`ipcjax.control.powers`).
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["sincos", "log"]

# --- sin and cos ----------------------------------------------------------------------------

# pi/2 in three parts, the first two with trailing zero bits, so k * part is exact for
# |k| < 2^20 (float64: FDLIBM's pio2_1, pio2_2, pio2_3) and |k| < 2^8 or so (float32:
# Cephes' DP1-DP3, doubled).
_PIO2_64 = (1.57079632673412561417e00, 6.07710050630396597660e-11, 2.02226624871116645580e-21)
_PIO2_32 = (1.5703125, 4.837512969970703125e-4, 7.549789954891882e-8)
# sin(r) = r + r^3 P(r^2), cos(r) = 1 - r^2/2 + r^4 Q(r^2) on |r| <= pi/4.
_SIN_64 = (
    -1.66666666666666324348e-01,
    8.33333333332248946124e-03,
    -1.98412698298579493134e-04,
    2.75573137070700676789e-06,
    -2.50507602534068634195e-08,
    1.58969099521155010221e-10,
)
_COS_64 = (
    4.16666666666666019037e-02,
    -1.38888888888741095749e-03,
    2.48015872894767294178e-05,
    -2.75573143513906633035e-07,
    2.08757232129817482790e-09,
    -1.13596475577881948265e-11,
)
_SIN_32 = (-1.6666654611e-1, 8.3321608736e-3, -1.9515295891e-4)
_COS_32 = (4.166664568298827e-2, -1.388731625493765e-3, 2.443315711809948e-5)


def _horner(z, coefficients):
    """``c0 + c1 z + c2 z^2 + ...``."""
    out = jnp.full_like(z, coefficients[-1])
    for c in coefficients[-2::-1]:
        out = out * z + c
    return out


# jit(inline=True), here and below: traced once per input type and inlined, so the program
# is the same and a step that calls these many times traces them once.
@functools.partial(jax.jit, inline=True)
def sincos(x: jax.Array) -> tuple[jax.Array, jax.Array]:
    """``(sin x, cos x)`` of a float array, one shared range reduction (see the module
    docstring for the accuracy)."""
    x = jnp.asarray(x)
    wide = x.dtype == jnp.float64
    pio2 = _PIO2_64 if wide else _PIO2_32
    k = jnp.round(x * (2.0 / np.pi))
    r = ((x - k * pio2[0]) - k * pio2[1]) - k * pio2[2]  # |r| <= pi/4, to a few ulp
    z = r * r
    sin_r = r + r * z * _horner(z, _SIN_64 if wide else _SIN_32)
    if wide:
        # FDLIBM's split keeps 1 - z/2 exact enough for |r| up to pi/4 (< 1 ulp)
        hz = 0.5 * z
        w = 1.0 - hz
        cos_r = w + (((1.0 - w) - hz) + z * z * _horner(z, _COS_64))
    else:
        cos_r = 1.0 - 0.5 * z + z * z * _horner(z, _COS_32)
    # quadrant q = k mod 4: (sin, cos) x = (s, c), (c, -s), (-s, -c), (-c, s) of r; in
    # floating point (an integer conversion would cost more than the polynomials)
    q = k - 4.0 * jnp.floor(0.25 * k)
    swap = (q == 1.0) | (q == 3.0)
    sin_x = jnp.where(swap, cos_r, sin_r)
    cos_x = jnp.where(swap, sin_r, cos_r)
    sin_x = jnp.where(q >= 2.0, -sin_x, sin_x)
    cos_x = jnp.where((q == 1.0) | (q == 2.0), -cos_x, cos_x)
    return sin_x, cos_x


# --- log --------------------------------------------------------------------------------------

_LN2_HI_64, _LN2_LO_64 = 6.93147180369123816490e-01, 1.90821492927058770002e-10
_LG_64 = (
    6.666666666666735130e-01,
    3.999999999940941908e-01,
    2.857142874366239149e-01,
    2.222219843214978396e-01,
    1.818357216161805012e-01,
    1.531383769920937332e-01,
    1.479819860511658591e-01,
)
_LN2_HI_32, _LN2_LO_32 = 0.693359375, -2.12194440e-4
_LOG_32 = (
    3.3333331174e-1,
    -2.4999993993e-1,
    2.0000714765e-1,
    -1.6668057665e-1,
    1.4249322787e-1,
    -1.2420140846e-1,
    1.1676998740e-1,
    -1.1514610310e-1,
    7.0376836292e-2,
)


@functools.partial(jax.jit, inline=True)
def log(x: jax.Array) -> jax.Array:
    """Natural logarithm of a float array (see the module docstring for the accuracy)."""
    x = jnp.asarray(x)
    wide = x.dtype == jnp.float64
    # x = m 2^e with 1 <= m < 2, from the bits (jnp.frexp is several times slower)
    itype, bits, bias = (jnp.int64, 52, 1023) if wide else (jnp.int32, 23, 127)
    raw = jax.lax.bitcast_convert_type(x, itype)
    e = ((raw >> bits) & (2 * bias + 1)) - bias
    one = jnp.asarray(bias << bits, itype)
    m = jax.lax.bitcast_convert_type((raw & ((1 << bits) - 1)) | one, x.dtype)
    high = m > math.sqrt(2.0)
    m = jnp.where(high, 0.5 * m, m)  # now sqrt(1/2) < m <= sqrt(2)
    e = e.astype(x.dtype) + high.astype(x.dtype)
    f = m - 1.0
    if wide:
        # FDLIBM e_log.c: log(1+f) = 2s + s R(s^2), s = f / (2 + f)
        s = f / (2.0 + f)
        z = s * s
        R = z * _horner(z, _LG_64)
        hfsq = 0.5 * f * f
        out = e * _LN2_HI_64 - ((hfsq - (s * (hfsq + R) + e * _LN2_LO_64)) - f)
    else:
        # Cephes logf: log(1+f) = f - f^2/2 + f^3 P(f)
        z = f * f
        y = f * z * _horner(f, _LOG_32) + e * _LN2_LO_32 - 0.5 * z
        out = f + y + e * _LN2_HI_32
    out = jnp.where(x == 0, -jnp.inf, out)  # (subnormals are zero to XLA:CPU)
    out = jnp.where(x == jnp.inf, jnp.inf, out)
    return jnp.where((x < 0) | jnp.isnan(x), jnp.nan, out)
