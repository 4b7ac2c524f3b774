"""Sensitivity analysis (issue 8): the Sobol pipeline on a function with known indices,
DGSM by autodiff against central differences and its bound, local sensitivities of a
rollout against central differences, and the simulator as the model."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd
import pytest

import ipcjax
from ipcjax.sensitivity import (
    Input,
    autodiff_model,
    dgsm,
    local_sensitivities,
    one_at_a_time,
    saltelli_sample,
    simulator_model,
    sobol_analysis,
)
from ipcjax.sim import metrics
from ipcjax.sweep import Axis, SweepDesign

A, B = 7.0, 0.1
ISHIGAMI_INPUTS = [Input(n, -np.pi, np.pi) for n in ("theta0", "x0", "x_ref")]  # any names
# Known indices of the Ishigami function with a = 7, b = 0.1 (Saltelli et al. 2008).
_V = A**2 / 8 + B * np.pi**4 / 5 + B**2 * np.pi**8 / 18 + 0.5
_V1 = 0.5 * (1 + B * np.pi**4 / 5) ** 2
_V2 = A**2 / 8
_V13 = B**2 * np.pi**8 * (1 / 18 - 1 / 50)
S1_EXACT = np.array([_V1, _V2, 0.0]) / _V
ST_EXACT = np.array([_V1 + _V13, _V2, _V13]) / _V


def ishigami(z):
    return jnp.stack([jnp.sin(z[0]) + A * jnp.sin(z[1]) ** 2 + B * z[2] ** 4 * jnp.sin(z[0])])


def ishigami_model(points: pd.DataFrame) -> pd.DataFrame:
    """A model as the simulator's is one: points in, a frame of outputs out."""
    z = jnp.asarray(points[[i.name for i in ISHIGAMI_INPUTS]].to_numpy())
    y = np.asarray(jax.vmap(ishigami)(z))[:, 0]
    return pd.DataFrame({"y": y, "failed": y > 14.0})  # the top ~3 % "fail"


def test_known_indices_of_ishigami():
    np.testing.assert_allclose(S1_EXACT, [0.3139, 0.4424, 0.0], atol=1e-4)
    np.testing.assert_allclose(ST_EXACT, [0.5576, 0.4424, 0.2437], atol=1e-4)


def test_sobol_pipeline_recovers_ishigami_within_its_bootstrap_intervals():
    table, evaluations = sobol_analysis(
        ISHIGAMI_INPUTS,
        ishigami_model,
        n=2048,
        metrics=("y", "failed"),
        penalty={"y": 14.0},
        seed=3,
    )
    assert len(evaluations) == 2048 * 5 and set(evaluations.block) >= {"A", "B", "AB0"}
    y = table[table.metric == "y"].reset_index(drop=True)
    # with the penalty equal to the failure threshold the metric is nearly unchanged
    assert "failed rollouts set to 14" in y.policy[0]
    failures = int(evaluations.failed.sum())
    assert failures > 0 and y.failures[0] == failures
    exact = sobol_analysis(
        ISHIGAMI_INPUTS,
        lambda p: ishigami_model(p).assign(failed=False),
        n=2048,
        metrics=("y",),
        seed=3,
    )[0]
    for k in range(3):
        r = exact.iloc[k]
        assert r.S1_low <= S1_EXACT[k] <= r.S1_high, (k, r.S1_low, r.S1_high)
        assert r.ST_low <= ST_EXACT[k] <= r.ST_high, (k, r.ST_low, r.ST_high)
        assert r.S1_high - r.S1_low < 0.15  # the intervals are informative, not huge
    fail = table[table.metric == "failed"]
    assert fail.policy.iloc[0] == "indicator of failure"
    assert fail.ST.max() > 0.1  # the failure region depends on the inputs


def test_bootstrap_intervals_are_reproducible_and_leave_numpy_alone():
    """SciPy's bootstrap draws from NumPy's global state; the same seed must give the same
    intervals, and the caller's random stream must be where it was."""
    run = lambda seed: sobol_analysis(  # noqa: E731
        ISHIGAMI_INPUTS, ishigami_model, n=256, metrics=("y",), seed=seed, n_resamples=99
    )[0]
    np.random.seed(7)  # noqa: NPY002 (the state SciPy's bootstrap reads)
    expected_next = np.random.random()  # noqa: NPY002 (the state SciPy's bootstrap reads)
    np.random.seed(7)  # noqa: NPY002 (the state SciPy's bootstrap reads)
    a = run(3)
    assert np.random.random() == expected_next  # noqa: NPY002 (the state SciPy's bootstrap reads)
    b = run(3)
    cols = ["S1_low", "S1_high", "ST_low", "ST_high"]
    pd.testing.assert_frame_equal(a[cols], b[cols])
    assert not np.allclose(a[cols].to_numpy(), run(4)[cols].to_numpy())


