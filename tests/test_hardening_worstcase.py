"""Issue 36, worst case, boundary, tuning, sensitivity and signals: every count has a
limit checked before any work, every bad input is one line, every signal ends the run
within seconds in every phase."""

import signal
import subprocess
import sys
import time
import types

import matplotlib
import numpy as np
import pytest
from inprocess import cli_here
from timeouts import scaled

from ipcjax.errors import BadInput
from ipcjax.sensitivity import Input
from ipcjax.worstcase import Box

matplotlib.use("Agg")

BOX = "[mass_scale]\nlow = 0.5\nhigh = 2.0\nlog = true\n"


def _no_work(*args, **kwargs):
    raise AssertionError("work started before the counts were checked")


# ---- item 9 and 10: every count has a declared limit, checked before any work -----------


@pytest.mark.parametrize(
    "flag, value, what",
    [
        ("--rays", "100000000", "rays"),
        ("--rays", "0", "rays"),
        ("--seeds", "100000000", "seeds"),
    ],
)
def test_boundary_counts_beyond_their_limit_exit_2_before_any_work(monkeypatch, flag, value, what):
    monkeypatch.setattr("ipcjax.worstcase.run.run_boundary", _no_work)
    args = ["boundary", "--controller", "lqr", "--param", "mass_scale", "--T", "0.1"]
    if flag == "--rays":
        args += ["--param2", "shock_amplitude"]
    r = cli_here(*args, flag, value)
    assert r.returncode == 2, r.stderr
    (line,) = r.stderr.strip().splitlines()
    assert f"argument {flag}" in line and "10,000" in line and "Traceback" not in r.stderr


@pytest.mark.parametrize(
    "flags, words",
    [
        (["--starts", "100000000"], "starts"),
        (["--steps", "1000000000"], "steps"),
        (["--seeds", "100000"], "seeds"),
        (["--grad-cost", "100000"], "grad-cost"),
        # each count inside its range, their product (the rollouts counted) beyond it
        (["--starts", "10000", "--steps", "1000"], "(steps + 1) x starts x grad_cost"),
    ],
)
def test_worst_case_counts_beyond_their_limit_exit_2_before_any_work(
    tmp_path, monkeypatch, flags, words
):
    monkeypatch.setattr("ipcjax.worstcase.run.compare_searches", _no_work)
    box = tmp_path / "box.toml"
    box.write_text(BOX)
    r = cli_here("worst-case", "--controller", "lqr", "--box", box, "--T", "0.1", *flags)
    assert r.returncode == 2, r.stderr
    (line,) = r.stderr.strip().splitlines()
    assert words in line and "Traceback" not in r.stderr


def test_the_python_functions_check_their_counts_before_any_work(monkeypatch):
    from ipcjax.worstcase import boundary, run, search

    monkeypatch.setattr(search, "evaluate_points", _no_work)
    monkeypatch.setattr(boundary, "evaluate_points", _no_work)
    monkeypatch.setattr(search, "ascend", _no_work)
    box = Box((Input("mass_scale", 0.5, 2.0, log=True),))
    x, y = Input("mass_scale", 0.5, 2.0, log=True), Input("shock_amplitude", 0.0, 10.0)
    cases = [
        (lambda: search.gradient_search("lqr", box, starts=10**8), "starts = 100,000,000"),
        (lambda: search.gradient_search("lqr", box, steps=0), "steps = 0"),
        (lambda: search.gradient_search("lqr", box, seed=-1), "seed = -1"),
        (lambda: search.gradient_search("lqr", box, learning_rate=np.nan), "learning_rate"),
        (lambda: search.monte_carlo("lqr", box, rollouts=10**9), "rollouts = 1,000,000,000"),
        (lambda: search.monte_carlo("lqr", box, rollouts=8, seed=1e30), "seed = 1e+30"),
        (lambda: run.compare_searches("lqr", box, seeds=range(10**5)), "search seeds"),
        (lambda: run.compare_searches("lqr", box, seeds=5), "sequence of seeds"),
        (lambda: run.compare_searches("lqr", box, seeds=[0, 0]), "appear once"),
        (lambda: boundary.boundary_curve("lqr", x, y, rays=10**8), "rays = 100,000,000"),
        (lambda: boundary.boundary_curve("lqr", x, y, grid=1), "grid = 1"),
        (lambda: boundary.critical_values("lqr", "mass_scale", 0.5, 4, seeds=10**8), "seeds"),
        (lambda: boundary.critical_values("lqr", "mass_scale", 0.5, 4, grid=10**7), "grid"),
        (lambda: run.run_boundary("lqr", x, y, seeds=3), "one seed"),
    ]
    for call, words in cases:
        with pytest.raises(BadInput, match=None) as info:
            call()
        assert words in str(info.value), (words, str(info.value))
        assert "\n" not in str(info.value)


