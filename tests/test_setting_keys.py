"""The setting of a rollout beyond its numbers (issue 37): ``integrator``, ``substeps``,
``disturbance_channel`` and ``controller_knows_plant`` reach every analysis with the names
of :func:`ipcjax.build`'s keywords in files and the flags of ``ipcjax simulate`` on every
command."""

import json
import textwrap

import numpy as np
import pandas as pd
import pytest
from inprocess import cli_here

import ipcjax
from ipcjax.errors import BadInput
from ipcjax.setting import SETTING_KEYS
from ipcjax.sweep.design import design_from_dict

SETTING = {
    "integrator": "euler",
    "substeps": 2,
    "disturbance_channel": "cart",
    "controller_knows_plant": True,
}
SETTING_TOML = textwrap.dedent(
    """\
    integrator = "euler"
    substeps = 2
    disturbance_channel = "cart"
    controller_knows_plant = true
    """
)
FLAGS = ["--integrator", "euler", "--substeps", "2", "--disturbance-channel", "cart"]
FLAGS += ["--known-plant"]


def test_a_sweep_with_the_setting_equals_simulate_with_the_same_flags(tmp_path):
    (tmp_path / "d.toml").write_text(
        SETTING_TOML
        + textwrap.dedent(
            """\
            controllers = ["hnftsm", "elm-hnftsm"]
            scenario = "shock"
            T = 1.0
            seeds = 1
            [set]
            shock_onset = 0.3
            [axes.mass_scale]
            values = [1.0, 2.5]
            """
        )
    )
    r = cli_here("sweep", "d.toml", "--out", "o", "-q", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    rows = pd.read_parquet(tmp_path / "o" / "rollouts.parquet")
    assert len(rows) == 4
    plain = None
    for row in rows.itertuples():
        args = ["simulate", "--controller", row.controller, "--scenario", "shock"]
        args += ["--T", "1", "--mass-scale", row.mass_scale, "--set", "shock_onset=0.3"]
        args += ["--seed", row.seed, "--json", *FLAGS]
        one = cli_here(*args)
        assert one.returncode == 0, one.stderr
        m = json.loads(one.stdout)
        assert row.failed == m["failed"]
        np.testing.assert_allclose(row.rms_theta, m["rms_theta"], rtol=1e-9)
        np.testing.assert_allclose(row.rms_x, m["rms_x"], rtol=1e-9)
        if plain is None:  # and the setting changed the rollout: rk4, force, unknown plant
            args = args[: args.index("--integrator")]
            plain = json.loads(cli_here(*args).stdout)
            assert abs(plain["rms_theta"] - m["rms_theta"]) > 1e-6 * m["rms_theta"]


@pytest.mark.parametrize(
    "key, value, fragment",
    [
        ("integrator", '"rk5"', "integrator = 'rk5': must be one of rk4, euler"),
        ("substeps", "0", "substeps = 0: must be in 1 ... 1,000"),
        ("substeps", "1.5", "substeps = 1.5: must be an integer"),
        ("disturbance_channel", '"pole"', "disturbance_channel = 'pole': must be one of"),
        ("controller_knows_plant", '"yes"', "controller_knows_plant = 'yes': must be true"),
    ],
)
def test_a_bad_setting_in_a_design_file_is_one_line(tmp_path, key, value, fragment):
    (tmp_path / "d.toml").write_text(f'controllers = ["hsmc"]\nT = 0.1\n{key} = {value}\n')
    r = cli_here("sweep", "d.toml", "--out", "o", cwd=tmp_path)
    assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stderr
    assert fragment in r.stderr, r.stderr
    assert not (tmp_path / "o").exists()


def test_the_substeps_work_limit_holds_in_a_design_too():
    with pytest.raises(BadInput, match="integration steps; at most"):
        design_from_dict({"controllers": ["hsmc"], "T": 1500.0, "substeps": 1000})


def test_a_reliability_model_file_takes_the_setting_and_its_flags_win(tmp_path):
    from ipcjax.reliability import load_model
    from ipcjax.reliability.limit import PendulumLimitState

    (tmp_path / "m.toml").write_text(
        SETTING_TOML
        + 'controller = "hntsm"\nT = 0.5\nlimit = "rms_theta > 0.04"\n[inputs.mass_scale]\n'
        'dist = "lognormal"\nmu = 0.0\nsigma = 0.1\n'
    )
    model = load_model(tmp_path / "m.toml")
    # where every reliability method builds its rollouts: at u = 0, mass scale 1, where
    # g = 0.04 - rms_theta (the angle limit's side, 1 - max|theta|, is far larger)
    g, failed = PendulumLimitState(model).values(np.zeros((1, 1)))
    want = ipcjax.simulate("hntsm", T=0.5, **SETTING).metrics.rms_theta
    np.testing.assert_allclose(0.04 - g[0], float(want), rtol=1e-9)
    plain = ipcjax.simulate("hntsm", T=0.5).metrics.rms_theta
    assert abs(float(plain) - float(want)) > 1e-6 * float(want)
    r = cli_here(
        "reliability", tmp_path / "m.toml", "--method", "mc", "--n", "4", "--json",
        "--integrator", "rk4", "--substeps", "3",
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["model"]["T"] == 0.5


def test_a_tuning_file_s_setting_reaches_training_and_every_held_out_design(tmp_path):
    from ipcjax.tuning.config import load_config, with_setting

    (tmp_path / "t.toml").write_text(SETTING_TOML + 'controller = "hnftsm"\n')
    cfg = load_config(tmp_path / "t.toml")
    for design in [cfg.train, *cfg.heldout.values()]:
        assert {k: getattr(design, k) for k in SETTING_KEYS} == SETTING
    again = with_setting(cfg, {"integrator": "rk4"})  # a flag over the file
    assert again.train.integrator == "rk4" and again.train.substeps == 2
    (tmp_path / "both.toml").write_text(
        'controller = "hnftsm"\nsubsteps = 2\n[train]\nsubsteps = 3\n'
    )
    with pytest.raises(BadInput, match=r"substeps is set at the top .* and in \[train\]"):
        load_config(tmp_path / "both.toml")


def test_a_box_file_s_setting_is_the_worst_case_s_base_and_flags_win(tmp_path):
    import argparse

    from ipcjax.cli.worstcase import _base
    from ipcjax.worstcase.box import load_box

    (tmp_path / "b.toml").write_text(SETTING_TOML + "[mass_scale]\nlow = 0.5\nhigh = 2.0\n")
    box = load_box(tmp_path / "b.toml")
    assert box.names == ["mass_scale"] and box.setting == SETTING
    args = argparse.Namespace(scenario="nominal", T=1.0, integrator="rk4", substeps=None)
    base = _base(args, box.setting)
    assert base.integrator == "rk4" and base.substeps == 2 and base.controller_knows_plant


@pytest.mark.parametrize("command", ["simulate", "tune", "worst-case", "boundary", "reliability"])
def test_every_command_takes_the_setting_flags_of_simulate(command):
    from ipcjax.cli import build_parser
    from ipcjax.cli._common import setting_of

    required = {
        "simulate": [],
        "tune": [],
        "worst-case": ["--controller", "hsmc", "--box", "b.toml"],
        "boundary": ["--controller", "hsmc", "--param", "mass_scale"],
        "reliability": ["m.toml"],
    }[command]
    args = build_parser().parse_args([command, *required, *FLAGS])
    assert setting_of(args) == SETTING
    assert setting_of(build_parser().parse_args([command, *required])) == {}


def test_the_explorer_takes_the_setting_and_refuses_other_keywords():
    from ipcjax.explorer.session import Session

    session = Session("hnftsm", T=0.3, seeds=1, **SETTING)
    got = session.response({"mass_scale": 1.5}).result.metrics
    want = ipcjax.simulate("hnftsm", T=0.3, values={"mass_scale": 1.5}, **SETTING).metrics
    np.testing.assert_allclose(float(got.rms_theta), float(want.rms_theta), rtol=1e-12)
    assert session.replace(scenario="shock").setting == SETTING
    with pytest.raises(BadInput, match="explore: unknown keyword 'integratr'"):
        Session("hnftsm", T=0.3, integratr="euler")


def test_a_sweep_written_before_the_setting_keys_existed_still_resumes(tmp_path):
    from ipcjax.sweep import run_sweep
    from ipcjax.sweep.design import SweepDesign
    from ipcjax.uncertain import Uncertain

    design = SweepDesign(
        axes=(Uncertain("mass_scale", values=(1.0, 2.0)),), controllers=("hsmc",), T=0.05
    )
    first = run_sweep(design, tmp_path / "o", quiet=True)
    manifest = tmp_path / "o" / "manifest.json"
    old = json.loads(manifest.read_text())
    for key in SETTING_KEYS:  # as an older version wrote it
        del old["design"][key]
    manifest.write_text(json.dumps(old))
    again = run_sweep(design, tmp_path / "o", resume=True, quiet=True)
    pd.testing.assert_frame_equal(first, again)
    euler = SweepDesign(**{**design.__dict__, "integrator": "euler"})
    with pytest.raises(BadInput, match="holds a different sweep"):
        run_sweep(euler, tmp_path / "o", resume=True, quiet=True)


@pytest.mark.parametrize("cls", ["SimConfig", "SimParams"])
def test_a_setting_is_the_one_constructor_of_a_sim_config_and_its_params(cls):
    import ast
    from pathlib import Path

    root = Path(ipcjax.__file__).parent
    calls = []
    for path in sorted(root.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Call):
                name = getattr(node.func, "id", getattr(node.func, "attr", None))
                if name == cls:
                    calls.append(str(path.relative_to(root)))
    assert calls == ["setting.py"], calls


def test_build_and_a_design_give_the_same_params_for_the_same_setting():
    import jax

    from ipcjax.sweep.population import base_params

    values = {"mass_scale": 2.0, "shock_amplitude": 3.0, "gains.k1": 12.0}
    _, built = ipcjax.build("hnftsm", "shock", T=1.0, values=values)
    design = design_from_dict(
        {"controllers": ["hnftsm"], "scenario": "shock", "T": 1.0, "set": values}
    )
    from_design = base_params(design, design.structures()[0])
    same = jax.tree.map(
        lambda a, b: bool(np.all(np.asarray(a) == np.asarray(b))), built, from_design
    )
    assert all(jax.tree.leaves(same))
