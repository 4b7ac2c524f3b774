"""The command line, run as a user runs it: a subprocess, exit codes, one-line errors."""

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest
from inprocess import cli as run  # a new process, as a user runs it
from inprocess import cli_here, run_python
from timeouts import scaled


def test_simulate_json_has_the_spec_keys():
    out = run("simulate", "--controller", "elm-hnftsm", "--scenario", "shock", "--json", "--T", "6")
    assert out.returncode == 0, out.stderr
    values = json.loads(out.stdout)
    assert set(values) >= {
        "rms_x",
        "rms_theta",
        "settling_time_x",
        "settling_time_theta",
        "max_abs_u",
        "control_energy",
        "chattering",
        "max_abs_theta",
        "max_abs_x",
        "failed",
        "failure_time",
        "estimation_rms",
    }
    assert values["failed"] is False and values["failure_time"] is None
    assert values["max_abs_u"] > 7.0  # it had to fight the 7 N shock


def test_simulate_table_and_plot(tmp_path):
    png = tmp_path / "r.png"
    out = run("simulate", "--controller", "hsmc", "--T", "1", "--plot", str(png))
    assert out.returncode == 0, out.stderr
    assert "rms_theta" in out.stdout
    assert png.stat().st_size > 10_000


@pytest.mark.parametrize(
    "args,fragment",
    [
        (["--controller", "pid"], "invalid choice: 'pid'"),
        (["--dt", "0"], "dt = 0: must be > 0"),
        (["--dt", "-0.001"], "dt = -0.001"),
        (["--T", "0.0001"], "T = 0.0001: must be >= dt"),
        (["--mass-scale", "-2"], "--mass-scale = -2: must be > 0"),
        (["--cart-mass-scale", "0"], "--cart-mass-scale = 0: must be > 0"),
        (["--phi", "0"], "--phi = 0: must be > 0"),
        (["--set", "gains.k1=-3"], "--set gains.k1 = -3: must be > 0"),
        (["--set", "gains.k1"], "must be NAME=VALUE"),
        (["--set", "gains.k1=abc"], "'abc' is not a number"),
        (["--set", "plant.L=0"], "--set plant.L = 0: must be > 0 m"),
        (["--set", "gains.zeta1=2.0"], "--set gains.zeta1 = 2: must be in (1, 2)"),
        (["--set", "gains.Lambda2=1.1"], "gains.Lambda2 = 1.1: must be > gains.zeta2 = 1.15"),
        (["--set", "gains.q_x=1"], "gains.q_x: controller elm-hnftsm has no such gain"),
        (["--set", "theta=0.1"], "did you mean 'theta0'?"),
        (["--controller", "lqr", "--composition", "paper"], "--composition paper: controller lqr"),
        (["--controller", "hsmc", "--elm-law", "paper"], "--elm-law paper: controller hsmc"),
        (["--scenario", "storm"], "invalid choice: 'storm'"),
        (["--theta0", "abc"], "'abc' is not a number"),
    ],
)
def test_bad_input_exits_2_with_one_line(args, fragment):
    # in this process (tests/inprocess.py); the probe below is the same as a subprocess
    out = cli_here("simulate", *args)
    assert out.returncode == 2
    assert "Traceback" not in out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and fragment in lines[0], out.stderr


def test_bad_input_of_the_real_command_is_one_line_and_exit_2():
    out = run("simulate", "--set", "gains.zeta1=2.0")
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert out.stderr.strip().splitlines() == [
        "ipcjax: error: --set gains.zeta1 = 2: must be in (1, 2) (eq. 25)"
    ], out.stderr


@pytest.mark.slow  # 12 s; CI runs the slow tests
def test_set_changes_the_rollout_like_the_convenience_flag():
    a = run("simulate", "--controller", "hnftsm", "--T", "1", "--json", "--mass-scale", "2")
    b = run("simulate", "--controller", "hnftsm", "--T", "1", "--json", "--set", "mass_scale=2")
    c = run("simulate", "--controller", "hnftsm", "--T", "1", "--json")
    assert a.returncode == b.returncode == c.returncode == 0, a.stderr + b.stderr + c.stderr
    assert json.loads(a.stdout) == json.loads(b.stdout) != json.loads(c.stdout)
    d = run("simulate", "--controller", "hnftsm", "--T", "1", "--set", "gains.k1=25")
    assert d.returncode == 0 and "set gains.k1=25" in d.stdout.splitlines()[0]


