"""The closed loop: batching, precision, failure containment, gradients, online metrics."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ipcjax
from ipcjax import Gains, PlantParams, build, jit_rollout, metrics, rollout
from ipcjax.batch import batch_metrics, single_metrics


def _short(controller="elm-hnftsm", scenario="nominal", T=2.0, **kw):
    return build(controller, scenario, T=T, **kw)


def _mass_batch(params, scales):
    batch = jax.tree.map(
        lambda x: jnp.broadcast_to(jnp.asarray(x), (len(scales),) + jnp.shape(x)), params
    )
    return dataclasses.replace(
        batch,
        scenario=dataclasses.replace(
            batch.scenario, cart_mass_scale=scales, pole_mass_scale=scales
        ),
    )


def _assert_same(a, b, index=None):
    for name, x, y in zip(metrics.METRIC_NAMES, a, b, strict=True):
        x = np.asarray(x) if index is None else np.asarray(x)[index]
        np.testing.assert_array_equal(x, np.asarray(y), err_msg=name)


def test_batch_reproduces_single_rollouts_exactly():
    """ipcjax.batch: a rollout's metrics do not depend on the batch it ran in."""
    config, params = _short(T=1.0)
    scales = jnp.array([0.5, 1.0, 2.5, 4.0, 0.3, 3.0, 1.5, 2.0, 0.8, 1.2, 3.5])
    keys = jax.random.split(jax.random.key(0), len(scales))
    batch = batch_metrics(config, _mass_batch(params, scales), keys)
    for i in range(len(scales)):
        p = jax.tree.map(lambda x, i=i: x[i], _mass_batch(params, scales))
        _assert_same(batch, single_metrics(config, p, keys[i]), i)


def test_plain_vmap_matches_scalar_program_to_rounding():
    # Without lane blocks, XLA compiles the batched and the scalar program differently;
    # they agree to rounding, not bit for bit (the reason ipcjax.batch exists).
    config, params = _short(T=1.0)
    scales = jnp.array([0.5, 1.0, 2.5, 4.0])
    keys = jax.random.split(jax.random.key(0), 4)
    plain = jax.jit(jax.vmap(lambda p, k: rollout(config, p, k).metrics))(
        _mass_batch(params, scales), keys
    )
    for i in range(4):
        p = jax.tree.map(lambda x, i=i: x[i], _mass_batch(params, scales))
        single = jit_rollout(config, p, keys[i]).metrics
        for name in ("rms_x", "rms_theta", "control_energy", "max_abs_u"):
            np.testing.assert_allclose(
                np.asarray(getattr(plain, name))[i], getattr(single, name), rtol=1e-10, err_msg=name
            )


def test_same_seed_same_numbers_other_seed_other_numbers():
    config, params = _short()
    a = jit_rollout(config, params, jax.random.key(7)).metrics
    b = jit_rollout(config, params, jax.random.key(7)).metrics
    c = jit_rollout(config, params, jax.random.key(8)).metrics
    assert float(a.rms_theta) == float(b.rms_theta)
    assert float(a.rms_theta) != float(c.rms_theta)


# Documented float32 tolerances (README "Precision"): without the ELM the RMS, peak and
# energy metrics agree to 1e-4 relative; the ELM's adaptation amplifies rounding inside the
# boundary layer, so with it they agree to 2e-2.
FLOAT32_RTOL = {"hnftsm": 1e-4, "lqr": 1e-4, "elm-hnftsm": 2e-2}


@pytest.mark.parametrize("controller", sorted(FLOAT32_RTOL))
def test_float32_agrees_with_float64(controller):
    c64, params = _short(controller)
    c32, _ = _short(controller, dtype="float32")
    m64 = jit_rollout(c64, params, jax.random.key(0)).metrics
    m32 = jit_rollout(c32, params, jax.random.key(0)).metrics
    assert m32.rms_theta.dtype == jnp.float32
    for name in ("rms_x", "rms_theta", "control_energy"):
        np.testing.assert_allclose(
            getattr(m32, name), getattr(m64, name), rtol=FLOAT32_RTOL[controller], err_msg=name
        )


