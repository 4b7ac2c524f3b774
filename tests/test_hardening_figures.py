"""Figures read as a new user reads them (issue 36, items 29-31): the disturbance window
and the failure limit marked on a response, no legend of one entry, sweep legends that
leave the plot its width, failure rates drawn only where they were measured, tick labels
that are plain numbers and stand apart. Checked on the matplotlib objects, after a draw."""

import math

import jax
import matplotlib
import numpy as np
import pandas as pd
import pytest
from inprocess import cli_here
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.patches import Rectangle

from ipcjax.api import build, run_one
from ipcjax.sim import metrics

matplotlib.use("Agg")

SIX = ("hsmc", "hntsm", "elm-hntsm", "hnftsm", "elm-hnftsm", "lqr")  # five and LQR


def _rollout(controller="hnftsm", scenario="shock", T=0.5, **kw):
    config, params = build(controller, scenario, T=T, record=True, **kw)
    r = run_one(config, params, jax.random.key(0))
    m = metrics.to_dict(r.metrics)
    return r.trajectory, m["failed"], m["failure_time"] or math.inf, params


def _spans(ax):
    """``(start, end)`` in data coordinates of every vertical span (axvspan) of ``ax``."""
    out = []
    for p in ax.patches:
        if isinstance(p, Rectangle) and p.get_height() == 1.0:  # full height, axes units
            out.append((p.get_x(), p.get_x() + p.get_width()))
    return out


def _hlines(ax):
    return sorted(
        float(line.get_ydata()[0])
        for line in ax.get_lines()
        if len(set(np.asarray(line.get_ydata(), float))) == 1 and len(line.get_ydata()) == 2
    )


def _texts(fig):
    return " | ".join(t.get_text() for ax in fig.axes for t in ax.texts)


# --- item 29: response plots -------------------------------------------------------------


def test_a_response_marks_the_shock_window_and_the_failure_limit_from_its_parameters():
    from ipcjax.figures.response import response_figure

    tr, failed, t_fail, params = _rollout(
        shock_onset=0.1, shock_duration=0.2, shock_amplitude=7.0, theta_fail=0.8
    )
    fig = response_figure(tr, "hnftsm", failed, t_fail, "shock", s_unit="m", params=params)
    for ax in fig.axes:  # every panel, in data coordinates
        assert [pytest.approx(s) for s in _spans(ax)] == [(0.1, 0.3)]
        assert ax.get_legend() is None  # one rollout: nothing for a legend to tell apart
    theta = fig.axes[0]
    assert _hlines(theta) == [-0.8, 0.8]  # limits.theta_fail of the params, not 1 rad
    assert "0.8 rad" in _texts(fig) and "shock 7 N" in _texts(fig)
    low, high = theta.get_xlim()
    assert -0.02 < low <= 0.0 and high == pytest.approx(0.5)  # the whole horizon


def test_without_its_parameters_a_response_finds_the_window_in_the_recorded_force():
    from ipcjax.figures.response import panel_figure

    tr, failed, t_fail, _ = _rollout(shock_onset=0.1, shock_duration=0.2, shock_amplitude=7.0)
    fig = panel_figure({"hnftsm": (tr, failed, t_fail)}, ("theta", "u"), "t")
    ((start, end),) = _spans(fig.axes[0])
    assert start == pytest.approx(0.1, abs=1.5e-3) and end == pytest.approx(0.3, abs=1.5e-3)
    assert _hlines(fig.axes[0]) == [-1.0, 1.0]  # the declared default limit
    # what the plant felt: 7 N held from 0.1 s to about 0.3 s (0.301 where the sample at
    # 0.3 s lies below onset + duration = 0.30000000000000004 in floating point)
    assert "d = 7 N, 0.1-0.3" in _texts(fig)


