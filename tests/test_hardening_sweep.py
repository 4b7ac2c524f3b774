"""Issue 36, the sweep's part: design files, counts, seeds, the sweep command line, its
progress and estimate, the distributed start-up, and a signal while the report is written.
Bad input is one line and exit 2, before any work; never a traceback."""

import re
import signal
import subprocess
import sys
import textwrap
import time
import tomllib
from pathlib import Path

import jax
import pytest
from inprocess import cli_here, run_python
from timeouts import scaled

from ipcjax.errors import BadInput
from ipcjax.sweep.design import Axis, SweepDesign, design_from_dict

REPO = Path(__file__).resolve().parents[1]

SMALL = textwrap.dedent(
    """\
    controllers = ["hnftsm"]
    seeds = 1
    T = 0.05
    [axes.mass_scale]
    values = [1.0]
    """
)


def design_text(text: str):
    return design_from_dict(tomllib.loads(textwrap.dedent(text)))


def refused(text: str, *fragments: str) -> str:
    """The one-line BadInput of a design file's text, with every fragment in it."""
    with pytest.raises(BadInput) as info:
        design_text(text)
    message = str(info.value)
    assert "\n" not in message, message
    for f in fragments:
        assert f in message, message
    return message


def one_line(result, fragment: str) -> str:
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 2, result.stderr
    assert len(lines) == 1 and "Traceback" not in result.stderr, result.stderr
    assert fragment in lines[0], lines[0]
    return lines[0]


# ---- item 6: an axis given twice --------------------------------------------------------


def test_an_axis_given_as_a_quoted_key_and_as_nested_tables_is_refused(tmp_path):
    twice = """\
        controllers = ["hnftsm"]
        seeds = 1
        T = 0.05
        [axes."gains.k1"]
        values = [1.0]
        [axes.gains.k1]
        values = [2.0]
        """
    refused(twice, "gains.k1", "twice")
    # the fixed values too; and two names of one number (an alias) stay refused
    refused('[set]\n"gains.k1" = 1.0\n[set.gains]\nk1 = 2.0\n', "set gains.k1", "twice")
    both = SMALL + "[axes.cart_mass_scale]\nvalues = [2.0]\n"
    refused(both, "mass_scale", "cart_mass_scale")
    path = tmp_path / "d.toml"
    path.write_text(textwrap.dedent(twice))
    one_line(cli_here("sweep", path, "--out", tmp_path / "o"), "axis gains.k1 is given twice")
    assert not (tmp_path / "o").exists()


# ---- item 7: keys the design kind does not use ------------------------------------------


def test_a_key_that_the_design_kind_does_not_use_is_refused():
    grid = SMALL.replace("seeds = 1", "seeds = 1\nn_points = 5")
    refused(grid, "n_points = 5", "'grid'", "random, lhs, sobol")
    zipped = SMALL.replace("seeds = 1", 'seeds = 1\ndesign = "zip"\ndesign_seed = 3')
    refused(zipped, "design_seed = 3", "'zip'", "random, lhs, sobol")
    # an axis of values has no num and no log spacing to use
    refused(SMALL + "num = 4\n", "axis mass_scale: num", "values")
    refused(SMALL + "log = true\n", "axis mass_scale: log", "values")
    # the kinds that take them still do
    lhs = 'design = "lhs"\nn_points = 3\ndesign_seed = 2\ncontrollers = ["hnftsm"]\n'
    d = design_text(lhs + "[axes.mass_scale]\nlow = 0.5\nhigh = 2.0\n")
    assert d.n_design_points() == 3 and len(d.points()) == 3


# ---- item 23: the kind is checked first --------------------------------------------------


def test_an_unknown_design_kind_is_named_before_anything_else():
    for text in ('design = "halton"\ncontrollers = ["hnftsm"]\n', "design = 3\n"):
        refused(text, "design = ", "must be one of grid, zip, random, lhs, sobol")
    with pytest.raises(BadInput, match="halton.*must be one of"):
        SweepDesign(kind="halton")