def test_saltelli_sample_follows_scipy_layout():
    A_, B_, AB = saltelli_sample(ISHIGAMI_INPUTS, 8, seed=0)
    assert A_.shape == (3, 8) and AB.shape == (3, 3, 8)
    for i in range(3):
        np.testing.assert_array_equal(AB[i, i], B_[i])
        for j in set(range(3)) - {i}:
            np.testing.assert_array_equal(AB[i, j], A_[j])
    with pytest.raises(ValueError, match="n = 6: must be a power of 2"):
        saltelli_sample(ISHIGAMI_INPUTS, 6)


def _central_difference_model(f, h=1e-5):
    def model(z):
        z = np.asarray(z, float)
        vals = np.stack([np.asarray(f(jnp.asarray(p))) for p in z])
        jac = np.zeros((len(z), vals.shape[1], z.shape[1]))
        for k in range(z.shape[1]):
            e = np.zeros(z.shape[1])
            e[k] = h
            up = np.stack([np.asarray(f(jnp.asarray(p + e))) for p in z])
            dn = np.stack([np.asarray(f(jnp.asarray(p - e))) for p in z])
            jac[:, :, k] = (up - dn) / (2 * h)
        return vals, jac, np.ones(len(z), bool)

    return model


def test_dgsm_by_autodiff_matches_central_differences_and_bounds_the_total_index():
    n = 1024
    auto = dgsm(ISHIGAMI_INPUTS, autodiff_model(ishigami), n=n, metrics=("y",))
    fd = dgsm(ISHIGAMI_INPUTS, _central_difference_model(jax.jit(ishigami)), n=n, metrics=("y",))
    np.testing.assert_allclose(auto.nu, fd.nu, rtol=1e-6)
    # nu_1 = E[cos^2 x1] E[(1 + b x3^4)^2] in closed form: the sample gets close
    nu1 = 0.5 * (1 + 2 * B * np.pi**4 / 5 + B**2 * np.pi**8 / 9)
    np.testing.assert_allclose(auto.nu[0], nu1, rtol=0.05)
    # Sobol'-Kucherenko: S_Ti <= (b - a)^2 nu_i / (pi^2 V), with the exact V and S_Ti
    bound = dgsm(ISHIGAMI_INPUTS, autodiff_model(ishigami), n=n, metrics=("y",), variance={"y": _V})
    assert np.all(ST_EXACT <= bound.ST_bound.to_numpy())


def test_local_sensitivities_of_a_rollout_match_central_differences():
    pop = SweepDesign(
        axes=(Axis("mass_scale", values=(0.8, 2.0)),),
        seeds=1,
        T=1.0,
        scenario="shock",
        values={"shock_onset": 0.3, "shock_amplitude": 2.0},
    )
    names = ("gains.k1", "gains.phi", "plant.L", "mass_scale")
    df = local_sensitivities("hnftsm", pop, names=names, metrics=("rms_theta", "control_energy"))
    assert len(df) == 2 * 4 * 2 and not df.failed.any()
    for _, r in df.iterrows():
        kw = {"T": 1.0, "shock_onset": 0.3, "shock_amplitude": 2.0}
        base = {"mass_scale": r.mass_scale}
        v0 = {"gains.k1": 10.0, "gains.phi": 0.05, "plant.L": 0.125, "mass_scale": r.mass_scale}
        h = 1e-6 * v0[r["name"]]

        def f(value, r=r, base=base, kw=kw):
            m = ipcjax.simulate("hnftsm", "shock", values={**base, r["name"]: value}, **kw)
            return float(getattr(m.metrics, r.metric))

        fd = (f(v0[r["name"]] + h) - f(v0[r["name"]] - h)) / (2 * h)
        np.testing.assert_allclose(
            r.derivative, fd, rtol=1e-4, atol=1e-10, err_msg=f"{r.metric} {r['name']}"
        )
        np.testing.assert_allclose(r.elasticity, r.derivative * v0[r["name"]] / r.value, rtol=1e-12)


@pytest.mark.slow  # CI runs the slow tests; the default suite stays under 10 min
def test_shock_timing_has_a_derivative_that_matches_differences_over_many_samples():
    """Onset and duration enter through the sample grid, so a rollout is piecewise constant
    in them and their exact derivative is zero; the shock's straight-through derivative
    (logistic edges of width dt) must match a central difference over 10 samples instead.
    The values themselves are the rectangle's (the reference tables check that)."""
    shock = {"shock_onset": 0.5, "shock_amplitude": 2.0, "shock_duration": 0.3}
    pop = SweepDesign(
        axes=(Axis("mass_scale", values=(1.0, 2.0)),),
        seeds=1,
        T=2.0,
        scenario="shock",
        values=shock,
    )
    names = ("shock_onset", "shock_duration")
    df = local_sensitivities("hnftsm", pop, names=names, metrics=("rms_theta",))
    assert len(df) == 2 * 2 and not df.failed.any()
    for _, r in df.iterrows():

        def f(value, r=r):
            values = {**shock, "mass_scale": r.mass_scale, r["name"]: value}
            return float(ipcjax.simulate("hnftsm", "shock", values=values, T=2.0).metrics.rms_theta)

        h = 0.01  # s: 10 samples, so the difference sees the slope, not one step
        fd = (f(shock[r["name"]] + h) - f(shock[r["name"]] - h)) / (2 * h)
        assert abs(fd) > 1e-3  # a real slope, which the plain rectangle's autodiff calls 0
        np.testing.assert_allclose(r.derivative, fd, rtol=0.1, err_msg=r["name"])


