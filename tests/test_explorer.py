"""The notebook explorer (issue 21): sliders from the declarations, a response that is
``ipcjax.simulate``'s, a strip that is the sweeps', updates that never re-trace, a gains
file that ``ipcjax simulate --gains`` reads, debounced moves."""

import asyncio
import json
import sys

import jax
import numpy as np
import pytest
from inprocess import cli_here

import ipcjax
from ipcjax import _compiles
from ipcjax.control.registry import ControllerSpec
from ipcjax.errors import BadInput
from ipcjax.explorer.controls import default_names, slider_range, slider_ranges
from ipcjax.explorer.debounce import Debounced
from ipcjax.explorer.session import Session
from ipcjax.setting import Setting
from ipcjax.uncertain import Uncertain

pytest.importorskip("ipywidgets")
from ipcjax.explorer.app import Explorer  # noqa: E402

# Small and fast: HNTSM (no ELM: one seed) over 1.5 s, a 3-value strip.
T = 1.5
AXIS = Uncertain("mass_scale", 0.5, 4.0, num=3, log=True)


def small(controller="hntsm", scenario="shock", **kw):
    kw = {"T": T, "axis": AXIS, "seeds": 2, "delay": None, "strip_delay": None, **kw}
    return Explorer(controller, scenario, **kw)


@pytest.fixture(scope="module")
def app():
    return small(params=["gains.k1", "gains.phi", "mass_scale", "shock_amplitude"])


# -- what each slider covers ------------------------------------------------------------


def test_slider_ranges_come_from_the_declarations():
    spec = ControllerSpec.of("elm-hnftsm")
    base = Setting(spec).params()
    ranges = slider_ranges(None, spec, base)
    assert list(ranges) == list(default_names(spec))  # every gain, then mass_scale
    zeta = ranges["gains.zeta1"]  # declared (1, 2): that range, off its open ends
    assert 1.0 < zeta.low < 1.01 and 1.99 < zeta.high < 2.0 and not zeta.log
    ms = ranges["mass_scale"]  # a ratio, declared log_scale: x0.1 .. x10, logarithmic
    assert ms.log and np.isclose(ms.low, 0.1) and np.isclose(ms.high, 10.0)
    k1 = ranges["gains.k1"]  # a positive gain: a tenth of its value to five times, linear
    assert (k1.low, k1.high, k1.log) == (1.0, 50.0, False)
    shock = slider_range("shock_amplitude", 7.0, spec)  # signed: +-10 times its size
    assert (shock.low, shock.high) == (-63.0, 77.0)


def test_a_given_range_wins_and_other_controllers_gains_are_left_out():
    spec = ControllerSpec.of("hntsm")
    base = Setting(spec).params()
    given = Uncertain("theta0", -0.3, 0.3)
    ranges = slider_ranges(["gains.eta", given, "gains.k2"], spec, base)
    assert list(ranges) == ["theta0", "gains.k2"]  # HNTSM has no ELM gain eta
    assert ranges["theta0"] is given
    with pytest.raises(BadInput, match="unknown"):
        slider_ranges(["plant.mass"], spec, base)
    with pytest.raises(BadInput, match="twice"):
        slider_ranges(["gains.k1", "gains.k1"], spec, base)
    with pytest.raises(BadInput, match="needs a range"):
        slider_ranges([Uncertain("theta0", dist="normal", mu=0.0, sigma=0.1)], spec, base)


# -- the computations ------------------------------------------------------------------