# ---- item 12: every count, from the counts alone -----------------------------------------


def test_counts_are_refused_from_the_counts_without_building_the_grid(monkeypatch, tmp_path):
    from ipcjax.uncertain import Uncertain

    def never(self):
        raise AssertionError("a grid was built while the design was checked")

    monkeypatch.setattr(Uncertain, "grid", never)
    one = 'controllers = ["hnftsm"]\nseeds = 1\nT = 0.05\n'
    refused(one + "[axes.mass_scale]\nlow = 0.5\nhigh = 2.0\nnum = 1000000000\n",
            "axis mass_scale: num = 1,000,000,000", "100,000,000")  # fmt: skip
    product = (
        one
        + "[axes.mass_scale]\nlow = 0.5\nhigh = 2.0\nnum = 100000\n"
        + "[axes.shock_amplitude]\nlow = 0.0\nhigh = 2.0\nnum = 100000\n"
    )
    refused(product, "grid points", "100000 x 100000", "10,000,000,000")
    many = 'controllers = ["elm-hnftsm"]\nseeds = 1000000\n'
    refused(
        many + "[axes.mass_scale]\nlow = 0.5\nhigh = 2.0\nnum = 1000\n", "rollouts = 1,000,000,000"
    )
    refused('controllers = ["elm-hnftsm"]\nseeds = 10000000\n', "seeds = 10,000,000")
    refused('controllers = ["hnftsm"]\nseeds = 0\n', "seeds = 0")
    random = 'design = "random"\ncontrollers = ["hnftsm"]\n[axes.mass_scale]\nlow = 0.5\nhigh = 2\n'
    refused(
        random.replace("\n[", "\nn_points = 1000000000000\n[", 1), "n_points = 1,000,000,000,000"
    )
    refused(random.replace("\n[", "\nn_points = 0\n[", 1), "n_points = 0")
    refused(random, "n_points", "random design needs")
    # the command line refuses the same, in milliseconds of its own (no grid, no table)
    path = tmp_path / "d.toml"
    path.write_text(one + "[axes.mass_scale]\nlow = 0.5\nhigh = 2.0\nnum = 1000000000000\n")
    start = time.perf_counter()
    one_line(cli_here("sweep", path, "--yes", "--out", tmp_path / "o"), "num = 1,000,000,000,000")
    assert time.perf_counter() - start < scaled(10)  # a hang guard: it took 22-51 s
    path.write_text(SMALL)
    r = cli_here("sweep", path, "--chunk-size", "10000000", "--out", tmp_path / "o")
    assert r.returncode == 2 and "10,000,000: must be in 1 ... 1,000,000" in r.stderr, r.stderr
    assert not (tmp_path / "o").exists()


def test_a_grid_is_built_in_the_order_of_its_axes():
    import itertools

    import numpy as np

    axes = (
        Axis("mass_scale", values=(1.0, 2.0, 3.0)),
        Axis("shock_amplitude", 0.0, 1.0, num=2),
        Axis("theta0", values=(0.01, 0.02)),
    )
    d = SweepDesign(axes=axes, controllers=("hnftsm",), seeds=1)
    expected = np.array(list(itertools.product(*(a.grid() for a in axes))))
    assert np.array_equal(d.points().to_numpy(), expected)
    assert len(SweepDesign(controllers=("hnftsm",), seeds=1).points()) == 1


# ---- item 15: seeds ------------------------------------------------------------------------


