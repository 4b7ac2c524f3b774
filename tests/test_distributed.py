"""Sweeps past one machine: two processes on this machine (coordinator on 127.0.0.1) give
the single-process table bit for bit (issue 10)."""

import os
import socket
import subprocess
import sys

import pandas as pd
import pytest
from timeouts import scaled

from ipcjax.sweep.engine import read_rollouts

CONFIG = """
controllers = ["hnftsm", "elm-hnftsm"]
seeds = 3
T = 0.5
[axes.mass_scale]
values = [0.6, 1.0, 2.0, 3.0]
"""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _sweep(cfg, out, *extra, env=None):
    return [
        sys.executable,
        "-m",
        "ipcjax",
        "sweep",
        str(cfg),
        "--out",
        str(out),
        "--chunk-size",
        "4",
        "-q",
        *extra,
    ]


@pytest.mark.slow
def test_two_processes_on_localhost_equal_one(tmp_path):
    cfg = tmp_path / "d.toml"
    cfg.write_text(CONFIG)
    env = dict(os.environ, IPCJAX_CPU_DEVICES="1")
    port = _free_port()
    procs = [
        subprocess.Popen(
            _sweep(
                cfg,
                tmp_path / "two",
                "--distributed",
                "--coordinator",
                f"127.0.0.1:{port}",
                "--num-processes",
                "2",
                "--process-id",
                str(i),
            ),
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for i in range(2)
    ]
    outs = [p.communicate(timeout=scaled(600)) for p in procs]
    for p, (_, e) in zip(procs, outs, strict=True):
        assert p.returncode == 0, e[-2000:]
    assert "process 1: chunks written" in outs[1][0]
    two, meta = read_rollouts(tmp_path / "two")
    assert meta["versions"]["processes"] == 2
    one = subprocess.run(
        _sweep(cfg, tmp_path / "one"), capture_output=True, text=True, timeout=scaled(600)
    )
    assert one.returncode == 0, one.stderr
    pd.testing.assert_frame_equal(two, read_rollouts(tmp_path / "one")[0])
    # each process wrote its own share of the 1 + 3 = 4 chunks
    assert len(list((tmp_path / "two" / "chunks").glob("*.parquet"))) == 4


@pytest.mark.slow  # CI runs the slow tests; the default suite stays under 10 min
def test_distributed_options_are_checked(tmp_path):
    cfg = tmp_path / "d.toml"
    cfg.write_text(CONFIG)
    for extra, fragment in (
        (["--coordinator", "127.0.0.1:1"], "need --distributed"),
        (["--distributed", "--num-processes", "2"], "give all of --coordinator"),
        (
            [
                "--distributed",
                "--coordinator",
                "127.0.0.1:1",
                "--num-processes",
                "2",
                "--process-id",
                "5",
            ],
            "--process-id 5: must be in 0 ... 1",
        ),
    ):
        r = subprocess.run(
            _sweep(cfg, tmp_path / "x", *extra), capture_output=True, text=True, timeout=scaled(120)
        )
        assert r.returncode == 2 and fragment in r.stderr, r.stderr
        assert len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "x").exists()
