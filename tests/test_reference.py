"""Regression check: today's numbers against the tables in ``tests/data/``, within stated
tolerances.

Exact means agreeing with an independent reference within a stated tolerance
(``tests/test_reference_loop.py`` checks every controller and scenario against an
independent NumPy loop). These tables guard against a *change of behaviour*: a metric that
moves beyond its tolerance below, a failure flag or reason that changes, or a failure or
settling time that moves by a sample. Changing a rounding (a faster formula, another XLA)
moves the continuous metrics by far less than their tolerance. Where the tables were
written on this very platform (``reference_platform.json``: JAX, jaxlib, CPU, Python), the
rollouts must also agree bit for bit; elsewhere that check is skipped, never the
tolerance one. To rewrite the tables when an issue allows a number to change, run the
commands in ``reference_platform.json`` and record what changed there.
"""

import csv
import json
import math
import platform
import sys
from pathlib import Path

import jax
import jaxlib
import pytest
from timeouts import scaled

from ipcjax.sim import compile_options

DATA = Path(__file__).parent / "data"
sys.path.insert(0, str(DATA))
import reference_cases  # noqa: E402

PLATFORM = json.loads((DATA / "reference_platform.json").read_text())


def _cpu() -> str:
    """The CPU's model name and, where known, its widest vector instructions
    (:func:`ipcjax.sim.compile_options.cpu`)."""
    name, isa = compile_options.cpu()
    return name if isa is None else f"{name} ({isa})"


HERE = {
    "jax": jax.__version__,
    "jaxlib": jaxlib.__version__,
    "cpu": _cpu(),
    "python": platform.python_version(),
}
SAME_PLATFORM = all(PLATFORM.get(k) == v for k, v in HERE.items())
bit_for_bit = pytest.mark.skipif(
    not SAME_PLATFORM, reason="tables written on another platform: tolerance check only"
)

# Relative tolerance of every continuous metric: how far it may move when only the rounding
# changes. Measured at the last rewrites of the tables (reference_platform.json): with the
# boundary layer (sat switching) in float64 the largest change of any cell was 7e-14; with
# sign switching, which turns a last-bit difference into another switching sequence, 2e-7
# in 2 s; in float32, 1.8e-6 (chattering_smooth of the ELM case: a sum of |du|). On another
# CPU (the tables' Intel Xeon against an AMD EPYC, where XLA compiles for other vector
# units): float64 1.4e-13, sign switching 2.4e-14, float32 1.04e-5 (LQR's max_abs_x, whose
# float32 value is itself 2.3e-3 away from float64: its gain comes from a float32 Riccati
# solve). The tolerances leave a factor of 10 or more above that and still catch any change
# of the model (a wrong gain moves these metrics by 1e-3 or more).
RTOL = 1e-9
RTOL_SIGN = 1e-5  # sign switching
RTOL_FLOAT32 = 1e-4
CONTINUOUS = (
    "rms_x",
    "rms_theta",
    "control_energy",
    "max_abs_u",
    "max_abs_theta",
    "max_abs_x",
    "estimation_rms",
    "chattering",
    "soft_max_abs_theta",
    "failure_barrier",
    "chattering_smooth",
    "settling_surrogate_theta",
)
EXACT = ("failed", "failure_reason")  # a change here is a change of behaviour
SAMPLE_TIMES = ("settling_time_x", "settling_time_theta", "failure_time")  # within a sample


def rtol_for(case: dict) -> float:
    if case.get("dtype") == "float32":
        return RTOL_FLOAT32
    return RTOL_SIGN if case.get("switching") == "sign" else RTOL


def agree(metric: str, old, new, dt: float, rtol: float = RTOL) -> bool:
    """Whether ``new`` is within ``metric``'s tolerance of ``old`` (None / nan: missing)."""
    missing = [v is None or (isinstance(v, float) and math.isnan(v)) for v in (old, new)]
    if any(missing):
        return all(missing)
    if metric in EXACT or not isinstance(old, float):
        return old == new
    if metric in SAMPLE_TIMES:
        return abs(new - old) <= dt * (1 + 1e-9)
    return abs(new - old) <= rtol * abs(old)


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


