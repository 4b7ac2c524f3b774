import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ipcjax.control.powers import abs_power, signed_power


@pytest.mark.parametrize("p", [0.05, 0.85, 0.95, 1.0, 1.05, 1.15, 2.0, 10.0])
def test_values_match_numpy(p):
    a = np.linspace(-2, 2, 41)
    np.testing.assert_allclose(signed_power(a, p), np.sign(a) * np.abs(a) ** p, rtol=1e-14)
    np.testing.assert_allclose(abs_power(a, p), np.abs(a) ** p, rtol=1e-14)


@pytest.mark.parametrize("fn", [signed_power, abs_power])
@pytest.mark.parametrize("p", [0.05, 0.85, 1.0, 1.15, 9.0])
def test_gradients_finite_at_zero(fn, p):
    da, dp = jax.grad(fn, argnums=(0, 1))(0.0, p)
    assert np.isfinite(da) and np.isfinite(dp)
    assert float(dp) == 0.0
    # second order too (jacfwd over grad), as sensitivity notebooks need it
    assert np.isfinite(jax.jacfwd(jax.grad(fn))(0.0, p))


def test_naive_power_would_give_nan():
    # The reason the custom rule exists: plain |a|**p has a nan gradient at zero.
    assert np.isnan(jax.grad(lambda a: jnp.sign(a) * jnp.abs(a) ** 0.85)(0.0))


@pytest.mark.parametrize("fn", [signed_power, abs_power])
def test_gradients_match_finite_differences_away_from_zero(fn):
    rng = np.random.default_rng(0)
    for a, p in zip(rng.uniform(-2, 2, 10), rng.uniform(0.1, 3, 10), strict=True):
        if abs(a) < 0.05:
            continue
        h = 1e-6
        ga, gp = jax.grad(fn, argnums=(0, 1))(a, p)
        np.testing.assert_allclose(ga, (fn(a + h, p) - fn(a - h, p)) / (2 * h), rtol=1e-6)
        np.testing.assert_allclose(gp, (fn(a, p + h) - fn(a, p - h)) / (2 * h), rtol=1e-6)
