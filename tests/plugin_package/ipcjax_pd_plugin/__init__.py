"""A saturated PD state-feedback controller, registered with ipcjax on import.

``u = clip(k_x e_x + k_xdot xdot + k_theta theta + k_thetadot thetadot, -limit, limit)``
(N), with ``e_x = x - x_ref``. The default gains are the LQR gains of the nominal plant
(SPEC §6 weights) rounded, so the loop is stable at the nominal point; ``limit`` is a
static option (a change re-traces), here to show a plugin's own option being swept.
"""

import math

import jax.numpy as jnp

import ipcjax


@ipcjax.pytree_dataclass
class PdGains:
    prefix = "gains."

    k_x: float = ipcjax.param(3.2, "N/m", "PD gain on the cart position error", ipcjax.positive())
    k_xdot: float = ipcjax.param(3.9, "N s/m", "PD gain on the cart velocity", ipcjax.positive())
    k_theta: float = ipcjax.param(33.0, "N/rad", "PD gain on the angle", ipcjax.positive())
    k_thetadot: float = ipcjax.param(3.5, "N s/rad", "PD gain on the rate", ipcjax.positive())


def pd(limit: float = math.inf) -> ipcjax.Controller:
    """The controller of a structure: ``limit`` (N) bounds the force."""

    def init(gains, model, key):
        del gains, model, key
        return ()

    def step(gains, model, state, x, t):
        del t
        e = x - model.reference
        u = gains.k_x * e[0] + gains.k_xdot * e[1] + gains.k_theta * e[2] + gains.k_thetadot * e[3]
        u = jnp.clip(u, -limit, limit)
        return u, state, ipcjax.ControlInfo(jnp.full_like(u, jnp.nan), jnp.zeros_like(u))

    return ipcjax.Controller(init, step)


ipcjax.register(
    "pd",
    pd,
    gains=PdGains,
    options={
        "limit": ipcjax.Option(
            math.inf,
            check=lambda v: isinstance(v, int | float) and v > 0,
            allowed="a force > 0 N (inf: no limit)",
            doc="largest |u| of the PD law, N",
        )
    },
    description="saturated PD state feedback (example plugin, tests/plugin_package)",
)