def test_the_strip_is_the_single_rollouts_counted_as_sweeps_count_them():
    """Every strip row against its own rollout run on its own (a different program: the
    scalar one), failures counted, the median over survivors only. ELM-HNTSM, whose ELM
    seed matters, over the pendulum length (it fails with a long one)."""
    axis = Uncertain("length_scale", values=(1.0, 2.5))
    s = Session("elm-hntsm", "shock", T=T, axis=axis, seeds=2)
    values = {"gains.k2": 10.0, "shock_amplitude": 3.0, "shock_onset": 0.5}
    st = s.strip(values)
    assert list(st.summary.n_rollouts) == [2, 2]
    for row in st.rows.itertuples():
        one = ipcjax.simulate(
            "elm-hntsm", "shock", T=T, seed=int(row.seed),
            values={**values, "length_scale": row.length_scale},
        ).metrics  # fmt: skip
        assert bool(row.failed) == bool(one.failed)
        np.testing.assert_allclose(row.rms_theta, float(one.rms_theta), rtol=1e-9)
    assert st.rows.groupby("length_scale").rms_theta.nunique().min() == 2  # seeds differ
    for point in st.summary.itertuples():
        rows = st.rows[st.rows.length_scale == point.length_scale]
        assert point.n_failed == int(rows.failed.sum())
        held = rows.rms_theta[~rows.failed.astype(bool)]
        expect = float(np.median(held)) if len(held) else np.nan
        np.testing.assert_equal(point.rms_theta_median, expect)
    assert list(st.summary.n_failed) == [0, 2]  # x2.5 fails, x1 holds: both counted


def test_a_controller_without_random_features_runs_one_seed_per_value():
    """HNTSM's rollouts do not depend on the seed: four seeds would count one rollout
    four times and narrow the interval for nothing."""
    s = Session("hntsm", "shock", T=T, axis=AXIS, seeds=4)
    assert s.seeds == 1 and len(s.points) == AXIS.size
    assert Session("elm-hntsm", "shock", T=T, axis=AXIS, seeds=4).seeds == 4
    assert s.replace(controller="elm-hntsm").seeds == 4  # the seeds asked for come back


# -- the application, driven as a hand drives it -------------------------------------


def test_a_slider_move_draws_what_simulate_gives(app):
    app.set("gains.k1", 14.0)
    app.set("shock_amplitude", 3.0)
    ref = ipcjax.simulate(
        "hntsm", "shock", T=T, record=True, values={**app.values}
    )  # every slider's value, as the explorer ran it
    assert app.values["gains.k1"] == 14.0 and app.values["shock_amplitude"] == 3.0
    m = app.response.result.metrics
    for name in ("rms_theta", "rms_x", "failed", "control_energy"):
        assert float(m[name]) == float(ref.metrics[name]), name
    theta = app.response_figure.lines["theta"].get_ydata()
    np.testing.assert_array_equal(theta, np.asarray(ref.trajectory.state[:, 2]))
    u = app.response_figure.lines["u"].get_ydata()
    np.testing.assert_array_equal(u, np.asarray(ref.trajectory.u))
    assert f"{float(ref.metrics.rms_theta):.3g}" in app.response_figure.title.get_text()
    # the strip ran with the same k1 and shock, and marks the response's mass scale
    app.set("mass_scale", 2.0)
    assert app.strip.current == 2.0
    assert list(app.strip_figure.marks[0].get_xdata()) == [2.0, 2.0]
    app.set("mass_scale", 1.0)
    point = app.strip.rows.iloc[0]
    one = ipcjax.simulate(
        "hntsm", "shock", T=T, seed=int(point.seed),
        values={**app.values, "mass_scale": float(point.mass_scale)},
    )  # fmt: skip
    np.testing.assert_allclose(point.rms_theta, float(one.metrics.rms_theta), rtol=1e-9)


def test_a_failure_is_marked_and_its_frozen_tail_not_drawn(app):
    app.set("mass_scale", 8.0)  # HNTSM loses the pendulum above about x3
    m = app.response.result.metrics
    assert bool(m.failed)
    t_fail = float(m.failure_time)
    t = app.response_figure.lines["theta"].get_xdata()
    assert t.max() < t_fail and t.size > 0
    assert all(mark.get_visible() for mark in app.response_figure.failure_marks)
    assert "FAILED at t =" in app.response_figure.title.get_text()
    app.set("mass_scale", 1.0)
    assert not bool(app.response.result.metrics.failed)
    assert not any(mark.get_visible() for mark in app.response_figure.failure_marks)