def test_a_periodic_force_spans_the_horizon_and_a_nominal_run_has_no_window():
    from ipcjax.figures.response import response_figure

    tr, failed, t_fail, params = _rollout(scenario="periodic", T=0.2)
    fig = response_figure(tr, "hnftsm", failed, t_fail, "p", params=params)
    assert _spans(fig.axes[0]) == [pytest.approx((0.0, 0.2))]
    assert "periodic 1 sin(1 t) N" in _texts(fig)
    tr, failed, t_fail, params = _rollout(scenario="nominal", T=0.1)
    fig = response_figure(tr, "hnftsm", failed, t_fail, "n", params=params)
    assert _spans(fig.axes[0]) == []
    tr, failed, t_fail, params = _rollout(scenario="uncertainty", T=0.1)
    fig = response_figure(tr, "hnftsm", failed, t_fail, "u", params=params)
    assert _spans(fig.axes[0]) == []  # a plant variation holds throughout: no window
    assert "true plant: cart mass x3, pendulum mass x3" in _texts(fig)


def test_a_failed_rollout_is_shown_as_a_failure_with_the_limit_in_view():
    from ipcjax.figures.response import response_figure

    tr, failed, t_fail, params = _rollout(
        shock_onset=0.05, shock_duration=0.2, shock_amplitude=300.0, T=0.4
    )
    assert failed
    fig = response_figure(tr, "hnftsm", failed, t_fail, "big shock", s_unit="m", params=params)
    assert "FAILED at t =" in fig.get_suptitle()
    theta = fig.axes[0]
    low, high = theta.get_ylim()
    assert low < -1.0 and high > 1.0  # the limit lines are in view
    assert any(line.get_marker() == "x" for line in theta.get_lines())  # the last sample
    assert any(  # the failure time, dotted, on every panel
        np.allclose(line.get_xdata(), t_fail) for line in fig.axes[-1].get_lines()
    )


def test_several_controllers_keep_their_legend():
    from ipcjax.figures.response import panel_figure

    a = _rollout(T=0.1)[:3]
    b = _rollout("hsmc", T=0.1)[:3]
    fig = panel_figure({"hnftsm": a, "hsmc": b}, ("theta", "S"), "two")
    assert fig.axes[1].get_ylabel() == "sliding variable S (m; hsmc: m/s)"  # each unit
    legends = [ax.get_legend() for ax in fig.axes if ax.get_legend() is not None]
    assert len(legends) == 1
    assert [t.get_text() for t in legends[0].get_texts()] == ["hnftsm", "hsmc"]


