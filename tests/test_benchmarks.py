"""The benchmark scripts run (a tiny smoke size; no timing is asserted, ever)."""

import subprocess
import sys
from pathlib import Path

import pytest
from timeouts import scaled

ROOT = Path(__file__).parents[1]


@pytest.mark.heavy  # 1-2 min; not in CI (benchmarks are run by hand, with their baselines)
def test_throughput_smoke_run_checks_its_baselines_and_writes_its_table(tmp_path):
    out = tmp_path / "RESULTS.md"
    r = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "throughput.py"), "--smoke", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=scaled(900),
    )
    assert r.returncode == 0, r.stderr[-3000:]
    text = out.read_text()
    assert "## Smoke run" in text
    assert "Baselines checked against ipcjax first" in text
    assert "| elm-hnftsm | 64 |" in text and "| hnftsm | 64 |" in text
    assert "no recompilation" in text
    assert "a further structure" in text


@pytest.mark.heavy  # about 1 min; not in CI
def test_scale_smoke_run_measures_every_phase(tmp_path):
    out = tmp_path / "RESULTS.md"
    r = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "scale.py"), "--sizes", "100,1000"]
        + ["--out", str(out)],
        capture_output=True,
        text=True,
        timeout=scaled(900),
    )
    assert r.returncode == 0, r.stderr[-3000:]
    text = out.read_text()
    assert "## Scale on CPU" in text and "| 1,000 |" in text
    assert "Peak RSS grows by" in text


@pytest.mark.slow
def test_the_openturns_comparison_runs_where_openturns_is_installed():
    pytest.importorskip("openturns")  # a bench extra: CI's test install skips this
    r = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "reliability_openturns.py"), "--quick"],
        capture_output=True,
        text=True,
        timeout=scaled(600),
    )
    assert r.returncode == 0, r.stderr[-3000:]
    assert "ipcjax form" in r.stdout and "openturns subset" in r.stdout
