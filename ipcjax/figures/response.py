"""Figures of single rollouts (the paper's Figs. 3-16); every number plotted is computed.

Each panel marks what a reader needs to judge the response: the disturbance window
(SPEC §7: the shock's ``onset <= t < onset + duration``, the periodic force's span, shaded
and labelled on the axes), the failure limit ``±limits.theta_fail`` on the angle panel
(SPEC §2, dashed) and, for a rollout that failed, its failure time (dotted, with the
rollout's last sample crossed). The samples after a failure are frozen, not a response
(SPEC §2), and are not drawn; the time axis still spans the whole horizon. Given the
parameters, a plant that differs from the controller's model (the uncertainty scenario's
masses x3) is named above the top panel.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import matplotlib.pyplot as plt
import matplotlib.transforms as mtransforms
import numpy as np

from ipcjax.figures.ticks import plain_axis
from ipcjax.model.failure import Limits
from ipcjax.sim.loop import Trajectory

__all__ = [
    "response_figure",
    "panel_figure",
    "disturbance_windows",
    "windows_of_trajectory",
    "plant_note",
    "Window",
    "PANELS",
]

# panel name -> (y label, how to read it from a trajectory)
PANELS = {
    "theta": ("angle \u03b8 (rad)", lambda tr: tr.state[:, 2]),
    "thetadot": ("angular velocity \u03b8' (rad/s)", lambda tr: tr.state[:, 3]),
    "x": ("cart position x (m)", lambda tr: tr.state[:, 0]),
    "xdot": ("cart velocity x' (m/s)", lambda tr: tr.state[:, 1]),
    "S": ("sliding variable S", lambda tr: tr.S),
    "u": ("control force u (N)", lambda tr: tr.u),
    "d_hat": ("ELM estimate d_hat (N)", lambda tr: tr.d_hat),
    "d_err": ("d - d_hat (N)", lambda tr: tr.d - tr.d_hat),
}

# the limit lines are brought into view once the angle comes this close to them; a
# rollout far inside keeps an axis scaled to its response (a note names the limit)
_LIMIT_IN_VIEW = 0.25
_FAIL_COLOUR = "C3"


class Window(NamedTuple):
    """A span of time in which a disturbance force acts (s), and its label."""

    start: float
    end: float
    label: str
    whole: bool  # it covers the whole horizon (the periodic force): drawn fainter


def _scalar(v) -> float:
    return float(np.asarray(v).reshape(-1)[0])


def disturbance_windows(params, horizon: float) -> list[Window]:
    """The disturbance windows of a rollout's parameters (a :class:`SimParams`, or its
    :class:`~ipcjax.model.scenarios.Scenario`) inside ``[0, horizon]`` s (SPEC §7).

    The shock acts for ``onset <= t < onset + duration`` (cut at the horizon); the periodic
    force ``A sin(omega t)`` over the whole horizon. A force of zero amplitude (or a
    periodic one of zero frequency: ``sin 0 = 0``) has no window.
    """
    sc = getattr(params, "scenario", params)
    out = []
    amp, onset, dur = (_scalar(v) for v in (sc.shock_amplitude, sc.shock_onset, sc.shock_duration))
    if amp != 0.0 and dur > 0.0 and onset < horizon:
        end = min(onset + dur, horizon)
        out.append(Window(onset, end, f"shock {amp:g} N, {onset:g}-{onset + dur:g} s", False))
    amp, omega = _scalar(sc.periodic_amplitude), _scalar(sc.periodic_frequency)
    if amp != 0.0 and omega != 0.0:
        out.append(Window(0.0, horizon, f"periodic {amp:g} sin({omega:g} t) N", True))
    return out


def windows_of_trajectory(t, d) -> list[Window]:
    """The disturbance windows of a recorded rollout: where its force ``d`` (N, at the
    sample times ``t``, s) is non-zero, each sample held for ``dt`` (SPEC §2): what the
    plant felt, when the parameters are not at hand. A force at nine samples in ten or
    more (a sinusoid, zero only where it crosses) is one faint span over the horizon; a
    constant force in a window (a shock) is labelled with its value."""
    t, d = np.asarray(t), np.asarray(d)
    if not t.size:
        return []
    dt = float(t[1] - t[0]) if t.size >= 2 else 0.0
    on = d != 0.0
    if not on.any():
        return []
    edges = np.flatnonzero(np.diff(np.concatenate([[0], on.astype(np.int8), [0]])))
    starts, ends = edges[::2], edges[1::2] - 1
    horizon = float(t[-1]) + dt
    if on.mean() >= 0.9:
        return [Window(0.0, horizon, "disturbance d(t) \u2260 0", True)]
    out = []
    for a, b in zip(starts, ends, strict=True):
        start, end, level = float(t[a]), float(t[b]) + dt, d[a : b + 1]
        what = f"d = {level[0]:g} N" if np.all(level == level[0]) else "disturbance"
        out.append(Window(start, end, f"{what}, {start:g}-{end:g} s", False))
    return out


def plant_note(params) -> str:
    """What the true plant differs in from the controller's nominal model (SPEC §1, §7),
    ``""`` when nothing: ``"true plant: cart mass x3, pendulum mass x3"``."""
    sc = getattr(params, "scenario", params)
    parts = [
        f"{what} x{_scalar(v):g}"
        for what, v in (
            ("cart mass", sc.cart_mass_scale),
            ("pendulum mass", sc.pole_mass_scale),
            ("pendulum length", sc.length_scale),
        )
        if _scalar(v) != 1.0
    ]
    return "true plant: " + ", ".join(parts) if parts else ""


def _mark_windows(axes, windows: list[Window]) -> None:
    """Shade each window on every panel; its label sits just above the top panel, clear of
    the data and of the limit lines."""
    for ax in axes:
        for w in windows:
            ax.axvspan(
                w.start,
                w.end,
                color="0.5" if w.whole else "C1",
                alpha=0.08 if w.whole else 0.18,
                lw=0,
                zorder=0,
                label="_window",  # not a legend entry: the label is on the axes
            )
    top = axes[0]
    blend = mtransforms.blended_transform_factory(top.transData, top.transAxes)
    for w in windows:
        if not w.label:
            continue
        if w.whole:  # no span to centre on: the upper left corner
            top.text(0.0, 1.01, w.label, transform=top.transAxes, fontsize=7, va="bottom")
        else:
            top.text(
                0.5 * (w.start + w.end), 1.01, w.label, transform=blend,
                fontsize=7, ha="center", va="bottom", color="C1", clip_on=False,
            )  # fmt: skip


def _mark_limit(ax, theta_fail: float, reach: float, failed: bool) -> None:
    """Dashed lines at ``±theta_fail`` (SPEC §2), in view when the angle came within
    :data:`_LIMIT_IN_VIEW` of them or a rollout failed; otherwise a note names the limit
    and the axis stays scaled to the response (a 0.05 rad response under ±1 rad lines
    would be a flat line)."""
    text = f"failure limit |\u03b8| = {theta_fail:g} rad"
    view = ax.get_ylim()  # the response's own scale, before the lines widen it
    for sign in (1.0, -1.0):
        ax.axhline(sign * theta_fail, color=_FAIL_COLOUR, ls="--", lw=0.9, zorder=1, label="_limit")
    ax.set_ylim(view)
    if failed or reach >= _LIMIT_IN_VIEW * theta_fail:
        ax.set_ylim(-1.18 * theta_fail, 1.18 * theta_fail)
        blend = mtransforms.blended_transform_factory(ax.transAxes, ax.transData)
        ax.text(
            0.99, theta_fail, f"\u00b1{theta_fail:g} rad: failure limit", transform=blend,
            ha="right", va="bottom", fontsize=7, color=_FAIL_COLOUR,
        )  # fmt: skip
    else:
        ax.text(
            0.99, 0.04, f"{text}: off scale", transform=ax.transAxes, ha="right",
            va="bottom", fontsize=7, color=_FAIL_COLOUR,
        )  # fmt: skip


def _s_unit(labels) -> str:
    """The unit of S (that of the boundary layer ``gains.phi``) for runs labelled by their
    controllers' names: ``"m"``, or ``"m; hsmc: m/s"`` where they differ; ``""`` where a
    label names no controller with a sliding surface."""
    from ipcjax import space

    units = {}
    for label in labels:
        try:
            units[label] = space.info("gains.phi", label).unit
        except ValueError:  # not a controller's name, or one without a boundary layer
            return ""
    if not units:
        return ""
    seen = list(dict.fromkeys(units.values()))  # in the runs' order: ties stay put
    order = sorted(seen, key=lambda u: -list(units.values()).count(u))
    rest = [f"{', '.join(k for k, v in units.items() if v == u)}: {u}" for u in order[1:]]
    return "; ".join([order[0], *rest])


def _horizon(t: np.ndarray) -> float:
    """The horizon ``T`` (s): the last sample's time plus one sample."""
    if t.size >= 2:
        return float(t[-1] + (t[1] - t[0]))
    return float(t[-1]) if t.size else 1.0


