"""Worst-case runs with their outputs: gradient search against Monte Carlo at equal cost,
and failure boundaries, written to a folder."""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from ipcjax.control.registry import ControllerSpec
from ipcjax.errors import BadInput
from ipcjax.figures import save_figure
from ipcjax.figures.worstcase import boundary_figure, search_figure
from ipcjax.sensitivity.inputs import Input
from ipcjax.sweep.design import SweepDesign
from ipcjax.sweep.population import evaluate_points
from ipcjax.worstcase.boundary import boundary_curve, critical_values, summarize_critical
from ipcjax.worstcase.box import Box
from ipcjax.worstcase.search import (
    check_search,
    check_seed,
    gradient_search,
    lookup,
    monte_carlo,
)

__all__ = ["compare_searches", "write_worst_case", "run_boundary", "DEFAULT_RANGES"]

# Ranges a boundary search walks when the user gives none: (low, high, log).
DEFAULT_RANGES = {
    "mass_scale": (0.05, 20.0, True),
    "cart_mass_scale": (0.05, 20.0, True),
    "pole_mass_scale": (0.05, 20.0, True),
    "length_scale": (0.1, 10.0, True),
    # 0-20 N: every tested controller's tolerable shock lies within it (LQR's is ~10 N at
    # nominal mass), so a 2-D boundary fills the figure instead of its bottom 5 %
    "shock_amplitude": (0.0, 20.0, False),
    "shock_duration": (0.0, 5.0, False),
    "periodic_amplitude": (0.0, 20.0, False),
    "periodic_frequency": (0.1, 100.0, True),
    "theta0": (0.0, 0.99, False),
}


def compare_searches(
    controller: str | ControllerSpec,
    box: Box,
    *,
    starts: int = 16,
    steps: int = 20,
    kind: str = "max_theta",
    base: SweepDesign | None = None,
    seeds: Sequence[int] = (0,),
    grad_cost: int = 8,
    compare: bool = True,
    log: Callable[[str], None] = print,
) -> tuple[pd.DataFrame, dict]:
    """Gradient search (and Monte Carlo at the same rollouts) for each search seed.

    Returns:
        ``(comparison, outcomes)``: one row per method and seed (worst confirmed severity,
        whether it failed, distinct failing points, rollouts to the first failure, wall
        time), and ``{(method, seed): SearchOutcome}``.
    """
    label = ControllerSpec.of(controller).label  # the name, and any option not its default
    # every count is checked before the first search, not when its turn comes
    lookup(kind)
    starts, steps, grad_cost = check_search(starts, steps, grad_cost)
    seeds = _search_seeds(seeds)
    rows, outcomes = [], {}
    for s in seeds:
        g = gradient_search(
            controller,
            box,
            starts=starts,
            steps=steps,
            kind=kind,
            base=base,
            seed=s,
            grad_cost=grad_cost,
        )
        outcomes[("gradient", s)] = g
        todo = [g]
        if compare:  # two baselines at the gradient search's cost in rollouts
            m = monte_carlo(controller, box, rollouts=g.rollouts, kind=kind, base=base, seed=s)
            c = monte_carlo(
                controller, box, rollouts=g.rollouts, kind=kind, base=base, seed=s,
                corners_first=True,
            )  # fmt: skip
            outcomes[("monte carlo", s)] = m
            outcomes[("corners", s)] = c
            todo += [m, c]
        per_grad = g.seconds / ((steps + 1) * starts)
        for o in todo:
            w = o.worst
            ratio = per_grad / (m.seconds / m.rollouts) if compare else np.nan
            rows.append(
                {
                    "controller": label,
                    "method": o.method,
                    "search_seed": s,
                    "rollouts": o.rollouts,
                    "worst_failed": bool(w.failed),
                    "worst_failure_time": float(w.failure_time) if w.failed else np.nan,
                    "worst_severity": float(w.confirmed_severity),
                    "failing_distinct": o.failing_distinct,
                    "first_failure_rollouts": o.first_failure,
                    "seconds": round(o.seconds, 2),
                    "measured_grad_cost": round(ratio, 2) if o is g else np.nan,
                    "worst_point": ", ".join(f"{d.name} {w[d.name]:.4g}" for d in box.dims),
                }
            )
        log(
            f"  {label} seed {s}: gradient worst {g.worst.confirmed_severity:.4g}"
            f"{' (failed)' if g.worst.failed else ''}, {g.failing_distinct} failing points"
            + (
                f"; Monte Carlo worst {m.worst.confirmed_severity:.4g}"
                f"{' (failed)' if m.worst.failed else ''}, {m.failing_distinct} failing points"
                f"; corners worst {c.worst.confirmed_severity:.4g}"
                f"{' (failed)' if c.worst.failed else ''}, {c.failing_distinct} failing points"
                if compare
                else ""
            )
        )
    return pd.DataFrame(rows), outcomes