@pytest.mark.parametrize(
    "key, value, fragment",
    [
        ("design_seed", "-1", "design_seed = -1"),
        ("design_seed", "1e30", "design_seed = 1e+30"),
        ("design_seed", "1.0", "without a decimal point"),
        ("design_seed", "true", "design_seed = True"),
        ("design_seed", "9223372036854775808", "design_seed = 9223372036854775808"),
        ("first_seed", "-1", "first_seed = -1"),
        ("first_seed", "2.0", "without a decimal point"),
    ],
)
def test_a_seed_in_a_design_file_is_an_integer_in_range(key, value, fragment):
    text = f'design = "random"\nn_points = 2\n{key} = {value}\ncontrollers = ["hnftsm"]\n'
    message = refused(text + "[axes.mass_scale]\nlow = 0.5\nhigh = 2\n", fragment)
    last = 2**63 - 1 - (16 - 1) if key == "first_seed" else 2**63 - 1  # 16 seeds: the default
    assert f"0 ... {last}" in message, message


def test_the_largest_design_seed_runs():
    d = SweepDesign(
        axes=(Axis("mass_scale", 0.5, 2.0),), kind="random", n_points=2,
        design_seed=2**63 - 1, controllers=("hnftsm",), seeds=1,
    )  # fmt: skip
    assert len(d.points()) == 2


# ---- item 14 and 11: the distributed start-up ---------------------------------------------


@pytest.mark.parametrize("address", ["notahost", "host:0", "host:65536", ":80", "host:x"])
def test_a_coordinator_must_be_host_colon_port(tmp_path, address):
    path = tmp_path / "d.toml"
    path.write_text(SMALL)
    r = cli_here(
        "sweep", path, "--distributed", "--coordinator", address,
        "--num-processes", "2", "--process-id", "1",
    )  # fmt: skip
    one_line(r, "HOST:PORT with a port in 1 ... 65535")


def test_connect_timeout_and_num_processes_have_limits(tmp_path):
    path = tmp_path / "d.toml"
    path.write_text(SMALL)
    for flag, value in (("--connect-timeout", "0"), ("--connect-timeout", "nan"),
                        ("--connect-timeout", "1e9"), ("--num-processes", "100000")):  # fmt: skip
        r = cli_here("sweep", path, flag, value)
        one_line(r, flag)
    one_line(cli_here("sweep", path, "--connect-timeout", "5"), "need --distributed")


def _waiting(tmp_path, *extra):
    path = tmp_path / "d.toml"
    path.write_text(SMALL)
    args = [sys.executable, "-m", "ipcjax", "sweep", str(path), "--out", str(tmp_path / "o")]
    args += ["--distributed", "--coordinator", "localhost:1", "--num-processes", "2"]
    args += ["--process-id", "1", *extra]
    return subprocess.Popen(args, stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True)


def test_a_process_that_finds_no_coordinator_gives_up_after_its_timeout(tmp_path):
    """Port 1: nobody listens. JAX's own deadline aborts the process with a C++ stack dump;
    ours says what it waited for, in one line, exit 2."""
    p = _waiting(tmp_path, "--connect-timeout", "2")
    out, err = p.communicate(timeout=scaled(120))
    lines = err.strip().splitlines()
    assert p.returncode == 2, err
    assert "waiting up to 2 s for the coordinator at localhost:1" in lines[0], err
    assert len(lines) == 2 and lines[1].startswith("ipcjax: error: --distributed: no answer")
    assert "Check failure" not in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_process_waiting_for_its_coordinator_stops_on_a_signal(tmp_path, sig):
    p = _waiting(tmp_path)  # the default timeout, 60 s
    first = p.stderr.readline()
    assert "waiting up to 60 s for the coordinator at localhost:1" in first, first
    time.sleep(0.5)
    p.send_signal(sig)
    sent = time.monotonic()
    out, err = p.communicate(timeout=scaled(60))
    assert time.monotonic() - sent < scaled(5)
    assert p.returncode == 128 + sig, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "interrupted by" in lines[0] and "coordinator" in lines[0], err


# ---- item 24: a signal while the report is written ---------------------------------------