def test_simulate_plot_marks_the_shock_window(tmp_path, monkeypatch):
    import ipcjax.figures as figures

    made = []
    monkeypatch.setattr(figures, "save_figure", lambda fig, path, **kw: made.append(fig))
    r = cli_here(
        "simulate", "--controller", "hnftsm", "--scenario", "shock", "--shock-onset", "0.1",
        "--shock-duration", "0.2", "--T", "0.5", "--plot", tmp_path / "r.png",
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    (fig,) = made
    ((start, end),) = _spans(fig.axes[0])
    assert start == pytest.approx(0.1, abs=1.5e-3) and end == pytest.approx(0.3, abs=1.5e-3)
    assert all(ax.get_legend() is None for ax in fig.axes)
    assert _hlines(fig.axes[0]) == [-1.0, 1.0]


# --- items 30 and 31: sweep figures ------------------------------------------------------


def _table(controllers=SIX, masses=(0.25, 0.5, 1.0, 2.0, 4.0)):
    """A one-axis table: non-ELM controllers fail at mass >= 2 (one rollout per point),
    ELM ones run three seeds per point and fail at 4 on seed 0."""
    rows = []
    for c in controllers:
        seeds = [0, 1, 2] if c.startswith("elm") else [0]
        for m in masses:
            for s in seeds:
                bad = m >= 4.0 and s == 0 if c.startswith("elm") else m >= 2.0
                rows.append(
                    {
                        "rollout": len(rows), "controller": c, "mass_scale": m, "seed": s,
                        "failed": bad, "rms_theta": 0.002 * m * (1 + s),
                        "settling_time_theta": 0.5 * m,
                    }
                )  # fmt: skip
    return pd.DataFrame(rows)


@pytest.fixture
def sweep_figures(monkeypatch, tmp_path):
    """The figures ``write_figures`` makes, laid out as written (its own ``_save``)."""
    from ipcjax.figures import sweep as figs

    made = {}
    monkeypatch.setattr(
        figs, "save_figure", lambda fig, path, **kw: made.setdefault(path.stem, fig)
    )
    figs.write_figures(_table(), {"axes": [{"name": "mass_scale"}], "T": 2.0}, tmp_path)
    for fig in made.values():  # pyplot closed them: a canvas to draw on, as savefig has
        FigureCanvasAgg(fig).draw()
    return made


STEMS = (
    "failure_rate_vs_mass_scale",
    "ecdf_rms_theta",
    "settling_survival_theta",
    "elm_seed_spread_mass_scale",
)


@pytest.mark.parametrize("stem", STEMS)
def test_sweep_legends_are_inside_the_figure_and_leave_the_plot_its_width(sweep_figures, stem):
    fig = sweep_figures[stem]
    ax = fig.axes[0]
    legend = ax.get_legend()
    assert legend is not None
    box, whole, plot = legend.get_window_extent(), fig.bbox, ax.get_window_extent()
    assert whole.x0 <= box.x0 and box.x1 <= whole.x1 and whole.y0 <= box.y0 <= box.y1
    assert box.y1 <= whole.y1
    assert plot.width >= 0.8 * whole.width  # it took about 60 % with the legend beside it
    assert not box.overlaps(plot)  # below the axes, the data never hidden
    # nothing else covers the legend: the x label and tick labels stay above it
    assert ax.xaxis.label.get_window_extent().y0 > box.y1
    n = len(legend.get_texts())
    assert n == (6 if stem != "elm_seed_spread_mass_scale" else 2)
    assert all(t.get_fontsize() >= 7 for t in legend.get_texts())


def test_failure_rates_are_markers_with_intervals_and_no_line_between(sweep_figures):
    ax = sweep_figures["failure_rate_vs_mass_scale"].axes[0]
    points = [line for line in ax.get_lines() if len(line.get_xdata()) >= 2]
    assert len(points) >= 6  # one series per controller
    for line in points:  # a drawn line would show rates no rollout measured
        assert line.get_linestyle() in ("None", "none", "", " "), line.get_label()
        assert line.get_marker() not in (None, "None", "none", "")
    # the ELM controllers' points hold 3 rollouts each: their Wilson intervals are drawn
    bars = [c for c in ax.collections if len(c.get_segments()) == 5]
    assert len(bars) >= 2
    assert "Wilson" in ax.get_ylabel()


@pytest.mark.parametrize("stem", STEMS)
def test_sweep_tick_labels_stand_apart_and_nothing_is_cut_off(sweep_figures, stem):
    from ipcjax.figures.ticks import overlapping_ticklabels

    fig = sweep_figures[stem]
    ax = fig.axes[0]
    assert overlapping_ticklabels(ax, "x") == [] and overlapping_ticklabels(ax, "y") == []
    renderer = fig.canvas.get_renderer()
    whole = fig.bbox
    lo, hi = ax.get_xlim()
    shown = [t for t in ax.get_xticklabels() if lo <= t.get_position()[0] <= hi]
    for text in [ax.title, ax.xaxis.label, ax.yaxis.label, *shown]:
        if text.get_text():
            box = text.get_window_extent(renderer)
            assert whole.x0 - 1 <= box.x0 and box.x1 <= whole.x1 + 1, text.get_text()


def test_a_log_ecdf_axis_reads_in_plain_numbers(sweep_figures):
    ax = sweep_figures["ecdf_rms_theta"].axes[0]
    assert ax.get_xscale() == "log"  # 0.0005 ... 0.024: more than a decade
    labels = [t.get_text() for t in ax.get_xticklabels() if t.get_text()]
    assert labels and all("10^" not in t and "mathdefault" not in t for t in labels), labels
    assert "0.01" in labels


# --- shared tick helpers -----------------------------------------------------------------


def test_plain_formatter_never_writes_9_999_times_10_to_the_minus_1():
    import matplotlib.pyplot as plt

    from ipcjax.figures.ticks import log_axis

    fig, ax = plt.subplots(figsize=(5, 3))
    ax.plot([1, 2], [0.9995, 1.0005])
    log_axis(ax, 0.9995, 1.0005, "y")
    fig.canvas.draw()
    labels = [t.get_text() for t in ax.get_yticklabels() if t.get_text()]
    assert len(labels) >= 2 and len(set(labels)) == len(labels), labels
    assert all("10" not in t.replace("1.000", "") and "\u00d7" not in t for t in labels), labels


def test_plain_formatter_writes_each_tick_exactly_and_briefly():
    from ipcjax.figures.ticks import PlainFormatter

    fmt = PlainFormatter().format_ticks
    assert fmt([0.01025, 0.0105, 0.01075]) == ["0.01025", "0.0105", "0.01075"]  # not 0.0103
    assert fmt([0.0, 0.2, 0.4, 0.6000000000000001]) == ["0", "0.2", "0.4", "0.6"]
    assert fmt([10000.0, 20000.0]) == ["10000", "20000"]  # not 1e+04


def test_plain_axis_has_no_offset():
    import matplotlib.pyplot as plt

    from ipcjax.figures.ticks import plain_axis

    fig, ax = plt.subplots(figsize=(5, 3))
    ax.plot([0, 1], [0.99999, 1.00001])
    plain_axis(ax, "y")
    fig.canvas.draw()
    assert ax.yaxis.get_offset_text().get_text() == ""


def test_overlapping_ticklabels_finds_labels_that_run_together():
    import matplotlib.pyplot as plt

    from ipcjax.figures.ticks import overlapping_ticklabels

    fig, ax = plt.subplots(figsize=(1.2, 1.0))
    ax.set_xlim(0, 30000)
    ax.set_xticks([0, 10000, 20000, 30000])
    ax.ticklabel_format(style="plain")
    assert overlapping_ticklabels(ax, "x")  # "10000" and "20000" run together
    fig.set_size_inches(8, 3)
    assert overlapping_ticklabels(ax, "x") == []


def test_response_tick_labels_stand_apart():
    from ipcjax.figures.response import response_figure
    from ipcjax.figures.ticks import overlapping_ticklabels

    tr, failed, t_fail, params = _rollout(shock_onset=0.1, shock_duration=0.2)
    fig = response_figure(tr, "hnftsm", failed, t_fail, "shock", s_unit="m", params=params)
    for ax in fig.axes:
        assert overlapping_ticklabels(ax, "y") == []
        assert ax.yaxis.get_offset_text().get_text() == ""
    assert overlapping_ticklabels(fig.axes[-1], "x") == []


# --- the explorer's figures, the same marks ----------------------------------------------


def test_the_explorer_response_shades_the_shock_and_draws_the_limit():
    from ipcjax.explorer.figure import ResponseFigure
    from ipcjax.explorer.session import Session
    from ipcjax.uncertain import Uncertain

    s = Session("hnftsm", "shock", T=0.4, axis=Uncertain("mass_scale", 0.5, 2.0, num=2))
    fig = ResponseFigure("m", estimates=False)
    shocked = {"shock_onset": 0.1, "shock_duration": 0.2, "limits.theta_fail": 0.6}
    fig.update(s.response(shocked), "t")
    theta = fig.axes["theta"]
    ((start, end),) = _spans(theta)
    assert start == pytest.approx(0.1, abs=1.5e-3) and end == pytest.approx(0.3, abs=1.5e-3)
    assert sorted(float(line.get_ydata()[0]) for line in fig.limit_lines) == [-0.6, 0.6]
    assert "0.6 rad" in fig.limit_note.get_text()
    fig.update(s.response({"shock_amplitude": 0.0}), "t")  # no force: the span goes
    assert _spans(theta) == []
    fig.update(s.response({"shock_onset": 0.1, "shock_amplitude": 400.0}), "t")
    assert theta.get_ylim()[1] > 1.0  # it failed: the limit in view
    fig.update(s.response({}), "t")  # and the next response has its own scale again
    assert theta.get_ylim()[1] < 0.5


def test_the_explorer_strip_draws_failure_rates_as_points_with_bars():
    from ipcjax.explorer.figure import StripFigure
    from ipcjax.explorer.session import Session
    from ipcjax.uncertain import Uncertain

    s = Session("hntsm", "nominal", T=0.2, axis=Uncertain("mass_scale", 0.5, 2.0, num=3))
    fig = StripFigure("mass_scale", 0.5, 2.0)
    fig.update(s.strip({}), 1.0, "t")
    assert fig.rate_line.get_linestyle() in ("None", "none", "", " ")
    assert len(fig.rate_line.get_xdata()) == 3
    assert len(fig.rate_bars.get_segments()) == 3  # one Wilson interval per value
