"""Sweeps: designs, the engine's invariances, resume, statistics, the command line."""

import dataclasses
import json
import os
import subprocess
import sys

import jax
import numpy as np
import pandas as pd
import pytest
from inprocess import run_python
from timeouts import scaled

import ipcjax
from ipcjax.sim import metrics
from ipcjax.sweep.design import Axis, SweepDesign, design_from_dict, rollout_table
from ipcjax.sweep.engine import read_rollouts, run_sweep
from ipcjax.sweep.stats import (
    censored_median,
    robustness_margin,
    summarize,
    survival_curve,
    wilson_interval,
)

SMALL = SweepDesign(
    axes=(Axis("mass_scale", 0.5, 3.0, num=4, log=True),),
    controllers=("hnftsm", "elm-hnftsm"),
    seeds=3,
    T=0.6,
)
METRIC_COLS = list(metrics.metric_names())


def test_rollout_table_counts_seeds_only_for_elm_controllers():
    t = rollout_table(SMALL)
    assert len(t) == 4 * 1 + 4 * 3
    assert set(t[t.controller == "hnftsm"].seed) == {0}
    assert set(t[t.controller == "elm-hnftsm"].seed) == {0, 1, 2}
    assert list(t.rollout) == list(range(len(t)))


@pytest.mark.parametrize("kind", ["random", "lhs", "sobol"])
def test_random_designs_are_seeded_and_in_range(kind):
    d = SweepDesign(
        axes=(Axis("shock_amplitude", 1.0, 5.0), Axis("theta0", -0.2, 0.2)),
        kind=kind,
        n_points=16,
        controllers=("lqr",),
        design_seed=3,
    )
    a, b = d.points(), d.points()
    pd.testing.assert_frame_equal(a, b)
    assert a.shock_amplitude.between(1, 5).all() and a.theta0.between(-0.2, 0.2).all()
    if kind == "lhs":  # one sample per stratum of each axis
        strata = np.floor((a.shock_amplitude - 1) / 4 * 16).astype(int)
        assert sorted(strata) == list(range(16))


def test_sweep_row_equals_single_rollout(tmp_path):
    df = run_sweep(SMALL, tmp_path, quiet=True)
    row = df[(df.controller == "elm-hnftsm") & (df.seed == 2)].iloc[1]
    single = metrics.to_dict(
        ipcjax.simulate(
            "elm-hnftsm",
            "nominal",
            seed=2,
            T=0.6,
            cart_mass_scale=row.mass_scale,
            pole_mass_scale=row.mass_scale,
        ).metrics
    )
    for name in (
        "rms_x",
        "rms_theta",
        "control_energy",
        "chattering",
        "max_abs_u",
        "estimation_rms",
    ):
        # the sweep's lane block and the scalar program differ only in rounding (README:
        # agreement to 1e-9, measured 1e-13); a different model is off by far more
        np.testing.assert_allclose(row[name], single[name], rtol=1e-12, err_msg=name)
    assert bool(row.failed) == bool(single["failed"])


def test_identical_for_chunk_sizes_1_7_64(tmp_path):
    tables = [run_sweep(SMALL, tmp_path / str(c), chunk_size=c, quiet=True) for c in (1, 7, 64)]
    for t in tables[1:]:
        pd.testing.assert_frame_equal(t, tables[0])
    assert len(list((tmp_path / "7" / "chunks").glob("*.parquet"))) == 1 + 2  # 4 rows, 12 rows


_TWO_DEVICE_SCRIPT = """
import sys, pandas as pd, jax
from ipcjax.sweep.design import Axis, SweepDesign
from ipcjax.sweep.engine import run_sweep
assert len(jax.devices()) == 2, jax.devices()
d = SweepDesign(axes=(Axis("mass_scale", 0.5, 3.0, num=4, log=True),),
                controllers=("hnftsm", "elm-hnftsm"), seeds=3, T=0.6)
run_sweep(d, sys.argv[1], chunk_size=5, devices=2, quiet=True)
"""