def _slow_or_heavy(case):
    """The rest of the matrix: each variant's ELM-HNFTSM case with the slow tests (CI), its
    other controllers with the heavy ones."""
    return pytest.mark.slow if case["controller"] == "elm-hnftsm" else pytest.mark.heavy


@pytest.mark.parametrize(
    "case",
    [c if _fast(c) else pytest.param(c, marks=_slow_or_heavy(c)) for c in CASES],
    ids=[reference_cases.case_id(c) for c in CASES],
)
def test_rollout_numbers_within_tolerance(case):
    expected = _reference_rows()[reference_cases.case_id(case)]
    got = reference_cases.compute(case)
    dt = case.get("dt", 1e-3)
    diffs = [
        f"{k}: {expected[k]} -> {got[k]!r}"
        for k in expected
        if k != "case"
        and not agree(k.split(".", 1)[1], _parse(expected[k]), got[k], dt, rtol_for(case))
    ]
    assert not diffs, "; ".join(diffs)


@pytest.mark.slow
@bit_for_bit
def test_rollout_numbers_bit_for_bit_on_the_tables_platform():
    """On the platform that wrote them, the fast cases reproduce every bit."""
    rows = _reference_rows()
    for case in (c for c in CASES if _fast(c)):
        got = reference_cases.compute(case)
        for k, text in rows[reference_cases.case_id(case)].items():
            if k == "case":
                continue
            old, new = _parse(text), got[k]
            same = old == new or (
                isinstance(old, float) and isinstance(new, float) and math.isnan(old)
            )
            assert same or (old is None and new is None), f"{case}: {k}: {old!r} -> {new!r}"


def test_tolerances_catch_a_change_of_behaviour():
    """The check fails for what it must catch: a moved RMS, a flipped flag, a time off by
    two samples; and passes rounding."""
    assert agree("rms_theta", 0.01, 0.01 * (1 + 1e-12), 1e-3)
    assert not agree("rms_theta", 0.01, 0.01 * (1 + 1e-6), 1e-3)
    assert not agree("failed", False, True, 1e-3)
    assert not agree("failure_reason", "angle limit", "non-finite state", 1e-3)
    assert agree("failure_time", 5.001, 5.002, 1e-3)
    assert not agree("failure_time", 5.001, 5.003, 1e-3)
    assert not agree("settling_time_theta", 2.5, None, 1e-3)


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


def _column_rule(column: str):
    """``("rtol", r)``, ``("sample", None)`` or ``("exact", None)`` for a table column: a
    metric's own rule, and for a statistic of a metric (``rms_theta_median``) the metric's."""
    metric = max(
        (m for m in (*CONTINUOUS, *SAMPLE_TIMES) if column.startswith(m)), key=len, default=""
    )
    if metric in CONTINUOUS:
        return "rtol", RTOL
    if metric in SAMPLE_TIMES:
        return "sample", None
    return "exact", None  # counts, flags, reasons, failure rates, the paper's numbers