def test_moving_sliders_seed_and_scenario_compiles_nothing(app):
    app.set("gains.k1", 11.0)  # everything this test runs has run once before it
    with _compiles.counting() as c:
        for v in (9.0, 13.5, 21.0):
            app.set("gains.k1", v)
        app.set("mass_scale", 2.0)
        app.set("gains.phi", 0.08)
        app.seed.value = 3
        app.scenario.value = "periodic"  # a scenario is values, not structure
        app.scenario.value = "shock"
    assert (c.traces, c.compiles) == (0, 0)
    assert "compilations in the last update: 0" in app.status.value
    assert app.response is not None and app.strip is not None


def test_the_counter_sees_a_new_structure_compile():
    """The zero above could be a counter that never counts: a new structure compiles."""
    with _compiles.counting() as c:
        Session("hntsm", "shock", T=0.37).response({})
    assert c.traces >= 1 and c.compiles >= 1


def test_a_bad_value_is_one_line_in_the_status_and_the_figure_stays():
    a = small(params=[Uncertain("theta0", -2.0, 0.5)])
    good = a.response
    a.set("theta0", -1.5)  # a start outside the failure limits (|theta| < 1 rad)
    assert "theta0" in a.status.value and "#b00" in a.status.value
    assert "Traceback" not in a.status.value
    assert a.response is good  # the last valid response stays drawn
    a.set("theta0", -0.1)
    assert "#b00" not in a.status.value and a.response.values["theta0"] == -0.1