@pytest.mark.slow  # CI runs the slow tests; the default suite stays under 10 min
def test_identical_for_one_and_two_host_devices(tmp_path):
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2")
    out = run_python(_TWO_DEVICE_SCRIPT, tmp_path / "two", env=env, timeout=600)
    assert out.returncode == 0, out.stderr
    two, meta = read_rollouts(tmp_path / "two")
    assert meta["versions"]["devices"] == 2
    one = run_sweep(SMALL, tmp_path / "one", chunk_size=5, devices=1, quiet=True)
    pd.testing.assert_frame_equal(two, one)


_KILL_AFTER_3_CHUNKS = """
import os, signal, sys
from ipcjax.sweep.design import design_from_dict
from ipcjax.sweep.engine import run_sweep
done = []
def on_chunk(name):
    done.append(name)
    if len(done) == 3:
        os.kill(os.getpid(), signal.SIGKILL)
design = design_from_dict({"controllers": ["elm-hnftsm"], "seeds": 40, "T": 1.0,
                           "axes": {"mass_scale": {"values": [1.0, 2.0]}}})
run_sweep(design, sys.argv[1], chunk_size=8, quiet=True, on_chunk=on_chunk)
"""


@pytest.mark.slow  # CI runs the slow tests; the default suite stays under 10 min
def test_resume_after_kill_gives_the_same_table_and_recomputes_only_missing(tmp_path):
    design = {
        "controllers": ["elm-hnftsm"],
        "seeds": 40,
        "T": 1.0,
        "axes": {"mass_scale": {"values": [1.0, 2.0]}},
    }
    out = tmp_path / "run"
    proc = run_python(_KILL_AFTER_3_CHUNKS, out, timeout=600)
    assert proc.returncode == -9  # killed by SIGKILL from its own on_chunk hook
    chunks = out / "chunks"
    done_before = {p.name for p in chunks.glob("*.parquet")}
    assert len(done_before) == 3, done_before  # 80 rollouts / 8 = 10 chunks
    assert not (out / "rollouts.parquet").exists()

    recomputed = []
    resumed = run_sweep(
        design_from_dict(design),
        out,
        chunk_size=8,
        resume=True,
        quiet=True,
        on_chunk=recomputed.append,
    )
    assert {f"{c}.parquet" for c in recomputed}.isdisjoint(done_before)
    assert len(recomputed) + len(done_before) == 10
    fresh = run_sweep(design_from_dict(design), tmp_path / "fresh", chunk_size=8, quiet=True)
    pd.testing.assert_frame_equal(resumed, fresh)


def test_failures_counted_and_statistics_finite_for_the_rest(tmp_path):
    d = SweepDesign(
        axes=(Axis("shock_amplitude", values=(0.0, 2.0, 500.0)),),
        controllers=("hnftsm",),
        scenario="shock",
        T=6.0,
        seeds=1,
    )
    df = run_sweep(d, tmp_path, quiet=True)
    assert list(df.failed) == [False, False, True]
    s = summarize(df).iloc[0]
    assert s.n_failed == 1 and s.n_rollouts == 3
    assert np.isfinite(s.rms_theta_median)
    np.testing.assert_allclose(s.rms_theta_median, np.median(df.rms_theta[:2]))
    lo, hi = wilson_interval(1, 3)
    assert s.failure_rate_lo == lo and s.failure_rate_hi == hi
    m = robustness_margin(df, "shock_amplitude", threshold=0.05).iloc[0]
    assert m.margin == 2.0


def test_wilson_interval_hand_computed():
    np.testing.assert_allclose(wilson_interval(0, 10), (0.0, 0.277533), atol=1e-6)
    np.testing.assert_allclose(wilson_interval(5, 10), (0.236593, 0.763407), atol=1e-6)
    np.testing.assert_allclose(wilson_interval(10, 10), (0.722467, 1.0), atol=1e-6)
    assert all(np.isnan(wilson_interval(0, 0)))


def test_censored_median_and_survival_hand_computed():
    nan = np.nan
    assert censored_median([1.0, 2.0, nan]) == 2.0
    assert censored_median([1.0, 2.0, 3.0, nan]) == 2.5
    assert np.isnan(censored_median([1.0, nan, nan]))
    assert np.isnan(censored_median([1.0, 2.0, nan, nan]))  # middle pair not both observed
    np.testing.assert_allclose(
        survival_curve([1.0, 2.0, nan, 3.0], np.array([0, 1.5, 2.5, 9])), [1.0, 0.75, 0.5, 0.25]
    )


