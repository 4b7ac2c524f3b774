"""Bad and edge inputs, interrupts and internal errors, run as a user runs them: a
subprocess, its exit status, one line on stderr, no traceback, nothing left behind."""

import dataclasses
import json
import os
import re
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import jax
import matplotlib
import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
from inprocess import cli, cli_here, run_python
from timeouts import scaled

import ipcjax
from ipcjax.sim.loop import rollout
from ipcjax.sweep.design import design_from_dict
from ipcjax.sweep.engine import run_sweep

matplotlib.use("Agg")

SMALL = textwrap.dedent(
    """\
    controllers = ["hnftsm"]
    seeds = 1
    T = {T}
    [axes.mass_scale]
    values = {values}
    """
)


def config(folder: Path, name="d.toml", T="0.05", values="[1.0]", text=None) -> Path:
    path = folder / name
    path.write_text(text or SMALL.format(T=T, values=values))
    return path


def assert_bad_input(result, fragment, folder=None, before=()):
    """Exit 2, one line naming the problem, no traceback, no new file."""
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 2, result.stderr
    assert len(lines) == 1, result.stderr
    assert "Traceback" not in result.stderr
    assert fragment in lines[0], lines[0]
    if folder is not None:
        assert set(folder.rglob("*")) == set(before), "a bad input left files behind"


# (name, argv builder(folder) -> args, fragment of the one-line message)
PROBES = [
    ("theta0 beyond the failure angle", lambda d: ["simulate", "--theta0", "3.2"], "--theta0"),
    ("theta0 just beyond", lambda d: ["simulate", "--theta0", "1.2"], "theta_fail = 1"),
    ("theta0 absurd", lambda d: ["simulate", "--theta0", "1e6"], "initial state"),
    (
        "seed above the PRNG range",
        lambda d: ["simulate", "--seed", "36893488147419103232"],
        "0 ... 2^63 - 1",
    ),
    ("negative seed", lambda d: ["simulate", "--seed", "-1"], "a seed must be"),
    ("absurd horizon", lambda d: ["simulate", "--T", "1e12"], "at most 1e+09 per rollout"),
    ("horizon not a multiple of dt", lambda d: ["simulate", "--T", "1.0005"], "whole number"),
    (
        "plot into a missing folder",
        lambda d: ["simulate", "--plot", "/nonexistent_dir/x.png"],
        "does not exist",
    ),
    (
        "sweep T not a multiple of dt",
        lambda d: ["sweep", config(d, T="1.0005"), "--out", d / "o"],
        "whole number",
    ),
    (
        "sweep value inf",
        lambda d: ["sweep", config(d, values="[1e6, inf]"), "--out", d / "o"],
        "value inf",
    ),
    (
        "sweep initial angle beyond the failure angle",
        lambda d: [
            "sweep",
            config(
                d, text=SMALL.format(T="0.05", values="[0.1, 1.5]").replace("mass_scale", "theta0")
            ),
            "--out",
            d / "o",
        ],
        "axis theta0 = 1.5",
    ),
    ("too many devices", lambda d: ["sweep", config(d), "--out", d / "o", "--devices", "99"], "99"),
    (
        "out is below a file",
        lambda d: ["sweep", config(d), "--out", "/dev/null/x"],
        "is a file, not a folder",
    ),
    ("summarize a missing folder", lambda d: ["summarize", d / "nope"], "no such file"),
    (
        "a plot file that is no image",
        lambda d: ["simulate", "--plot", d / "out.txt"],
        "'txt' is not an image format",
    ),
    (
        "--learning-rate inf names the flag",
        lambda d: ["tune", "--learning-rate", "inf"],
        "--learning-rate = inf",
    ),
    (
        "substeps count in the work limit",
        lambda d: ["simulate", "--substeps", "1000", "--T", "1500"],
        "1.5e+09 integration steps; at most 1e+09",
    ),
    (
        "two names setting one mass",
        lambda d: ["simulate", "--set", "mass_scale=2", "--set", "cart_mass_scale=3"],
        "both set cart_mass_scale: use one",
    ),
    (
        "a flag and --set for one name",
        lambda d: ["simulate", "--mass-scale", "2", "--set", "mass_scale=3"],
        "already set by --mass-scale",
    ),
    ("--set dt checked as --dt is", lambda d: ["simulate", "--set", "dt=0.0007"], "whole number"),
    (
        "--dt and --set dt disagree",
        lambda d: ["simulate", "--set", "dt=0.002"] + ["--dt", "1e-3"],
        "disagree",
    ),
    ("implausible mass scale", lambda d: ["simulate", "--mass-scale", "1e308"], "plausible range"),
    (
        "implausible axis value",
        lambda d: ["sweep", config(d, values="[1.0, 1e308]"), "--out", d / "o"],
        "axis mass_scale = 1e+308: must be in [0.01, 100]",
    ),
    (
        "dt as a sweep axis",
        lambda d: [
            "sweep",
            config(
                d, text=SMALL.format(T="0.05", values="[1e-3, 2e-3]").replace("mass_scale", "dt")
            ),
            "--out",
            d / "o",
        ],
        "the design's own dt key",
    ),
    (
        "a billion-row design",
        lambda d: [
            "sweep",
            config(
                d,
                text='design = "random"\nn_points = 100000000\nseeds = 16\nT = 0.001\n'
                "[axes.mass_scale]\nlow = 0.5\nhigh = 2\n",
            ),
            "--out",
            d / "o",
            "--yes",
        ],
        "rollouts = 3,600,000,000: must be in 1 ... 100,000,000",
    ),
    (
        "a box beyond the failure angle at its corner",
        lambda d: ["worst-case", "--controller", "hnftsm", "--box", _box(d, "theta0", -2, 2)],
        "box corner theta0 = -2: the initial state must be inside",
    ),
    (
        "worst-case into a file",
        lambda d: [
            "worst-case",
            "--controller",
            "hnftsm",
            "--box",
            _box(d, "mass_scale", 0.5, 2),
            "--out",
            _file(d),
        ],
        "is a file, not a folder",
    ),
    (
        "boundary --range2 alone",
        lambda d: [
            "boundary",
            "--controller",
            "hnftsm",
            "--param",
            "mass_scale",
            "--range2",
            "1:2",
        ],
        "--range2 needs --param2",
    ),
    (
        "boundary range corner outside the failure angle",
        lambda d: ["boundary", "--controller", "hnftsm", "--param", "theta0", "--range=-2:2"],
        "range corner theta0 = -2",
    ),
]


