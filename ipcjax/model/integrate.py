"""One control sample of the plant: zero-order hold, RK4 or Euler (SPEC §2).

The input ``u`` and the disturbance ``d`` are held over the sample; the plant of SPEC §1 is
integrated over it with ``substeps`` steps of classical RK4 (default) or explicit Euler
(for comparison). Pure and jittable; the method and the number of substeps are static.
"""

from __future__ import annotations

from typing import Literal

import jax

from ipcjax.model.plant import DisturbanceChannel, PlantParams, vector_field

__all__ = ["Integrator", "INTEGRATORS", "integrate"]

Integrator = Literal["rk4", "euler"]
INTEGRATORS = ("rk4", "euler")


def integrate(
    plant: PlantParams,
    state: jax.Array,
    u: jax.Array,
    d: jax.Array,
    dt: jax.Array,
    *,
    method: Integrator = "rk4",
    substeps: int = 1,
    channel: DisturbanceChannel = "force",
) -> jax.Array:
    """The state after one sample ``dt`` (s) under held force ``u`` and disturbance ``d`` (N).

    Args:
        plant: true plant parameters.
        state: ``[x, xdot, theta, thetadot]``, shape ``(4,)``.
        u, d: control and disturbance force, N, constant over the sample.
        dt: sample time, s.
        method: ``"rk4"`` or ``"euler"`` (static).
        substeps: integration steps per sample (static, >= 1).
        channel: where ``d`` acts (SPEC §1; static).
    """
    h = dt / substeps

    def field(x):
        return vector_field(plant, x, u, d, channel)

    def rk4(x, _):
        k1 = field(x)
        k2 = field(x + 0.5 * h * k1)
        k3 = field(x + 0.5 * h * k2)
        k4 = field(x + h * k3)
        return x + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4), None

    def euler(x, _):
        return x + h * field(x), None

    step = rk4 if method == "rk4" else euler
    if substeps == 1:
        return step(state, None)[0]
    return jax.lax.scan(step, state, None, length=substeps)[0]