def test_the_gains_button_writes_a_file_simulate_reads(app, tmp_path):
    app.set("gains.k1", 17.5)
    app.set("shock_amplitude", 3.0)
    app.gains_path.value = str(tmp_path / "g.json")
    app.write_button.click()
    assert "wrote" in app.saved.value
    body = json.loads((tmp_path / "g.json").read_text())
    assert body["controller"] == "hntsm" and body["gains"]["gains.k1"] == 17.5
    r = cli_here(
        "simulate", "--controller", "hntsm", "--scenario", "shock", "--T", T,
        "--gains", tmp_path / "g.json", "--set", "shock_amplitude=3", "--set",
        f"mass_scale={app.values['mass_scale']!r}", "--set",
        f"gains.phi={app.values['gains.phi']!r}", "--json",
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["rms_theta"] == float(app.response.result.metrics.rms_theta)
    app.gains_path.value = str(tmp_path / "no" / "such" / "folder" / "g.json")
    app.write_button.click()
    assert "#b00" in app.saved.value  # an unwritable path: said in the box, no traceback


def test_switching_controller_rebuilds_sliders_and_panels():
    a = small("hntsm", "nominal")
    assert "gains.eta" not in a.sliders and a.response_figure.lines["d_hat"] is None
    a.controller.value = "lqr"
    assert set(a.sliders) == {*(n for n in default_names(ControllerSpec.of("lqr"))), "mass_scale"}
    assert "S" not in a.response_figure.axes  # LQR has no sliding variable
    ref = ipcjax.simulate("lqr", "nominal", T=T)
    assert float(a.response.result.metrics.rms_theta) == float(ref.metrics.rms_theta)


# -- debouncing ------------------------------------------------------------------------


def test_a_burst_of_moves_runs_one_update_after_the_rest():
    runs = []

    async def burst():
        d = Debounced(lambda: runs.append(len(runs)), delay=0.05)
        for _ in range(6):
            d()
            await asyncio.sleep(0.005)
        assert runs == [] and d.pending
        await asyncio.sleep(0.15)
        assert d.runs == 1 and not d.pending
        d()
        d.flush()  # a caller who cannot wait
        assert d.runs == 2 and not d.pending

    asyncio.run(burst())
    assert runs == [0, 1]
    d = Debounced(lambda: runs.append(-1), delay=0.05)
    d()  # no running event loop (a script): at once
    assert runs[-1] == -1 and d.runs == 1
    with pytest.raises(ValueError, match="delay"):
        Debounced(lambda: None, delay=-1)


def test_explore_says_what_to_install_without_ipywidgets(monkeypatch):
    monkeypatch.setitem(sys.modules, "ipywidgets", None)
    monkeypatch.delitem(sys.modules, "ipcjax.explorer.app", raising=False)
    with pytest.raises(BadInput, match=r'pip install "ipcjax\[notebook\]"'):
        ipcjax.explore("hntsm")


def test_explore_returns_the_application():
    a = ipcjax.explore("hntsm", "nominal", ["gains.k2"], T=T, axis=AXIS, seeds=1, delay=None)
    assert isinstance(a, Explorer) and list(a.sliders) == ["gains.k2"]
    bundle = a._repr_mimebundle_()
    assert "application/vnd.jupyter.widget-view+json" in bundle
    assert a.response_image.value[:4] == b"\x89PNG" and a.strip_image.value[:4] == b"\x89PNG"
    assert jax.numpy.isfinite(a.response.result.metrics.rms_theta)


def test_a_slider_grid_holds_the_value_so_a_browser_does_not_move_it():
    """A browser puts a slider on ``min + k step`` and sends that back at once: the
    declared value must be such a position, or k1 = 10 would run as 10.06."""
    from ipcjax.explorer.app import _grid, _read, _slider

    spec = ControllerSpec.of("elm-hnftsm")
    base = Setting(spec).params()
    for name, r in slider_ranges(None, spec, base).items():
        value = float(ipcjax.space.get(base, name))
        s = _slider(r, value, "")
        lo, step = (s.min, s.step)
        at = np.log10(value) if r.log else value
        k = (at - lo) / step
        assert abs(k - round(k)) < 1e-9, name  # on the grid
        shown = 10 ** (lo + round(k) * step) if r.log else lo + round(k) * step
        assert _read(shown) == value, name  # read back as the declared number
        assert (
            r.low - 1e-12 <= (10**s.min if r.log else s.min)
            and s.max <= (np.log10(r.high) if r.log else r.high) + 1e-12
        ), name
        assert 50 <= (s.max - s.min) / step <= 201, name  # fine enough to drag
    assert _grid(1.001, 1.999, 1.05)[2] == 0.005
    assert _read(9.999999999999998) == 10.0 and _read(0.05032) == 0.05032


def test_an_axis_or_a_slider_may_be_given_by_name_alone():
    s = Session("hntsm", "shock", T=T, axis="shock_amplitude")
    # the slider's default range around the scenario's 7 N, nine values
    assert (s.axis.low, s.axis.high, s.axis.size) == (-63.0, 77.0, 9)
    assert list(s.points.shock_amplitude) == list(np.linspace(-63.0, 77.0, 9))
    spec = ControllerSpec.of("hntsm")
    assert list(slider_ranges("gains.k1", spec, Setting(spec).params())) == ["gains.k1"]
    with pytest.raises(BadInput, match="explore axis = 3"):
        Session("hntsm", axis=3)
    with pytest.raises(BadInput, match="needs values"):
        Session("hntsm", axis=Uncertain("mass_scale", dist="lognormal", mu=0.0, sigma=0.3))


def test_the_latency_benchmark_refuses_bad_sizes_in_one_line(capsys):
    import importlib.util
    from pathlib import Path

    path = Path(__file__).parents[1] / "benchmarks" / "explorer_latency.py"
    spec = importlib.util.spec_from_file_location("explorer_latency", path)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    with pytest.raises(SystemExit) as exit_:
        bench.main(["--moves", "0"])
    assert exit_.value.code == 2 and "--moves 0: must be >= 1" in capsys.readouterr().err
    assert bench.main(["--controllers", "nope", "--moves", "1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "controller = 'nope'" in err