def test_a_bisection_tolerance_below_float64_precision_is_refused_and_the_loop_ends():
    """A relative tolerance of 1e-300 never holds once the bracket is one float apart: the
    bisection looped for ever. It is refused, and the loop has the declared limit."""
    from ipcjax.counts import COUNTS
    from ipcjax.worstcase import boundary

    with pytest.raises(BadInput, match=r"tolerance = 1e-300: must be a relative width"):
        boundary.critical_values("lqr", "mass_scale", 0.5, 4.0, tolerance=1e-300)
    r = cli_here("boundary", "--controller", "lqr", "--param", "mass_scale", "--tolerance", "0")
    assert r.returncode == 2 and "--tolerance = 0" in r.stderr, r.stderr

    calls = []

    def fails_above_1(mid, todo):
        calls.append(1)
        return mid > 1.0

    lo, hi, n = boundary._bisect(
        fails_above_1, np.array([0.5]), np.array([2.0]), False, 1e-300, np.array([True])
    )
    assert n == len(calls) == COUNTS["bisections"].maximum
    assert lo[0] <= 1.0 < hi[0] and hi[0] - lo[0] <= 4 * np.spacing(1.0)


def test_options_that_do_not_apply_to_a_boundary_are_refused():
    base = ["boundary", "--controller", "lqr", "--param", "mass_scale", "--T", "0.1"]
    for extra, words in (
        (["--rays", "4"], "--rays needs --param2"),
        (["--param2", "shock_amplitude", "--seeds", "4"], "--seeds: applies to one parameter"),
        (["--param2", "shock_amplitude", "--direction", "down"], "--direction: applies"),
    ):
        r = cli_here(*base, *extra)
        assert r.returncode == 2, r.stderr
        assert words in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_tuning_counts_have_limits_checked_before_any_work(tmp_path, monkeypatch):
    from ipcjax.tuning import run as tuning_run
    from ipcjax.tuning.config import default_config

    r = cli_here("tune", "--controller", "hnftsm", "--steps", "1000000000", "--out", tmp_path)
    assert r.returncode == 2 and "argument --steps" in r.stderr and "100,000" in r.stderr
    with pytest.raises(BadInput, match="steps = 1,000,000,000: must be in 1 ... 100,000"):
        default_config("hnftsm", steps=10**9)
    with pytest.raises(BadInput, match="search_seed = -1"):
        default_config("hnftsm", search_seed=-1)
    # each count in range, the rollouts they make beyond the budget: refused before the
    # objective is compiled and before the folder is made
    monkeypatch.setattr(tuning_run, "Objective", _no_work)
    cfg = default_config("hnftsm", steps=100_000)
    with pytest.raises(BadInput, match=r"\(steps \+ 1\) x training rollouts"):
        tuning_run.run_tuning(cfg, tmp_path / "t")
    assert not (tmp_path / "t").exists()


# ---- item 22: the tuning file names the bad key ---------------------------------------


@pytest.mark.parametrize(
    "text, words",
    [
        ("[weights]\nnonsense = 1\n", "unknown weight 'nonsense': allowed are theta, x,"),
        ("weights = 3\n", "weights = 3: must be a table of theta"),
        ("[weights]\nmetrics = [1, 2]\n", "weights.metrics = [1, 2]: must be a table"),
        ("[weights.metrics]\nnonsense = 1\n", "nonsense"),
        ("[weights]\ntheta = -1\n", "weights.theta = -1"),
        ("[weights]\ntheta = 0\nx = 0\nenergy = 0\nchattering = 0\nbarrier = 0\nfailure = 0\n",
         "weights: all zero"),
        ("steps = 0\n", "steps = 0"),
        ("steps = 1e9\n", "steps = 1,000,000,000"),
        ("steps = true\n", "steps = True"),
        ("baselines = 1\n", "baselines = 1: must be true or false"),
        ("search_seed = -1\n", "search_seed = -1"),
        ("cvar_level = nan\n", "cvar_level = nan"),
        ("learning_rate = inf\n", "learning_rate = inf"),
        ("nonsense = 1\n", "unknown key 'nonsense'"),
        ('free = ["k9"]\n', "k9"),
        ("[bounds]\nk1 = [2, 1]\n", "k1"),
        ("[bounds]\nk1 = [nan, 1]\n", "k1"),
        ("[train]\nnonsense = 1\n", "train: "),
        ("heldout = 1\n", "heldout"),
        ("[heldout.a]\nT = -1\n", "heldout.a"),
        ("[[weights]]\n", "weights"),
        ("steps = [\n", "TOML"),
    ],
)  # fmt: skip
def test_every_bad_key_of_a_tuning_file_is_named_in_one_line(tmp_path, text, words):
    cfg = tmp_path / "tune.toml"
    cfg.write_text('controller = "hnftsm"\n' + text)
    r = cli_here("tune", "--config", cfg, "--out", tmp_path / "o")
    assert r.returncode == 2, (text, r.stderr)
    (line,) = r.stderr.strip().splitlines()
    assert words in line and "Traceback" not in r.stderr, (text, line)
    assert not (tmp_path / "o").exists()


