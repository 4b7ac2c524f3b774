"""A user's own controller and metric: declared once, then seen by every command.

Controllers come in by ``--plugin MODULE``, ``plugins = [...]`` in a TOML file, or an
installed package's entry point (``tests/plugin_package``, which CI pip-installs); a metric
by one :func:`ipcjax.register_metric` call.
"""

import importlib.metadata
import json
import textwrap

import jax.numpy as jnp
import numpy as np
import pandas as pd
import pytest
from inprocess import cli_here

import ipcjax
from ipcjax.control.registry import unregister
from ipcjax.sim import metrics

# A controller module a user might keep beside a design file: u = k theta + c thetadot
# (N) with a static option, the sign of the cart feedback.
_MODULE = """
import jax.numpy as jnp
import ipcjax

@ipcjax.pytree_dataclass
class G:
    prefix = "gains."
    k: float = ipcjax.param(40.0, "N/rad", "angle gain", ipcjax.positive())
    c: float = ipcjax.param(4.0, "N s/rad", "rate gain", ipcjax.positive())

def make(cart: str = "on"):
    def init(gains, model, key):
        return ()
    def step(gains, model, state, x, t):
        u = gains.k * x[2] + gains.c * x[3]
        if cart == "on":
            u = u + 3.0 * (x[0] - model.reference[0]) + 3.5 * x[1]
        return u, state, ipcjax.ControlInfo(jnp.nan * u, 0.0 * u)
    return ipcjax.Controller(init, step)

ipcjax.register("{name}", make, gains=G,
    options={{"cart": ipcjax.Option("on", ("on", "off"), doc="cart feedback")}})
"""


@pytest.fixture
def user_module(tmp_path, request):
    """A controller module in ``tmp_path``, named after the test (fresh each time)."""
    name = "user_ctrl_" + request.node.name.replace("[", "_").replace("]", "").replace("-", "_")
    (tmp_path / f"{name}.py").write_text(_MODULE.format(name=name.replace("_", "-")))
    yield name, name.replace("_", "-")
    unregister(name.replace("_", "-"))


