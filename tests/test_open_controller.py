"""The controller interface is open: a controller with its own state, defined here, runs
through a rollout, a sweep and a gradient after one registration call -- no library file
changes (issue 6)."""

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ipcjax
from ipcjax import space
from ipcjax._pytree import nonnegative, param, pytree_dataclass
from ipcjax.sweep import Axis, SweepDesign, run_sweep

# --- a PD controller with integral action on the cart position: one module's worth ------


@pytree_dataclass
class PdiGains:
    """u = -(kx e + kv xdot + kth theta + kw thetadot + ki int e dt), e = x - x_ref."""

    prefix = "gains."

    kx: float = param(-3.2, "N/m", "cart position gain", None)
    kv: float = param(-3.9, "N s/m", "cart velocity gain", None)
    kth: float = param(-32.7, "N/rad", "angle gain", None)
    kw: float = param(-3.5, "N s/rad", "angular velocity gain", None)
    ki: float = param(0.0, "N/(m s)", "integral gain on the cart error", None)
    leak: float = param(0.0, "1/s", "integrator leak (0: pure integral)", nonnegative())


class PdiState(NamedTuple):
    integral: jax.Array  # shape=(), m s: int e dt
    traces: jax.Array  # shape=(), int: samples seen (the controller's own counter)


TRACES = []


def make_pdi() -> ipcjax.Controller:
    def init(gains, model, key):
        del gains, key
        zero = jnp.zeros_like(model.dt)
        return PdiState(zero, jnp.zeros((), jnp.int32))

    def step(gains, model, state, x, t):
        del t
        TRACES.append(1)  # Python side effect: runs once per trace, not per sample
        e = x - model.reference
        u = -(
            gains.kx * e[0]
            + gains.kv * e[1]
            + gains.kth * e[2]
            + gains.kw * e[3]
            + gains.ki * state.integral
        )
        integral = state.integral + model.dt * (e[0] - gains.leak * state.integral)
        info = ipcjax.ControlInfo(jnp.full_like(u, jnp.nan), jnp.zeros_like(u))
        return u, PdiState(integral, state.traces + 1), info

    return ipcjax.Controller(init=init, step=step)


@pytest.fixture
def pdi():
    ipcjax.register("pdi", make_pdi, gains=PdiGains, description="PD with integral action")
    yield "pdi"
    ipcjax.unregister("pdi")


# -----------------------------------------------------------------------------------------


def test_rollout_of_a_registered_controller_with_its_own_state(pdi):
    assert "pdi" in ipcjax.registered()
    base = ipcjax.simulate(pdi, "nominal", T=5.0, values={"x_ref": 0.1}).metrics
    integ = ipcjax.simulate(pdi, "nominal", T=5.0, values={"x_ref": 0.1, "gains.ki": -1.0})
    assert not bool(base.failed) and not bool(integ.metrics.failed)
    # a PD law on a set-point: the integral state changes the response
    assert float(integ.metrics.rms_x) != float(base.rms_x)
    assert np.isnan(float(base.estimation_rms))  # it estimates no disturbance
    names = space.names(pdi)
    assert names["gains.ki"].unit == "N/(m s)"
    with pytest.raises(ValueError, match="gains.leak = -1: must be >= 0"):
        ipcjax.build(pdi, values={"gains.leak": -1.0})


def test_it_recovers_from_a_tilt_and_its_failures_are_contained(pdi):
    config, params = ipcjax.build(pdi, "nominal", T=3.0, record=True, values={"theta0": 0.3})
    r = ipcjax.jit_rollout(config, params, jax.random.key(0))
    assert not bool(r.metrics.failed)
    assert abs(float(r.trajectory.state[-1, 2])) < 0.01
    config, params = ipcjax.build(pdi, "shock", T=1.0, shock_onset=0.2, shock_amplitude=500.0)
    r = ipcjax.jit_rollout(config, params, jax.random.key(0))
    assert bool(r.metrics.failed) and 0.2 < float(r.metrics.failure_time) < 1.0


def test_a_sweep_over_its_gain_is_one_trace(pdi, tmp_path):
    TRACES.clear()
    axes = (Axis("gains.ki", values=(0.0, -0.5, -1.0, -2.0)), Axis("mass_scale", 0.5, 2, num=3))
    with pytest.raises(ValueError, match="gains.ki: controller lqr has no such gain"):
        SweepDesign(axes=axes, controllers=(pdi, "lqr"), T=1.0)
    design = SweepDesign(axes=axes, controllers=(pdi,), T=1.0, values={"x_ref": 0.05}, seeds=3)
    df = run_sweep(design, tmp_path / "a", chunk_size=5, quiet=True)
    assert len(df) == 12  # deterministic: one rollout per point, whatever `seeds` says
    assert len(TRACES) <= 1  # 3 chunks, 12 values of the gain: at most one trace
    other = SweepDesign(axes=(Axis("gains.ki", values=(-3.0, -4.0)),), controllers=(pdi,), T=1.0)
    run_sweep(other, tmp_path / "b", chunk_size=5, quiet=True)
    assert len(TRACES) <= 2
    assert df.groupby("gains.ki").rms_x.first().nunique() == 4
    row = df.iloc[7]
    single = ipcjax.simulate(
        pdi,
        "nominal",
        T=1.0,
        values={"x_ref": 0.05, "gains.ki": row["gains.ki"], "mass_scale": row["mass_scale"]},
    ).metrics
    assert row["rms_x"] == float(single.rms_x)


def test_a_gradient_through_it(pdi):
    config, params = ipcjax.build(pdi, "nominal", T=2.0, values={"x_ref": 0.1})
    key = jax.random.key(0)

    def f(ki):
        return ipcjax.rollout(config, space.set(params, "gains.ki", ki), key).metrics.rms_x

    g = float(jax.jit(jax.grad(f))(jnp.asarray(-0.5)))
    fj = jax.jit(f)
    fd = (float(fj(-0.5 + 1e-5)) - float(fj(-0.5 - 1e-5))) / 2e-5
    np.testing.assert_allclose(g, fd, rtol=1e-5)
    assert g != 0
