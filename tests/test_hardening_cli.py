"""Third round of hardening (issue 36): the sample time's plausible range, numbers that are
not numbers, the hidden-node limit, a plugin's errors named as the plugin's, and output
paths checked before any work. Each probe is what a new user typed."""

import textwrap
import uuid
from pathlib import Path

import jax
import pytest
from inprocess import cli_here

import ipcjax
from ipcjax import space
from ipcjax.control.registry import ControllerSpec, unregister
from ipcjax.counts import COUNTS, check_count
from ipcjax.errors import BadInput


def one_line_exit_2(result, *fragments):
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 2, result.stderr
    assert len(lines) == 1, result.stderr
    assert "Traceback" not in result.stderr and "internal error" not in result.stderr
    for fragment in fragments:
        assert fragment in lines[0], lines[0]
    return lines[0]


# --- the sample time: 1 us ... 0.1 s unless implausible values are allowed ---------------


@pytest.mark.parametrize(
    "args, label",
    [
        (["--T", "2", "--dt", "0.5"], "--dt"),
        (["--T", "2", "--set", "dt=0.5"], "--set dt"),
        (["--T", "0.001", "--dt", "1e-7"], "--dt"),
    ],
)
def test_a_sample_time_outside_its_plausible_range_is_refused(args, label):
    line = one_line_exit_2(cli_here("simulate", "--controller", "hnftsm", *args), label)
    assert "1e-06, 0.1" in line and "--allow-implausible" in line


def test_the_python_api_refuses_an_implausible_sample_time_unless_allowed():
    with pytest.raises(BadInput, match=r"dt = 0\.5.*plausible range"):
        ipcjax.simulate("hnftsm", T=2.0, dt=0.5)
    with space.implausible_allowed():  # the user who means it gets the rollout
        result = ipcjax.simulate("hnftsm", T=1.0, dt=0.5)
    assert bool(result.metrics.failed)  # one 0.5 s hold lets the pendulum fall (SPEC §2)


def test_a_sweep_file_with_an_implausible_sample_time_is_refused(tmp_path):
    design = tmp_path / "d.toml"
    design.write_text(
        'controllers = ["hnftsm"]\nseeds = 1\nT = 2\ndt = 0.5\n[axes.mass_scale]\nvalues = [1.0]\n'
    )
    one_line_exit_2(cli_here("sweep", design, "--out", tmp_path / "o", "-q"), "dt = 0.5")


# --- numbers that are not numbers ---------------------------------------------------------


@pytest.mark.parametrize(
    "kwargs, fragment",
    [
        ({"mass_scale": "2"}, "mass_scale = '2'"),
        ({"mass_scale": True}, "mass_scale = True"),
        ({"shock_amplitude": None}, "shock_amplitude = None"),
        ({"values": {"gains.k1": "12"}}, "gains.k1 = '12'"),
        ({"T": True}, "T = True"),
        ({"dt": "0.001"}, "dt = '0.001'"),
    ],
)
def test_the_python_api_refuses_what_is_not_a_number(kwargs, fragment):
    with pytest.raises(BadInput) as info:
        ipcjax.simulate("hnftsm", **{"T": 0.01, **kwargs})
    assert fragment in str(info.value)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize(
    "kwargs, fragment",
    [
        ({"seed": -1}, "seed = -1: must be an integer in 0 ... 2^63 - 1"),
        ({"seed": 2**64}, "seed = 18446744073709551616"),
        ({"seed": 1.5}, "seed = 1.5"),
        ({"seed": True}, "seed = True"),
        ({"gains": 3}, "must be a HnftsmGains"),
        ({"plant": 3}, "must be a PlantParams"),
        ({"values": [1, 2]}, "must be a mapping"),
        ({"values": {"plant.L": [0.2, 0.3]}}, "plant.L: a batch of values"),
        ({"substeps": 5000}, "substeps = 5,000: must be in 1 ... 1,000"),
    ],
)
def test_simulate_refuses_a_bad_seed_a_wrong_pytree_and_a_batch(kwargs, fragment):
    with pytest.raises(BadInput) as info:
        ipcjax.simulate("hnftsm", **{"T": 0.01, **kwargs})
    assert fragment in str(info.value)


def test_a_whole_float_seed_is_that_seed():
    a = ipcjax.simulate("elm-hnftsm", T=0.01, seed=3.0).metrics.rms_theta
    b = ipcjax.simulate("elm-hnftsm", T=0.01, seed=3).metrics.rms_theta
    assert float(a) == float(b)


def test_arrays_and_numpy_numbers_are_still_numbers():
    import numpy as np

    config, params = ipcjax.build("hnftsm", T=np.float64(0.01), mass_scale=np.float32(2.0))
    assert float(params.scenario.cart_mass_scale) == 2.0
    assert config.n_steps == 10


# --- every count has a declared limit, checked from the count alone ------------------------