def _assert_frames_agree(new, old, keys, cols, dt=1e-3):
    """Every row of ``old`` in ``new``, each column within its tolerance. Rows are matched
    by ``keys``; a float key (a mass scale) needs only agree to 1e-15 relative: NumPy's
    ``geomspace`` rounds one of the mass sweep's 16 grid values one ulp differently on an
    AMD EPYC than on the Intel Xeon that wrote the tables (its vectorised ``pow``)."""
    import numpy as np

    exact = [k for k in keys if old[k].dtype.kind != "f"]
    approx = [k for k in keys if old[k].dtype.kind == "f"]
    new = new.copy()
    for k in approx:  # each new value replaced by the old one it is within 1e-15 of
        grid = np.unique(old[k].to_numpy())
        v = new[k].to_numpy()
        i = np.clip(np.searchsorted(grid, v), 1, len(grid) - 1)
        near = np.where(np.abs(grid[i - 1] - v) <= np.abs(grid[i] - v), grid[i - 1], grid[i])
        close = np.abs(near - v) <= 1e-15 * np.abs(v)
        new[k] = np.where(close, near, v)
    merged = old.merge(
        new, on=exact + approx, how="left", suffixes=("_old", "_new"), indicator=True
    )
    assert (merged["_merge"] == "both").all(), "rows missing from the new table"
    for c in cols:
        a, b = merged[f"{c}_old"].to_numpy(), merged[f"{c}_new"].to_numpy()
        rule, rtol = _column_rule(c)
        if a.dtype.kind != "f":
            same = a == b
        else:
            b = b.astype(float)
            both_nan = np.isnan(a) & np.isnan(b)
            if rule == "rtol":
                same = (np.abs(a - b) <= rtol * np.abs(a)) | both_nan
            elif rule == "sample":
                same = (np.abs(a - b) <= dt * (1 + 1e-9)) | both_nan
            else:
                same = (a == b) | both_nan
        assert same.all(), f"{c}: {int((~same).sum())} rows differ"


@pytest.mark.heavy  # not in CI: test_mass_sweep_study_agrees (CI) checks every row
def test_mass_sweep_rollouts_agree_on_a_subset():
    """A sub-design of studies/mass_sweep.py: its rows agree with the reference rows (a
    rollout's numbers do not depend on the design around it)."""
    import numpy as np
    import pandas as pd

    from ipcjax.control import CONTROLLERS
    from ipcjax.sweep import Axis, SweepDesign, run_sweep

    old = pd.read_parquet(DATA / "mass_sweep_rollouts_before.parquet")
    grid = np.unique(old.mass_scale.to_numpy())  # the study's geometric grid of 16
    picks = (float(grid[3]), float(grid[12]))
    design = SweepDesign(
        axes=(Axis("mass_scale", values=picks),), controllers=CONTROLLERS, seeds=3, T=10.0
    )
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        new = run_sweep(design, tmp, quiet=True)
    old = old[old.mass_scale.isin(picks) & (old.seed < 3)]
    assert len(old) == len(new) == 2 * (4 + 2 * 3)
    _assert_frames_agree(new, old, ["controller", "mass_scale", "seed"], METRICS)


@pytest.mark.slow
def test_mass_sweep_study_agrees(tmp_path):
    """``python studies/mass_sweep.py``: every rollout and every summary number."""
    import subprocess

    import pandas as pd

    out = tmp_path / "ms"
    r = subprocess.run(
        [sys.executable, str(ROOT / "studies" / "mass_sweep.py"), "-q", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=scaled(900),
    )
    assert r.returncode == 0, r.stderr
    new = pd.read_parquet(out / "rollouts.parquet")
    old = pd.read_parquet(DATA / "mass_sweep_rollouts_before.parquet")
    assert len(new) == len(old)
    _assert_frames_agree(new, old, ["controller", "mass_scale", "seed"], METRICS)
    new_s = pd.read_csv(out / "summary.csv")
    old_s = pd.read_csv(DATA / "mass_sweep_summary_before.csv")
    labels = ("controller", "composition", "elm_law", "switching")
    numeric = [c for c in old_s.columns if c not in labels]
    _assert_frames_agree(new_s, old_s, ["controller"], numeric)


@pytest.mark.heavy  # 1-2 min; not in CI: notebooks/reproduce_paper.ipynb (CI) runs the study small
def test_table3_study_agrees(tmp_path):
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
        timeout=scaled(1200),
    )
    assert r.returncode == 0, r.stderr
    new = pd.read_csv(out / "table3.csv")
    old = pd.read_csv(DATA / "table3_before.csv")
    old["elm_law"] = old.elm_law.where(old.elm_law != "n/a", None)  # "n/a" is gone (issue 6)
    for t in (new, old):
        t["elm_law"] = t.elm_law.fillna("-")
    keys = ["controller", "scenario", "composition", "elm_law"]
    assert len(new) == len(old)
    _assert_frames_agree(new, old, keys, [c for c in old.columns if c not in keys])