def test_robustness_margin_walks_up_to_first_failing_value():
    df = pd.DataFrame(
        {
            "controller": "c",
            "composition": "h",
            "elm_law": "n/a",
            "mass_scale": [0.5, 0.5, 1, 1, 2, 2, 4, 4],
            "failed": [False, False, False, False, True, False, False, False],
        }
    )
    assert robustness_margin(df, "mass_scale", 0.05).margin[0] == 1
    assert robustness_margin(df, "mass_scale", 0.5).margin[0] == 4


def test_bad_config_values_rejected():
    ok = {"axes": {"mass_scale": {"low": 0.5, "high": 2.0, "num": 3}}}
    design_from_dict(ok)
    cases = [
        ({**ok, "colour": 1}, "unknown key 'colour'"),
        ({"axes": {"mass_scale": {"low": -1.0, "high": 2.0, "num": 3}}}, "low = -1: must be > 0"),
        ({"axes": {"mass_scale": {"low": 2.0, "high": 2.0, "num": 3}}}, "empty or reversed"),
        ({"axes": {"mass_scale": {"low": 3.0, "high": 2.0, "num": 3}}}, "empty or reversed"),
        ({"axes": {"mass_scale": {"values": []}}}, "must not be empty"),
        ({**ok, "seeds": 0}, "seeds = 0: must be an integer >= 1"),
        ({"axes": {"wind": {"values": [1.0]}}}, "axis 'wind': unknown"),
        ({"axes": {"gains.kk": {"values": [1.0]}}}, "axis 'gains.kk': unknown"),
        ({"axes": {"gains.k1": {"values": [-1.0]}}}, "axis gains.k1: value -1: must be > 0"),
        (
            {"axes": {"gains.k1": {"values": [1.0]}}, "controllers": ["lqr"]},
            "gains.k1: controller lqr has no such gain",
        ),
        ({**ok, "set": {"plant.L": -1.0}}, "set plant.L = -1: must be > 0 m"),
        ({**ok, "set": {"plant": {"L": "long"}}}, "set plant.L = 'long': must be a number"),
        ({**ok, "set": {"mass_scale": 2.0}}, "mass_scale is both an axis and a fixed value"),
        (
            {"axes": {"mass_scale": {"values": [1.0]}, "cart_mass_scale": {"values": [1.0]}}},
            "mass_scale and cart_mass_scale both set cart_mass_scale",
        ),
        ({**ok, "controllers": ["pid"]}, "controller = 'pid'"),
        ({**ok, "design": "lhs"}, "n_points"),
        ({"axes": {"mass_scale": {"low": 0.5, "high": 2.0, "num": 0}}}, "num = 0"),
        ({"axes": {"mass_scale": {"low": 0.5, "high": 2.0, "nmu": 3}}}, "unknown key 'nmu'"),
    ]
    for raw, fragment in cases:
        with pytest.raises(ValueError, match=fragment.replace("(", r"\(").replace(")", r"\)")):
            design_from_dict(raw)


@pytest.mark.parametrize(
    "text,fragment",
    [
        ("colour = 1\n[axes.mass_scale]\nvalues = [1.0]\n", "unknown key 'colour'"),
        ("[axes.mass_scale]\nlow = -2.0\nhigh = 1.0\nnum = 2\n", "low = -2: must be > 0"),
        ("[axes.mass_scale]\nlow = 1.0\nhigh = 1.0\nnum = 2\n", "empty or reversed"),
        ("seeds = 0\n[axes.mass_scale]\nvalues = [1.0]\n", "seeds = 0"),
        ("[axes.mass_scale\nvalues = [1.0]\n", "malformed TOML"),
    ],
)
def test_bad_config_exits_2_with_one_line_and_writes_nothing(tmp_path, text, fragment):
    from inprocess import cli, cli_here

    cfg = tmp_path / "bad.toml"
    cfg.write_text(text)
    out = tmp_path / "out"
    # one probe as the real command, in its own process; the rest in this one
    r = (
        cli("sweep", cfg, "--out", out, timeout=120)
        if "colour" in text
        else cli_here("sweep", cfg, "--out", out)
    )
    assert "Traceback" not in r.stderr
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and fragment in lines[0], r.stderr
    assert not out.exists()


