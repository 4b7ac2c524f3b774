"""One-at-a-time curves: a metric against one named parameter, everything else fixed.

The values of the parameter are one sweep design (a traced batch, no re-trace); at each
value the curve gives the failure rate and, over the rollouts that did not fail, the
median and 5-95 % band of the metric.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np
import pandas as pd

from ipcjax.sweep.design import Axis, SweepDesign
from ipcjax.sweep.population import evaluate

__all__ = ["one_at_a_time"]


def one_at_a_time(
    controllers: Sequence[str],
    name: str,
    values: Sequence[float],
    *,
    metric: str = "rms_theta",
    base: SweepDesign | None = None,
) -> pd.DataFrame:
    """The curve of ``metric`` against ``name`` for each controller.

    Args:
        controllers: controller names.
        name: the swept parameter (any name of :mod:`ipcjax.space`).
        values: its values.
        metric: the metric summarised.
        base: the rest of the design (scenario, horizon, seeds, fixed values); its axes are
            replaced by ``name``.

    Returns:
        One row per controller and value: ``rollouts``, ``failed``, ``failure_rate``,
        ``median``, ``p5``, ``p95`` of the metric over the rollouts that did not fail.
    """
    from ipcjax.sim.metrics import metric as declared_metric

    declared_metric(metric)  # an unknown name fails before any rollout, the known ones listed
    base = base or SweepDesign(axes=(Axis(name, values=tuple(values)),), seeds=4)
    design = dataclasses.replace(
        base, axes=(Axis(name, values=tuple(values)),), controllers=tuple(controllers)
    )
    df = evaluate(design)
    rows = []
    for (c, v), g in df.groupby(["controller", name], sort=False):
        ok = g.loc[~g.failed, metric].to_numpy(float)
        q = np.percentile(ok, [5, 50, 95]) if ok.size else [np.nan] * 3
        rows.append(
            {
                "controller": c,
                name: v,
                "rollouts": len(g),
                "failed": int(g.failed.sum()),
                "failure_rate": float(g.failed.mean()),
                "p5": q[0],
                "median": q[1],
                "p95": q[2],
            }
        )
    out = pd.DataFrame(rows)
    order = {c: i for i, c in enumerate(controllers)}  # the caller's order, not alphabetical
    return out.sort_values(
        by=["controller", name],
        key=lambda s: s.map(order) if s.name == "controller" else s,
        ignore_index=True,
    )