def test_the_hidden_nodes_have_a_declared_limit():
    limit = COUNTS["n_hidden"].maximum
    ControllerSpec("elm-hnftsm", n_hidden=limit)  # the limit itself is allowed
    with pytest.raises(BadInput, match=f"{limit:,}"):
        ControllerSpec("elm-hnftsm", n_hidden=limit + 1)
    line = one_line_exit_2(
        cli_here("simulate", "--controller", "elm-hnftsm", "--T", "2", "--n-hidden", "100000000"),
        "n_hidden = 100000000",
    )
    assert f"{limit:,}" in line


@pytest.mark.parametrize("value", [0, -3, 10**12, 2.5, float("nan"), float("inf"), True, "7"])
def test_check_count_refuses_anything_but_a_whole_number_in_range(value):
    with pytest.raises(BadInput, match="rays = "):
        check_count("rays", value)


def test_check_count_takes_whole_floats_and_numpy_integers():
    import numpy as np

    assert check_count("rays", 24.0) == 24
    assert check_count("rays", np.int64(24)) == 24


# --- a plugin's errors are the plugin's -----------------------------------------------------


def _module(tmp_path, body: str) -> str:
    name = f"user_plugin_{uuid.uuid4().hex[:8]}"
    (tmp_path / f"{name}.py").write_text(textwrap.dedent(body))
    return name


def test_a_plugin_that_raises_value_error_on_import_is_named(tmp_path):
    name = _module(tmp_path, 'raise ValueError("my plugin is broken")\n')
    one_line_exit_2(
        cli_here("params", "--plugin", name, cwd=tmp_path), f"plugin {name!r}", "my plugin"
    )
    design = tmp_path / "d.toml"
    design.write_text(
        f'plugins = ["{name}"]\ncontrollers = ["hnftsm"]\nseeds = 1\nT = 0.05\n'
        "[axes.mass_scale]\nvalues = [1.0]\n"
    )
    one_line_exit_2(cli_here("sweep", design, "--out", tmp_path / "o", "-q"), f"plugin {name!r}")


def test_a_plugin_that_calls_sys_exit_on_import_is_bad_input(tmp_path):
    name = _module(tmp_path, "import sys\nsys.exit(3)\n")
    one_line_exit_2(cli_here("params", "--plugin", name, cwd=tmp_path), "sys.exit(3)")


_CONTROLLER = """\
    import sys
    import jax.numpy as jnp
    import ipcjax
    from ipcjax.control.gains import HsmcGains

    def factory():
        def init(gains, model, key):
            return ()

        def step(gains, model, state, x, t):
            {step}

        return ipcjax.Controller(init, step)

    ipcjax.register("{name}", factory, gains=HsmcGains)
    """


@pytest.mark.parametrize(
    "step, fragment",
    [
        ("return -10.0 * x, state, ipcjax.ControlInfo(jnp.nan, 0.0)", "u of shape (4,)"),
        ("return jnp.int32(1), state, ipcjax.ControlInfo(jnp.nan, 0.0)", "type int32"),
        ("return 0.0 * x[0], (x,), ipcjax.ControlInfo(jnp.nan, 0.0)", "unlike the state"),
        ("return 0.0 * x[0], state", "must return (u, state, info)"),
        ("sys.exit(3)", "its step called sys.exit(3)"),
        ("raise RuntimeError('gain table missing')", "RuntimeError: gain table missing"),
    ],
)
def test_a_plugin_controller_that_breaks_the_loop_is_named_with_what_it_did(
    tmp_path, step, fragment
):
    controller = f"user-{uuid.uuid4().hex[:8]}"
    name = _module(tmp_path, _CONTROLLER.format(step=step, name=controller))
    try:
        result = cli_here(
            "simulate", "--plugin", name, "--controller", controller, "--T", "0.01", cwd=tmp_path
        )
        one_line_exit_2(result, f"controller {controller!r} (from {name})", fragment)
    finally:
        unregister(controller)


def test_a_sweep_refused_at_its_first_trace_leaves_no_output_folder(tmp_path):
    controller = f"user-{uuid.uuid4().hex[:8]}"
    step = "return -10.0 * x, state, ipcjax.ControlInfo(jnp.nan, 0.0)"
    name = _module(tmp_path, _CONTROLLER.format(step=step, name=controller))
    (tmp_path / "d.toml").write_text(
        f'plugins = ["{name}"]\ncontrollers = ["{controller}"]\nT = 0.01\nseeds = 1\n'
        '[axes.mass_scale]\nvalues = [1.0]\n'
    )
    try:
        result = cli_here("sweep", "d.toml", "--out", "o", "-q", cwd=tmp_path)
        one_line_exit_2(result, f"controller {controller!r}", "u of shape (4,)")
        assert not (tmp_path / "o").exists()
    finally:
        unregister(controller)


def test_a_well_behaved_plugin_controller_runs_unchanged(tmp_path):
    controller = f"user-{uuid.uuid4().hex[:8]}"
    step = "return -(10.0 * x[2] + x[3]) * 0.0, state, ipcjax.ControlInfo(jnp.nan, 0.0)"
    name = _module(tmp_path, _CONTROLLER.format(step=step, name=controller))
    try:
        result = cli_here(
            "simulate",
            "--plugin",
            name,
            "--controller",
            controller,
            "--T",
            "0.01",
            "--json",
            cwd=tmp_path,
        )
        assert result.returncode == 0, result.stderr
    finally:
        unregister(controller)