def test_failure_is_flagged_with_time_and_neighbours_unaffected():
    config, params = _short("hnftsm", T=3.0, shock_onset=1.0, shock_duration=0.5)
    amplitudes = jnp.array([1.0, 1000.0, 1.0])  # the middle one loses the pendulum
    batch_params = jax.tree.map(
        lambda x: jnp.broadcast_to(jnp.asarray(x), (3,) + jnp.shape(x)), params
    )
    batch_params = dataclasses.replace(
        batch_params,
        scenario=dataclasses.replace(batch_params.scenario, shock_amplitude=amplitudes),
    )
    keys = jnp.stack([jax.random.key(0)] * 3)
    batch = batch_metrics(config, batch_params, keys)
    single = single_metrics(
        config,
        dataclasses.replace(
            params, scenario=dataclasses.replace(params.scenario, shock_amplitude=1.0)
        ),
        jax.random.key(0),
    )
    assert list(np.asarray(batch.failed)) == [False, True, False]
    t_fail = float(batch.failure_time[1])
    assert 1.0 < t_fail < 1.5
    assert metrics.FAILURE_REASONS[int(batch.failure_reason[1])] in (
        "angle limit",
        "non-finite state",
    )
    assert np.isnan(batch.settling_time_theta[1])
    assert np.isnan(batch.failure_time[0])
    _assert_same(batch, single, 0)
    _assert_same(batch, single, 2)
    for name in ("rms_x", "rms_theta", "max_abs_u", "control_energy", "chattering"):
        assert np.all(np.isfinite(np.asarray(getattr(batch, name))))


def test_non_finite_state_is_contained():
    # An absurd plant mass makes the state blow up to inf/nan within a sample.
    config, params = _short("hsmc", T=0.5)
    params = dataclasses.replace(params, theta_fail=1e300)
    params = dataclasses.replace(params, plant=PlantParams(L=1e-300))
    result = jit_rollout(config, params, jax.random.key(0)).metrics
    assert bool(result.failed)
    assert metrics.FAILURE_REASONS[int(result.failure_reason)] == "non-finite state"
    assert np.isfinite(float(result.rms_theta))


def test_online_metrics_equal_metrics_of_the_recorded_trajectory():
    n = 1500
    config, params = _short("elm-hnftsm", "shock", T=n * 1e-3, shock_onset=0.5, shock_duration=0.3)
    m = jit_rollout(config, params, jax.random.key(0)).metrics
    # one more sample recorded gives x_0 .. x_n, the states the metrics cover
    rec_config = dataclasses.replace(config, n_steps=n + 1, record=True)
    tr = jit_rollout(rec_config, params, jax.random.key(0)).trajectory
    t = np.asarray(tr.t)
    x, theta = np.asarray(tr.state[:, 0]), np.asarray(tr.state[:, 2])
    u = np.asarray(tr.u)[:n]
    np.testing.assert_allclose(m.rms_x, np.sqrt(np.mean(x**2)), rtol=1e-12)
    np.testing.assert_allclose(m.rms_theta, np.sqrt(np.mean(theta**2)), rtol=1e-12)
    np.testing.assert_allclose(m.max_abs_u, np.max(np.abs(u)), rtol=1e-12)
    np.testing.assert_allclose(m.control_energy, np.sum(u**2) * 1e-3, rtol=1e-12)
    np.testing.assert_allclose(m.chattering, np.sum(np.abs(np.diff(u))), rtol=1e-12)
    np.testing.assert_allclose(m.max_abs_theta, np.max(np.abs(theta)), rtol=1e-12)
    est = np.asarray(tr.d_hat - tr.d)[:n]
    np.testing.assert_allclose(m.estimation_rms, np.sqrt(np.mean(est**2)), rtol=1e-12)
    outside = np.nonzero(np.abs(theta) > 0.005)[0]
    if outside[-1] == n:
        assert np.isnan(m.settling_time_theta)
    else:
        np.testing.assert_allclose(m.settling_time_theta, t[outside[-1]], rtol=1e-12)