def _box(folder: Path, name, low, high) -> Path:
    path = folder / "box.toml"
    path.write_text(f"[{name}]\nlow = {low}\nhigh = {high}\n")
    return path


def _file(folder: Path) -> Path:
    path = folder / "a_file"
    path.write_text("")
    return path


# A few probes run as a user runs them (a new process each); the rest in this process,
# which gives the same status and message in a tenth of the time.
AS_A_USER = {
    "sweep value inf",
    "a plot file that is no image",
}


@pytest.mark.parametrize("name,argv,fragment", PROBES, ids=[p[0] for p in PROBES])
def test_bad_input_is_one_line_exit_2_and_writes_nothing(tmp_path, name, argv, fragment):
    args = argv(tmp_path)
    before = set(tmp_path.rglob("*"))
    run = cli if name in AS_A_USER else cli_here
    assert_bad_input(run(*args, cwd=tmp_path), fragment, tmp_path, before)


def _parquet_without(tmp_path, drop=None, meta=True):
    out = tmp_path / "sweep"
    run_sweep(design_from_dict(json.loads(json.dumps(_small_dict()))), out, quiet=True)
    table = pq.read_table(out / "rollouts.parquet")
    if drop:
        table = table.drop([drop])
    if not meta:
        table = table.replace_schema_metadata({})
    pq.write_table(table, out / "rollouts.parquet")
    return out


def _small_dict(**kw):
    return {
        "controllers": ["hnftsm"],
        "seeds": 1,
        "T": 0.05,
        "axes": {"mass_scale": {"values": [1.0, 2.0]}},
        **kw,
    }


@pytest.mark.parametrize(
    "drop,meta,fragment",
    [(None, False, "not written by ipcjax"), ("failed", True, "column 'failed' is missing")],
)
def test_summarize_refuses_foreign_or_incomplete_tables(tmp_path, drop, meta, fragment):
    out = _parquet_without(tmp_path, drop, meta)
    before = set(tmp_path.rglob("*"))
    assert_bad_input(cli_here("summarize", out), fragment, tmp_path, before)


def test_an_older_table_without_a_metric_column_still_summarises_and_says_so(tmp_path):
    """A table written before a metric was declared lacks its column: its statistics are
    n/a, the summary names the column, and the rest is summarised as usual."""
    out = _parquet_without(tmp_path, "chattering", True)
    r = cli_here("summarize", out)
    assert r.returncode == 0, r.stderr
    text = (out / "summary.md").read_text()
    assert "lacks the columns chattering" in text
    summary = pd.read_csv(out / "summary.csv")
    assert summary.chattering_median.isna().all()
    assert summary.rms_theta_median.notna().all()


def test_summarize_of_a_damaged_file_names_it(tmp_path):
    (tmp_path / "x").mkdir()
    (tmp_path / "x" / "rollouts.parquet").write_bytes(b"junk")
    assert_bad_input(cli_here("summarize", tmp_path / "x"), "not a readable Parquet file")