def panel_figure(
    runs: dict[str, tuple[Trajectory, bool, float]],
    panels: tuple[str, ...],
    title: str,
    true_disturbance: bool = False,
    params=None,
):
    """One column of panels, one line per controller.

    Args:
        runs: label -> ``(trajectory, failed, failure_time)``; every trajectory of one
            scenario (the windows are those of the first). ``failure_time`` in s.
        panels: keys of :data:`PANELS`.
        title: figure title (controller set, scenario, composition ...).
        true_disturbance: overlay the true ``d(t)`` on a ``d_hat`` panel.
        params: the rollouts' :class:`~ipcjax.sim.params.SimParams` (scalar leaves): the
            disturbance windows and ``limits.theta_fail`` are read from it. Without it the
            windows are where the recorded force is non-zero and the limit is the
            declared default of :class:`~ipcjax.model.failure.Limits`.

    A legend is drawn only where it tells lines apart (two entries or more).
    """
    fig, axes = plt.subplots(
        len(panels), 1, figsize=(7.5, 2.6 * len(panels)), sharex=True, squeeze=False
    )
    axes = list(axes[:, 0])
    first = next(iter(runs.values()))[0] if runs else None
    t0 = np.asarray(first.t) if first is not None else np.zeros(0)
    horizon = _horizon(t0)
    if params is not None:
        windows = disturbance_windows(params, horizon)
        theta_fail = _scalar(params.limits.theta_fail)
    else:
        windows = windows_of_trajectory(t0, first.d) if t0.size else []
        theta_fail = float(Limits().theta_fail)
    entries = 0
    for ax, panel in zip(axes, panels, strict=True):
        ylabel, read = PANELS[panel]
        reach = 0.0
        for label, (tr, failed, t_fail) in runs.items():
            t = np.asarray(tr.t)
            y = np.asarray(read(tr))
            if failed:  # the frozen tail after a failure is not a response: do not draw it
                keep = t < t_fail
                t, y = t[keep], y[keep]
            note = f"{label} (failed at t = {t_fail:.3f} s)" if failed else label
            (line,) = ax.plot(t, y, lw=1.0, label=note)
            if failed and t.size:  # the last sample before the failure, crossed
                ax.plot(t[-1:], y[-1:], "x", color=line.get_color(), ms=8, mew=2)
            if failed and math.isfinite(t_fail):
                ax.axvline(t_fail, color=line.get_color(), ls=":", lw=1.2, label="_failure")
            if y.size:
                reach = max(reach, float(np.nanmax(np.abs(y))))
        if panel == "d_hat" and true_disturbance and runs:
            ax.plot(np.asarray(first.t), np.asarray(first.d), "k--", lw=1.0, label="true d(t)")
        if panel == "theta":
            failed_any = any(f for _, f, _ in runs.values())
            _mark_limit(ax, theta_fail, reach, failed_any)
        if panel == "S" and (unit := _s_unit(runs)):
            ylabel = f"{ylabel} ({unit})"
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
        plain_axis(ax, "y")
        entries = max(entries, len(ax.get_legend_handles_labels()[1]))
    # a sliver left of t = 0, so that a jump at the first sample is not hidden in the spine
    axes[0].set_xlim(-0.01 * horizon, horizon)
    _mark_windows(axes, windows)
    note = plant_note(params) if params is not None else ""
    if note:  # a plant variation has no window: it holds throughout
        axes[0].text(1.0, 1.01, note, transform=axes[0].transAxes, fontsize=7, ha="right")
    if entries >= 2:  # one entry names what the title already names
        for ax in axes:
            if len(ax.get_legend_handles_labels()[1]) == entries:
                ax.legend(fontsize=7, loc="best", framealpha=0.9)
                break
    axes[-1].set_xlabel("time t (s)")
    plain_axis(axes[-1], "x")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return fig


def response_figure(
    trajectory: Trajectory,
    label: str,
    failed: bool,
    failure_time: float,
    title: str,
    s_unit: str | None = "",
    params=None,
):
    """The response of one rollout: angle, cart position, the sliding variable S (in
    ``s_unit``, the unit of the boundary layer ``phi``; ``None``: the controller has no
    sliding variable, LQR, and the panel is left out), control.

    ``failure_time`` in s (``inf`` when it did not fail); ``params`` as in
    :func:`panel_figure`. One rollout has no legend: ``label`` joins the title when the
    title does not name it, and a failure is stated in the title, in red.
    """
    panels = ("theta", "x", "S", "u") if s_unit is not None else ("theta", "x", "u")
    if label and label not in title:
        title = f"{label}: {title}"
    if failed:
        title += f"\nFAILED at t = {failure_time:.3f} s (the frozen state after it is not drawn)"
    fig = panel_figure({label: (trajectory, failed, failure_time)}, panels, title, params=params)
    if s_unit:
        fig.axes[panels.index("S")].set_ylabel(f"sliding variable S ({s_unit})")
    if failed:  # the same title, in red: a failure reads at a glance
        fig.suptitle(title, fontsize=10, color=_FAIL_COLOUR)
    return fig