def test_settling_time_is_censored_when_outside_at_the_end():
    config, params = _short("hnftsm", T=0.05)  # far too short to settle
    m = metrics.to_dict(jit_rollout(config, params, jax.random.key(0)).metrics)
    assert m["settling_time_theta"] is None and not m["failed"]


def test_elm_estimate_converges_to_constant_matched_force():
    config, params = build(
        "elm-hnftsm",
        "nominal",
        T=8.0,
        record=True,
        shock_amplitude=2.0,
        shock_onset=0.0,
        shock_duration=1e6,
    )
    tr = jit_rollout(config, params, jax.random.key(0)).trajectory
    err = np.abs(np.asarray(tr.d_hat - tr.d))
    early, late = err[:1000].mean(), err[-1000:].mean()
    assert late < 0.02 * 2.0, late
    assert late < early / 10


def test_rms_theta_gradient_finite_for_every_gain_and_plant_parameter():
    config, params = _short("elm-hnftsm", T=0.5)
    key = jax.random.key(0)

    def loss(gains, plant):
        p = dataclasses.replace(params, gains=gains, plant=plant)
        return rollout(config, p, key).metrics.rms_theta

    gains = jax.tree.map(jnp.asarray, Gains())
    plant = jax.tree.map(jnp.asarray, PlantParams())
    g_gains, g_plant = jax.jit(jax.grad(loss, argnums=(0, 1)))(gains, plant)
    for name, value in list(vars(g_gains).items()) + list(vars(g_plant).items()):
        if name.startswith("lqr"):
            continue
        assert np.all(np.isfinite(np.asarray(value))), name
    assert float(jnp.abs(g_gains.k).sum()) > 0  # the loss really depends on the gains
    assert float(jnp.abs(g_plant.L)) > 0


def test_lqr_gradient_through_riccati_is_finite():
    config, params = _short("lqr", T=0.5)

    def loss(q):
        p = dataclasses.replace(params, gains=dataclasses.replace(params.gains, lqr_q=q))
        return rollout(config, p, jax.random.key(0)).metrics.rms_theta

    g = jax.jit(jax.grad(loss))(jnp.asarray(params.gains.lqr_q))
    assert np.all(np.isfinite(np.asarray(g))) and float(jnp.abs(g).sum()) > 0


@pytest.mark.parametrize(
    "kw,message",
    [
        ({"dt": 0.0}, r"dt = 0: must be > 0"),
        ({"dt": -1e-3}, r"dt = -0.001: must be > 0"),
        ({"T": 1e-4}, r"T = 0.0001: must be >= dt"),
        ({"cart_mass_scale": -1.0}, r"cart_mass_scale = -1: must be > 0"),
        ({"shock_duration": -1.0}, r"shock_duration = -1: must be >= 0"),
        ({"integrator": "rk45"}, r"integrator = 'rk45'"),
        ({"substeps": 0}, r"substeps = 0"),
        ({"dtype": "float16"}, r"dtype = 'float16'"),
    ],
)
def test_bad_simulation_input_rejected(kw, message):
    with pytest.raises(ValueError, match=message):
        build("hnftsm", "nominal", **kw)


def test_unknown_names_rejected():
    with pytest.raises(ValueError, match="controller = 'pid'"):
        build("pid")
    with pytest.raises(ValueError, match="scenario = 'storm'"):
        build("hsmc", "storm")


def test_public_api_is_importable():
    for name in ipcjax.__all__:
        assert hasattr(ipcjax, name), name
