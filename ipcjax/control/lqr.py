"""LQR baseline on the linearisation at upright (SPEC §6), differentiable end to end.

The continuous algebraic Riccati equation is solved with the matrix sign function of the
Hamiltonian (Roberts 1971; determinant scaling after Byers 1987), a fixed number of Newton
iterations, so the gain is a traced function of the plant model and the weights: sweeps
that give the controller the true plant (``controller_knows_plant``) recompute it per
rollout, and ``jax.grad`` passes through it. Checked against ``scipy.linalg.solve_continuous_are``
in the tests.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ipcjax._ordered import ordered_sum
from ipcjax.control.base import ControlInfo, Controller, Model
from ipcjax.model.plant import PlantParams, vector_field

__all__ = ["linearise", "solve_care", "lqr_gain", "lqr"]

_SIGN_ITERATIONS = 40  # quadratic convergence; 40 is far past machine precision here


def linearise(params: PlantParams, dtype=None) -> tuple[jax.Array, jax.Array]:
    """``(A, B)`` of ``dx/dt = A x + B u`` at the upright equilibrium, shapes (4,4), (4,1)."""
    x0 = jnp.zeros(4, dtype or jnp.result_type(float))
    u0 = jnp.zeros((), x0.dtype)
    A = jax.jacfwd(lambda x: vector_field(params, x, u0, u0))(x0)
    B = jax.jacfwd(lambda u: vector_field(params, x0, u, u0))(u0)
    return A, B[:, None]


def solve_care(A, B, Q, R) -> jax.Array:
    """Stabilising solution ``P`` of ``A'P + PA - P B R^-1 B' P + Q = 0``."""
    n = A.shape[0]
    G = B @ jnp.linalg.solve(R, B.T)
    Z = jnp.block([[A, -G], [-Q, -A.T]])

    def newton(Z, _):
        # Scaling by |det Z|^(1/2n) keeps the iteration well conditioned from the start.
        scale = jnp.exp(jnp.linalg.slogdet(Z)[1] / (2 * n))
        return 0.5 * (Z / scale + scale * jnp.linalg.inv(Z)), None

    W, _ = jax.lax.scan(newton, Z, None, length=_SIGN_ITERATIONS)
    W11, W12 = W[:n, :n], W[:n, n:]
    W21, W22 = W[n:, :n], W[n:, n:]
    eye = jnp.eye(n, dtype=A.dtype)
    lhs = jnp.concatenate([W12, W22 + eye], axis=0)
    rhs = -jnp.concatenate([W11 + eye, W21], axis=0)
    P = jnp.linalg.lstsq(lhs, rhs)[0]
    return 0.5 * (P + P.T)


def lqr_gain(params: PlantParams, q, r, dtype=None) -> jax.Array:
    """State-feedback gain ``K`` (shape (4,)) with ``u = -K x`` minimising
    ``int x'Qx + R u^2 dt`` on the linearised model; ``Q = diag(q)``, ``R = r``."""
    A, B = linearise(params, dtype)
    Q = jnp.diag(jnp.asarray(q, A.dtype))
    R = jnp.reshape(jnp.asarray(r, A.dtype), (1, 1))
    P = solve_care(A, B, Q, R)
    return jnp.linalg.solve(R, B.T @ P)[0]


def lqr() -> Controller:
    """State feedback ``u = -K (x - x_ref)`` with the LQR gain of the controller's model.

    ``K`` is solved once per rollout, in ``init``, from the model the controller holds
    (nominal unless it knows the plant), and is the controller's state.
    """

    def init(gains, model: Model, key):
        del key
        return lqr_gain(model.plant, gains.q, gains.r, model.dt.dtype)

    def step(gains, model: Model, K, x, t):
        del gains, t
        u = -ordered_sum(K * (x - model.reference))
        return u, K, ControlInfo(jnp.full_like(u, jnp.nan), jnp.zeros_like(u))

    return Controller(init=init, step=step)
