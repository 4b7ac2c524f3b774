"""Memory, not time: summarising a million rollouts stays within a stated peak RSS, and the
streamed final table equals the chunks put together."""

import json

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from inprocess import run_python

from ipcjax.sim.metrics import metric_names
from ipcjax.sweep.design import design_from_dict
from ipcjax.sweep.engine import run_sweep
from ipcjax.sweep.stats import median_ci

PEAK_RSS_LIMIT = 1.5 * 2**30  # bytes: a summary of 10^6 rollouts, figures included
N_ROWS = 1_000_000


def _synthetic_rollouts(folder, n=N_ROWS):
    """A rollouts table as a sweep of ELM-HNFTSM over 8 mass scales writes it, with random
    metrics (2 % failures, some unsettled) and ipcjax metadata."""
    design = design_from_dict(
        {
            "controllers": ["elm-hnftsm"],
            "seeds": n // 8,
            "T": 1.0,
            "axes": {"mass_scale": {"values": [0.25, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0, 4.0]}},
        }
    )
    rng = np.random.default_rng(0)
    failed = rng.random(n) < 0.02
    cols = {
        "rollout": np.arange(n),
        "controller": np.array(["elm-hnftsm"] * n, dtype=object),
        "composition": np.array(["hierarchical"] * n, dtype=object),
        "elm_law": np.array(["lyapunov"] * n, dtype=object),
        "switching": np.array(["sat"] * n, dtype=object),
        "n_hidden": np.full(n, 20),
        "point": np.arange(n) // (n // 8),
        "mass_scale": np.repeat([0.25, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0, 4.0], n // 8),
        "seed": np.tile(np.arange(n // 8), 8),
    }
    for name in metric_names():
        cols[name] = rng.lognormal(-4, 0.3, n)
    cols["failed"] = failed
    cols["failure_time"] = np.where(failed, rng.random(n), np.nan)
    cols["failure_reason"] = np.where(failed, "angle limit", "none").astype(object)
    cols["settling_time_theta"] = np.where(rng.random(n) < 0.1, np.nan, rng.random(n))
    table = pa.Table.from_pandas(pd.DataFrame(cols), preserve_index=False)
    meta = {"design": design.to_dict(), "versions": {"devices": 1, "platform": "cpu"}}
    table = table.replace_schema_metadata(
        {**table.schema.metadata, b"ipcjax": json.dumps(meta).encode()}
    )
    folder.mkdir(parents=True, exist_ok=True)
    pq.write_table(table, folder / "rollouts.parquet", row_group_size=65_536)


@pytest.mark.slow
def test_summarizing_a_million_rollouts_stays_under_the_memory_limit(tmp_path):
    _synthetic_rollouts(tmp_path / "sweep")
    # VmHWM is this process's own high-water mark; ru_maxrss would report the parent's
    # (pytest's) peak, which a child inherits across fork on Linux
    code = (
        "import sys\nfrom ipcjax.cli import main\n"
        "status = main(['summarize', sys.argv[1]])\n"
        "hwm = [l for l in open('/proc/self/status') if l.startswith('VmHWM')][0]\n"
        "print('PEAK', int(hwm.split()[1]) * 1024)\n"
        "sys.exit(status)\n"
    )
    r = run_python(code, tmp_path / "sweep", timeout=600)
    assert r.returncode == 0, r.stderr
    peak = int(r.stdout.split("PEAK ")[1].split()[0])
    assert peak < PEAK_RSS_LIMIT, f"peak RSS {peak / 2**30:.2f} GiB"
    summary = pd.read_csv(tmp_path / "sweep" / "summary.csv")
    assert summary.n_rollouts.item() == N_ROWS  # every row counted, failures included
    assert (
        summary.n_failed.item()
        == pq.read_table(tmp_path / "sweep" / "rollouts.parquet", columns=["failed"])
        .column("failed")
        .to_numpy()
        .sum()
    )


def test_the_median_interval_is_the_order_statistic_interval():
    # n = 10: the distribution-free 95 % interval of the median is (x_(2), x_(9)) (coverage
    # 1 - 2 P(Bin(10, 1/2) <= 1) = 97.9 %; (x_(3), x_(8)) would cover only 89 %)
    x = np.random.default_rng(1).permutation(np.arange(1.0, 11.0))
    assert median_ci(x) == (2.0, 9.0)
    # too few values to reach 95 %: no interval rather than a wrong one
    assert all(np.isnan(median_ci([1.0, 2.0, 3.0])))
    # coverage over many samples is at least the level
    rng = np.random.default_rng(2)
    hits = [lo <= 0.0 <= hi for lo, hi in (median_ci(rng.normal(size=25)) for _ in range(400))]
    assert np.mean(hits) >= 0.93


@pytest.mark.slow  # CI runs the slow tests; the default suite stays under 10 min
def test_the_streamed_table_equals_the_chunks_put_together(tmp_path):
    design = design_from_dict(
        {
            "controllers": ["hnftsm", "elm-hnftsm", "lqr"],
            "seeds": 2,
            "T": 0.05,
            "axes": {"mass_scale": {"values": [0.5, 1.0, 2.0]}},
        }
    )
    df = run_sweep(design, tmp_path / "o", chunk_size=2, quiet=True)
    chunks = sorted((tmp_path / "o" / "chunks").glob("*.parquet"))
    together = pd.concat([pq.read_table(c).to_pandas() for c in chunks], ignore_index=True)
    together = pa.Table.from_pandas(together, preserve_index=False).to_pandas()
    pd.testing.assert_frame_equal(df, together.sort_values("rollout", ignore_index=True))
    assert pq.ParquetFile(tmp_path / "o" / "rollouts.parquet").num_row_groups == len(chunks)
