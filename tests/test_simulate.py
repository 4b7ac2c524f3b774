"""The closed loop: batching, precision, failure containment, options, gradients, metrics."""

import dataclasses
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ipcjax
from ipcjax import build, jit_rollout, rollout, space
from ipcjax.control import entry
from ipcjax.model import FAILURE_REASONS, PlantParams
from ipcjax.sim import batch_metrics, metrics


def _short(controller="elm-hnftsm", scenario="nominal", T=2.0, **kw):
    return build(controller, scenario, T=T, **kw)


def _batch(params, n):
    return jax.tree.map(lambda x: jnp.broadcast_to(jnp.asarray(x), (n,) + jnp.shape(x)), params)


def _mass_batch(params, scales):
    return space.set(_batch(params, len(scales)), "mass_scale", scales)


def _assert_same(a, b, index=None):
    for name, x, y in zip(metrics.metric_names(), a.values(), b.values(), strict=True):
        x = np.asarray(x) if index is None else np.asarray(x)[index]
        np.testing.assert_array_equal(x, np.asarray(y), err_msg=name)


def _alone(config, params, key):
    """One rollout through the batch path (a batch of one, padded to a lane block)."""
    one = batch_metrics(config, *jax.tree.map(lambda x: jnp.asarray(x)[None], (params, key)))
    return jax.tree.map(lambda x: x[0], one)


def _m(controller, scenario, **kw):
    return metrics.to_dict(ipcjax.simulate(controller, scenario, **kw).metrics)


SCALES = jnp.array([0.5, 1.0, 2.5, 4.0, 0.3, 3.0, 1.5, 2.0, 0.8, 1.2, 3.5])


def test_a_rollouts_numbers_do_not_depend_on_its_batch():
    """ipcjax.sim.batch: the same rollout in a batch of one and in a batch of 11, bit for
    bit (the lane block makes a row independent of its batch)."""
    config, params = _short(T=1.0)
    keys = jax.random.split(jax.random.key(0), len(SCALES))
    batch = batch_metrics(config, _mass_batch(params, SCALES), keys)
    for i in range(len(SCALES)):
        p = jax.tree.map(lambda x, i=i: x[i], _mass_batch(params, SCALES))
        _assert_same(batch, _alone(config, p, keys[i]), i)


@pytest.mark.parametrize("controller", ["hnftsm", "elm-hnftsm", "lqr"])
def test_lane_blocks_agree_with_an_independent_jit_rollout(controller):
    """The lane-block program against the plain scalar program, compiled on its own:
    the same rollout to rounding (XLA compiles the two differently)."""
    config, params = _short(controller, T=1.0)
    keys = jax.random.split(jax.random.key(0), len(SCALES))
    batch = batch_metrics(config, _mass_batch(params, SCALES), keys)
    scalar = jax.jit(lambda p, k: rollout(config, p, k).metrics)
    for i in range(len(SCALES)):
        p = jax.tree.map(lambda x, i=i: x[i], _mass_batch(params, SCALES))
        single = scalar(p, keys[i])
        assert bool(batch.failed[i]) == bool(single.failed)
        for name in ("rms_x", "rms_theta", "control_energy", "max_abs_u", "max_abs_theta"):
            np.testing.assert_allclose(
                np.asarray(getattr(batch, name))[i],
                getattr(single, name),
                rtol=1e-9,
                err_msg=name,
            )


def test_same_seed_same_numbers_other_seed_other_numbers():
    config, params = _short()
    a = jit_rollout(config, params, jax.random.key(7)).metrics
    b = jit_rollout(config, params, jax.random.key(7)).metrics
    c = jit_rollout(config, params, jax.random.key(8)).metrics
    assert float(a.rms_theta) == float(b.rms_theta)
    assert float(a.rms_theta) != float(c.rms_theta)


# Documented float32 tolerances (README "Precision"), measured over the full 10 s horizon in
# all four scenarios: without the ELM the RMS and energy metrics agree to 2e-5 relative
# (1e-4 stated); the ELM's adaptation amplifies rounding inside the boundary layer, so with
# it they agree to 1.4e-2 (2e-2 stated). Failure flags agree everywhere.
FLOAT32_RTOL = {"hnftsm": 1e-4, "lqr": 1e-4, "elm-hnftsm": 2e-2}


