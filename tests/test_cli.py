"""The command line, run as a user runs it: a subprocess, exit codes, one-line errors."""

import json
import subprocess
import sys

import pytest


def run(*args):
    return subprocess.run(
        [sys.executable, "-m", "ipcjax", *args], capture_output=True, text=True, timeout=300
    )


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
        (["--mass-scale", "-2"], "cart_mass_scale = -2: must be > 0"),
        (["--phi", "0"], "phi = 0: must be > 0"),
        (["--scenario", "storm"], "invalid choice: 'storm'"),
        (["--theta0", "abc"], "'abc' is not a number"),
    ],
)
def test_bad_input_exits_2_with_one_line(args, fragment):
    out = run("simulate", *args)
    assert out.returncode == 2
    assert "Traceback" not in out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and fragment in lines[0], out.stderr