REPORT_DRIVER = """\
import os, signal, sys, time
import ipcjax.report as report
from ipcjax.cli import main

def interrupted(*args, **kw):
    os.kill(os.getpid(), signal.SIGTERM)
    time.sleep(3)  # the signal's exception arrives in here
    raise AssertionError("the signal did not arrive")

report.write_figures = interrupted
sys.exit(main(sys.argv[1:]))
"""


def test_sigterm_while_the_figures_are_written_says_the_table_is_complete(tmp_path):
    path = tmp_path / "d.toml"
    path.write_text(SMALL)
    out = tmp_path / "o"
    r = run_python(REPORT_DRIVER, "sweep", path, "--out", out, "-q")
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 143, r.stderr
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    assert "interrupted by SIGTERM" in lines[0]
    assert f"{out / 'rollouts.parquet'} is complete and saved" in lines[0], lines[0]
    assert f"ipcjax summarize {out}" in lines[0], lines[0]
    # and the suggested command does draw them
    r = cli_here("summarize", out)
    assert r.returncode == 0, r.stderr
    assert (out / "figures").is_dir() and (out / "summary.md").exists()


# ---- item 26: "compiling ..." until the first chunk --------------------------------------


def test_the_progress_says_compiling_until_the_first_chunk_is_back(tmp_path, capsys):
    from ipcjax.sweep.engine import run_sweep

    d = SweepDesign(
        axes=(Axis("mass_scale", values=(1.0, 1.5, 2.0)),),
        controllers=("hnftsm", "lqr"),
        seeds=1,
        T=0.05,
    )
    run_sweep(d, tmp_path / "o", chunk_size=2, quiet=False, load=False)
    err = capsys.readouterr().err.replace("\r", "\n")
    lines = [x for x in err.splitlines() if x.strip()]
    assert lines[0].startswith("sweep: compiling hnftsm"), lines
    bars = [x for x in lines if "rollout" in x and "|" in x]
    assert bars and not any(re.match(r"\s*0%", x) for x in bars), bars
    assert bars[0].lstrip().startswith("33%"), bars  # it starts where the first chunk ended


# ---- item 28: the estimate models the chunk size -----------------------------------------


def test_the_estimate_counts_each_chunk_padded_to_a_lane_block():
    from ipcjax.cli.sweep import _CHUNK_S, _COMPILE_S, _STEPS_PER_S, _estimate
    from ipcjax.sim.batch import default_lanes

    devs = jax.local_devices()
    if devs[0].platform not in _STEPS_PER_S:
        pytest.skip(f"no rate is declared for {devs[0].platform}: the estimate gives no time")
    d = SweepDesign(controllers=("elm-hnftsm",), seeds=310, T=20.0)

    def seconds(chunk):
        text = _estimate(d, devs, chunk)
        return float(re.search(r"about (\d+) s", text).group(1)), text

    width = len(devs) * default_lanes(devs[0].platform)
    block = width * 20_000 / (_STEPS_PER_S["cpu"] * len(devs))  # one padded block, s
    default, text = seconds(None)
    assert "1 chunk(s)" in text
    assert abs(default - (_COMPILE_S + block + _CHUNK_S)) <= 1
    small, text = seconds(32)
    assert "10 chunk(s) of up to 32" in text  # ceil(310 / 32)
    assert abs(small - (_COMPILE_S + 10 * (block + _CHUNK_S))) <= 1
    assert small > 4 * default


# ---- item 27: a study and the example of the same name, in one checkout --------------------

STUDY = """\
import sys
sys.path.insert(0, {studies!r})
from _study import run
from ipcjax.sweep.design import Axis, SweepDesign

def design(full, args):
    return SweepDesign(axes=(Axis("mass_scale", values=(1.0,)),), controllers=("hnftsm",),
                       seeds=1, T=0.05)

sys.exit(run("A small mass sweep.", "mass_sweep", design, sys.argv[1:]))
"""