@pytest.mark.slow  # CI runs the slow tests; the default suite stays under 10 min
def test_a_folder_holding_a_sweep_needs_resume_or_overwrite(tmp_path):
    cfg = config(tmp_path)
    out = tmp_path / "o"
    assert cli("sweep", cfg, "--out", out, "-q").returncode == 0
    stale = out / "figures" / "heatmap_of_another_sweep.png"
    stale.write_bytes(b"old")
    before = set(tmp_path.rglob("*"))
    assert_bad_input(cli("sweep", cfg, "--out", out, "-q"), "--overwrite", tmp_path, before)
    r = cli("sweep", cfg, "--out", out, "-q", "--overwrite")
    assert r.returncode == 0, r.stderr
    assert not stale.exists()  # the old sweep's outputs went; the new ones are all there
    assert (out / "rollouts.parquet").exists() and (out / "summary.md").exists()


def test_a_design_past_a_million_rollouts_asks_for_yes(tmp_path):
    text = 'design = "random"\nn_points = 1500000\ncontrollers = ["hnftsm"]\nseeds = 1\n'
    text += "T = 0.001\n[axes.mass_scale]\nlow = 0.5\nhigh = 2\n"
    cfg = config(tmp_path, text=text)
    before = set(tmp_path.rglob("*"))
    r = cli_here("sweep", cfg, "--out", tmp_path / "o")
    assert_bad_input(r, "1,500,000 rollouts", tmp_path, before)
    assert "--yes" in r.stderr


def test_the_rollout_count_and_an_estimate_come_before_the_run(tmp_path):
    r = cli_here("sweep", config(tmp_path), "--out", tmp_path / "o")
    assert r.returncode == 0, r.stderr
    assert "sweep: 1 rollouts x 50 samples" in r.stderr and "about" in r.stderr


def test_sobol_balance_warning_is_in_our_words(tmp_path):
    text = 'design = "sobol"\nn_points = 5\ncontrollers = ["hnftsm"]\nseeds = 1\nT = 0.01\n'
    text += "[axes.mass_scale]\nlow = 0.5\nhigh = 2\n"
    r = cli_here("sweep", config(tmp_path, text=text), "--out", tmp_path / "o", "-q")
    assert r.returncode == 0, r.stderr
    assert r.stderr.strip() == (
        "ipcjax: warning: Sobol: n_points = 5 is not a power of 2; balance is lost"
    )


DRIVER = """\
import os, signal, sys
import ipcjax.sweep.engine as engine
from ipcjax.cli import main

SIG = getattr(signal, sys.argv[1])
real = engine.run_sweep

def interrupting(*args, **kw):
    def on_chunk(name):
        if name.endswith("c000001"):  # a deterministic point: after the second chunk
            os.kill(os.getpid(), SIG)
    return real(*args, **{**kw, "on_chunk": on_chunk})

engine.run_sweep = interrupting
sys.exit(main(sys.argv[2:]))
"""


# 11-12 s each: with the slow tests; the default suite interrupts a sweep in
# test_sigterm_in_a_long_chunk_gives_it_up_within_seconds
@pytest.mark.slow
@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
def test_an_interrupt_saves_the_chunks_and_prints_the_resume_command(tmp_path, sig):
    cfg = config(tmp_path, values="[0.5, 0.75, 1.0, 1.5, 2.0, 3.0]")
    out = tmp_path / "o"
    driver = tmp_path / "driver.py"
    driver.write_text(DRIVER)
    r = subprocess.run(
        [sys.executable, driver, sig, "sweep", cfg, "--out", out, "--chunk-size", "2", "-q"],
        capture_output=True,
        text=True,
        timeout=scaled(300),
    )
    assert r.returncode == 128 + getattr(signal, sig), r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    assert f"interrupted by {sig}: 4 of 6 rollouts saved" in lines[0]
    chunks = sorted((out / "chunks").glob("*.parquet"))
    assert [c.name for c in chunks] == ["s00-c000000.parquet", "s00-c000001.parquet"]
    assert all(pq.read_table(c).num_rows == 2 for c in chunks)  # valid, whole
    assert not (out / "rollouts.parquet").exists()
    command = lines[0].split("continue with: ")[1].split()
    assert command[:2] == ["ipcjax", "sweep"] and "--resume" in command
    resumed = cli(*command[1:], "-q")
    assert resumed.returncode == 0, resumed.stderr
    fresh = run_sweep(design_from_dict(_toml(cfg)), tmp_path / "fresh", chunk_size=2, quiet=True)
    pd.testing.assert_frame_equal(pd.read_parquet(out / "rollouts.parquet"), fresh)