@pytest.mark.slow  # CI runs the slow tests; the default suite stays under 10 min
def test_cli_sweep_then_summarize_rebuilds_tables_and_figures(tmp_path):
    cfg = tmp_path / "d.toml"
    cfg.write_text(
        'controllers = ["hnftsm", "lqr"]\nseeds = 2\nT = 0.5\n'
        "[axes.mass_scale]\nvalues = [1.0, 2.0]\n[axes.theta0]\nvalues = [-0.05, 0.1]\n"
    )
    out = tmp_path / "out"
    r = subprocess.run(
        [sys.executable, "-m", "ipcjax", "sweep", str(cfg), "--out", str(out), "-q", "--csv"],
        capture_output=True,
        text=True,
        timeout=scaled(300),
    )
    assert r.returncode == 0, r.stderr
    assert "Sweep summary: 8 rollouts" in r.stdout
    df, meta = read_rollouts(out)
    assert len(df) == 8 and meta["design"]["seeds"] == 2 and "jax" in meta["versions"]
    assert (out / "rollouts.csv").exists()
    figures = {p.name for p in (out / "figures").iterdir()}
    assert "failure_rate_vs_mass_scale.png" in figures and "ecdf_rms_theta.pdf" in figures
    assert any(name.startswith("heatmap_mass_scale_theta0") for name in figures)
    summary_before = (out / "summary.csv").read_text()
    (out / "summary.csv").unlink()
    r = subprocess.run(
        [sys.executable, "-m", "ipcjax", "summarize", str(out)],
        capture_output=True,
        text=True,
        timeout=scaled(300),
    )
    assert r.returncode == 0, r.stderr
    assert (out / "summary.csv").read_text() == summary_before
    r = subprocess.run(
        [sys.executable, "-m", "ipcjax", "summarize", str(tmp_path / "nope")],
        capture_output=True,
        text=True,
        timeout=scaled(60),
    )
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
    # the default chunk: one lane block per device (2 x 1024 on two CPU cores)
    from ipcjax.sweep.population import sweep_lanes

    devices = jax.local_devices()
    expected = len(devices) * sweep_lanes(devices)
    assert json.loads((out / "manifest.json").read_text())["chunk_size"] == expected


def test_sweep_over_gains_and_plant_parameters_equals_single_rollouts(tmp_path):
    """Axes over gains.eta x plant.L x mass_scale run as one traced batch; each row is
    the single rollout with those values set by name."""
    raw = {
        "controllers": ["elm-hnftsm", "hnftsm"],
        "seeds": 2,
        "T": 0.5,
        "axes": {
            "gains": {"eta": {"values": [40.0, 90.0]}},
            "plant.L": {"values": [0.1, 0.2]},
            "mass_scale": {"values": [1.0, 2.5]},
        },
        "set": {"gains.k1": 12.0},
    }
    with pytest.raises(ValueError, match="gains.eta: controller hnftsm has no such gain"):
        design_from_dict(raw)
    raw["axes"]["gains"] = {"k2": {"values": [8.0, 14.0]}}
    design = design_from_dict(raw)
    df = run_sweep(design, tmp_path, quiet=True)
    assert len(df) == 8 * 2 + 8
    assert list(df.columns[:6]) == [
        "rollout",
        "controller",
        "composition",
        "switching",
        "elm_law",
        "n_hidden",
    ]
    assert df[df.controller == "hnftsm"].elm_law.isna().all()
    for _, row in df.sample(6, random_state=0).iterrows():
        single = metrics.to_dict(
            ipcjax.simulate(
                row.controller,
                "nominal",
                seed=int(row.seed),
                T=0.5,
                values={
                    "gains.k1": 12.0,
                    "gains.k2": row["gains.k2"],
                    "plant.L": row["plant.L"],
                    "mass_scale": row["mass_scale"],
                },
            ).metrics
        )
        for name in ("rms_x", "rms_theta", "control_energy", "max_abs_u"):
            np.testing.assert_allclose(row[name], single[name], rtol=1e-9, err_msg=name)
    assert df.groupby("plant.L").rms_theta.median().nunique() == 2  # the axis matters