# --- output paths, checked before the rollout -----------------------------------------------


def test_plot_into_a_folder_is_refused_before_the_rollout_and_leaves_nothing(tmp_path):
    (tmp_path / "figs").mkdir()
    before = set(tmp_path.rglob("*"))
    one_line_exit_2(
        cli_here("simulate", "--T", "0.01", "--plot", "figs", cwd=tmp_path), "is a folder"
    )
    assert set(tmp_path.rglob("*")) == before  # no temporary file beside it


@pytest.mark.parametrize(
    "args",
    [
        ["sweep", "examples/mass_sweep.toml", "--out", ""],
        ["simulate", "--plot", ""],
        ["tune", "--out", ""],
        ["worst-case", "--out", ""],
        ["boundary", "--out", ""],
    ],
)
def test_an_empty_output_path_is_refused(args):
    one_line_exit_2(cli_here(*args), "an empty path")


def test_no_test_here_left_a_traced_controller_registered():
    # the controllers above were unregistered: the registry lists only what it had
    assert not any(n.startswith("user-") for n in ipcjax.registered())
    jax.clear_caches()


@pytest.mark.parametrize(
    "kwargs, fragment",
    [
        ({"seeds": 10**9}, "explore seeds = 1,000,000,000: must be in 1 ... 1,000,000"),
        ({"seeds": 0}, "explore seeds = 0"),
        ({"seed": -1}, "explore seed = -1"),
        ({"seed": True}, "explore seed = True"),
    ],
)
def test_the_explorer_session_bounds_its_seeds(kwargs, fragment):
    from ipcjax.explorer import Session

    with pytest.raises(BadInput) as info:
        Session("elm-hnftsm", T=0.05, **kwargs)
    assert fragment in str(info.value)


@pytest.mark.parametrize(
    "onset, duration", [(0.1, 0.2), (0.7, 0.1), (5.0, 1.0), (0.3, 0.3), (1.1, 2.2)]
)
@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_a_shock_covers_exactly_the_samples_its_decimal_edges_say(onset, duration, dtype):
    # SPEC §7: onset <= t < onset + duration at t = k dt. Counted in whole samples (exact
    # integers) to compare with: round(onset / dt) ... round((onset + duration) / dt) - 1.
    import jax.numpy as jnp

    from ipcjax.model.scenarios import shock_force

    dt = jnp.asarray(1e-3, dtype)
    k = jnp.arange(int(round((onset + duration) * 1000)) + 50)
    on = shock_force(jnp.asarray(1.0, dtype), onset, duration, k.astype(dtype) * dt, dt)
    inside = [int(i) for i in jnp.flatnonzero(on)]
    assert inside == list(range(round(onset * 1000), round((onset + duration) * 1000)))


# --- the second probe of every command (issue 36, "try every command again") --------------


@pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="needs Linux's /proc")
def test_plot_into_a_folder_that_refuses_files_is_refused_before_the_rollout(tmp_path):
    # os.access says /proc is writable for root; creating a file there still fails
    result = cli_here("simulate", "--T", "0.01", "--plot", "/proc/x.png", cwd=tmp_path)
    one_line_exit_2(result, "--plot /proc/x.png: cannot write into folder '/proc'")
    assert result.stdout == ""  # refused before the rollout, not after it


def test_a_figure_that_cannot_be_written_names_the_user_s_file(tmp_path, monkeypatch):
    import matplotlib.figure

    from ipcjax.figures import save_figure

    def refuse(self, fname, **kwargs):
        raise PermissionError(13, "Permission denied", str(fname))

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", refuse)
    with pytest.raises(PermissionError) as info:
        save_figure(matplotlib.figure.Figure(), tmp_path / "a.png")
    assert info.value.filename == str(tmp_path / "a.png")  # not its temporary ".a.png.tmp"
    assert list(tmp_path.iterdir()) == []


def test_an_empty_design_file_is_refused_not_run_with_every_default(tmp_path):
    (tmp_path / "empty.toml").write_text("")
    result = cli_here("sweep", "empty.toml", cwd=tmp_path)
    one_line_exit_2(result, "config 'empty.toml': empty")
    assert not (tmp_path / "results").exists()


def test_a_range_with_a_negative_low_end_reaches_the_boundary_command(tmp_path):
    # argparse would read "-0.3:-0.1" as an option and say "expected one argument"
    result = cli_here(
        "boundary", "--controller", "hsmc", "--param", "theta0", "--range", "-0.3:-0.1",
        "--T", "0.01", cwd=tmp_path,
    )  # fmt: skip
    line = one_line_exit_2(result, "start = -0.1 is the up end of the range")
    assert "nominal value -0.05" in line and "--direction down" in line