def _search_seeds(seeds) -> list[int]:
    """The search seeds, each a seed, at least one and no more than the ``seeds`` limit."""
    from ipcjax.counts import check_count

    if isinstance(seeds, int | np.integer) and not isinstance(seeds, bool):
        raise BadInput(f"seeds = {seeds!r}: must be a sequence of seeds, e.g. range({seeds})")
    try:
        seeds = list(seeds)
    except TypeError:
        raise BadInput(f"seeds = {seeds!r}: must be a sequence of seeds, e.g. range(4)") from None
    check_count("seeds", len(seeds), "number of search seeds")
    seeds = [check_seed(s, "search seed") for s in seeds]
    if len(set(seeds)) != len(seeds):
        raise BadInput(f"seeds = {seeds}: each search seed may appear once")
    return seeds


def write_worst_case(controller, box, comparison, outcomes, kind, out: str | Path) -> Path:
    """``worst.csv`` (the worst confirmed points of every search), ``comparison.csv``,
    ``summary.json`` and ``search_seed<N>.png``."""
    import matplotlib.pyplot as plt

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    frames = [
        o.points.assign(method=o.method, search_seed=s, rank=np.arange(1, len(o.points) + 1))
        for (_, s), o in outcomes.items()
    ]
    pd.concat(frames, ignore_index=True).to_csv(out / "worst.csv", index=False)
    comparison.to_csv(out / "comparison.csv", index=False)
    for s in sorted({s for _, s in outcomes}):
        pair = {o.method: o for (_, ss), o in outcomes.items() if ss == s}
        fig = search_figure(pair, controller, lookup(kind).label)
        save_figure(fig, out / f"search_seed{s}.png")
        plt.close(fig)
    g = next(o for (m, _), o in outcomes.items() if m == "gradient")
    worst = g.worst
    summary = {
        "controller": controller,
        "severity": kind,
        "box": [{"name": d.name, "low": d.low, "high": d.high, "log": d.log} for d in box.dims],
        "worst": {
            k: (None if pd.isna(v) else (v if isinstance(v, str) else float(v)))
            for k, v in worst.items()
            if k not in ("failure_reason",)
        },
        "worst_failure_reason": str(worst.failure_reason),
        "comparison": json.loads(comparison.to_json(orient="records")),
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    return out


def run_boundary(
    controller: str | ControllerSpec,
    x: Input,
    y: Input | None = None,
    *,
    base: SweepDesign | None = None,
    seeds: int | None = None,
    direction: str = "up",
    tolerance: float = 1e-3,
    rays: int = 24,
    grid: int = 16,
    out: str | Path | None = None,
) -> dict:
    """One parameter: the critical value per seed and its summary; two: the boundary
    curve along rays and a grid sweep to lay it on. Writes CSV and figures to ``out``."""
    import matplotlib.pyplot as plt

    from ipcjax.counts import check_count

    grid = check_count("grid", grid)  # the 2-D grid sweep is grid^2 rollouts
    if y is not None:
        rays = check_count("rays", rays)
        if seeds is not None:
            raise BadInput("seeds: a 2-D boundary runs one seed (base.first_seed); leave it out")
    if y is None:
        df = critical_values(
            controller,
            x.name,
            x.low,
            x.high,
            direction=direction,
            log=x.log,
            base=base,
            seeds=seeds,
            tolerance=tolerance,
        )
        summary = summarize_critical(df)
        if out is not None:
            out = Path(out)
            out.mkdir(parents=True, exist_ok=True)
            df.to_csv(out / "critical.csv", index=False)
            (out / "critical.json").write_text(json.dumps(summary, indent=1))
        return summary
    curve = boundary_curve(controller, x, y, rays=rays, base=base, tolerance=tolerance)
    ux, uy = np.meshgrid(np.linspace(0, 1, grid), np.linspace(0, 1, grid))
    pts = pd.DataFrame({x.name: x.from_unit(ux.ravel()), y.name: y.from_unit(uy.ravel())})
    grid_df = evaluate_points(base or _nominal(), controller, pts)
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        curve.to_csv(out / "boundary.csv", index=False)
        grid_df.to_csv(out / "grid.csv", index=False)
        fig = boundary_figure(grid_df, curve, x.name, y.name, ControllerSpec.of(controller).label)
        save_figure(fig, out / f"boundary_{x.name}_{y.name}.png")
        plt.close(fig)
    return {
        "controller": ControllerSpec.of(controller).label,
        "param": x.name,
        "param2": y.name,
        "tolerance": tolerance,
        "boundary": json.loads(curve.to_json(orient="records")),
    }


def _nominal() -> SweepDesign:

    return SweepDesign(seeds=1)
