"""Failure boundaries: where, exactly, a controller starts to fail.

One parameter (:func:`critical_values`): walking from a safe value (the nominal one) up
or down a range, the value where failure starts, for every seed in one batch. A coarse
scan brackets the first failure (the last passing and the first failing grid value),
then bisection on the
failure flag halves every seed's bracket at once until it is narrower than ``tolerance``
(relative, in the parameter; geometric midpoints on a log range). The answer is the
bracket itself -- ``lower`` passed, ``upper`` failed -- and its midpoint, ``critical``.
Only the first crossing on the walk is located: a failure region beyond a safe gap after
it is not looked for.

Two parameters (:func:`boundary_curve`): the same search along rays from a safe point of
the unit square, one batch of rays, so the boundary comes as a curve that can be laid on
a sweep's heatmap.

Every flag is an ordinary rollout's, computed by the sweep engine.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pandas as pd

from ipcjax import space
from ipcjax.control.registry import ControllerSpec
from ipcjax.counts import COUNTS, check_count
from ipcjax.errors import BadInput
from ipcjax.sensitivity.inputs import Input
from ipcjax.sweep.design import SweepDesign
from ipcjax.sweep.population import evaluate_points

__all__ = ["critical_values", "summarize_critical", "boundary_curve"]


# The narrowest relative bracket asked for: 40 halvings of a unit range, far above float64's
# 2.2e-16, where a midpoint would round onto one end and the bracket stop shrinking.
TOLERANCE_MIN = 1e-12


def check_tolerance(tolerance) -> float:
    """A relative bracket width in ``[1e-12, 1)``, else :class:`~ipcjax.errors.BadInput`."""
    ok = isinstance(tolerance, int | float | np.floating) and not isinstance(tolerance, bool)
    if not (ok and TOLERANCE_MIN <= tolerance < 1):
        raise BadInput(
            f"tolerance = {tolerance!r}: must be a relative width in [{TOLERANCE_MIN:g}, 1)"
        )
    return float(tolerance)


def _base(base: SweepDesign | None, controller: str) -> SweepDesign:
    base = base or SweepDesign(seeds=1)
    return dataclasses.replace(base, controllers=(controller,))


def _mid(lo, hi, log):
    return np.sqrt(lo * hi) if log else 0.5 * (lo + hi)


def _failed(design, spec, name, values, seeds) -> np.ndarray:
    pts = pd.DataFrame({name: np.asarray(values, float), "seed": np.asarray(seeds, int)})
    return evaluate_points(design, spec, pts).failed.to_numpy(bool)


def _bisect(fails_at, lo, hi, log, tolerance, active):
    """Halve every active bracket (``lo`` passes, ``hi`` fails; either may be the larger)
    until ``|hi - lo| <= tolerance * max(|lo|, |hi|)``."""
    lo, hi = lo.copy(), hi.copy()
    iterations = 0
    while True:
        todo = active & (np.abs(hi - lo) > tolerance * np.maximum(np.abs(lo), np.abs(hi)))
        # a bracket that straddles 0 on a linear range, or any that float64 cannot halve
        # further, would never satisfy a relative width: the declared bisection limit ends it
        if not todo.any() or iterations >= COUNTS["bisections"].maximum:
            return lo, hi, iterations
        mid = _mid(lo, hi, log)
        f = fails_at(mid, todo)
        hi = np.where(todo & f, mid, hi)
        lo = np.where(todo & ~f, mid, lo)
        iterations += 1


def critical_values(
    controller: str | ControllerSpec,
    name: str,
    low: float,
    high: float,
    *,
    start: float | None = None,
    direction: str = "up",
    log: bool | None = None,
    base: SweepDesign | None = None,
    seeds: int | None = None,
    grid: int = 24,
    tolerance: float = 1e-3,
) -> pd.DataFrame:
    """The critical value of ``name`` for each seed: walking from ``start`` towards
    ``high`` (``direction="up"``) or ``low`` (``"down"``), where failure starts.

    Args:
        controller: the controller (a name, or a spec with its options).
        name: the parameter (any name of :mod:`ipcjax.space`).
        low, high: the range.
        start: the safe end the walk starts from (default: the parameter's nominal value,
            clipped into the range).
        direction: ``"up"`` or ``"down"``.
        log: geometric grid and midpoints (default: the name's declared scale, log for
            mass and length scales).
        base: scenario, horizon and fixed values (default: nominal, 10 s).
        seeds: seeds for controllers that draw from a key (default ``base.seeds``);
            others run one.
        grid: points of the bracketing scan.
        tolerance: relative width of the final bracket.

    Returns:
        One row per seed: ``critical``, ``lower``, ``upper`` (the final bracket: one side
        passed, the other failed), ``status`` (``"boundary"``; ``"no failure"`` up to the
        end; ``"fails at start"``), ``tolerance`` and the rollouts spent.
    """
    if not (math.isfinite(low) and math.isfinite(high) and high > low):
        raise BadInput(f"range of {name}: [{low:g}, {high:g}] must be finite with high > low")
    tolerance = check_tolerance(tolerance)
    grid = check_count("grid", grid)
    if grid < 2:
        raise BadInput(f"grid = {grid}: must be >= 2 (the start and the end of the walk)")
    if seeds is not None:
        seeds = check_count("seeds", seeds)
    if direction not in ("up", "down"):
        raise BadInput(f"direction = {direction!r}: must be up or down")
    log = space.info(name).log_scale if log is None else log  # declared with the name
    Input(name, low, high, log=log)  # checks that a log range has low > 0
    spec = ControllerSpec.of(controller)
    design = _base(base, spec.name)
    nominal = None
    if start is None:
        nominal = float(space.info(name, spec).default)
        start = float(np.clip(nominal, low, high))
    if not low <= start <= high:
        raise BadInput(f"start = {start:g}: must lie in [{low:g}, {high:g}]")
    end = high if direction == "up" else low
    if end == start:
        where = (  # the walk starts at the nominal value: say so where the range missed it
            f" (the walk starts at {name}'s nominal value {nominal:g}, clipped to the range; "
            f"walk the other way, --direction {'down' if direction == 'up' else 'up'}, or "
            "give a range that holds the nominal value)"
            if nominal is not None and nominal != start
            else ""
        )
        raise BadInput(
            f"start = {start:g} is the {direction} end of the range: nothing to walk{where}"
        )
    n_seeds = (seeds or design.seeds) if spec.uses_key else 1
    seed_ids = design.first_seed + np.arange(n_seeds)
    values = np.geomspace(start, end, grid) if log else np.linspace(start, end, grid)
    scan = _failed(design, spec, name, np.repeat(values, n_seeds), np.tile(seed_ids, grid))
    scan = scan.reshape(grid, n_seeds)
    first = np.where(scan.any(axis=0), scan.argmax(axis=0), -1)
    status = np.where(first < 0, "no failure", np.where(first == 0, "fails at start", "boundary"))
    active = first > 0
    ok = np.where(active, values[np.maximum(first - 1, 0)], np.nan)  # passed
    bad = np.where(active, values[np.maximum(first, 0)], np.nan)  # failed
    spent = [grid * n_seeds]

    def fails_at(mid, todo):
        out = np.zeros(n_seeds, bool)
        out[todo] = _failed(design, spec, name, mid[todo], seed_ids[todo])
        spent.append(int(todo.sum()))
        return out

    # bisection keeps "lo" passing and "hi" failing; on a downward walk they swap sides
    ok, bad = _bisect(fails_at, ok, bad, log, tolerance, active)[:2]
    ok = np.where(first < 0, end, ok)  # no failure: everything passed, up to the end
    bad = np.where(first == 0, start, bad)  # failed at once: the start itself fails
    lower, upper = (ok, bad) if direction == "up" else (bad, ok)
    critical = np.where(active, _mid(ok, bad, log), np.where(first == 0, start, np.nan))
    return pd.DataFrame(
        {
            "controller": spec.label,
            "param": name,
            "direction": direction,
            "seed": seed_ids,
            "critical": critical,
            "lower": lower,
            "upper": upper,
            "status": status,
            "tolerance": tolerance,
            "start": start,
            "end": end,
            "rollouts": sum(spent),
        }
    )


def summarize_critical(df: pd.DataFrame) -> dict:
    """One controller's critical value over its seeds: median, spread, the bracket."""
    found = df[df.status == "boundary"]
    out = {
        "controller": str(df.controller.iloc[0]),
        "param": str(df.param.iloc[0]),
        "seeds": len(df),
        "tolerance": float(df.tolerance.iloc[0]),
        "status": "boundary" if len(found) == len(df) else ", ".join(sorted(set(df.status))),
        "critical": float(found.critical.median()) if len(found) else None,
        "direction": str(df.direction.iloc[0]),
        "lower": float(found.lower.min()) if len(found) else None,
        "upper": float(found.upper.max()) if len(found) else None,
        "critical_min": float(found.critical.min()) if len(found) else None,
        "critical_max": float(found.critical.max()) if len(found) else None,
        "rollouts": int(df.rollouts.iloc[0]),
    }
    if (df.status == "no failure").any():
        out["no_failure_to"] = float(df.end.iloc[0])
    if (df.status == "fails at start").any():
        out["fails_at_start"] = float(df.start.iloc[0])
    return out