# ---- item 32: the loss curve reads at a glance over any range --------------------------


def _labels(ax) -> list[str]:
    ax.figure.canvas.draw()
    lo, hi = ax.get_ylim()
    return [t.get_text() for t in ax.yaxis.get_ticklabels() if t.get_text() and lo <= t._y <= hi]


@pytest.mark.parametrize("spread", [1e-3, 1e-5])
def test_a_loss_curve_over_a_narrow_range_has_plain_distinct_ticks(tmp_path, monkeypatch, spread):
    """A run that lowers the objective by 0.1 % (or 0.001 %): the log axis labelled it
    "9.999x10^-1" on every tick. Now the change from the start, in %, in plain numbers."""
    import matplotlib.pyplot as plt

    from ipcjax.figures.ticks import overlapping_ticklabels
    from ipcjax.tuning import run as tuning_run
    from ipcjax.tuning.optimize import SearchResult, Step

    losses = 1.0 - spread * (1 - np.exp(-np.arange(20) / 4))
    steps = tuple(Step(i, v, 0.1, 8 * (i + 1), 0.1) for i, v in enumerate(losses))
    searches = {"gradient (Adam)": SearchResult("g", np.zeros(1), losses[-1], steps, 160, 1, 0)}
    cfg = types.SimpleNamespace(controller="hnftsm", train=types.SimpleNamespace(T=4.0))
    shown = {}
    monkeypatch.setattr(plt, "close", lambda fig: shown.setdefault("fig", fig))
    tuning_run._loss_figure(searches, cfg, 8, tmp_path)
    ax = shown["fig"].axes[0]
    labels = _labels(ax)
    assert len(labels) >= 3 and len(set(labels)) == len(labels), labels
    values = [float(t.replace("\u2212", "-")) for t in labels]  # plain numbers, no x10^n
    assert "%" in ax.get_ylabel()
    # the labels span the drawn change: from the start (0 %) to the best (-100 x spread %)
    assert min(values) <= -100 * spread * 0.5 and max(values) >= -100 * spread * 0.1
    assert not overlapping_ticklabels(ax, "y")
    assert (tmp_path / "loss_curve.png").stat().st_size > 0


def test_a_wide_loss_curve_stays_on_a_log_axis_with_plain_labels(tmp_path, monkeypatch):
    import matplotlib.pyplot as plt

    from ipcjax.tuning import run as tuning_run
    from ipcjax.tuning.optimize import SearchResult, Step

    losses = [1.0, 3.0, 0.2, 0.05, 0.01]
    steps = tuple(Step(i, v, 0.1, 8 * (i + 1), 0.1) for i, v in enumerate(losses))
    searches = {"random search": SearchResult("r", np.zeros(1), 0.01, steps, 40, 1, 0)}
    cfg = types.SimpleNamespace(controller="hnftsm", train=types.SimpleNamespace(T=4.0))
    shown = {}
    monkeypatch.setattr(plt, "close", lambda fig: shown.setdefault("fig", fig))
    tuning_run._loss_figure(searches, cfg, 8, tmp_path)
    ax = shown["fig"].axes[0]
    assert ax.get_yscale() == "log"
    labels = _labels(ax)
    assert "10" in labels and "1" in labels and "0.01" in labels, labels
    assert not any("e" in t or "times" in t for t in labels), labels


# ---- item 25: a signal in any phase ends the run within seconds --------------------------