@pytest.mark.parametrize("scenario", ["nominal", "uncertainty", "shock", "periodic"])
@pytest.mark.parametrize("controller", sorted(FLOAT32_RTOL))
def test_float32_agrees_with_float64_over_10_s(controller, scenario):
    c64, params = build(controller, scenario, T=10.0)
    c32, _ = build(controller, scenario, T=10.0, dtype="float32")
    m64 = jit_rollout(c64, params, jax.random.key(0)).metrics
    m32 = jit_rollout(c32, params, jax.random.key(0)).metrics
    assert m32.rms_theta.dtype == jnp.float32
    assert bool(m32.failed) == bool(m64.failed)
    for name in ("rms_x", "rms_theta", "control_energy"):
        np.testing.assert_allclose(
            getattr(m32, name), getattr(m64, name), rtol=FLOAT32_RTOL[controller], err_msg=name
        )


def test_failure_is_flagged_with_time_and_neighbours_unaffected():
    config, params = _short("hnftsm", T=3.0, shock_onset=1.0, shock_duration=0.5)
    amplitudes = jnp.array([1.0, 1000.0, 1.0])  # the middle one loses the pendulum
    batch_params = space.set(_batch(params, 3), "shock_amplitude", amplitudes)
    keys = jnp.stack([jax.random.key(0)] * 3)
    batch = batch_metrics(config, batch_params, keys)
    single = _alone(config, space.set(params, "shock_amplitude", 1.0), jax.random.key(0))
    assert list(np.asarray(batch.failed)) == [False, True, False]
    t_fail = float(batch.failure_time[1])
    assert 1.0 < t_fail < 1.5
    assert FAILURE_REASONS[int(batch.failure_reason[1])] in ("angle limit", "non-finite state")
    assert np.isnan(batch.settling_time_theta[1])
    assert np.isnan(batch.failure_time[0])
    _assert_same(batch, single, 0)
    _assert_same(batch, single, 2)
    for name in ("rms_x", "rms_theta", "max_abs_u", "control_energy", "chattering"):
        assert np.all(np.isfinite(np.asarray(getattr(batch, name))))


def test_non_finite_state_is_contained():
    # An absurd plant length makes the state blow up to inf/nan within a sample.
    config, params = _short("hsmc", T=0.5, theta_fail=1e300)
    params = dataclasses.replace(params, plant=PlantParams(L=1e-300))
    result = jit_rollout(config, params, jax.random.key(0)).metrics
    assert bool(result.failed)
    assert FAILURE_REASONS[int(result.failure_reason)] == "non-finite state"
    assert np.isfinite(float(result.rms_theta))


@pytest.mark.parametrize("scenario", ["nominal", "uncertainty", "shock", "periodic"])
@pytest.mark.parametrize("controller", ["hsmc", "hntsm", "hnftsm"])
def test_printed_composition_loses_the_pendulum(controller, scenario):
    """SPEC §4: eqs. (27)-(29), (34) as printed lose the pendulum (in 0.17-0.26 s here)."""
    m = _m(controller, scenario, composition="paper", T=1.0)
    assert m["failed"] and m["failure_reason"] == "angle limit"
    assert m["failure_time"] < 0.3
    assert not _m(controller, "nominal", T=1.0)["failed"]  # the default law does not


@pytest.mark.parametrize("composition", ["hierarchical", "paper"])
@pytest.mark.parametrize("controller", ["elm-hntsm", "elm-hnftsm"])
def test_printed_elm_law_loses_the_pendulum_for_every_seed(controller, composition):
    """SPEC §5: with eq. (41)'s |S| the weights grow one way and destabilise."""
    config, params = _short(controller, T=1.0, elm_law="paper", composition=composition)
    keys = jax.vmap(jax.random.key)(jnp.arange(8))
    m = batch_metrics(config, _batch(params, 8), keys)
    assert np.all(np.asarray(m.failed))
    assert np.all(np.asarray(m.failure_time) < 0.2)
    lyap = batch_metrics(_short(controller, T=1.0)[0], _batch(params, 8), keys)
    assert not np.any(np.asarray(lyap.failed))


def test_cart_channel_makes_the_shock_unmatched():
    """With d dropped from the pendulum row (eq. 3) the shock is no longer a matched force:
    the ELM, which cancels a matched force (SPEC §5), cannot cancel it, and the angle
    suffers; without a disturbance the channel makes no difference at all."""
    kw = {"T": 3.0, "shock_onset": 1.0, "shock_duration": 0.5, "shock_amplitude": 3.0}
    for c in ("elm-hnftsm", "hnftsm"):
        force = _m(c, "shock", **kw)
        cart = _m(c, "shock", disturbance_channel="cart", **kw)
        assert cart["rms_theta"] > 3 * force["rms_theta"]
        assert cart["max_abs_theta"] > 3 * force["max_abs_theta"]
    assert _m("hnftsm", "nominal", T=1.0, disturbance_channel="cart") == _m(
        "hnftsm", "nominal", T=1.0
    )


