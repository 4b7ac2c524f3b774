"""The plant against an independent integration, and its physical invariants (SPEC §1-2)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from numpy_model import numpy_rhs
from scipy.integrate import solve_ivp

from ipcjax.model import PlantParams, affine_terms, energy, integrate, vector_field

P = PlantParams()


def test_affine_terms_match_mass_matrix_inverse():
    rng = np.random.default_rng(0)
    for _ in range(20):
        s = rng.uniform(-2, 2, 4)
        u = rng.uniform(-5, 5)
        t = affine_terms(P, jnp.asarray(s))
        ours = np.array([t.f1 + t.g1 * u, t.f2 + t.g2 * u])
        ref = numpy_rhs(s, u, 0.0)[[1, 3]]
        np.testing.assert_allclose(ours, ref, rtol=1e-12, atol=1e-12)


def test_cart_channel_drops_disturbance_from_pendulum_row():
    s = jnp.array([0.0, 0.1, 0.2, -0.3])
    force = vector_field(P, s, 1.0, 2.0, "force")
    cart = vector_field(P, s, 1.0, 2.0, "cart")
    np.testing.assert_allclose(force[1], cart[1])
    t = affine_terms(P, s)
    np.testing.assert_allclose(cart[3], t.f2 + t.g2 * 1.0)
    assert abs(float(force[3] - cart[3])) > 1e-3


def _rk4_trajectory(u_seq, d, dt, x0, substeps=1, integrator="rk4"):
    step = jax.jit(lambda x, u: integrate(P, x, u, d, dt, method=integrator, substeps=substeps))
    xs = [x0]
    for u in u_seq:
        xs.append(step(xs[-1], u))
    return np.stack([np.asarray(x) for x in xs])


def test_rk4_agrees_with_dop853_under_piecewise_constant_input():
    dt, n, d = 1e-3, 2000, 0.3
    rng = np.random.default_rng(1)
    u_seq = rng.uniform(-0.5, 0.5, n)
    x0 = np.array([0.0, 0.0, -0.05, 0.0])
    ours = _rk4_trajectory(jnp.asarray(u_seq), d, dt, jnp.asarray(x0))
    ref = [x0]
    for k in range(n):
        sol = solve_ivp(
            lambda t, s, k=k: numpy_rhs(s, u_seq[k], d),
            (0.0, dt),
            ref[-1],
            method="DOP853",
            rtol=1e-13,
            atol=1e-14,
        )
        ref.append(sol.y[:, -1])
    np.testing.assert_allclose(ours, np.stack(ref), rtol=0, atol=1e-8)


@pytest.mark.parametrize("integrator,order", [("rk4", 4.0), ("euler", 1.0)])
def test_observed_order_of_integrator(integrator, order):
    x0 = np.array([0.0, 0.1, 0.2, -0.3])
    T = 0.5
    ref = solve_ivp(
        lambda t, s: numpy_rhs(s, 0.3, 0.0), (0, T), x0, method="DOP853", rtol=1e-13, atol=1e-14
    ).y[:, -1]
    hs, errs = [], []
    for n in (64, 128, 256, 512):  # asymptotic range: ratios settle near 2^order
        out = _rk4_trajectory(
            jnp.full(1, 0.3), 0.0, T, jnp.asarray(x0), substeps=n, integrator=integrator
        )[-1]
        hs.append(T / n)
        errs.append(np.max(np.abs(out - ref)))
    slope = np.polyfit(np.log(hs), np.log(errs), 1)[0]
    assert abs(slope - order) < 0.3, (slope, errs)


def test_energy_of_free_pendulum_is_conserved():
    x0 = jnp.array([0.0, 0.3, 0.5, 0.0])
    traj = _rk4_trajectory(jnp.zeros(3000), 0.0, 1e-3, x0)
    e = np.array([float(energy(P, jnp.asarray(s))) for s in traj[::100]])
    assert np.ptp(e) < 1e-9 * abs(e[0])
    # and it is not trivially constant: the state moved
    assert np.ptp(traj[:, 2]) > 0.5


def test_mirror_symmetry():
    x0 = jnp.array([0.02, -0.1, -0.05, 0.2])
    u = jnp.asarray(np.random.default_rng(2).uniform(-1, 1, 500))
    a = _rk4_trajectory(u, 0.2, 1e-3, x0)
    b = _rk4_trajectory(-u, -0.2, 1e-3, -x0)
    np.testing.assert_allclose(a, -b, rtol=0, atol=1e-13)


@pytest.mark.parametrize("field,value", [("m", 0.0), ("M", -1.0), ("L", -0.1), ("g", 0.0)])
def test_nonpositive_plant_parameter_rejected(field, value):
    with pytest.raises(ValueError, match=rf"plant.{field} = .*must be > 0"):
        PlantParams(**{field: value})