def boundary_curve(
    controller: str | ControllerSpec,
    x: Input,
    y: Input,
    *,
    safe: tuple[float, float] | None = None,
    rays: int = 24,
    base: SweepDesign | None = None,
    grid: int = 16,
    tolerance: float = 1e-3,
) -> pd.DataFrame:
    """The failure boundary in the ``(x, y)`` plane, along ``rays`` rays from ``safe``.

    The rays leave ``safe`` (default: the low corner) at angles spanning the part of the
    unit square they can reach; on each, the distance to the first failure is bracketed on
    a ``grid`` and bisected to ``tolerance`` (relative in the distance along the ray). One
    seed (``base.first_seed``).

    Returns:
        One row per ray: ``angle``, the boundary point (``x.name``, ``y.name``), the
        bracket in unit-square distance (``t_lower``, ``t_upper``) and ``status``.
    """
    rays = check_count("rays", rays)
    grid = check_count("grid", grid)
    if grid < 2:
        raise BadInput(f"grid = {grid}: must be >= 2 (the safe point and the edge)")
    tolerance = check_tolerance(tolerance)
    if safe is not None:
        for inp, v in zip((x, y), safe, strict=True):
            if not (isinstance(v, int | float) and inp.low <= v <= inp.high):
                raise BadInput(f"safe {inp.name} = {v!r}: must lie in [{inp.low:g}, {inp.high:g}]")
    spec = ControllerSpec.of(controller)
    design = _base(base, spec.name)
    sx = 0.0 if safe is None else _unit(x, safe[0])
    sy = 0.0 if safe is None else _unit(y, safe[1])
    if safe is None or (sx == 0.0 and sy == 0.0):
        angles = np.linspace(0.0, np.pi / 2, rays)
    else:
        angles = np.linspace(0.0, 2 * np.pi, rays, endpoint=False)
    dx, dy = np.cos(angles), np.sin(angles)
    with np.errstate(divide="ignore", invalid="ignore"):
        tx = np.where(dx > 0, (1 - sx) / dx, np.where(dx < 0, -sx / dx, np.inf))
        ty = np.where(dy > 0, (1 - sy) / dy, np.where(dy < 0, -sy / dy, np.inf))
    t_max = np.minimum(tx, ty)

    def point(t):  # t: shape (..., rays)
        ux, uy = (sx + t * dx).ravel(), (sy + t * dy).ravel()
        return x.from_unit(np.clip(ux, 0, 1)), y.from_unit(np.clip(uy, 0, 1))

    def fails(t, todo):
        vx, vy = point(t)
        pts = pd.DataFrame({x.name: vx[todo], y.name: vy[todo]})
        out = np.zeros(len(t), bool)
        out[todo] = evaluate_points(design, spec, pts).failed.to_numpy(bool)
        return out

    frac = np.linspace(0.0, 1.0, grid)
    ts = t_max[None, :] * frac[:, None]  # (grid, rays)
    vx, vy = point(ts)
    scan = evaluate_points(design, spec, pd.DataFrame({x.name: vx, y.name: vy}))
    scan = scan.failed.to_numpy(bool).reshape(grid, rays)
    if scan[0].any():
        raise BadInput(f"the safe point {safe} fails: choose a point that does not")
    first = np.where(scan.any(axis=0), scan.argmax(axis=0), -1)
    active = first > 0
    lo = np.where(active, ts[np.maximum(first - 1, 0), np.arange(rays)], t_max)
    hi = np.where(active, ts[np.maximum(first, 0), np.arange(rays)], t_max)
    lo, hi, _ = _bisect(fails, lo, hi, False, tolerance, active)
    t = np.where(active, 0.5 * (lo + hi), t_max)
    bx, by = point(t)
    return pd.DataFrame(
        {
            "controller": spec.label,
            "angle": angles,
            x.name: bx,
            y.name: by,
            "t_lower": lo,
            "t_upper": hi,
            "status": np.where(active, "boundary", "no failure to the edge"),
        }
    )


def _unit(inp: Input, v: float) -> float:
    lo, hi = inp.z_range
    return float((inp.to_z(v) - lo) / (hi - lo))