@pytest.mark.parametrize("controller", ["hnftsm", "hntsm", "lqr"])
def test_knowing_the_true_plant_helps_under_mass_uncertainty(controller):
    known = _m(controller, "nominal", T=5.0, mass_scale=3.0, controller_knows_plant=True)
    nominal = _m(controller, "nominal", T=5.0, mass_scale=3.0)
    assert not known["failed"]
    assert known["rms_theta"] < 0.75 * nominal["rms_theta"]
    # with the nominal plant there is nothing to know
    assert _m(controller, "nominal", T=1.0, controller_knows_plant=True) == _m(
        controller, "nominal", T=1.0
    )


def test_a_tighter_x_fail_fails_earlier_on_the_position_limit():
    free = _m("hnftsm", "nominal", T=5.0)
    assert not free["failed"]
    times = []
    for x_fail in (0.004, 0.02):
        m = _m("hnftsm", "nominal", T=5.0, x_fail=x_fail)
        assert m["failed"] and m["failure_reason"] == "position limit"
        # the failing sample counts in the maxima: just past the limit, below the free run's
        assert x_fail < m["max_abs_x"] < free["max_abs_x"]
        times.append(m["failure_time"])
    assert times[0] < times[1]
    assert _m("hnftsm", "nominal", T=5.0, x_fail=1.0) == free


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


def test_smooth_surrogates_equal_their_definitions_on_the_recorded_trajectory():
    n = 1200
    config, params = _short(
        "hnftsm",
        "shock",
        T=n * 1e-3,
        shock_onset=0.3,
        shock_duration=0.3,
        shock_amplitude=4.0,
        theta0=0.1,
        surrogates=True,
    )
    m = jit_rollout(config, params, jax.random.key(0)).metrics
    tr = jit_rollout(
        dataclasses.replace(config, n_steps=n + 1, record=True), params, jax.random.key(0)
    ).trajectory
    t, theta, u = np.asarray(tr.t), np.asarray(tr.state[:, 2]), np.asarray(tr.u)[:n]
    assert not bool(m.failed) and float(m.max_abs_theta) > 0.6  # past the barrier's start
    beta = 100.0
    soft = np.log(np.mean(np.exp(beta * np.abs(theta)))) / beta
    np.testing.assert_allclose(m.soft_max_abs_theta, soft, rtol=1e-12)
    assert np.max(np.abs(theta)) - np.log(n + 1) / beta <= soft <= np.max(np.abs(theta))
    hinge = np.maximum(np.abs(theta) / 1.0 - 0.5, 0.0) / 0.5
    np.testing.assert_allclose(m.failure_barrier, np.sum(hinge**2) * 1e-3, rtol=1e-12)
    du = np.diff(u)
    np.testing.assert_allclose(
        m.chattering_smooth, np.sum(np.sqrt(du**2 + 1e-4) - 1e-2), rtol=1e-12
    )
    assert float(m.chattering_smooth) <= float(m.chattering)
    np.testing.assert_allclose(
        m.settling_surrogate_theta, np.sum(t * theta**2) / np.sum(theta**2), rtol=1e-12
    )


def test_surrogates_are_computed_only_when_asked_and_change_nothing_else():
    config, params = _short("elm-hnftsm", "shock", T=1.0, shock_onset=0.3)
    plain = jit_rollout(config, params, jax.random.key(0)).metrics
    asked = jit_rollout(
        dataclasses.replace(config, surrogates=True), params, jax.random.key(0)
    ).metrics
    for name in metrics.surrogate_names():
        assert np.isnan(getattr(plain, name)) and np.isfinite(getattr(asked, name)), name
    for name in metrics.table_metric_names():
        a, b = np.asarray(getattr(plain, name)), np.asarray(getattr(asked, name))
        np.testing.assert_allclose(a, b, rtol=1e-12, err_msg=name)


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

    gains = jax.tree.map(jnp.asarray, params.gains)
    plant = jax.tree.map(jnp.asarray, params.plant)
    g_gains, g_plant = jax.jit(jax.grad(loss, argnums=(0, 1)))(gains, plant)
    for name, value in list(vars(g_gains).items()) + list(vars(g_plant).items()):
        assert np.all(np.isfinite(np.asarray(value))), name
    assert float(jnp.abs(g_gains.k1)) > 0  # the loss really depends on the gains
    assert float(jnp.abs(g_plant.L)) > 0