def test_plugin_flag_brings_a_controller_and_its_option_to_the_command_line(tmp_path, user_module):
    module, controller = user_module
    r = cli_here(
        "simulate", "--plugin", module, "--controller", controller, "--T", "0.5", "--json",
        cwd=tmp_path,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    on = json.loads(r.stdout)
    r = cli_here(
        "simulate", "--plugin", module, "--controller", controller, "--cart", "off",
        "--T", "0.5", "--json", cwd=tmp_path,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    off = json.loads(r.stdout)
    assert on["rms_x"] != off["rms_x"]  # the option reached the controller
    r = cli_here("params", "--plugin", module, "--controller", controller, "--json", cwd=tmp_path)
    assert {"gains.k", "gains.c"} <= {row["name"] for row in json.loads(r.stdout)}


def test_an_unknown_plugin_is_one_line_of_bad_input(tmp_path):
    r = cli_here("params", "--plugin", "no_such_module_xyz", cwd=tmp_path)
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and "plugin 'no_such_module_xyz'" in r.stderr


def test_plugins_key_of_a_design_file_and_its_option_swept(tmp_path, user_module):
    module, controller = user_module
    (tmp_path / "d.toml").write_text(
        textwrap.dedent(
            f"""
            plugins = ["{module}"]
            controllers = ["{controller}"]
            seeds = 1
            T = 0.3
            [options]
            cart = ["on", "off"]
            [axes.mass_scale]
            values = [1.0, 2.0]
            """
        )
    )
    r = cli_here("sweep", tmp_path / "d.toml", "--out", tmp_path / "o", "-q")
    assert r.returncode == 0, r.stderr
    df = pd.read_parquet(tmp_path / "o" / "rollouts.parquet")
    assert sorted(df.cart.unique()) == ["off", "on"] and len(df) == 4
    by = df.groupby("cart").rms_x.median()
    assert by["on"] != by["off"]


def test_an_option_no_controller_of_the_design_takes_is_refused():
    with pytest.raises(ValueError, match="options.n_hidden: none of the controllers"):
        ipcjax.sweep.SweepDesign(
            axes=(ipcjax.sweep.Axis("mass_scale", values=(1.0,)),),
            controllers=("hnftsm",),
            options={"n_hidden": [4]},
        )


def _installed() -> bool:
    try:
        importlib.metadata.distribution("ipcjax-pd-plugin")
        return True
    except importlib.metadata.PackageNotFoundError:
        return False


needs_package = pytest.mark.skipif(
    not _installed(), reason="pip install ./tests/plugin_package (CI installs it)"
)


@pytest.mark.slow  # CI runs the slow tests (and installs the package); ~15 s
@needs_package
def test_an_installed_controller_runs_through_every_command(tmp_path):
    """The entry point alone (no --plugin): params, simulate, sweep with its own option
    swept, tune, worst-case and boundary."""
    r = cli_here("params", "--json")
    assert "gains.k_theta" in {row["name"] for row in json.loads(r.stdout)}
    r = cli_here("simulate", "--controller", "pd", "--limit", "0.5", "--T", "1", "--json")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["max_abs_u"] <= 0.5 + 1e-12
    (tmp_path / "d.toml").write_text(
        'controllers = ["pd"]\nscenario = "shock"\nseeds = 1\nT = 1.0\n'
        "[options]\nlimit = [0.5, inf]\n[axes.mass_scale]\nvalues = [0.5, 2.0]\n"
    )
    r = cli_here("sweep", tmp_path / "d.toml", "--out", tmp_path / "s", "-q")
    assert r.returncode == 0, r.stderr
    df = pd.read_parquet(tmp_path / "s" / "rollouts.parquet")
    assert set(df.limit) == {0.5, np.inf}
    assert (df[df.limit == 0.5].max_abs_u <= 0.5 + 1e-12).all()
    assert (df[df.limit == np.inf].max_abs_u > 0.5).any()
    (tmp_path / "t.toml").write_text(
        'controller = "pd"\nsteps = 2\nbaselines = false\n'
        "[train]\nseeds = 1\nT = 0.5\n[train.axes.mass_scale]\nvalues = [1.0]\n"
        "[heldout.h]\nseeds = 1\nT = 0.5\n[heldout.h.axes.mass_scale]\nvalues = [2.0]\n"
    )
    r = cli_here("tune", "--config", tmp_path / "t.toml", "--out", tmp_path / "t", "-q")
    assert r.returncode == 0, r.stderr
    assert json.loads((tmp_path / "t" / "gains_tuned.json").read_text())["controller"] == "pd"
    (tmp_path / "b.toml").write_text("[mass_scale]\nlow = 0.5\nhigh = 2.0\n")
    r = cli_here(
        "worst-case", "--controller", "pd", "--T", "0.5", "--box", tmp_path / "b.toml",
        "--starts", "2", "--steps", "1", "--out", tmp_path / "w",
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    r = cli_here(
        "boundary", "--controller", "pd", "--T", "0.5", "--param", "mass_scale",
        "--range", "1:4", "--json", "--out", tmp_path / "bd",
    )  # fmt: skip
    assert r.returncode == 0, r.stderr


# -- a metric declared in one place ---------------------------------------------------------


@pytest.fixture
def iae_theta():
    """The integral of |theta| dt, declared once."""
    m = ipcjax.register_metric(
        ipcjax.Metric(
            "iae_theta",
            "rad s",
            "integral of |theta| dt over the samples",
            metrics.state_sum(lambda s: s.dt * jnp.abs(s.e_theta)),
            smooth=True,
            summary=True,
            label="angle IAE",
        )
    )
    yield m
    metrics.unregister("iae_theta")


def test_a_metric_declared_once_reaches_table_summary_objective_and_listing(tmp_path, iae_theta):
    from ipcjax.report import write_report
    from ipcjax.sweep import Axis, SweepDesign, run_sweep
    from ipcjax.tuning.objective import Objective, Weights, training_set
    from ipcjax.tuning.parametrize import make_parametrization

    # the rollout: an independent sum over the recorded trajectory (samples k < n; the
    # state at T is one more term, at most dt * 1 rad)
    r = ipcjax.simulate("hnftsm", "shock", T=1.0, record=True)
    by_hand = 1e-3 * np.abs(np.asarray(r.trajectory.state[:, 2])).sum()
    assert abs(float(r.metrics.iae_theta) - by_hand) <= 1e-3 * 0.06
    # the sweep table and the summary
    design = SweepDesign(
        axes=(Axis("mass_scale", values=(1.0, 2.0)),), controllers=("hnftsm",), seeds=1, T=1.0
    )
    out = tmp_path / "s"
    run_sweep(design, out, quiet=True)
    df = pd.read_parquet(out / "rollouts.parquet")
    assert df.iae_theta.notna().all() and (df.iae_theta > 0).all()
    text = write_report(out, figures=False)
    assert "angle IAE (rad s)" in text
    summary = pd.read_csv(out / "summary.csv")
    assert np.isclose(summary.iae_theta_median[0], df.iae_theta.median())
    # the tuning objective: weighing it adds exactly its mean to the raw cost
    train = training_set(design, "hnftsm")
    par = make_parametrization("hnftsm", free=("gains.k1",))
    plain = Objective(train, par)
    weighted = Objective(train, par, Weights(metrics={"iae_theta": 2.0}))
    theta = jnp.asarray(par.theta())
    iae = np.asarray(plain.metrics(theta).iae_theta)
    assert np.isclose(float(weighted.raw(theta)) - float(plain.raw(theta)), 2.0 * iae.mean())
    # a worst-case severity by its own name
    from ipcjax.worstcase.search import severity_names

    assert "iae_theta" in severity_names()
    # the listing
    listed = {m["name"]: m for m in json.loads(cli_here("metrics", "--json").stdout)}
    assert listed["iae_theta"]["unit"] == "rad s" and listed["iae_theta"]["smooth"] is True
    assert listed["rms_theta"]["unit"] == "rad"


def test_only_smooth_declared_metrics_may_be_weighed():
    from ipcjax.tuning.objective import Weights

    with pytest.raises(ValueError, match="weights.metrics.chattering: not a smooth metric"):
        Weights(metrics={"chattering": 1.0})
    with pytest.raises(ValueError, match="metric 'nope': unknown"):
        Weights(metrics={"nope": 1.0})
    with pytest.raises(ValueError, match="already declared"):
        ipcjax.register_metric(metrics.metric("rms_x"))