@pytest.mark.slow  # CI runs the slow tests; the default suite stays under 10 min
def test_sweep_rows_agree_with_simulate_over_a_long_sliding_mode_horizon():
    """A sweep runs lane blocks, ``simulate`` the scalar program (no padded block): over a
    10 s shock horizon, where sliding mode grows rounding differences, every row agrees
    with its single rollout to 1e-9 (measured: 1e-13), with the same failure flag, and the
    same settling and failure times."""
    from ipcjax.sim.batch import default_lanes
    from ipcjax.sweep.population import SWEEP_LANES, evaluate

    assert default_lanes("cpu") == SWEEP_LANES["cpu"]
    d = SweepDesign(
        axes=(Axis("mass_scale", values=(0.4, 2.7)),),
        controllers=("elm-hnftsm", "hsmc"),
        seeds=2,
        T=10.0,
        scenario="shock",
    )
    df = evaluate(d)
    for _, row in df.iterrows():
        single = metrics.to_dict(
            ipcjax.simulate(
                row.controller, "shock", seed=int(row.seed), T=10.0, mass_scale=row.mass_scale
            ).metrics
        )
        assert bool(row.failed) == single["failed"]
        for name in ("rms_x", "rms_theta", "control_energy", "chattering", "max_abs_u"):
            np.testing.assert_allclose(row[name], single[name], rtol=1e-9, err_msg=name)
        for name in ("settling_time_x", "settling_time_theta", "failure_time"):
            expected = np.nan if single[name] is None else single[name]
            np.testing.assert_allclose(row[name], expected, atol=1e-3, err_msg=name)


@pytest.mark.slow  # CI runs the slow tests; the default suite stays under 10 min
def test_float32_sweep_agrees_with_float64_to_the_documented_tolerance(tmp_path):
    base = {
        "axes": {"mass_scale": {"values": [0.7, 2.0]}},
        "T": 2.0,
        "seeds": 2,
        "controllers": ["hnftsm", "elm-hnftsm"],
    }
    f64 = run_sweep(design_from_dict(base), tmp_path / "64", quiet=True)
    f32 = run_sweep(design_from_dict({**base, "dtype": "float32"}), tmp_path / "32", quiet=True)
    assert f32.rms_theta.dtype == np.float32
    for c, rtol in (("hnftsm", 1e-4), ("elm-hnftsm", 2e-2)):
        a, b = f64[f64.controller == c], f32[f32.controller == c]
        np.testing.assert_allclose(b.rms_theta, a.rms_theta, rtol=rtol)
    with pytest.raises(ValueError, match="dtype = 'float16'"):
        design_from_dict({**base, "dtype": "float16"})


@pytest.mark.parametrize(
    "kw",
    [
        {"axes": (Axis("mass_scale", 0.5, 2.0, num=5), Axis("theta0", values=(-0.05, 0.05)))},
        {"axes": (Axis("mass_scale", 0.5, 2.0),), "kind": "random", "n_points": 7},
        {
            "axes": (Axis("mass_scale", values=(1.0, 2.0)), Axis("theta0", values=(0.0, 0.1))),
            "kind": "zip",
            "controllers": ("hnftsm", "elm-hnftsm"),
            "options": {"switching": ("sat", "sign")},
        },
    ],
)
def test_the_rollout_count_from_the_design_equals_its_table(kw):
    """The size limits are checked from counts alone (before a 10^9-row table is built):
    the count must be the table's length."""
    design = SweepDesign(seeds=3, **kw)
    assert design.n_rollouts() == len(rollout_table(design))
    assert sum(design.rollouts_per_structure()) == design.n_rollouts()


