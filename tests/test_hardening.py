"""Bad and edge inputs, interrupts and internal errors, run as a user runs them: a
subprocess, its exit status, one line on stderr, no traceback, nothing left behind."""

import json
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import jax
import matplotlib
import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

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


def cli(*args, cwd=None, env=None):
    return subprocess.run(
        [sys.executable, "-m", "ipcjax", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=cwd,
        env=env,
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
]


@pytest.mark.parametrize("name,argv,fragment", PROBES, ids=[p[0] for p in PROBES])
def test_bad_input_is_one_line_exit_2_and_writes_nothing(tmp_path, name, argv, fragment):
    args = argv(tmp_path)
    before = set(tmp_path.rglob("*"))
    assert_bad_input(cli(*args, cwd=tmp_path), fragment, tmp_path, before)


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
    [(None, False, "not written by ipcjax"), ("rms_theta", True, "column 'rms_theta' is missing")],
)
def test_summarize_refuses_foreign_or_incomplete_tables(tmp_path, drop, meta, fragment):
    out = _parquet_without(tmp_path, drop, meta)
    before = set(tmp_path.rglob("*"))
    assert_bad_input(cli("summarize", out), fragment, tmp_path, before)


def test_summarize_of_a_damaged_file_names_it(tmp_path):
    (tmp_path / "x").mkdir()
    (tmp_path / "x" / "rollouts.parquet").write_bytes(b"junk")
    assert_bad_input(cli("summarize", tmp_path / "x"), "not a readable Parquet file")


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
    r = cli("sweep", cfg, "--out", tmp_path / "o")
    assert_bad_input(r, "1,500,000 rollouts", tmp_path, before)
    assert "--yes" in r.stderr


def test_the_rollout_count_and_an_estimate_come_before_the_run(tmp_path):
    r = cli("sweep", config(tmp_path), "--out", tmp_path / "o")
    assert r.returncode == 0, r.stderr
    assert "sweep: 1 rollouts x 50 samples" in r.stderr and "about" in r.stderr


def test_sobol_balance_warning_is_in_our_words(tmp_path):
    text = 'design = "sobol"\nn_points = 5\ncontrollers = ["hnftsm"]\nseeds = 1\nT = 0.01\n'
    text += "[axes.mass_scale]\nlow = 0.5\nhigh = 2\n"
    r = cli("sweep", config(tmp_path, text=text), "--out", tmp_path / "o", "-q")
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
        timeout=300,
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
    bare = cli()
    assert bare.returncode == 2 and "usage: ipcjax" in bare.stderr and "simulate" in bare.stderr
    sweep_help = cli("sweep", "--help").stdout
    assert "(default: devices x lane width" in sweep_help and "--overwrite" in sweep_help
    assert "``" not in cli("--help").stdout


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


def _rows(failed_where):
    """A small two-axis table: hnftsm fails where ``failed_where(mass, amp)``, ELM never."""
    rows = []
    for c, seeds in (("hnftsm", [0]), ("elm-hnftsm", [0, 1])):
        for m in (0.25, 0.5, 1.0, 2.0, 4.0):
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
    assert ax.get_legend().get_bbox_to_anchor().x0 > ax.get_window_extent().x1 - 1  # outside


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
