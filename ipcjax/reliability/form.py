"""FORM and SORM: the most probable failure point and the probability its distance gives.

**The design point** (:func:`design_points`) is the point of the failure set nearest the
origin of standard-normal space. We find it by the HL-RF fixed point -- at the design
point ``u*`` the gradient of ``g`` points back along ``u*`` -- but measure every distance
by bisection of the *failure flag* along a ray, never by a Newton step on ``g``: a
sliding-mode loop's ``g`` is continuous but steep and kinked (the angle margin of HNTSM
falls from 0.6 to 0 rad over 0.2 % of mass), so Newton's step overshoots, while the flag
is exact. One iteration, for every start at once:

1. at the safe end of each ray's bracket, the gradient ``dg/du`` (forward-mode autodiff
   through the closed loop) gives the HL-RF direction ``-dg/du / |dg/du|``;
2. three steps towards it (the full step, a half, a quarter) are searched along their
   rays in one batch; the shortest distance to failure wins if it is shorter than the
   current one by more than the tolerance, and the start has converged when none is.

The ray search evaluates ``grid`` radii of ``(0, r_max]`` in one batch, then ``grid``
points inside the bracket per round until it is narrower than ``tol``. Several starts
(the HL-RF direction at the origin and both directions of every axis) find several
failure regions; their design points are kept when they are distinct.

**FORM** gives ``Phi(-beta_j)`` for each distinct design point, ``beta_j`` its distance,
summed over the points (one failure region each), with the most probable point's
``beta`` and importance factors ``alpha_i^2``. **SORM** corrects each point's share with
the main curvatures ``kappa_i`` of the failure surface there (:func:`curvatures`: from the
Hessian of ``g`` where ``g`` is continuous across the boundary, by point fitting on the
flag where it jumps). Breitung (1984): ``p = Phi(-beta) prod (1 + beta kappa_i)^(-1/2)``;
Hohenbichler and Rackwitz (1988) replace ``beta`` by ``phi(beta) / Phi(-beta)``.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy import stats

from ipcjax.counts import COUNTS
from ipcjax.errors import BadInput
from ipcjax.reliability.estimate import DesignPoint, Estimate, check_seed
from ipcjax.reliability.limit import LimitState

__all__ = ["design_points", "form", "sorm", "curvatures", "DEFAULTS"]

# r_max: how far from the origin a ray looks (|u| = 8: p = 6e-16); tol: the bisection's
# bracket on beta; angle_tol: a direction has converged when the step turns it less.
DEFAULTS = {"r_max": 8.0, "tol": 1e-3, "grid": 16, "max_iter": 20, "angle_tol": 1e-3}
# rad: design points further apart than this are different regions (at 0.05, HNFTSM's
# long-pendulum region came out twice, 0.07 rad apart, and was counted twice)
_DISTINCT = 0.2
_AROUND = 0.05  # rad: how far the saddle check looks around a stationary direction


R_MAX = 37.0  # |u| beyond which Phi(-|u|) < 6e-300: no failure probability left to find


def _check(r_max, tol, grid, max_iter, angle_tol):
    for name, v in (("r_max", r_max), ("tol", tol), ("angle_tol", angle_tol)):
        if isinstance(v, bool) or not (isinstance(v, int | float) and v > 0 and np.isfinite(v)):
            raise BadInput(f"{name} = {v!r}: must be a finite number > 0")
    if r_max > R_MAX:
        raise BadInput(
            f"r_max = {r_max:g}: must be at most {R_MAX:g} (Phi(-{R_MAX:g}) = "
            f"{stats.norm.sf(R_MAX):.0e}: a ray beyond finds no probability a float can hold)"
        )
    for name, v, least, most in (("grid", grid, 2, 1024), ("max_iter", max_iter, 1, 1000)):
        if isinstance(v, bool) or not (isinstance(v, int) and least <= v <= most):
            raise BadInput(f"{name} = {v!r}: must be an integer in {least} ... {most}")


def _ray_search(ls: LimitState, dirs, origin_failed, r_max, tol, grid):
    """``(lo, hi, found)`` per unit direction: the flag differs from the origin's first
    between ``lo`` and ``hi`` (``hi - lo <= tol``); ``found`` is false where it never does
    up to ``r_max``."""
    m, d = dirs.shape
    r = np.linspace(0.0, r_max, grid + 1)[1:]
    _, f = ls.values((dirs[:, None, :] * r[None, :, None]).reshape(-1, d))
    crossed = f.reshape(m, grid) != origin_failed
    found = crossed.any(axis=1)
    first = np.argmax(crossed, axis=1)
    hi = np.where(found, r[first], np.inf)
    lo = np.where(found & (first > 0), r[np.maximum(first - 1, 0)], 0.0)
    lo = np.where(found, lo, r_max)
    t = np.linspace(0.0, 1.0, grid + 2)[1:-1]
    while found.any() and np.max((hi - lo)[found]) > tol:
        idx = np.flatnonzero(found & (hi - lo > tol))
        rr = lo[idx, None] + (hi - lo)[idx, None] * t[None, :]
        _, f = ls.values((dirs[idx, None, :] * rr[:, :, None]).reshape(-1, d))
        crossed = f.reshape(len(idx), grid) != origin_failed
        any_c = crossed.any(axis=1)
        first = np.argmax(crossed, axis=1)
        new_hi = np.where(any_c, rr[np.arange(len(idx)), first], hi[idx])
        below = np.where(first > 0, rr[np.arange(len(idx)), np.maximum(first - 1, 0)], lo[idx])
        new_lo = np.where(any_c, below, rr[:, -1])
        lo[idx], hi[idx] = new_lo, new_hi
    return lo, hi, found


def _take_shorter(ls, alpha, lo, hi, idx, cand, origin_failed, r_max, tol, grid):
    """For each start ``idx[i]``, the candidate direction of ``cand[i]`` (``(k, c, d)``)
    with the shortest distance to failure replaces its direction if shorter by more than
    ``tol`` (``alpha``, ``lo``, ``hi`` updated in place); which ones moved."""
    k, c, d = cand.shape
    c_lo, c_hi, c_found = _ray_search(ls, cand.reshape(-1, d), origin_failed, r_max, tol, grid)
    c_lo, c_hi = c_lo.reshape(k, c), np.where(c_found, c_hi, np.inf).reshape(k, c)
    rows, pick = np.arange(k), np.argmin(c_hi, axis=1)
    better = c_hi[rows, pick] < hi[idx] - tol
    j = idx[better]
    alpha[j] = cand[rows[better], pick[better]]
    lo[j], hi[j] = c_lo[rows[better], pick[better]], c_hi[rows[better], pick[better]]
    return better


def _around(alpha, angle):
    """Directions ``angle`` rad from each of ``alpha`` ``(k, d)``, both ways along every
    axis of its tangent plane: ``(k, 2 (d - 1), d)``."""
    k, d = alpha.shape
    out = np.empty((k, 2 * (d - 1), d))
    for i, a in enumerate(alpha):
        q, _ = np.linalg.qr(np.column_stack([a, np.eye(d)]))
        t = q[:, 1:d].T
        out[i] = _unit(np.concatenate([a + np.tan(angle) * t, a - np.tan(angle) * t]))
    return out


def _unit(v):
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(n > 0, n, 1.0)


def _starts(ls: LimitState, sign: float, starts: int | None, seed: int):
    d = ls.dim
    _, dg0 = ls.gradients(np.zeros((1, d)))
    dirs = []
    if np.all(np.isfinite(dg0)) and np.linalg.norm(dg0) > 0:
        dirs.append(-sign * _unit(dg0[0]))  # HL-RF's first step from the origin
    eye = np.eye(d)
    if starts is None:
        dirs += [e for i in range(d) for e in (eye[i], -eye[i])]
    else:
        dirs += list(_unit(np.random.default_rng(seed).standard_normal((starts, d))))
    kept: list[np.ndarray] = []
    for v in dirs:
        if all(np.arccos(np.clip(v @ k, -1, 1)) > 1e-6 for k in kept):
            kept.append(v)
    return np.asarray(kept)


def design_points(
    ls: LimitState,
    *,
    starts: int | None = None,
    seed: int = 0,
    r_max: float = DEFAULTS["r_max"],
    tol: float = DEFAULTS["tol"],
    grid: int = DEFAULTS["grid"],
    max_iter: int = DEFAULTS["max_iter"],
    angle_tol: float = DEFAULTS["angle_tol"],
):
    """Distinct design points, most probable first, and the search's history.

    Args:
        ls: the limit state (it must have a gradient).
        starts: ``None``: the HL-RF direction at the origin and ``+-`` every axis;
            an integer: that many random directions (``seed``) besides the first.
        r_max, tol, grid, max_iter, angle_tol: the search (module docstring).

    Returns:
        ``(points, origin_failed, history, n_starts)``; ``history`` holds
        ``(rollouts, beta)`` after each iteration (``beta`` of the most probable point so
        far).
    """
    _check(r_max, tol, grid, max_iter, angle_tol)
    seed = check_seed(seed)
    if starts is not None:  # each start is a ray, bisected as a boundary's rays are
        most = COUNTS["rays"].maximum
        if isinstance(starts, bool) or not isinstance(starts, int) or not 1 <= starts <= most:
            raise BadInput(f"starts = {starts!r}: must be an integer in 1 ... {most:,} (rays)")
    if not ls.has_gradient:
        model = getattr(ls, "model", None)
        what = f" (limit {model.limit.text!r}: a metric that is not smooth)" if model else ""
        raise BadInput(f"FORM needs a gradient of the limit state{what}: use --method mc or subset")
    start = ls.cost
    d = ls.dim
    _, f0 = ls.values(np.zeros((1, d)))
    origin_failed = bool(f0[0])
    sign = -1.0 if origin_failed else 1.0
    alpha = _starts(ls, sign, starts, seed)
    lo, hi, found = _ray_search(ls, alpha, origin_failed, r_max, tol, grid)
    active, converged = found.copy(), np.zeros(len(alpha), bool)

    def best():
        return np.min(np.where(found, hi, np.inf)) if found.any() else np.inf

    history = [(ls.spent(start)["rollouts"], sign * best())]
    for _ in range(max_iter):
        idx = np.flatnonzero(active)
        if not len(idx):
            break
        safe_r = hi[idx] if origin_failed else lo[idx]
        _, dg = ls.gradients(alpha[idx] * safe_r[:, None])
        with np.errstate(over="ignore", invalid="ignore"):  # a gradient that blew up
            norm = np.linalg.norm(dg, axis=1)
        usable = np.isfinite(norm) & (norm > 0)
        target = -sign * _unit(np.where(usable[:, None], dg, alpha[idx]))
        turn = np.arccos(np.clip(np.sum(target * alpha[idx], 1), -1, 1))
        done = ~usable | (turn < angle_tol)
        moving, target = idx[~done], target[~done]
        stationary = list(idx[done])
        if len(moving):
            steps = np.array([1.0, 0.5, 0.25])
            cand = _unit(
                alpha[moving, None, :] + steps[None, :, None] * (target - alpha[moving])[:, None, :]
            )
            better = _take_shorter(ls, alpha, lo, hi, moving, cand, origin_failed, r_max, tol, grid)
            stationary += list(moving[~better])  # no step shortens the distance
        if stationary and d > 1:
            # a stationary direction may be a saddle (a symmetric start on a surface that
            # curves towards the origin): look around it before calling it a minimum
            st = np.asarray(stationary)
            cand = _around(alpha[st], _AROUND)
            moved = _take_shorter(ls, alpha, lo, hi, st, cand, origin_failed, r_max, tol, grid)
            stationary = list(st[~moved])
        converged[stationary] = True
        active[stationary] = False
        history.append((ls.spent(start)["rollouts"], sign * best()))

    order = np.argsort(np.where(found, hi, np.inf))
    points: list[DesignPoint] = []
    for j in order:
        if not found[j]:
            continue
        if any(np.arccos(np.clip(alpha[j] @ p.alpha, -1, 1)) < _DISTINCT for p in points):
            continue  # another start's point of the same region
        r = 0.5 * (lo[j] + hi[j])
        u = alpha[j] * r
        x = ls.physical(u[None, :]).iloc[0].to_dict()
        bracket = (-hi[j], -lo[j]) if origin_failed else (lo[j], hi[j])
        points.append(
            DesignPoint(
                tuple(map(float, u)),
                x,
                float(sign * r),
                tuple(map(float, bracket)),
                bool(converged[j]),
            )
        )
    return points, origin_failed, history, len(alpha)


def _no_point(method, ls, start, r_max, history, n_dirs, origin_failed=False):
    """No ray changed the flag: no failure seen (p = 0), or, where the origin fails, no
    safe point seen (p = 1); neither is a bound."""
    p, ci = (1.0, (float("nan"), 1.0)) if origin_failed else (0.0, (0.0, float("nan")))
    what = "safe point (the origin fails)" if origin_failed else "failure"
    region = "safe" if origin_failed else "failure"
    return Estimate(
        method=method,
        p_failure=p,
        ci=ci,
        history=tuple((r, p, *ci) for r, _ in history),
        cost=ls.spent(start),
        note=(
            f"no {what} on any of the {n_dirs} rays searched up to |u| = {r_max:g} "
            f"(Phi(-{r_max:g}) = {stats.norm.sf(r_max):.1e}); this is not a bound: a {region} "
            "region between the rays is not excluded (use subset)"
        ),
        details={"origin_failed": origin_failed},
    )


def _series(p_points, origin_failed: bool) -> float:
    """The probability of the union of the regions of distinct design points, to first
    order: the sum of theirs (exact for disjoint regions, an upper bound otherwise).
    Where the origin fails the design points bound the *safe* regions instead."""
    total = float(np.sum(p_points))
    return float(np.clip(total if not origin_failed else 1.0 - total, 0.0, 1.0))


def form(ls: LimitState, **options) -> Estimate:
    """FORM (keyword ``options``: :func:`design_points`'): ``Phi(-beta_j)`` summed over
    the distinct design points (one failure region each: a controller that fails under a
    large shock of either sign has two); ``beta`` is the most probable point's."""
    start = ls.cost
    points, origin_failed, history, n_starts = design_points(ls, **options)
    r_max = options.get("r_max", DEFAULTS["r_max"])
    if not points:
        return _no_point("form", ls, start, r_max, history, n_starts, origin_failed)
    p0 = points[0]

    def region(beta):  # the failure (or, the origin failing, the safe) region's share
        return stats.norm.sf(abs(beta))

    p = _series([region(q.beta) for q in points], origin_failed)
    ends = [_series([region(q.bracket[i]) for q in points], origin_failed) for i in (0, 1)]
    note = (
        ""
        if all(q.converged for q in points)
        else ("a design point did not converge in max_iter iterations")
    )
    if origin_failed:
        note = (note + "; " if note else "") + "the origin (every input at its median) fails"
    return Estimate(
        method="form",
        p_failure=p,
        ci=(min(ends), max(ends)),
        beta=p0.beta,
        design_points=tuple(points),
        history=tuple((r, float(stats.norm.sf(b)), np.nan, np.nan) for r, b in history),
        cost=ls.spent(start),
        note=note,
        details={
            "p_most_probable": float(stats.norm.sf(p0.beta)),
            "p_points": [float(stats.norm.sf(q.beta)) for q in points],
            "origin_failed": origin_failed,
            "starts": n_starts,
        },
    )


def curvatures(ls: LimitState, point: DesignPoint, how: str = "auto") -> tuple[np.ndarray, str]:
    """The main curvatures of the failure surface at ``point`` (positive: curving away
    from the origin, a smaller failure set than FORM's half-space), and how they were
    found.

    ``how``:

    - ``"hessian"``: the Hessian of ``g`` (forward over forward autodiff) in the tangent
      plane, divided by ``|dg/du|``. Right where ``g`` is smooth across the boundary, so
      that its level set there is the failure surface (a function, a metric threshold).
    - ``"fit"``: point fitting on the flag. A ray at angle ``t`` from the design
      direction, tangent direction ``e``, meets a surface of curvature matrix ``K`` at
      the point ``(r cos t, r sin t)`` of the surface ``u_n = beta + e'Ke y^2 / 2``, so
      ``e'Ke = 2 (r cos t - beta) / (r sin t)^2``; ``t = +-0.15`` rad along every tangent
      axis and pair of axes (bisection of the flag to 1e-5) gives ``K``. Right for the
      pendulum's failure limit, whose ``g`` jumps at the boundary (the soft maximum's
      level set there is not the failure surface: its Hessian gave curvatures of -183
      for HNTSM).
    - ``"auto"``: ``hessian`` where the limit state says its ``g`` is continuous across
      the boundary, ``fit`` elsewhere.
    """
    if how == "auto":
        how = "hessian" if ls.continuous else "fit"
    if how not in ("hessian", "fit"):
        raise BadInput(f"curvature = {how!r}: must be auto, hessian or fit")
    alpha, d = point.alpha, ls.dim
    if d == 1:
        return np.zeros(0), how
    q, _ = np.linalg.qr(np.column_stack([alpha, np.eye(d)]))
    tangent = q[:, 1:d]  # an orthonormal basis of the tangent plane
    if how == "hessian":
        r_safe = point.bracket[0] if point.beta >= 0 else -point.bracket[1]
        _, dg, h = ls.hessians((alpha * abs(r_safe))[None, :])
        return np.linalg.eigvalsh(tangent.T @ h[0] @ tangent / np.linalg.norm(dg[0])), how
    return _fitted_curvatures(ls, point, tangent), how


_FIT_ANGLE, _FIT_TOL = 0.15, 1e-5


def _fitted_curvatures(ls, point, tangent):
    alpha, k = point.alpha, tangent.shape[1]
    beta = abs(point.beta)
    pairs = [(i, j) for i in range(k) for j in range(i + 1, k)]
    axes = [tangent[:, i] for i in range(k)]
    axes += [(tangent[:, i] + s * tangent[:, j]) / np.sqrt(2) for i, j in pairs for s in (1, -1)]
    e = np.asarray(axes)
    t = _FIT_ANGLE
    dirs = np.concatenate([np.cos(t) * alpha + np.sin(t) * e, np.cos(t) * alpha - np.sin(t) * e])
    origin_failed = point.beta < 0
    lo, hi, found = _ray_search(ls, dirs, origin_failed, 2 * beta + 1, _FIT_TOL, 16)
    r = np.where(found, 0.5 * (lo + hi), np.inf)
    # the surface u_n = beta + kappa_e y^2 / 2 through the point (r cos t, r sin t) of the
    # ray, both signs of t averaged (the odd terms cancel)
    kappa_e = (2 * (r * np.cos(t) - beta) / (r * np.sin(t)) ** 2).reshape(2, -1).mean(axis=0)
    m = np.diag(kappa_e[:k])
    for n, (i, j) in enumerate(pairs):  # e'Ke along (e_i +- e_j) / sqrt(2)
        m[i, j] = m[j, i] = 0.5 * (kappa_e[k + 2 * n] - kappa_e[k + 2 * n + 1])
    return np.linalg.eigvalsh(m)


def _breitung(beta, kappa) -> float:
    factor = 1 + beta * kappa
    return float(stats.norm.sf(beta) * np.prod(factor**-0.5)) if np.all(factor > 0) else np.nan


def _hohenbichler(beta, kappa) -> float:
    factor = 1 + stats.norm.pdf(beta) / stats.norm.sf(beta) * kappa
    return float(stats.norm.sf(beta) * np.prod(factor**-0.5)) if np.all(factor > 0) else np.nan


def sorm(ls: LimitState, curvature: str = "auto", form_estimate=None, **options) -> Estimate:
    """SORM: Breitung's formula at every distinct design point, summed as FORM's are,
    the curvatures found as ``curvature`` says (:func:`curvatures`); ``details`` also
    gives Hohenbichler's value. Where the origin itself fails it is FORM's value.

    ``form_estimate``: a FORM result of the same limit state to start from (its cost is
    counted in this one's); otherwise FORM runs first, with ``options``."""
    if curvature not in ("auto", "hessian", "fit"):
        raise BadInput(f"curvature = {curvature!r}: must be auto, hessian or fit")
    start = ls.counting_from(form_estimate)
    f = form_estimate or form(ls, **options)
    if not f.design_points or f.details["origin_failed"]:
        note = f.note if not f.design_points else f.note + "; SORM gives FORM's value here"
        return dataclasses.replace(f, method="sorm", cost=ls.spent(start), note=note)
    found = [curvatures(ls, q, curvature) for q in f.design_points]
    kappas, how = [k for k, _ in found], found[0][1]
    points = f.design_points
    # Breitung's formula needs 1 + beta kappa > 0, true at every minimum of |u| on the
    # surface; where a design point is not one (the search stopped on a saddle), FORM's
    # value stands in for that point's region, and the note says so
    broken = [
        k
        for k, (q, ks) in enumerate(zip(points, kappas, strict=True))
        if not np.all(1 + q.beta * ks > 0)
    ]

    def total(formula, which):
        ps = []
        for k, (q, ks) in enumerate(zip(points, kappas, strict=True)):
            b = q.beta if which is None else q.bracket[which]
            ps.append(stats.norm.sf(b) if k in broken else formula(b, ks))
        return _series(ps, False)

    p = total(_breitung, None)
    ends = sorted([total(_breitung, 0), total(_breitung, 1)])
    hohen = total(_hohenbichler, None)
    note = f.note
    if broken:
        note = (note + "; " if note else "") + (
            f"Breitung's formula breaks down at design point(s) {[k + 1 for k in broken]} "
            "(1 + beta kappa <= 0: not a minimum of |u|, a saddle), FORM's value used there"
        )
    return Estimate(
        method="sorm",
        p_failure=p,
        ci=(ends[0], ends[1]),
        beta=f.beta,
        design_points=points,
        history=f.history + ((ls.spent(start)["rollouts"], p, np.nan, np.nan),),
        cost=ls.spent(start),
        note=note,
        details={
            "p_form": f.p_failure,
            "p_hohenbichler": hohen,
            "curvatures": [float(k) for k in kappas[0]],
            "curvatures_per_point": [[float(k) for k in ks] for ks in kappas],
            "curvature_from": how,
            "breitung_broken_at": [k + 1 for k in broken],
            "origin_failed": False,
        },
    )
