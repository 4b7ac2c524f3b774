"""The explorer's two figures, drawn once and updated in place (new data on the same
artists: no figure is rebuilt per update), rendered to PNG for an image widget.

They are :class:`matplotlib.figure.Figure` objects of their own, outside pyplot, so a
notebook's inline backend never shows a second copy and nothing accumulates in pyplot's
registry as sliders move.
"""

from __future__ import annotations

import io

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.ticker import MaxNLocator

from ipcjax import space
from ipcjax.figures.response import windows_of_trajectory
from ipcjax.figures.ticks import PlainFormatter, plain_axis, scale_axis
from ipcjax.model.failure import FAILURE_REASONS, Limits

__all__ = ["ResponseFigure", "StripFigure", "png"]


def png(fig: Figure) -> bytes:
    """The figure as PNG bytes, at its own size and resolution."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


class ResponseFigure:
    """Cart position, angle, control, the sliding variable and the disturbance (the ELM's
    estimate against the true force) of one rollout, the failure time marked, the
    disturbance window shaded (where the recorded force is non-zero, SPEC §7) and the
    failure limit ``±limits.theta_fail`` dashed on the angle panel (SPEC §2; in view once
    the angle comes within a quarter of it, else named in a note).

    Args:
        s_unit: unit of the sliding variable S (that of the boundary layer ``phi``);
            ``None``: the controller has no sliding variable (LQR), no S panel.
        estimates: the controller estimates the disturbance (its ``d_hat`` is drawn).
    """

    def __init__(self, s_unit: str | None, estimates: bool):
        panels = ["x", "theta", "u"] + (["S"] if s_unit is not None else []) + ["d"]
        self.fig = Figure(figsize=(8.0, 1.55 * len(panels) + 0.6), dpi=90)
        FigureCanvasAgg(self.fig)
        axes = self.fig.subplots(len(panels), 1, sharex=True)
        self.axes = dict(zip(panels, axes, strict=True))
        labels = {
            "x": "cart x (m)",
            "theta": "angle \u03b8 (rad)",
            "u": "control u (N)",
            "S": f"S ({s_unit})" if s_unit else "S",
            "d": "disturbance (N)",
        }
        self.lines = {}
        for name, ax in self.axes.items():
            (self.lines[name],) = ax.plot([], [], lw=1.0, color="C0")
            ax.set_ylabel(labels[name], fontsize=9)
            ax.grid(alpha=0.3)
            ax.tick_params(labelsize=8)
            plain_axis(ax, "y")
        theta_ax = self.axes["theta"]
        self.limit_lines = [
            theta_ax.axhline(np.nan, color="C3", ls="--", lw=0.9, label="_limit") for _ in "+-"
        ]
        self.limit_note = theta_ax.text(
            0.99, 0.04, "", transform=theta_ax.transAxes, ha="right", va="bottom",
            fontsize=7, color="C3",
        )  # fmt: skip
        self.windows = []  # the shaded disturbance spans of the current response
        d_ax = self.axes["d"]
        self.lines["d"].set_color("k")
        self.lines["d"].set_linestyle("--")
        self.lines["d"].set_label("true d(t)")
        self.lines["d_hat"] = None
        if estimates:
            (self.lines["d_hat"],) = d_ax.plot([], [], lw=1.0, color="C1", label="ELM estimate")
        d_ax.legend(fontsize=8, loc="upper right")
        self.failure_marks = [
            ax.axvline(np.nan, color="C3", lw=1.2, ls=":", visible=False) for ax in axes
        ]
        axes[-1].set_xlabel("time t (s)", fontsize=9)
        self.title = self.fig.suptitle("", fontsize=10)
        self.fig.subplots_adjust(left=0.12, right=0.97, top=0.93, bottom=0.08, hspace=0.12)

    def update(self, response, title: str) -> None:
        """Draw ``response`` (an :class:`~ipcjax.explorer.session.Response`); the samples
        after a failure are frozen, not a response, and are not drawn."""
        m, tr = response.result.metrics, response.result.trajectory
        failed = bool(m.failed)
        t = np.asarray(tr.t)
        keep = t < float(m.failure_time) if failed else np.ones(t.shape, bool)
        series = {
            "x": tr.state[:, 0],
            "theta": tr.state[:, 2],
            "u": tr.u,
            "S": tr.S,
            "d": tr.d,
            "d_hat": tr.d_hat,
        }
        for name, line in self.lines.items():
            if line is not None:
                line.set_data(t[keep], np.asarray(series[name])[keep])
        for line in self.limit_lines:  # not in the data limits: the response sets the scale
            line.set_ydata([np.nan] * 2)
        for ax in self.axes.values():
            ax.set_autoscaley_on(True)  # the limit may have fixed the angle's scale last time
            ax.relim()
            ax.autoscale_view()
            ax.set_xlim(-0.01 * t[-1] if t.size else 0.0, t[-1] if t.size else 1.0)
        self._mark_limit(response, np.asarray(series["theta"])[keep], failed)
        for span in self.windows:
            span.remove()
        self.windows = [
            ax.axvspan(
                w.start,
                w.end,
                color="0.5" if w.whole else "C1",
                alpha=0.08 if w.whole else 0.18,
                lw=0,
                zorder=0,
            )  # fmt: skip
            for w in windows_of_trajectory(t, tr.d)
            for ax in self.axes.values()
        ]
        for mark in self.failure_marks:
            mark.set_xdata([float(m.failure_time)] * 2 if failed else [np.nan] * 2)
            mark.set_visible(failed)
        if failed:
            reason = FAILURE_REASONS[int(m.failure_reason)]
            verdict = f"FAILED at t = {float(m.failure_time):.3f} s ({reason})"
        else:
            verdict = f"rms \u03b8 = {float(m.rms_theta):.3g} rad, rms x = {float(m.rms_x):.3g} m"
        self.title.set_text(f"{title}\n{verdict}")
        self.title.set_color("C3" if failed else "k")

    def _mark_limit(self, response, theta, failed: bool) -> None:
        theta_fail = float(response.values.get("limits.theta_fail", Limits().theta_fail))
        for line, sign in zip(self.limit_lines, (1.0, -1.0), strict=True):
            line.set_ydata([sign * theta_fail] * 2)
        reach = float(np.nanmax(np.abs(theta))) if theta.size else 0.0
        ax = self.axes["theta"]
        if failed or reach >= 0.25 * theta_fail:
            ax.set_ylim(-1.18 * theta_fail, 1.18 * theta_fail)
            self.limit_note.set_text(f"dashed: failure limit \u00b1{theta_fail:g} rad")
        else:
            self.limit_note.set_text(f"failure limit \u00b1{theta_fail:g} rad: off scale")

    def png(self) -> bytes:
        return png(self.fig)


class StripFigure:
    """The failure rate (Wilson 95 % interval) and the median angle RMS of the rollouts
    that did not fail, over the strip's axis; the current value marked.

    The failure rate is drawn as markers with their intervals as bars, no line between:
    it is measured only at the strip's grid values (a line would show rates in between
    that no rollout measured). The RMS medians keep their line: a gap in it is a value
    where every rollout failed.

    Args:
        axis: the strip's axis name; its declared ``log_scale`` makes a log axis.
        low, high: the axis's extent.
    """

    def __init__(self, axis: str, low: float, high: float):
        self.axis = axis
        self.fig = Figure(figsize=(8.0, 2.5), dpi=90)
        FigureCanvasAgg(self.fig)
        self.rate_ax, self.rms_ax = self.fig.subplots(1, 2)
        log = space.info(axis).log_scale
        for ax in (self.rate_ax, self.rms_ax):
            if log:
                scale_axis(ax, low, high)
            pad = (high / low) ** 0.04 if log else 0.04 * (high - low)
            ax.set_xlim(low / pad, high * pad) if log else ax.set_xlim(low - pad, high + pad)
            ax.set_xlabel(space.info(axis).label, fontsize=9)
            ax.grid(alpha=0.3)
            ax.tick_params(labelsize=8)
        self.rate_ax.set_ylim(-5, 105)
        self.rate_ax.set_ylabel("failure rate (%)", fontsize=9)
        self.rms_ax.set_ylabel("median rms \u03b8 (rad)\nof rollouts that held", fontsize=9)
        (self.rate_line,) = self.rate_ax.plot(
            [], [], "o", ls="none", color="C3", ms=4, label="failed (measured points)"
        )
        self.rate_bars = self.rate_ax.add_collection(
            LineCollection([], colors="C3", linewidths=1.0, alpha=0.6)
        )
        self.rate_ax.legend(
            handles=[
                self.rate_line,
                Line2D([], [], color="C3", alpha=0.6, marker="|", ls="none", ms=10,
                       label="95 % interval (Wilson)"),
            ],
            fontsize=7,
            loc="best",
        )  # fmt: skip
        (self.rms_line,) = self.rms_ax.plot([], [], "o-", color="C0", ms=4)
        # few, short labels: a narrow RMS range would otherwise read 0.012675 ... 0.012825
        # and run into the axis label
        self.rms_ax.yaxis.set_major_locator(MaxNLocator(nbins=4))
        self.rms_ax.yaxis.set_major_formatter(PlainFormatter())
        self.marks = [
            ax.axvline(np.nan, color="0.4", lw=1.0, ls="--") for ax in (self.rate_ax, self.rms_ax)
        ]
        self.rms_note = self.rms_ax.text(
            0.5, 0.5, "every rollout failed", transform=self.rms_ax.transAxes,
            ha="center", va="center", color="C3", fontsize=9, visible=False,
        )  # fmt: skip
        self.title = self.fig.suptitle("", fontsize=10)
        self.fig.subplots_adjust(left=0.09, right=0.98, top=0.84, bottom=0.2, wspace=0.38)

    def update(self, strip, current: float | None, title: str) -> None:
        """Draw ``strip`` (an :class:`~ipcjax.explorer.session.Strip`); ``current``: the
        axis's value in the response (marked)."""
        s = strip.summary
        x = s[self.axis].to_numpy(float)
        self.rate_line.set_data(x, 100 * s.failure_rate.to_numpy(float))
        lo, hi = 100 * s.failure_rate_lo.to_numpy(float), 100 * s.failure_rate_hi.to_numpy(float)
        self.rate_bars.set_segments([[(v, a), (v, b)] for v, a, b in zip(x, lo, hi, strict=True)])
        rms = s.rms_theta_median.to_numpy(float)
        self.rms_line.set_data(x, rms)  # nan where every rollout failed: a gap
        self.rms_note.set_visible(bool(np.isnan(rms).all()))
        self.rms_ax.relim()
        self.rms_ax.autoscale_view(scalex=False)
        for mark in self.marks:
            mark.set_xdata([np.nan] * 2 if current is None else [current] * 2)
        n, k = int(s.n_rollouts.sum()), int(s.n_failed.sum())
        self.title.set_text(f"{title}: {k} of {n} rollouts failed")

    def png(self) -> bytes:
        return png(self.fig)