def test_sigterm_in_a_long_chunk_gives_it_up_within_seconds(tmp_path):
    """One chunk of 2 048 rollouts x 2 000 s (hours of work): SIGTERM a second after the
    announcement ends the run, with the message on its own line below the progress bar."""
    text = 'controllers = ["hnftsm"]\nseeds = 1\nT = 2000\n'
    cfg = config(tmp_path, text=text + "[axes.mass_scale]\nlow = 0.5\nhigh = 2\nnum = 2048\n")
    log = (tmp_path / "log.txt").open("w+")
    proc = subprocess.Popen(
        [sys.executable, "-m", "ipcjax", "sweep", cfg, "--out", tmp_path / "o", "--yes"],
        stdout=subprocess.DEVNULL,
        stderr=log,
        text=True,
    )
    try:
        for _ in range(600):  # the announcement comes once the design is checked
            if proc.poll() is not None or "sweep: 2,048 rollouts" in Path(log.name).read_text():
                break
            time.sleep(0.1)
        time.sleep(1.0)
        proc.send_signal(signal.SIGTERM)
        status = proc.wait(timeout=scaled(120))  # the chunk alone would take minutes to hours
    finally:
        proc.kill()
    text = Path(log.name).read_text()
    assert status == 143, text
    last = text.strip().splitlines()[-1]
    assert last.startswith("ipcjax: interrupted by SIGTERM: 0 of 2048 rollouts saved"), text
    assert "(the chunk in flight, 2048 rollouts, was given up)" in last
    assert "Traceback" not in text
    assert not list((tmp_path / "o" / "chunks").glob("*.parquet"))


FINAL_DRIVER = """\
import os, signal, sys
import ipcjax.sweep.engine as engine
from ipcjax.cli import main

real = engine.write_final

def interrupted_while_writing(*args, **kw):
    os.kill(os.getpid(), signal.SIGTERM)  # arrives while the final table is written
    return real(*args, **kw)

engine.write_final = interrupted_while_writing
sys.exit(main(sys.argv[1:]))
"""


def test_sigterm_while_the_final_table_is_written_is_reported(tmp_path):
    cfg = config(tmp_path, values="[0.5, 1.0, 2.0]")
    out = tmp_path / "o"
    driver = tmp_path / "driver.py"
    driver.write_text(FINAL_DRIVER)
    r = subprocess.run(
        [sys.executable, driver, "sweep", cfg, "--out", out, "-q"],
        capture_output=True,
        text=True,
        timeout=scaled(300),
    )
    assert r.returncode == 143, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "all 3 rollouts are saved" in lines[0], r.stderr
    assert f"ipcjax summarize {out}" in lines[0]
    assert pq.read_table(out / "rollouts.parquet").num_rows == 3  # written whole


