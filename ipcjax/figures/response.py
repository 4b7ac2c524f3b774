"""Figures of single rollouts (the paper's Figs. 3-16); every number plotted is computed."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

from ipcjax.sim.loop import Trajectory

__all__ = ["response_figure", "panel_figure", "PANELS"]

# panel name -> (y label, how to read it from a trajectory)
PANELS = {
    "theta": ("angle theta (rad)", lambda tr: tr.state[:, 2]),
    "thetadot": ("angular velocity (rad/s)", lambda tr: tr.state[:, 3]),
    "x": ("cart position x (m)", lambda tr: tr.state[:, 0]),
    "xdot": ("cart velocity (m/s)", lambda tr: tr.state[:, 1]),
    "S": ("sliding variable S", lambda tr: tr.S),
    "u": ("control force u (N)", lambda tr: tr.u),
    "d_hat": ("ELM estimate d_hat (N)", lambda tr: tr.d_hat),
    "d_err": ("d - d_hat (N)", lambda tr: tr.d - tr.d_hat),
}


def _failure_note(label, failed, failure_time):
    if failed:
        return f"{label} (failed at t = {failure_time:.3f} s)"
    return label


def panel_figure(
    runs: dict[str, tuple[Trajectory, bool, float]],
    panels: tuple[str, ...],
    title: str,
    true_disturbance: bool = False,
):
    """One column of panels, one line per controller.

    Args:
        runs: label -> ``(trajectory, failed, failure_time)``.
        panels: keys of :data:`PANELS`.
        title: figure title (controller set, scenario, composition ...).
        true_disturbance: overlay the true ``d(t)`` on a ``d_hat`` panel.
    """
    fig, axes = plt.subplots(
        len(panels), 1, figsize=(7.5, 2.6 * len(panels)), sharex=True, squeeze=False
    )
    for ax, panel in zip(axes[:, 0], panels, strict=True):
        ylabel, read = PANELS[panel]
        for label, (tr, failed, t_fail) in runs.items():
            t = np.asarray(tr.t)
            y = np.asarray(read(tr))
            if failed:  # the frozen tail after a failure is not a response: do not draw it
                keep = t < t_fail
                t, y = t[keep], y[keep]
            ax.plot(t, y, lw=1.0, label=_failure_note(label, failed, t_fail))
        if panel == "d_hat" and true_disturbance and runs:
            tr = next(iter(runs.values()))[0]
            ax.plot(np.asarray(tr.t), np.asarray(tr.d), "k--", lw=1.0, label="true d(t)")
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=7, loc="best")
    axes[-1, 0].set_xlabel("time t (s)")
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
):
    """The response of one rollout: angle, cart position, the sliding variable S (in
    ``s_unit``, the unit of the boundary layer ``phi``; ``None``: the controller has no
    sliding variable, LQR, and the panel is left out), control."""
    panels = ("theta", "x", "S", "u") if s_unit is not None else ("theta", "x", "u")
    fig = panel_figure({label: (trajectory, failed, failure_time)}, panels, title)
    if s_unit:
        fig.axes[panels.index("S")].set_ylabel(f"sliding variable S ({s_unit})")
    return fig