@pytest.mark.slow
def test_a_study_and_the_example_of_its_name_both_run_in_either_order_twice(tmp_path):
    (tmp_path / "mass_sweep.toml").write_text(SMALL)
    study = tmp_path / "study.py"
    study.write_text(STUDY.format(studies=str(REPO / "studies")))

    def run_study():
        r = subprocess.run(
            [sys.executable, str(study), "-q"], cwd=tmp_path, capture_output=True, text=True,
            timeout=scaled(300),
        )  # fmt: skip
        assert r.returncode == 0, r.stderr
        assert (tmp_path / "results" / "mass_sweep" / "rollouts.parquet").exists()

    def run_example(*extra):
        r = cli_here("sweep", "mass_sweep.toml", "-q", *extra, cwd=tmp_path)
        assert r.returncode == 0, r.stderr
        assert (tmp_path / "results" / "sweep" / "mass_sweep" / "rollouts.parquet").exists()

    run_study()
    run_example()
    run_study()
    run_example("--overwrite")


def test_no_example_writes_where_a_study_does():
    from ipcjax.cli.sweep import DEFAULT_ROOT

    studies = {p.stem for p in (REPO / "studies").glob("*.py") if not p.stem.startswith("_")}
    study_folders = {Path("results") / s for s in studies} | {Path("results") / "tuning"}
    for example in (REPO / "examples").glob("*.toml"):
        folder = DEFAULT_ROOT / example.stem
        assert not any(
            folder == f or f in folder.parents or folder in f.parents for f in study_folders
        ), (example, folder)


# ---- more probes ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    "text, fragment",
    [
        ("controllers = [\n", "malformed TOML"),
        (SMALL.replace("[1.0]", "[nan]"), "value nan"),
        (SMALL.replace("[1.0]", "[inf]"), "value inf"),
        (SMALL.replace("[1.0]", "[]"), "values = []"),
        (SMALL.replace("T = 0.05", "T = nan"), "T = nan"),
        (SMALL.replace("T = 0.05", "T = inf"), "T = inf"),
        (SMALL + "[axes.shock_amplitude]\nlow = 0.0\nhigh = 1.0\nnum = 0\n", "num = 0"),
        (SMALL.replace("[1.0]", '["a"]'), "values: 'a' is not a number"),
        (SMALL.replace("[1.0]", "[[1.0, 2.0]]"), "values: [1.0, 2.0] is not a number"),
        (SMALL.replace("[1.0]", "[true]"), "values: True is not a number"),
        ('allow_implausible = "yes"\n' + SMALL, "allow_implausible = 'yes': must be true or false"),
        (SMALL + "[set]\n[set.plant]\n", "set plant: must be a number"),
    ],
)
def test_more_bad_design_files_are_one_line(tmp_path, text, fragment):
    path = tmp_path / "d.toml"
    path.write_text(text)
    one_line(cli_here("sweep", path, "--out", tmp_path / "o"), fragment)
    assert not (tmp_path / "o").exists()


def test_summarize_of_a_folder_that_is_not_a_sweep_is_one_line(tmp_path):
    one_line(cli_here("summarize", tmp_path), "no such file")
    (tmp_path / "rollouts.parquet").write_text("not parquet")
    one_line(cli_here("summarize", tmp_path), "not a readable Parquet file")


def test_a_study_refuses_an_empty_out_and_a_huge_chunk():
    for args, fragment in (
        (["--out", ""], "an empty path"),
        (["--chunk-size", "0"], "--chunk-size: 0: must be in 1 ... 1,000,000"),
    ):
        r = subprocess.run(
            [sys.executable, str(REPO / "studies" / "mass_sweep.py"), *args],
            capture_output=True, text=True, timeout=scaled(120),
        )  # fmt: skip
        lines = r.stderr.strip().splitlines()
        assert r.returncode == 2 and len(lines) == 1 and fragment in lines[0], r.stderr