def test_design_seeds_reach_the_same_limit_as_the_command_line():
    """One seed limit, 2^63 - 1, for --seed and for a design (it was 2^31 in designs): the
    last seeds run, and the row of seed 2^63 - 1 is the rollout of that key."""
    import dataclasses

    from ipcjax.sim.params import MAX_SEED
    from ipcjax.sweep.population import evaluate

    d = SweepDesign(
        axes=(Axis("mass_scale", values=(1.5,)),),
        controllers=("elm-hnftsm",),
        seeds=2,
        first_seed=MAX_SEED - 1,
        T=0.2,
    )
    df = evaluate(d)
    assert df.seed.tolist() == [MAX_SEED - 1, MAX_SEED] and df.seed.dtype == np.int64
    one = ipcjax.simulate("elm-hnftsm", T=0.2, seed=MAX_SEED, mass_scale=1.5)
    assert np.isclose(df.rms_theta.iloc[1], float(one.metrics.rms_theta), rtol=1e-12)
    with pytest.raises(ValueError, match="first_seed"):
        dataclasses.replace(d, first_seed=MAX_SEED)


def test_a_design_without_axes_is_one_point_and_seed_only_points_run():
    """No dummy axis: a design without axes runs the scenario with its fixed values once
    per seed; points that carry only a seed column run too (they raised KeyError 'theta0')."""
    from ipcjax.sweep.population import evaluate, evaluate_points

    d = SweepDesign(controllers=("elm-hnftsm",), seeds=3, T=0.2, scenario="shock")
    df = evaluate(d)
    assert df.seed.tolist() == [0, 1, 2]
    one = ipcjax.simulate("elm-hnftsm", "shock", T=0.2, seed=2)
    assert np.isclose(df.rms_theta.iloc[2], float(one.metrics.rms_theta), rtol=1e-12)
    pts = evaluate_points(d, "elm-hnftsm", pd.DataFrame({"seed": [2]}))
    assert np.isclose(pts.rms_theta.iloc[0], df.rms_theta.iloc[2], rtol=1e-12)
    # a base design with an axis: its axes are not the points' columns (the old KeyError)
    with_axis = SweepDesign(axes=(Axis("mass_scale", values=(1.5,)),), T=0.2, scenario="shock")
    pts = evaluate_points(with_axis, "elm-hnftsm", pd.DataFrame({"seed": [2]}))
    assert np.isclose(pts.rms_theta.iloc[0], df.rms_theta.iloc[2], rtol=1e-12)
    assert design_from_dict({"controllers": ["hnftsm"], "T": 0.2}).n_rollouts() == 1
    with pytest.raises(ValueError, match="needs at least one axis"):
        SweepDesign(kind="lhs", n_points=4)


def test_the_gradient_mode_computes_the_rows_the_lane_blocks_compute():
    # every derivative goes through population.metrics_of; its numbers must be the
    # forward evaluator's, to rounding (the two are compiled differently)
    import jax.numpy as jnp

    from ipcjax.control.registry import ControllerSpec
    from ipcjax.sim.params import SimConfig, n_steps_for
    from ipcjax.sweep.population import base_params, evaluate_points, metrics_of

    base = SweepDesign(seeds=1, T=3.0, controllers=("hntsm",))
    spec = ControllerSpec("hntsm")
    masses = np.array([0.5, 1.0, 2.0, 4.0])  # the last one fails
    rows = evaluate_points(base, spec, pd.DataFrame({"mass_scale": masses}))
    config = SimConfig(controller=spec, n_steps=n_steps_for(3.0, 1e-3))
    p0 = jax.tree.map(jnp.asarray, base_params(base, spec))
    m = jax.jit(jax.vmap(lambda v: metrics_of(config, p0, jax.random.key(0), {"mass_scale": v})))(
        jnp.asarray(masses)
    )
    assert rows.failed.tolist() == np.asarray(m.failed).tolist() == [False, False, False, True]
    for name in ("rms_theta", "max_abs_theta", "control_energy"):
        np.testing.assert_allclose(np.asarray(m[name]), rows[name].to_numpy(), rtol=1e-9)
    np.testing.assert_allclose(np.asarray(m.failure_time)[3], rows.failure_time[3], atol=1e-12)