def _signal_when(proc, marker: str | None, delay: float, log) -> float:
    """Send SIGTERM ``delay`` s after ``marker`` appears on the process's stderr (or after
    its start): the time it was sent."""
    deadline = time.monotonic() + scaled(120)
    while marker is not None:
        assert proc.poll() is None, log.read_text()
        if marker in log.read_text():
            break
        assert time.monotonic() < deadline, log.read_text()
        time.sleep(0.05)
    time.sleep(delay)
    sent = time.monotonic()
    proc.send_signal(signal.SIGTERM)
    return sent


def _run_and_signal(args, tmp_path, marker, delay):
    log = tmp_path / "stderr.txt"
    with log.open("w") as err:
        proc = subprocess.Popen(
            [sys.executable, "-m", "ipcjax", *map(str, args)], stdout=subprocess.DEVNULL,
            stderr=err,
        )  # fmt: skip
        try:
            sent = _signal_when(proc, marker, delay, log)
            status = proc.wait(timeout=scaled(120))
            took = time.monotonic() - sent
        finally:
            proc.kill()
    return status, took, log.read_text()


def test_sigterm_while_a_sweep_compiles_ends_it_within_seconds(tmp_path):
    """The signal lands while XLA compiles the sweep's program (a C++ call: Python's
    handler waits for it). It took the rest of the compilation plus the chunk's grace,
    7 s and more; the watchdog ends it within STUCK_S, or, where the compilation ended
    first, within the chunk's grace, with the sweep's own message."""
    cfg = tmp_path / "s.toml"
    cfg.write_text(
        'controllers = ["hnftsm"]\nseeds = 1\nT = 2000\n'
        "[axes.mass_scale]\nlow = 0.5\nhigh = 2\nnum = 64\n"
    )
    status, took, text = _run_and_signal(
        ["sweep", cfg, "--out", tmp_path / "o", "--yes"], tmp_path, "sweep: 64 rollouts", 0.2
    )
    assert status == 143, text
    # the watchdog's STUCK_S (1.5 s), or a finished compilation's chunk grace, GRACE_S (3 s)
    assert took < scaled(5.5), (took, text)
    last = text.strip().splitlines()[-1]
    assert last.startswith("ipcjax: interrupted by SIGTERM: 0 of 64 rollouts saved"), text
    assert "Traceback" not in text
    assert not list((tmp_path / "o" / "chunks").glob("*.parquet"))


# A C call the signal cannot interrupt, standing for XLA compiling or a batch computing:
# a pthread mutex locked again by its owner blocks for ever (it returns no EINTR), with the
# GIL released as ctypes does for every call.
STUCK = """\
import ctypes
_libc = ctypes.CDLL(None)
_mutex = ctypes.create_string_buffer(64)  # zeroed: PTHREAD_MUTEX_INITIALIZER (glibc)
_libc.pthread_mutex_lock(_mutex)

def stuck(*args, **kw):
    import sys
    print("stuck in C", file=sys.stderr, flush=True)
    _libc.pthread_mutex_lock(_mutex)
"""


def _stuck_run(tmp_path, driver: str, args) -> tuple[int, float, str]:
    path = tmp_path / "driver.py"
    path.write_text(STUCK + driver)
    log = tmp_path / "stderr.txt"
    with log.open("w") as err:
        proc = subprocess.Popen(
            [sys.executable, path, *map(str, args)], stdout=subprocess.DEVNULL, stderr=err
        )
        try:
            sent = _signal_when(proc, "stuck in C", 0.2, log)
            status = proc.wait(timeout=scaled(60))  # for ever, where nothing acts on it
            took = time.monotonic() - sent
        finally:
            proc.kill()
    return status, took, log.read_text()


def test_sigterm_while_a_command_is_inside_a_c_call_ends_it_within_seconds(tmp_path):
    """A boundary inside one long C call (its batch compiling, or computing: the main
    thread runs no Python, so Python's handler waits): SIGTERM took 22 s, and for ever
    here, since the fallback timer was started by that handler. The watchdog ends it."""
    driver = (
        "import sys\nimport ipcjax.worstcase.boundary as boundary\n"
        "from ipcjax.cli import main\nboundary.evaluate_points = stuck\n"
        "sys.exit(main(sys.argv[1:]))\n"
    )
    args = ["boundary", "--controller", "lqr", "--param", "mass_scale", "--T", "0.1"]
    status, took, text = _stuck_run(tmp_path, driver, [*args, "--out", tmp_path / "o"])
    assert status == 143, text
    assert took < scaled(3.5), (took, text)  # the watchdog's STUCK_S, 1.5 s, and slack
    assert text.strip().splitlines()[-1] == "ipcjax: interrupted by SIGTERM", text


