"""Every earlier number, bit for bit (issue 6: "must not change").

The reference files in ``tests/data/`` were written by the code before the issue-6
refactor (see ``tests/data/reference_platform.json`` for the commit, JAX version and CPU);
the sweep tables were regenerated once since, in issue 11, for a change in the last bits
that ``reference_platform.json`` ("regenerated") records and bounds.
A difference here means a change in what a rollout computes: if an issue allows it, say so
and regenerate with the commands in ``reference_platform.json``.
"""

import csv
import json
import math
import sys
from pathlib import Path

import pytest

DATA = Path(__file__).parent / "data"
sys.path.insert(0, str(DATA))
import reference_cases  # noqa: E402

PLATFORM = json.loads((DATA / "reference_platform.json").read_text())


def _parse(text: str):
    if text == "":
        return None
    if text in ("True", "False"):
        return text == "True"
    try:
        return float(text)
    except ValueError:
        return text


def _reference_rows():
    with open(DATA / "rollouts_before.csv", newline="") as f:
        return {row["case"]: row for row in csv.DictReader(f)}


def _same(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return a == b or (math.isnan(a) and math.isnan(b))
    return a == b


CASES = reference_cases.CASES + reference_cases.GAIN_CASES


def test_reference_cases_cover_every_controller_scenario_and_option():
    ids = [reference_cases.case_id(c) for c in CASES]
    assert len(set(ids)) == len(ids)
    assert set(_reference_rows()) == set(ids)
    assert {c["controller"] for c in CASES} == set(reference_cases.CONTROLLERS)
    keys = {k for c in CASES for k in c}
    for option in (
        "composition",
        "elm_law",
        "switching",
        "integrator",
        "substeps",
        "disturbance_channel",
        "controller_knows_plant",
        "dtype",
        "dt",
        "theta_fail",
        "x_fail",
        "n_hidden",
        "values",
    ):
        assert option in keys, option


def _fast(case) -> bool:
    """One rollout per controller and scenario, and the non-default gains, run by default;
    the whole matrix with --runslow."""
    return ("values" in case) or (
        set(case) == {"controller", "scenario", "seed", *reference_cases._BASE}
        and case["seed"] == 0
    )


@pytest.mark.parametrize(
    "case",
    [c if _fast(c) else pytest.param(c, marks=pytest.mark.slow) for c in CASES],
    ids=[reference_cases.case_id(c) for c in CASES],
)
def test_rollout_numbers_unchanged(case):
    expected = _reference_rows()[reference_cases.case_id(case)]
    got = reference_cases.compute(case)
    diffs = [
        f"{k}: {expected[k]} -> {got[k]!r}"
        for k in expected
        if k != "case" and not _same(_parse(expected[k]), got[k])
    ]
    assert not diffs, "; ".join(diffs)


# --- the studies' tables -------------------------------------------------------------------

ROOT = Path(__file__).parents[1]
METRICS = [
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
    "failure_reason",
]


def _assert_frames_equal_bitwise(new, old, keys, cols):
    import numpy as np

    merged = old.merge(new, on=keys, how="left", suffixes=("_old", "_new"), indicator=True)
    assert (merged["_merge"] == "both").all(), "rows missing from the new table"
    for c in cols:
        a, b = merged[f"{c}_old"].to_numpy(), merged[f"{c}_new"].to_numpy()
        if a.dtype.kind == "f":
            same = (a == b) | (np.isnan(a) & np.isnan(b.astype(float)))
        else:
            same = a == b
        assert same.all(), f"{c}: {int((~same).sum())} rows differ"


def test_mass_sweep_rollouts_unchanged_on_a_subset():
    """A sub-design of studies/mass_sweep.py: its rows equal the reference rows bit for bit
    (a rollout's numbers do not depend on the design around it)."""
    import numpy as np
    import pandas as pd

    from ipcjax.control import CONTROLLERS
    from ipcjax.sweep import Axis, SweepDesign, run_sweep

    old = pd.read_parquet(DATA / "mass_sweep_rollouts_before.parquet")
    grid = np.geomspace(0.25, 4.0, 16)
    picks = (grid[3], grid[12])
    design = SweepDesign(
        axes=(Axis("mass_scale", values=picks),), controllers=CONTROLLERS, seeds=3, T=10.0
    )
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        new = run_sweep(design, tmp, quiet=True)
    old = old[old.mass_scale.isin(picks) & (old.seed < 3)]
    assert len(old) == len(new) == 2 * (4 + 2 * 3)
    _assert_frames_equal_bitwise(new, old, ["controller", "mass_scale", "seed"], METRICS)


@pytest.mark.slow
def test_mass_sweep_study_unchanged(tmp_path):
    """``python studies/mass_sweep.py``: every rollout and every summary number."""
    import subprocess

    import pandas as pd

    out = tmp_path / "ms"
    r = subprocess.run(
        [sys.executable, str(ROOT / "studies" / "mass_sweep.py"), "-q", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert r.returncode == 0, r.stderr
    new = pd.read_parquet(out / "rollouts.parquet")
    old = pd.read_parquet(DATA / "mass_sweep_rollouts_before.parquet")
    assert len(new) == len(old)
    _assert_frames_equal_bitwise(new, old, ["controller", "mass_scale", "seed"], METRICS)
    new_s = pd.read_csv(out / "summary.csv")
    old_s = pd.read_csv(DATA / "mass_sweep_summary_before.csv")
    labels = ("controller", "composition", "elm_law", "switching")
    numeric = [c for c in old_s.columns if c not in labels]
    _assert_frames_equal_bitwise(new_s, old_s, ["controller"], numeric)


@pytest.mark.slow
def test_table3_study_unchanged(tmp_path):
    """``python studies/table3.py --seeds 200``: every cell of Table 3."""
    import subprocess

    import pandas as pd

    out = tmp_path / "t3"
    r = subprocess.run(
        [
            sys.executable,
            str(ROOT / "studies" / "table3.py"),
            "--seeds",
            "200",
            "--no-figures",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=1200,
    )
    assert r.returncode == 0, r.stderr
    new = pd.read_csv(out / "table3.csv")
    old = pd.read_csv(DATA / "table3_before.csv")
    old["elm_law"] = old.elm_law.where(old.elm_law != "n/a", None)  # "n/a" is gone (issue 6)
    for t in (new, old):
        t["elm_law"] = t.elm_law.fillna("-")
    keys = ["controller", "scenario", "composition", "elm_law"]
    assert len(new) == len(old)
    _assert_frames_equal_bitwise(new, old, keys, [c for c in old.columns if c not in keys])