def test_shock_force_values_are_the_rectangle_and_its_edges_integrate_to_a_shift():
    from ipcjax.model.scenarios import shock_force

    dt = 1e-3
    t = jnp.arange(2000.0) * dt
    f = jax.vmap(shock_force, in_axes=(None, None, None, 0, None))
    exact = jnp.where((t >= 0.5) & (t < 0.8), 3.0, 0.0)
    assert jnp.array_equal(f(3.0, 0.5, 0.3, t, dt), exact)
    # Moving the onset by s moves force 3 s out of the held samples: d/d onset of the
    # total impulse sum(d) dt is 0 (the shock keeps its length); d/d duration is 3 N.
    impulse = lambda onset, dur: jnp.sum(f(3.0, onset, dur, t, dt)) * dt  # noqa: E731
    d_onset, d_dur = jax.grad(impulse, argnums=(0, 1))(0.5, 0.3)
    np.testing.assert_allclose(d_onset, 0.0, atol=1e-9)
    np.testing.assert_allclose(d_dur, 3.0, rtol=1e-6)
    # The impulse before t = 0.65 s loses 3 N s per second of later onset.
    early = lambda onset: jnp.sum(jnp.where(t < 0.65, f(3.0, onset, 0.3, t, dt), 0.0)) * dt  # noqa: E731
    np.testing.assert_allclose(jax.grad(early)(0.5), -3.0, rtol=1e-6)


def test_the_simulator_model_is_the_sweep_engine():
    model = simulator_model(
        "elm-hnftsm", SweepDesign(axes=(Axis("theta0", values=(0.0,)),), T=0.5, first_seed=4)
    )
    points = pd.DataFrame({"mass_scale": [0.7, 2.5], "theta0": [0.02, -0.1]})
    out = model(points)
    for i, p in points.iterrows():
        single = metrics.to_dict(
            ipcjax.simulate("elm-hnftsm", "nominal", T=0.5, seed=4, values=dict(p)).metrics
        )
        # the sweep engine's lane block and the scalar program differ only in rounding
        # (README: agreement to 1e-9, measured 1e-13); a different model is off by far more
        np.testing.assert_allclose(out.rms_theta[i], single["rms_theta"], rtol=1e-12)
    with pytest.raises(ValueError, match="gains.eta: controller hnftsm has no such gain"):
        simulator_model("hnftsm")(pd.DataFrame({"gains.eta": [1.0]}))


def test_one_at_a_time_counts_failures_per_value():
    base = SweepDesign(
        axes=(Axis("theta0", values=(-0.05,)),),
        seeds=2,
        T=3.0,
        scenario="shock",
        values={"shock_onset": 1.0},
    )
    c = one_at_a_time(("hnftsm", "elm-hnftsm"), "shock_amplitude", (0.0, 30.0), base=base)
    assert list(c.controller) == ["hnftsm", "hnftsm", "elm-hnftsm", "elm-hnftsm"]
    h = c[c.controller == "hnftsm"].set_index("shock_amplitude")
    assert h.failure_rate[0.0] == 0.0 and h.failure_rate[30.0] == 1.0
    assert np.isnan(h["median"][30.0])  # no survivor, no median
    assert (c[c.controller == "elm-hnftsm"].rollouts == 2).all()


def test_a_float32_design_runs_its_derivatives_in_float32_too():
    """The gradient modes take their structure from the design (SweepDesign.sim_config):
    a float32 design's derivatives are float32 numbers, close to float64's, not float64
    ones silently (tuning, the worst-case ascent and DGSM build theirs the same way)."""
    from ipcjax.tuning.objective import training_set

    axis = Axis("mass_scale", values=(1.0, 2.0))
    d64 = SweepDesign(controllers=("hnftsm",), axes=(axis,), seeds=1, T=0.5)
    d32 = dataclasses.replace(d64, dtype="float32")
    assert training_set(d32, "hnftsm").config.dtype == "float32"
    assert training_set(d64, "hnftsm").config.dtype == "float64"
    kw = dict(names=["gains.k1", "plant.L"], metrics=["rms_theta"])
    a = local_sensitivities("hnftsm", d64, **kw)
    b = local_sensitivities("hnftsm", d32, **kw)
    assert not np.array_equal(a.derivative, b.derivative)  # float32 ran
    np.testing.assert_allclose(b.derivative, a.derivative, rtol=2e-3)