def test_a_new_horizon_compiles_nothing():
    """Neither compiled program depends on ``T`` (the run program takes the horizon as an
    input): a sweep with another horizon compiles nothing, and its numbers are those of a
    program compiled for that horizon alone (to rounding: the one program is compiled
    differently; 7e-16 relative here) and not those of the first horizon."""
    from ipcjax import _compiles
    from ipcjax.sim import batch
    from ipcjax.sweep import population

    d = SweepDesign(
        axes=(Axis("mass_scale", 0.8, 1.5, num=3),), controllers=("elm-hntsm",), seeds=2, T=0.21
    )
    short = population.evaluate(d, chunk_size=8)
    with _compiles.counting() as same:
        population.evaluate(d, chunk_size=8)
    runs = batch._run_program.cache_info()
    with _compiles.counting() as other:
        rows = population.evaluate(dataclasses.replace(d, T=0.23), chunk_size=8)
    assert same.compiles == 0
    assert other.compiles == 0
    after = batch._run_program.cache_info()
    assert (after.misses, after.hits) == (runs.misses, runs.hits + 1)
    # the horizon is honoured: the whole-batch program with T = 0.23 static
    config, params = ipcjax.build("elm-hntsm", "nominal", T=0.23, mass_scale=1.5)
    lanes = batch.default_lanes()
    keys = jax.vmap(jax.random.key)(np.full(lanes, 1))
    params = jax.tree.map(lambda x: np.repeat(np.asarray(x)[None], lanes, 0), params)
    one = jax.jit(batch.metrics_in_lanes, static_argnums=(0, 3))(config, params, keys, lanes)
    row = rows[(rows.seed == 1) & np.isclose(rows.mass_scale, 1.5)]
    for name in ("rms_x", "rms_theta", "control_energy"):
        assert row[name].item() == pytest.approx(np.asarray(one[name])[0], rel=1e-12), name
        assert row[name].item() != pytest.approx(short[name][row.index].item(), rel=1e-6), name


def test_a_new_structure_compiles_its_two_programs_and_nothing_else():
    """A sweep of a new structure compiles its start and run programs and nothing more: the
    padding is done on the host and the PRNG keys inside the start program (each eager JAX
    operation on the way compiled a program of its own, 0.3-0.5 s in all)."""
    from ipcjax import _compiles
    from ipcjax.sweep import population

    # n_hidden = 11: a structure no other test compiles (its start program is shared by
    # every horizon, so a structure another test ran in this process would compile one)
    d = SweepDesign(
        axes=(Axis("mass_scale", 0.8, 1.5, num=3),),
        controllers=("elm-hnftsm",),
        seeds=3,
        T=0.27,
        options={"n_hidden": 11},
    )
    # the process's own first compilations (XLA's options tried once) come before
    population.evaluate(dataclasses.replace(d, controllers=("hntsm",), options={}), chunk_size=8)
    with _compiles.counting() as new:
        rows = population.evaluate(d, chunk_size=8)
    assert new.compiles == 2
    # the keys made inside the program are jax.random.key(seed)'s
    config, params = ipcjax.build("elm-hnftsm", "nominal", T=0.27, mass_scale=0.8, n_hidden=11)
    alone = ipcjax.jit_rollout(config, params, jax.random.key(2)).metrics
    row = rows[(rows.seed == 2) & np.isclose(rows.mass_scale, 0.8)]
    np.testing.assert_allclose(row.estimation_rms, float(alone.estimation_rms), rtol=1e-9)


