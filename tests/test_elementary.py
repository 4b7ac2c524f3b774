"""The polynomial sin/cos and log (ipcjax/_elementary.py) against NumPy, with the error
bounds their docstring states."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ipcjax._elementary import log, sincos

# (dtype, range of |x| the bound covers): measured 0.5 eps (float64), 0.8 eps (float32)
RANGES = {np.float64: 1e5, np.float32: 1e3}


def _ulp(values, dtype):
    return np.spacing(np.abs(values).astype(dtype)).astype(np.float64)


@pytest.mark.parametrize("dtype", [np.float64, np.float32], ids=["float64", "float32"])
def test_sincos_within_one_eps_absolute_over_the_stated_range(dtype):
    rng = np.random.default_rng(0)
    x = np.concatenate(
        [
            np.linspace(-RANGES[dtype], RANGES[dtype], 400_001),
            rng.uniform(-4, 4, 200_000),  # where the pendulum lives
            np.linspace(-1e-6, 1e-6, 1001),
            np.pi / 4 * np.arange(-40, 41),  # the reduction's boundaries
        ]
    ).astype(dtype)
    s, c = jax.jit(sincos)(jnp.asarray(x))
    assert s.dtype == c.dtype == dtype
    exact = x.astype(np.float64)
    eps = np.finfo(dtype).eps
    assert np.max(np.abs(np.asarray(s, np.float64) - np.sin(exact))) <= eps
    assert np.max(np.abs(np.asarray(c, np.float64) - np.cos(exact))) <= eps
    small = np.abs(exact) < 0.5  # near 0, relative accuracy too: sin x ~ x
    rel = np.abs(np.asarray(s, np.float64)[small] - np.sin(exact[small]))
    assert np.all(rel <= 2 * _ulp(np.sin(exact[small]), dtype))


def test_sincos_of_non_finite_is_nan():
    s, c = sincos(jnp.array([np.inf, -np.inf, np.nan]))
    assert np.all(np.isnan(s)) and np.all(np.isnan(c))


@pytest.mark.parametrize("dtype", [np.float64, np.float32], ids=["float64", "float32"])
def test_log_within_two_ulp_for_positive_normal_numbers(dtype):
    info = np.finfo(dtype)
    y = np.concatenate(
        [np.geomspace(info.tiny, info.max / 2, 200_000), np.linspace(0.5, 2.0, 100_001)]
    ).astype(dtype)
    got = np.asarray(jax.jit(log)(jnp.asarray(y)), np.float64)
    want = np.log(y.astype(np.float64))
    assert np.all(np.abs(got - want) <= 2 * _ulp(want, dtype) + 1e-300)


def test_log_special_values():
    got = np.asarray(log(jnp.array([0.0, -0.0, np.inf, -1.0, np.nan, 1.0])))
    assert got[0] == got[1] == -np.inf and got[2] == np.inf and got[5] == 0.0
    assert np.isnan(got[3]) and np.isnan(got[4])


def test_the_signed_power_built_on_them_matches_numpy_and_has_finite_gradients():
    from ipcjax.control.powers import signed_power

    a = np.concatenate([np.linspace(-3, 3, 10_001), [0.0, 1e-300, -1e-12]])
    for p in (1.05, 0.85, 10.0):
        got = np.asarray(signed_power(jnp.asarray(a), p))
        # rtol: exp(p log|a|) is good to about |p log|a|| eps (here up to 600 eps, at
        # a = 1e-300); atol: a subnormal result is 0 here (XLA:CPU flushes subnormals)
        np.testing.assert_allclose(got, np.sign(a) * np.abs(a) ** p, rtol=1e-12, atol=1e-300)
        g = jax.vmap(jax.grad(lambda v, p=p: signed_power(v, p)))(jnp.asarray(a))
        assert np.all(np.isfinite(np.asarray(g)))