def test_sigterm_outside_a_sweep_is_a_message_and_143(tmp_path):
    proc = subprocess.Popen(
        [sys.executable, "-m", "ipcjax", "simulate", "--T", "500", "--json"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    time.sleep(4.0)  # importing JAX and compiling: a phase outside any sweep
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=scaled(120))
    if proc.returncode == 0:
        pytest.skip("the rollout finished before the signal (a very fast machine)")
    assert proc.returncode == 143, err
    assert err.strip().splitlines()[-1] == "ipcjax: interrupted by SIGTERM", err


def _catches_sigterm(pid: int) -> bool:
    """Whether process ``pid`` has a handler for SIGTERM (Linux: its SigCgt mask)."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    mask = next(
        int(line.split()[1], 16) for line in status.splitlines() if line.startswith("SigCgt")
    )
    return bool(mask >> (signal.SIGTERM - 1) & 1)


def _maps(pid: int) -> str:
    """The files process ``pid`` has mapped (Linux), e.g. the shared libraries it loaded."""
    try:
        return Path(f"/proc/{pid}/maps").read_text()
    except OSError:
        return ""


# The command as a user's terminal starts it, with SIGINT and SIGTERM at their defaults,
# then exec'd in the same process. A test run started with `cmd &` from a script inherits
# SIGINT ignored, and ipcjax rightly leaves an ignored SIGINT ignored (`nohup`, `cmd &`).
_WITH_DEFAULT_SIGNALS = (
    "import os, signal, sys\n"
    "for s in (signal.SIGINT, signal.SIGTERM):\n"
    "    signal.signal(s, signal.SIG_DFL)\n"
    "os.execv(sys.executable, [sys.executable, *sys.argv[1:]])\n"
)


@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="needs Linux's /proc")
@pytest.mark.parametrize(
    "command",
    [["-m", "ipcjax", "simulate", "--T", "500", "--json"], ["studies/tune_gains.py"]],
    ids=["ipcjax", "study"],
)
@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_a_signal_while_jax_is_imported_is_one_line_and_128_plus_signal(signum, command):
    """The first handler appears just before ``import jax`` (ipcjax.interrupt.
    quit_while_importing): the signal, sent as soon as it is there, arrives during the
    seconds of importing JAX. Before, SIGINT printed a KeyboardInterrupt traceback from
    inside that import and SIGTERM ended the process without a word."""
    proc = subprocess.Popen(
        [sys.executable, "-c", _WITH_DEFAULT_SIGNALS, *command],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=Path(__file__).parents[1],
    )
    deadline = time.monotonic() + scaled(60)
    while not _catches_sigterm(proc.pid) and proc.poll() is None:
        assert time.monotonic() < deadline, "no SIGTERM handler appeared"
        time.sleep(0.002)
    # the phase this test is about: XLA's library is not loaded yet
    jax_loaded = "xla_extension" in _maps(proc.pid) or "jaxlib" in _maps(proc.pid)
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=scaled(120))
    assert not jax_loaded, "the handler appeared only after JAX was imported"
    assert proc.returncode == 128 + signum, err
    assert err.strip().splitlines() == [f"ipcjax: interrupted by {signum.name}"], err


def test_a_study_interrupted_while_it_runs_says_so_in_one_line():
    """``run_interruptibly``, the entry point of the studies that are not sweeps (table3,
    tune_gains, worst_case, reliability): before, a Ctrl-C there was a traceback."""
    code = (
        "import os, signal, time, ipcjax.interrupt as i\n"
        "def main(argv):\n"
        "    os.kill(os.getpid(), signal.SIGTERM)\n"
        "    time.sleep(30)\n"
        "raise SystemExit(i.run_interruptibly(main, 'tune_gains'))\n"
    )
    r = run_python(code)
    assert r.returncode == 143, r.stderr
    assert r.stderr.strip().splitlines() == ["tune_gains: interrupted by SIGTERM"], r.stderr


def test_importing_ipcjax_leaves_the_signal_handlers_as_it_found_them():
    code = (
        "import signal; a = [signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)]; "
        "import ipcjax; b = [signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)]; "
        "assert a == b, (a, b); print('same')"
    )
    r = run_python(code)
    assert r.returncode == 0 and r.stdout.strip() == "same", r.stderr


def _toml(path):
    import tomllib

    return tomllib.loads(Path(path).read_text())


def test_a_corrupt_chunk_is_computed_again_on_resume(tmp_path, capsys):
    design = design_from_dict(_small_dict(axes={"mass_scale": {"values": [0.5, 1.0, 2.0]}}))
    first = run_sweep(design, tmp_path / "o", chunk_size=1, quiet=True)
    (tmp_path / "o" / "chunks" / "s00-c000001.parquet").write_bytes(b"damaged")
    (tmp_path / "o" / "rollouts.parquet").unlink()
    again = run_sweep(design, tmp_path / "o", chunk_size=1, quiet=True, resume=True)
    assert "chunk s00-c000001.parquet is unreadable" in capsys.readouterr().err
    pd.testing.assert_frame_equal(first, again)


def test_an_internal_error_says_so_and_keeps_the_traceback(tmp_path):
    driver = tmp_path / "bug.py"
    driver.write_text(
        "import sys\nimport ipcjax.cli.params as p\nfrom ipcjax.cli import main\n"
        "def broken(args):\n    raise KeyError('a bug of ours')\n"
        "p.run = broken\nsys.exit(main(['params']))\n"
    )
    env = {**os.environ, "TMPDIR": str(tmp_path)}
    r = subprocess.run([sys.executable, driver], capture_output=True, text=True, env=env)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 1 and len(lines) == 1, r.stderr
    assert "internal error, please report" in lines[0]
    log = Path(lines[0].split("traceback in ")[1].rstrip(")"))
    assert log.parent == tmp_path and "Traceback" in log.read_text()


def test_bare_ipcjax_prints_usage_and_help_shows_defaults():
    bare = cli_here()
    assert bare.returncode == 2 and "usage: ipcjax" in bare.stderr and "simulate" in bare.stderr
    sweep_help = cli_here("sweep", "--help").stdout
    assert "(default: devices x lane width" in sweep_help and "--overwrite" in sweep_help
    assert "``" not in cli_here("--help").stdout


def test_a_start_outside_the_limits_is_refused_in_python():
    with pytest.raises(ValueError, match="theta0 = 1.2"):
        ipcjax.simulate("hnftsm", theta0=1.2, T=0.01)
    with pytest.raises(ValueError, match="x0 = 2"):
        ipcjax.simulate("hnftsm", x_fail=1.0, values={"x0": 2.0}, T=0.01)


def test_a_rollout_failing_at_its_first_sample_reports_the_state_it_had():
    # the checks are for Python entry points; a traced start may still lie outside
    config, params = ipcjax.build("hnftsm", T=0.01)
    params = ipcjax.space.set(params, "theta0", 1.3)
    m = rollout(config, params, jax.random.key(0)).metrics
    assert bool(m.failed) and float(m.failure_time) == 0.0
    np.testing.assert_allclose(float(m.max_abs_theta), 1.3)
    np.testing.assert_allclose(float(m.rms_theta), 1.3)


def test_the_scan_has_no_array_that_grows_with_the_horizon():
    config, params = ipcjax.build("hnftsm", T=100.0)
    text = jax.jit(lambda p: rollout(config, p, jax.random.key(0)).metrics).lower(params).as_text()
    assert "100000x" not in text  # no tensor<100000x...>: the step counter is in the carry


def _figures_of(df, design, monkeypatch):
    """Every figure write_figures makes, as matplotlib objects (not pixels)."""
    from ipcjax.figures import sweep as figs

    made = {}
    monkeypatch.setattr(figs, "_save", lambda fig, out, stem, written: made.__setitem__(stem, fig))
    figs.write_figures(df, design, Path("."))
    return made


def _rows(failed_where, masses=(0.25, 0.5, 1.0, 2.0, 4.0)):
    """A small two-axis table: hnftsm fails where ``failed_where(mass, amp)``, ELM never."""
    rows = []
    for c, seeds in (("hnftsm", [0]), ("elm-hnftsm", [0, 1])):
        for m in masses:
            for a in (0.0, 5.0, 10.0):
                for s in seeds:
                    bad = c == "hnftsm" and failed_where(m, a)
                    rows.append(
                        {
                            "rollout": len(rows),
                            "controller": c,
                            "mass_scale": m,
                            "shock_amplitude": a,
                            "seed": s,
                            "failed": bad,
                            "rms_theta": 0.01 * m,
                            "settling_time_theta": 1.0,
                        }
                    )
    return pd.DataFrame(rows)


DESIGN2 = {"axes": [{"name": "mass_scale"}, {"name": "shock_amplitude"}], "T": 2.0}


def test_heatmap_failure_colours_are_fixed_to_0_1_and_empty_cells_are_masked(monkeypatch):
    df = _rows(lambda m, a: m >= 2.0)
    df = df[~((df.mass_scale == 0.5) & (df.shock_amplitude == 5.0))]  # an empty cell
    made = _figures_of(df, DESIGN2, monkeypatch)
    for stem in (
        "heatmap_mass_scale_shock_amplitude_hnftsm",
        "heatmap_mass_scale_shock_amplitude_elm-hnftsm",
    ):
        mesh = made[stem].axes[0].collections[0]
        assert mesh.get_clim() == (0.0, 1.0)  # ELM's all-zero map is white, not orange
        values = mesh.get_array()
        assert np.ma.is_masked(values) and values.mask.sum() == 1  # the empty cell only
    ok = made["heatmap_mass_scale_shock_amplitude_elm-hnftsm"].axes[0].collections[0]
    assert float(ok.get_array().max()) == 0.0


def test_log_axes_label_scales_not_powers_of_ten(monkeypatch):
    made = _figures_of(_rows(lambda m, a: m >= 2.0), DESIGN2, monkeypatch)
    for stem in ("failure_rate_vs_mass_scale", "elm_seed_spread_mass_scale"):
        ax = made[stem].axes[0]
        ax.figure.canvas.draw()
        major = [t.get_text() for t in ax.get_xticklabels() if t.get_text()]
        minor = [t.get_text() for t in ax.get_xticklabels(minor=True) if t.get_text()]
        assert major == ["\u00d70.25", "\u00d70.5", "\u00d71", "\u00d72", "\u00d74"], major
        assert minor == []  # no colliding 3x10^-1 4x10^-1
    spread = made["elm_seed_spread_mass_scale"].axes[0]
    assert not any(
        "10^" in t.get_text() or "times" in t.get_text() for t in spread.get_yticklabels()
    )


def test_survival_figure_uses_the_table_convention(monkeypatch):
    df = _rows(lambda m, a: m >= 2.0)
    made = _figures_of(df, DESIGN2, monkeypatch)
    ax = made["settling_survival_theta"].axes[0]
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    survivors = int((~df[df.controller == "hnftsm"].failed).sum())
    assert labels[0].startswith(f"hnftsm ({survivors} did not fail")
    assert "0.005 rad" in ax.get_title()
    fig = made["settling_survival_theta"]
    fig.canvas.draw()  # the legend sits below the axes, leaving the plot the figure's width
    assert ax.get_legend().get_window_extent().y1 < ax.get_window_extent().y0


def test_failure_rate_legend_names_every_controller(monkeypatch):
    made = _figures_of(_rows(lambda m, a: m >= 2.0), DESIGN2, monkeypatch)
    legend = made["failure_rate_vs_mass_scale"].axes[0].get_legend()
    labels = [t.get_text() for t in legend.get_texts()]
    assert [lab.split(" (")[0] for lab in labels] == ["hnftsm", "elm-hnftsm"]
    assert "6/15 failed" in labels[0] and "0/30 failed" in labels[1]


def test_one_rollout_per_point_controllers_are_in_the_legend_too(monkeypatch):
    df = _rows(lambda m, a: m >= 2.0)
    df = df[df.shock_amplitude == 0.0]
    made = _figures_of(df, {"axes": [{"name": "mass_scale"}], "T": 2.0}, monkeypatch)
    labels = [
        t.get_text() for t in made["failure_rate_vs_mass_scale"].axes[0].get_legend().get_texts()
    ]
    assert labels[0].startswith("hnftsm (2/5 failed; 1 rollout per point")
    assert labels[1].startswith("elm-hnftsm (0/10 failed")


def _json_run(*args):
    r = cli_here("simulate", *args, "--json")
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def test_set_dt_sets_the_sample_time_and_the_number_of_samples():
    """--set dt=0.002 --T 2 is 1 000 samples of 2 ms (once it ran 2 000, i.e. 4 s, and
    reported a settling time beyond T); it equals --dt 0.002."""
    by_set = _json_run("--controller", "hnftsm", "--set", "dt=0.002", "--T", "2")
    by_flag = _json_run("--controller", "hnftsm", "--dt", "0.002", "--T", "2")
    assert by_set == by_flag
    for key in ("settling_time_x", "settling_time_theta"):
        assert by_set[key] is None or by_set[key] <= 2.0


def test_a_failed_rollout_counts_its_failing_sample_in_the_maxima():
    """An angle-limit failure reports max_abs_theta beyond the limit (the crossing sample),
    not the last sample inside it; a 10^5 N shock shows its size at once."""
    out = _json_run("--controller", "hnftsm", "--mass-scale", "40", "--T", "10")
    assert out["failed"] and out["failure_reason"] == "angle limit", out
    assert out["max_abs_theta"] > 1.0
    r = cli_here(
        "simulate", "--controller", "hnftsm", "--scenario", "shock", "--allow-implausible",
        "--set", "shock_amplitude=1e5", "--T", "6", "--json",
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    shocked = json.loads(r.stdout)
    assert shocked["failed"] and 5.0 < shocked["failure_time"] < 5.01
    assert shocked["max_abs_theta"] > 1.0


def test_allow_implausible_widens_to_the_allowed_range():
    out = _json_run("--controller", "hnftsm", "--mass-scale", "1000", "--allow-implausible")
    assert out["failed"] in (True, False)
    r = cli_here("simulate", "--mass-scale", "0", "--allow-implausible")
    assert_bad_input(r, "must be > 0")


def test_resume_on_another_sweep_advises_overwrite(tmp_path):
    run_sweep(design_from_dict(_small_dict()), tmp_path / "o", quiet=True)
    r = cli_here(
        "sweep", config(tmp_path, values="[0.5, 2.0]"), "--out", tmp_path / "o", "--resume"
    )
    assert_bad_input(r, "holds a different sweep")
    assert "--overwrite" in r.stderr


def test_summary_explains_missing_intervals_and_counts_elm_seeds_only_for_elm(tmp_path):
    run_sweep(design_from_dict(_small_dict()), tmp_path / "o", quiet=True)
    r = cli_here("summarize", tmp_path / "o")
    assert r.returncode == 0, r.stderr
    text = (tmp_path / "o" / "summary.md").read_text()
    assert "[n/a, n/a]" not in text
    if "[n/a]" in text:
        assert "An interval [n/a]: fewer than 6 rollouts survived" in text
    assert "ELM seeds per point" not in text and "one rollout per point" in text


def test_a_sweep_estimate_counts_compilation_and_padded_lane_blocks(tmp_path):
    """A tiny design still compiles and runs one lane block per device: the estimate says
    seconds, not "a second or less" (it said 2 s for runs of 22-28 s)."""
    r = cli_here("sweep", config(tmp_path), "--out", tmp_path / "o")
    assert r.returncode == 0, r.stderr
    line = next(x for x in r.stderr.splitlines() if x.startswith("sweep:"))
    seconds = float(re.search(r"about (\d+) s", line).group(1))
    assert seconds >= 3


def test_a_controller_whose_rollouts_all_failed_stays_in_the_ecdf_legend(monkeypatch):
    made = _figures_of(_rows(lambda m, a: True), DESIGN2, monkeypatch)
    labels = [t.get_text() for t in made["ecdf_rms_theta"].axes[0].get_legend().get_texts()]
    assert any(lab.startswith("hnftsm (all 15 failed") for lab in labels), labels


def test_pooled_axes_are_named_in_the_seed_spread_and_heatmap_titles(monkeypatch):
    df = _rows(lambda m, a: m >= 2.0)
    made = _figures_of(df, DESIGN2, monkeypatch)
    spread = made["elm_seed_spread_mass_scale"].axes[0]
    assert "shock_amplitude" in spread.get_title()  # the band pools the other axis
    assert "shock_amplitude" in spread.get_legend().get_texts()[0].get_text()


def test_a_response_plot_of_lqr_has_no_empty_sliding_panel_and_s_has_a_unit(tmp_path):
    import matplotlib.image

    for controller, panels in (("lqr", 3), ("hnftsm", 4)):
        png = tmp_path / f"{controller}.png"
        r = cli_here("simulate", "--controller", controller, "--T", "0.5", "--plot", png)
        assert r.returncode == 0, r.stderr
        h = matplotlib.image.imread(png).shape[0]
        assert abs(h / 120 - 2.6 * panels) < 0.5  # 2.6 in per panel at 120 dpi
    from ipcjax.figures.response import response_figure

    config, params = ipcjax.build("hnftsm", T=0.1)
    config = dataclasses.replace(config, record=True)
    tr = rollout(config, params, jax.random.key(0)).trajectory
    fig = response_figure(tr, "hnftsm", False, np.inf, "t", s_unit="m")
    assert "sliding variable S (m)" in [a.get_ylabel() for a in fig.axes]


def test_a_48_value_grid_is_neither_binned_nor_squeezed_into_4_cells(monkeypatch):
    """The failure-rate plot shows each of 48 grid values (it binned them into 12), the
    heatmap gives a grid axis up to 20 cells (it gave 4), with level, readable ticks."""
    masses = tuple(np.geomspace(0.25, 4.0, 48))
    made = _figures_of(_rows(lambda m, a: m >= 2.0, masses), DESIGN2, monkeypatch)
    rate = made["failure_rate_vs_mass_scale"].axes[0]
    assert "binned" not in rate.get_xlabel()
    assert max(len(line.get_xdata()) for line in rate.get_lines()) == 48
    heat = made["heatmap_mass_scale_shock_amplitude_hnftsm"].axes[0]
    assert heat.collections[0].get_array().shape == (3, 20)  # 3 amplitudes x 20 mass cells
    for tick in heat.get_xticklabels():
        assert tick.get_rotation() == 0 and tick.get_fontsize() >= 8


def test_the_loss_curve_labels_a_decade_above_losses_beyond_1(tmp_path, monkeypatch):
    """Losses up to 1.2: the axis reaches 10, so a labelled tick lies above the data."""
    import types

    import matplotlib.pyplot as plt

    from ipcjax.tuning import run as tuning_run
    from ipcjax.tuning.optimize import SearchResult, Step

    steps = tuple(Step(i, loss, np.nan, 8 * (i + 1), 0.1) for i, loss in enumerate([1.0, 1.2, 0.3]))
    searches = {"gradient (Adam)": SearchResult("g", np.zeros(1), 0.3, steps, 24, 0.3, 0)}
    cfg = types.SimpleNamespace(controller="hnftsm", train=types.SimpleNamespace(T=4.0))
    shown = {}
    monkeypatch.setattr(plt, "close", lambda fig: shown.setdefault("fig", fig))
    tuning_run._loss_figure(searches, cfg, 8, tmp_path)
    ax = shown["fig"].axes[0]
    top = ax.get_ylim()[1]
    assert top >= 10 and any(1.2 < t <= top for t in ax.get_yticks())


def test_an_interrupted_tune_says_what_to_type_and_leaves_no_empty_folder(tmp_path):
    out = tmp_path / "tuned"
    proc = subprocess.Popen(
        [sys.executable, "-m", "ipcjax", "tune", "--controller", "hnftsm", "--steps", "40",
         "--no-baselines", "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )  # fmt: skip
    first = proc.stdout.readline()  # "tuning hnftsm: ...": the folder exists, still empty
    assert first.startswith("tuning hnftsm"), first
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=scaled(120))
    assert proc.returncode == 143, err
    line = err.strip().splitlines()[-1]
    assert line.startswith("ipcjax: interrupted by SIGTERM: tuning stopped, nothing was saved")
    assert "run again: ipcjax tune --controller hnftsm" in line and "run_sweep" not in line
    assert not out.exists()


def test_a_design_file_can_widen_the_plausible_range():
    from ipcjax.sweep.engine import check_design

    raw = _small_dict(axes={"mass_scale": {"values": [1.0, 200.0]}})
    with pytest.raises(ValueError, match="axis mass_scale = 200: must be in \\[0.01, 100\\]"):
        design_from_dict(raw)
    assert check_design(design_from_dict({**raw, "allow_implausible": True})) == 2