def test_params_lists_every_traced_number_with_unit_default_and_range():
    import ipcjax
    from ipcjax import space

    out = run("params", "--json")
    assert out.returncode == 0, out.stderr
    rows = json.loads(out.stdout)
    listed = {(r["controller"], r["name"]) for r in rows}
    for c in ipcjax.CONTROLLERS:
        config, params = ipcjax.build(c)
        leaves = len(__import__("jax").tree_util.tree_leaves(params))
        names = space.names(c)
        # every leaf of SimParams has exactly one (non-derived) name ...
        assert leaves == sum(1 for i in names.values() if not i.sets)
        for name, i in names.items():
            assert ((c if i.group == "gains" else None), name) in listed
            if not i.sets:  # ... and the name reaches that leaf
                assert float(space.get(params, name)) == i.default
    k1 = next(r for r in rows if r["name"] == "gains.k1" and r["controller"] == "hnftsm")
    assert k1["unit"] == "m/s^2" and k1["default"] == 10.0 and k1["allowed"].startswith("> 0")
    ms = next(r for r in rows if r["name"] == "mass_scale")
    assert ms["plausible"] == "in [0.01, 100] x nominal"
    table = run("params", "--controller", "lqr")
    assert table.returncode == 0 and "gains.q_theta" in table.stdout
    assert not any(line.strip().startswith("gains.k1 ") for line in table.stdout.splitlines())


@pytest.mark.parametrize(
    "command",
    [[], *([c] for c in ("simulate", "sweep", "summarize", "params", "tune", "worst-case"))]
    + [["boundary"]],
    ids=lambda c: " ".join(c) or "ipcjax",
)
def test_every_help_text_prints_and_exits_0(command):
    """``--help`` is the first thing a new user types (it once crashed on a '%'; that one
    runs as a new process, the others in this one)."""
    out = (run if command == ["simulate"] else cli_here)(*command, "--help")
    assert out.returncode == 0, out.stderr[-2000:]
    assert "usage:" in out.stdout and "Traceback" not in out.stderr


STUDIES = ["mass_sweep", "seed_sweep", "disturbance_sweep", "table3", "tune_gains", "worst_case"]


@pytest.mark.parametrize("study", STUDIES)
def test_a_study_help_names_its_command_and_ends_its_sentence(study):
    """The description is the docstring's first paragraph, whole (it was cut at the first
    line), and the program name is the command to type (not "seed_sweep/nominal")."""
    root = Path(__file__).resolve().parents[1]
    out = subprocess.run(
        [sys.executable, str(root / "studies" / f"{study}.py"), "--help"],
        capture_output=True,
        text=True,
        timeout=scaled(120),
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith(f"usage: python studies/{study}.py")
    description = out.stdout.split("\n\n")[1]
    assert description.rstrip().endswith((".", "?")), description


def test_plain_text_output_keeps_names_apart_from_values():
    out = run("simulate", "--controller", "elm-hnftsm", "--T", "0.2")
    assert out.returncode == 0, out.stderr
    for line in out.stdout.splitlines()[1:]:
        assert re.match(r"^  \S+ {2,}\S", line), line
    assert "soft_max_abs_theta" not in out.stdout  # not computed in a plain rollout


def test_boundary_prints_n_a_not_none(tmp_path):
    """No failure inside the range: the critical value does not exist (was `None`)."""
    out = run(
        "boundary", "--controller", "lqr", "--param", "shock_amplitude", "--range", "0:0.01",
        "--T", "0.2", "--seeds", "1", "--out", tmp_path / "b",
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert "None" not in out.stdout and "n/a" in out.stdout


def test_building_the_command_line_imports_no_command_s_own_dependencies():
    """The parser of every command is built at each start; the worst-case severities (and
    with them SciPy and pandas, 1.4 s of a 4-5 s start on a 2-core machine) are imported
    only when ``worst-case`` asks for them (``LazyChoices``)."""
    code = (
        "import sys; from ipcjax.cli import build_parser; p = build_parser(); "
        "print(sorted(m for m in ('ipcjax.worstcase', 'scipy.stats') if m in sys.modules)); "
        "p.parse_args(['worst-case', '--controller', 'hnftsm', '--box', 'b', "
        "'--severity', 'rms']); "
        "print('ipcjax.worstcase' in sys.modules)"
    )
    r = run_python(code)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split("\n")[:2] == ["[]", "True"], r.stdout