GRADIENT_CASES = [
    ("hnftsm", ("gains.k1", "gains.phi", "gains.zeta2", "plant.L", "plant.M", "mass_scale")),
    # 8-10 s: with the slow tests, which CI runs (HNFTSM and LQR stay in the default suite)
    pytest.param("elm-hnftsm", ("gains.eta", "gains.k2"), marks=pytest.mark.slow),
    ("lqr", ("gains.q_theta", "gains.r", "plant.L")),  # through the Riccati solve
]


@pytest.mark.parametrize("controller,names", GRADIENT_CASES)
def test_gradient_values_match_central_differences(controller, names):
    config, params = _short(
        controller, "shock", T=1.0, shock_onset=0.3, shock_duration=0.2, shock_amplitude=2.0
    )
    key = jax.random.key(0)

    def f(values):
        p = space.update(params, values)
        m = rollout(config, p, key).metrics
        return m.rms_theta + 0.1 * m.control_energy + m.rms_x

    v0 = {n: jnp.asarray(float(space.get(params, n))) for n in names}
    grad = jax.jit(jax.grad(f))(v0)
    fj = jax.jit(f)
    for n in names:
        h = 1e-5 * abs(float(v0[n]))
        up, down = dict(v0), dict(v0)
        up[n], down[n] = v0[n] + h, v0[n] - h
        fd = (float(fj(up)) - float(fj(down))) / (2 * h)
        np.testing.assert_allclose(float(grad[n]), fd, rtol=2e-5, err_msg=n)
        assert fd != 0


@pytest.mark.parametrize(
    "kw,message",
    [
        ({"dt": 0.0}, r"dt = 0: must be > 0"),
        ({"dt": -1e-3}, r"dt = -0.001: must be > 0"),
        ({"T": 1e-4}, r"T = 0.0001: must be >= dt"),
        ({"cart_mass_scale": -1.0}, r"cart_mass_scale = -1: must be > 0"),
        ({"mass_scale": 0.0}, r"mass_scale = 0: must be > 0"),
        ({"shock_duration": -1.0}, r"shock_duration = -1: must be >= 0"),
        ({"integrator": "rk45"}, r"integrator = 'rk45'"),
        ({"substeps": 0}, r"substeps = 0"),
        ({"dtype": "float16"}, r"dtype = 'float16'"),
        ({"theta_fail": 0.0}, r"limits.theta_fail = 0: must be > 0"),
        ({"values": {"gains.k1": -1.0}}, r"gains.k1 = -1: must be > 0"),
        ({"values": {"plant.L": 0.0}}, r"plant.L = 0: must be > 0"),
        ({"values": {"gains.q_x": 1.0}}, r"gains.q_x: controller hnftsm has no such gain"),
        ({"values": {"gains.k": 1.0}}, r"gains.k: controller hnftsm has no such gain"),
        ({"values": {"plant.mass": 1.0}}, r"parameter 'plant.mass': unknown"),
        ({"elm_law": "paper"}, r"elm_law = 'paper': not an option of controller hnftsm"),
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


@pytest.mark.slow  # CI runs the slow tests; the default suite stays under 10 min
def test_every_controller_runs_with_its_own_gains_family():
    for name in ipcjax.CONTROLLERS:
        config, params = _short(name, T=0.2)
        assert isinstance(params.gains, entry(name).gains)
        m = jit_rollout(config, params, jax.random.key(0)).metrics
        assert not bool(m.failed)


def test_public_api_is_importable():
    for name in ipcjax.__all__:
        assert hasattr(ipcjax, name), name


def test_import_sets_jax_flags_openly_and_can_leave_them_alone():
    """``import ipcjax`` turns on 64-bit types and one CPU device per core, and says so in
    JAX_SETUP; with IPCJAX_KEEP_JAX_CONFIG=1 it leaves both alone, and a float64 rollout is
    then refused in one line rather than run silently in float32."""
    from inprocess import run_python

    code = (
        "import jax, ipcjax; print(ipcjax.JAX_SETUP, jax.config.jax_enable_x64);"
        "\ntry: ipcjax.simulate('hnftsm', T=0.01)\nexcept ValueError as e: print('refused:', e)"
    )
    env = {**os.environ, "IPCJAX_KEEP_JAX_CONFIG": "1"}
    out = run_python(code, env=env)
    assert "'x64': 'left to the user'" in out.stdout and " False" in out.stdout, out.stderr
    assert "refused: dtype = 'float64' needs 64-bit types" in out.stdout
    import ipcjax

    assert ipcjax.JAX_SETUP["x64"] is True and jax.config.jax_enable_x64