@pytest.mark.parametrize("dtype", ["float64", "float32"])
@pytest.mark.parametrize("controller", ["elm-hnftsm", "hnftsm", "lqr"])
def test_the_start_program_is_compiled_quickly_only_where_its_numbers_cannot_change(
    controller, dtype
):
    """Controllers that declare ``quick_init`` get their start program compiled for speed
    of compilation on CPU (no LLVM optimisation, no fusion emitters); their initial carries
    must be the same bits as the default compilation's. The LQR gain is a solve: it keeps
    XLA's defaults."""
    from ipcjax.control.registry import make
    from ipcjax.sim import batch
    from ipcjax.sim.compile_options import start_compiler_options

    config, params = ipcjax.build(controller, "shock", T=0.1, dtype=dtype)
    quick = start_compiler_options("cpu", make(config.controller))
    assert (quick != {}) == (controller != "lqr")
    assert start_compiler_options("cuda", make(config.controller)) == {}
    lanes = 128
    keys = jax.vmap(jax.random.key)(np.arange(lanes))
    params = jax.tree.map(lambda x: np.repeat(np.asarray(x)[None], lanes, 0), params)

    def start(options):
        f = jax.jit(lambda p, k: batch.start_in_lanes(config, p, k, lanes))
        return f.lower(params, keys).compile(compiler_options=options)(params, keys)

    for a, b in zip(jax.tree.leaves(start({})), jax.tree.leaves(start(quick)), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


@pytest.mark.parametrize(("controller", "dtype"), [("elm-hnftsm", "float32"), ("lqr", "float64")])
def test_two_programs_compute_the_bits_of_one(controller, dtype):
    """``batch_metrics`` (start program, then run program) against ``metrics_in_lanes``
    compiled as one program: the same metrics, bit for bit."""
    from ipcjax import space
    from ipcjax.sim import batch

    config, params = ipcjax.build(controller, "shock", T=0.3, dtype=dtype)
    lanes = 128
    keys = jax.vmap(jax.random.key)(np.arange(lanes))
    params = jax.tree.map(lambda x: np.repeat(np.asarray(x)[None], lanes, 0), params)
    params = space.update(params, {"mass_scale": np.linspace(0.5, 3.0, lanes)})
    one = jax.jit(batch.metrics_in_lanes, static_argnums=(0, 3))(config, params, keys, lanes)
    two = batch.batch_metrics(config, params, keys, lanes)
    for a, b in zip(jax.tree.leaves(one), jax.tree.leaves(two), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_compiler_options_this_jaxlib_does_not_know_are_dropped():
    """``pyproject.toml`` allows any jax from 0.4.30, and XLA's options come and go: an
    unknown one must be dropped, not passed on to fail every sweep."""
    from ipcjax.sim.compile_options import known, run_compiler_options

    assert known({"xla_no_such_option_in_any_jaxlib": 1}) == {}
    assert known({"xla_backend_optimization_level": 0}) == {"xla_backend_optimization_level": 0}
    mixed = {"xla_backend_optimization_level": 1, "xla_no_such_option_in_any_jaxlib": 2}
    assert known(mixed) == {"xla_backend_optimization_level": 1}  # tried one by one then
    assert run_compiler_options("tpu") == {}


def test_the_run_program_uses_512_bit_vectors_only_on_avx512():
    from ipcjax.sim.compile_options import avx512, run_compiler_options

    width = run_compiler_options("cpu").get("xla_cpu_prefer_vector_width")
    assert width == (512 if avx512() else None)
    assert "xla_cpu_prefer_vector_width" not in run_compiler_options("gpu")


def _step_of(compiled) -> str:
    """The ``while_loop`` body of a compiled program with one loop (its HLO text)."""
    import re

    hlo = compiled.as_text()
    (body,) = re.findall(r"body=%([\w.\-]+)", hlo)
    return re.search(rf"^%{re.escape(body)} .*?^}}", hlo, re.S | re.M).group(0)


@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_the_forward_programs_copy_nothing_at_each_step(dtype):
    """The compiled run program's ``while_loop`` body (one step of a lane block) and the
    scalar program's (one step of ``ipcjax.jit_rollout``) have no ``copy``: XLA copied
    5-8 carried values at every step before they were compiled with region analysis in
    copy insertion (``ipcjax.sim.compile_options``)."""
    from ipcjax.api import _scalar_program
    from ipcjax.control.registry import make
    from ipcjax.sim import batch

    config, params = ipcjax.build("hnftsm", "shock", T=0.01, dtype=dtype)
    scalar = _scalar_program().lower(config, params, jax.random.key(0)).compile()
    key, lanes = batch.without_horizon(config), 64
    params = jax.tree.map(lambda x: np.repeat(np.asarray(x)[None], lanes, 0), params)
    carry = batch._start_program(key, lanes, None, make(config.controller))(
        params, np.arange(lanes)
    )
    horizon = np.full(lanes, config.n_steps, jax.dtypes.canonicalize_dtype(np.int64))
    run = batch._run_program(key, lanes, None, make(config.controller))
    for step in (_step_of(run.lower(params, carry, horizon).compile()), _step_of(scalar)):
        assert step.count(" fusion(") > 10  # the step's kernels are there
        assert " copy(" not in step