def test_sigterm_while_a_sweep_compiles_says_what_is_saved_within_seconds(tmp_path):
    """A sweep's first chunk compiling (a C call): the watchdog ends it with the sweep's
    own words, read from the run, and leaves no chunk half-written."""
    cfg = tmp_path / "s.toml"
    cfg.write_text(
        'controllers = ["lqr"]\nseeds = 1\nT = 0.1\n[axes.mass_scale]\nvalues = [0.5, 1, 2]\n'
    )
    driver = (
        "import sys\nimport ipcjax.sweep.engine as engine\n"
        "from ipcjax.cli import main\nengine.dispatch = stuck\n"
        "sys.exit(main(sys.argv[1:]))\n"
    )
    status, took, text = _stuck_run(tmp_path, driver, ["sweep", cfg, "--out", tmp_path / "o"])
    assert status == 143, text
    assert took < scaled(3.5), (took, text)
    last = text.strip().splitlines()[-1]
    assert last.startswith("ipcjax: interrupted by SIGTERM: 0 of 3 rollouts saved in "), text
    assert "(the chunk in flight, 3 rollouts, was given up)" in last and "--resume" in last
    assert not list((tmp_path / "o" / "chunks").iterdir())  # nothing half-written


def test_the_watchdog_leaves_a_process_alone_that_is_not_a_command_line():
    """A library caller (a notebook) never armed it: a sweep's deferred handlers alone."""
    code = (
        "import os, signal, threading, time\n"
        "import ipcjax.interrupt as i\n"
        "with i.deferred_interrupts() as flag:\n"
        "    os.kill(os.getpid(), signal.SIGTERM)\n"
        "    time.sleep(6.0)  # past every deadline of the watchdog\n"
        "print('alive', flag.signum, i._WATCHDOG)\n"
    )
    r = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=scaled(120)
    )
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == f"alive {int(signal.SIGTERM)} []", r.stdout


# ---- the sensitivity entry points: every bad argument is one line, before any rollout ----


def test_the_sensitivity_entry_points_refuse_bad_arguments_in_one_line(monkeypatch):
    """A float or huge ``n``, a negative seed, no or repeated inputs, an unknown metric,
    bootstrap settings out of range: raw TypeError, ValueError, KeyError or MemoryError
    (32 TiB) before; now BadInput naming the value, before any model evaluation."""
    from ipcjax import sensitivity as sa
    from ipcjax.sensitivity import oat

    monkeypatch.setattr(oat, "evaluate", _no_work)
    inp = [Input("mass_scale", 0.5, 2.0, log=True), Input("shock_amplitude", 0.0, 5.0)]

    def model(points):  # every metric constant but rms_theta: cheap, and no rollout
        return points.assign(rms_theta=points.mass_scale, failed=False)

    cases = [
        (lambda: sa.saltelli_sample(inp, 256.0), "n = 256.0: must be a power of 2"),
        (lambda: sa.saltelli_sample(inp, 2**40), "evaluations n (d + 2)"),
        (lambda: sa.saltelli_sample(inp, 8, seed=-1), "seed = -1"),
        (lambda: sa.saltelli_sample([], 8), "at least one Input"),
        (lambda: sa.saltelli_sample([inp[0], inp[0]], 8), "each name may appear once"),
        (lambda: sa.sobol_analysis(inp, model, n=4, metrics=("nonsense",)), "'nonsense'"),
        (lambda: sa.sobol_analysis(inp, model, n=4, confidence=2.0), "confidence = 2.0"),
        (lambda: sa.sobol_analysis(inp, model, n=4, n_resamples=0), "n_resamples = 0"),
        (lambda: sa.sobol_analysis(inp, model, n=4, n_resamples=10**12), "n_resamples"),
        (lambda: sa.one_at_a_time(["lqr"], "mass_scale", [1.0], metric="nonsense"), "nonsense"),
    ]
    for call, words in cases:
        with pytest.raises(BadInput) as info:
            call()
        assert words in str(info.value) and "\n" not in str(info.value), (words, info.value)
    indices, _ = sa.sobol_analysis(inp, model, n=8, n_resamples=99)
    # shock_amplitude has no effect on this model: every resample gives 0, and so does its
    # interval (SciPy's BCa interval is NaN there: a NaN table)
    none = indices.set_index("input").loc["shock_amplitude"]
    for col in ("S1", "S1_low", "S1_high", "ST", "ST_low", "ST_high"):
        assert none[col] == 0.0, (col, none[col])
    assert indices.drop(columns="policy").notna().all().all()
