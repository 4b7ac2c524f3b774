"""Global sensitivity over a box of uncertain inputs: Sobol indices and DGSM.

**Sobol indices.** Saltelli's scheme, as ``scipy.stats.sobol_indices`` uses it: a
scrambled Sobol sequence of ``2d`` dimensions gives ``A`` and ``B`` (``n`` points each, a
power of 2), and ``AB_i`` is ``A`` with input ``i`` taken from ``B``. The ``n (d + 2)``
evaluations come from a model -- for the simulator, one sweep design run by the sweep
engine (:func:`simulator_model`) -- and the first-order and total indices, with bootstrap
intervals, from ``scipy.stats.sobol_indices`` given the precomputed ``f_A``, ``f_B``,
``f_AB``. No index is estimated here.

**Failures.** A failed rollout has no RMS; the policy is part of every result:

- ``metric="failed"``: the indices of the failure indicator itself (0/1);
- any other metric: a failed rollout takes the stated ``penalty`` (default: twice the
  largest value among the rollouts that did not fail), so the indices say what drives
  the metric, a failure counting as that bad.

**DGSM.** ``nu_i = E[(df/dz_i)^2]`` from exact gradients (forward mode through the closed
loop) at the ``A`` points, in each input's uniform coordinate ``z_i``, over the rollouts
that did not fail (a failure has no derivative). For inputs uniform on ``[a_i, b_i]``,
``S_Ti <= (b_i - a_i)^2 nu_i / (pi^2 V)`` (Sobol' and Kucherenko 2009) for a smooth ``f``;
with failures inside the box ``f`` jumps at the failure boundary and the bound need not
hold, which the result says. The shock's onset and duration act through the sample grid,
so for them the gradient is the shock's straight-through derivative
(:func:`ipcjax.model.scenarios.shock_force`): the slope over many samples, not the exact
derivative of the sampled rollout (which is zero almost everywhere).
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import warnings
from collections.abc import Callable, Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd
from scipy.stats import qmc, sobol_indices

from ipcjax import space
from ipcjax.control.registry import ControllerSpec
from ipcjax.counts import check_count
from ipcjax.errors import BadInput
from ipcjax.sensitivity.inputs import Input
from ipcjax.sensitivity.local import metric_jacobians
from ipcjax.sweep.design import Axis, SweepDesign, rollout_table
from ipcjax.sweep.population import evaluate_points, params_for_rows, row_keys

__all__ = [
    "saltelli_sample",
    "sobol_analysis",
    "dgsm",
    "autodiff_model",
    "simulator_model",
    "simulator_gradients",
    "global_sensitivity",
]


class _Interval(NamedTuple):
    low: np.ndarray
    high: np.ndarray


def saltelli_sample(inputs: Sequence[Input], n: int, seed: int = 0):
    """``(A, B, AB)`` in the uniform coordinates ``z``: shapes ``(d, n)``, ``(d, n)``,
    ``(d, d, n)`` (``AB[i]`` is ``A`` with row ``i`` from ``B``)."""
    n, d = _check_sample(inputs, n, seed)
    u = qmc.Sobol(d=2 * d, scramble=True, seed=seed).random(n).T
    lo = np.array([i.z_range[0] for i in inputs])[:, None]
    hi = np.array([i.z_range[1] for i in inputs])[:, None]
    A, B = lo + u[:d] * (hi - lo), lo + u[d:] * (hi - lo)
    AB = np.tile(A, (d, 1, 1))
    AB[np.arange(d), np.arange(d)] = B
    return A, B, AB


def _check_sample(inputs, n, seed) -> tuple[int, int]:
    """``(n, d)`` of a Saltelli sample, every count and seed checked before any work: ``n``
    a power of 2, ``n (d + 2)`` evaluations within the ``samples`` limit, distinct
    inputs, a seed in ``0 ... 2^32 - 1``."""
    inputs = list(inputs)
    if not inputs or not all(isinstance(i, Input) for i in inputs):
        raise BadInput(f"inputs = {inputs!r}: give at least one Input(name, low, high)")
    names = [i.name for i in inputs]
    if len(set(names)) != len(names):
        raise BadInput(f"inputs {names}: each name may appear once")
    whole = isinstance(n, int) and not isinstance(n, bool)
    if not whole or n < 2 or n & (n - 1):
        raise BadInput(f"n = {n!r}: must be a power of 2 (>= 2), as Sobol' balance needs")
    d = len(inputs)
    check_count("samples", n * (d + 2), f"evaluations n (d + 2) = {n:,} x {d + 2}")
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**32:
        raise BadInput(f"seed = {seed!r}: must be a whole number in 0 ... 2^32 - 1")
    return n, d


def _interval(result) -> _Interval:
    """A bootstrap interval, where every resample gave the same index (an input with no
    effect: all 0) that value at both ends; SciPy's BCa interval is NaN there."""
    low = np.atleast_1d(np.asarray(result.confidence_interval.low, float)).copy()
    high = np.atleast_1d(np.asarray(result.confidence_interval.high, float)).copy()
    dist = np.asarray(result.bootstrap_distribution, float).reshape(len(low), -1)
    same = np.all(dist == dist[:, :1], axis=1) & np.isfinite(dist[:, 0])
    low[same], high[same] = dist[same, 0], dist[same, 0]
    return _Interval(low, high)


def _points(inputs, A, B, AB) -> pd.DataFrame:
    z = np.concatenate([A, B, np.moveaxis(AB, 0, 1).reshape(len(inputs), -1)], axis=1)
    return pd.DataFrame({i.name: i.from_z(z[k]) for k, i in enumerate(inputs)})


@contextlib.contextmanager
def _numpy_global_seed(seed: int):
    """``SobolResult.bootstrap`` takes no generator and draws from NumPy's global state
    (SciPy 1.17), so the intervals would change from call to call: seed that state for the
    call, and give the caller's state back after it."""
    saved = np.random.get_state()  # noqa: NPY002 (the state SciPy's bootstrap reads)
    np.random.seed(seed % 2**32)  # noqa: NPY002 (the state SciPy's bootstrap reads)
    try:
        yield
    finally:
        np.random.set_state(saved)  # noqa: NPY002 (the state SciPy's bootstrap reads)


def sobol_analysis(
    inputs: Sequence[Input],
    model: Callable[[pd.DataFrame], pd.DataFrame],
    *,
    n: int = 256,
    metrics: Sequence[str] = ("rms_theta",),
    penalty: dict | None = None,
    seed: int = 0,
    confidence: float = 0.95,
    n_resamples: int = 999,
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """First-order and total Sobol indices with bootstrap intervals.

    Args:
        inputs: the uncertain inputs.
        model: ``points -> outputs``: a frame with one column per input in, one column per
            metric (and ``failed``, bool) out, row for row.
        n: base sample size (a power of 2); ``n (d + 2)`` evaluations.
        metrics: outputs to analyse; ``"failed"`` analyses the failure indicator.
        penalty: metric -> value given to failed rollouts (default: 2 x the largest value
            among the rollouts that did not fail).
        seed: seed of the scrambled Sobol sequence (and of the bootstrap).
        confidence, n_resamples: of the bootstrap intervals (``SobolResult.bootstrap``).

    Returns:
        ``(indices, evaluations)``: one row per metric and input (``S1``, ``S1_low``,
        ``S1_high``, ``ST``, ``ST_low``, ``ST_high``, ``variance``, ``failures``,
        ``policy``), and every evaluation with its sample block (``A``, ``B``, ``AB<i>``).
    """
    d = _check_sample(inputs, n, seed)[1]
    if not (isinstance(confidence, float | int) and 0 < confidence < 1):
        raise BadInput(f"confidence = {confidence!r}: must be in (0, 1)")
    check_count("budget", n_resamples, "n_resamples")
    check_count("samples", n_resamples * n, f"n_resamples x n = {n_resamples:,} x {n:,}")
    metrics = tuple(metrics)
    if not metrics:
        raise BadInput("metrics: name at least one metric (or 'failed')")
    A, B, AB = saltelli_sample(inputs, n, seed)
    points = _points(inputs, A, B, AB)
    out = model(points)
    if len(out) != len(points):
        raise BadInput(f"model returned {len(out)} rows for {len(points)} points")
    missing = [m for m in metrics if m != "failed" and m not in out]
    if missing:
        columns = ", ".join(c for c in out.columns if c not in points)
        raise BadInput(f"metric {missing[0]!r}: not among the model's outputs ({columns})")
    failed = out["failed"].to_numpy(bool) if "failed" in out else np.zeros(len(out), bool)
    block = np.repeat(["A", "B", *[f"AB{i}" for i in range(d)]], n)
    evaluations = pd.concat([points, out.drop(columns=list(points), errors="ignore")], axis=1)
    evaluations["block"] = block
    rows = []
    for metric in metrics:
        if metric == "failed":
            y = failed.astype(float)
            policy = "indicator of failure"
        else:
            y = out[metric].to_numpy(float).copy()
            ok = ~failed & np.isfinite(y)
            worst = np.max(y[ok]) if ok.any() else 1.0
            fill = (penalty or {}).get(metric, 2.0 * worst)
            y[~ok] = fill
            policy = (
                f"failed rollouts set to {fill:.4g}"
                + ("" if (penalty or {}).get(metric) is not None else " (2 x the worst survivor)")
                if (~ok).any()
                else "no failures"
            )
        f_A, f_B, f_AB = y[:n], y[n : 2 * n], y[2 * n :].reshape(d, n)
        if np.ptp(y) == 0:  # a constant output has no variance to share out
            s1 = st = np.zeros(d)
            ci1 = cit = _Interval(np.full(d, np.nan), np.full(d, np.nan))
            policy += "; constant output: every index is 0"
        else:
            res = sobol_indices(
                func={"f_A": f_A[None], "f_B": f_B[None], "f_AB": f_AB[:, None]}, n=n
            )
            with warnings.catch_warnings(), _numpy_global_seed(seed):
                warnings.simplefilter("ignore")  # SciPy warns when BCa falls back; they stand
                boot = res.bootstrap(confidence_level=confidence, n_resamples=n_resamples)
            s1, st = np.atleast_1d(res.first_order), np.atleast_1d(res.total_order)
            ci1, cit = _interval(boot.first_order), _interval(boot.total_order)
        for k, inp in enumerate(inputs):
            rows.append(
                {
                    "metric": metric,
                    "input": inp.name,
                    "S1": float(s1[k]),
                    "S1_low": float(np.atleast_1d(ci1.low)[k]),
                    "S1_high": float(np.atleast_1d(ci1.high)[k]),
                    "ST": float(st[k]),
                    "ST_low": float(np.atleast_1d(cit.low)[k]),
                    "ST_high": float(np.atleast_1d(cit.high)[k]),
                    "variance": float(np.var(np.concatenate([f_A, f_B]))),
                    "n": n,
                    "evaluations": n * (d + 2),
                    "failures": int(failed.sum()),
                    "policy": policy,
                }
            )
    return pd.DataFrame(rows), evaluations


def autodiff_model(f: Callable, batch: int = 256) -> Callable:
    """A gradient model from a JAX function ``f(z: (d,)) -> (s,)`` (all evaluations
    succeed): ``z (n, d) -> (values (n, s), jacobians (n, s, d), ok (n,))``."""
    jac = jax.jit(jax.vmap(jax.jacfwd(f)))
    val = jax.jit(jax.vmap(f))

    def model(z):
        vals, jacs = [], []
        for s in range(0, len(z), batch):
            zz = jnp.asarray(z[s : s + batch])
            vals.append(np.asarray(val(zz)))
            jacs.append(np.asarray(jac(zz)))
        v = np.concatenate(vals)
        return v, np.concatenate(jacs), np.ones(len(v), bool)

    return model


def dgsm(
    inputs: Sequence[Input],
    grad_model: Callable,
    *,
    n: int = 256,
    metrics: Sequence[str] = ("rms_theta",),
    seed: int = 0,
    variance: dict | None = None,
) -> pd.DataFrame:
    """``nu_i = E[(df/dz_i)^2]`` at the ``A`` points of :func:`saltelli_sample` (the same
    sample as the Sobol indices for the same ``n`` and ``seed``), and the bound it gives
    on the total index, ``(b_i - a_i)^2 nu_i / (pi^2 V)``.

    Args:
        grad_model: ``z (n, d) -> (values (n, s), jacobians (n, s, d), ok (n,))``.
        variance: metric -> ``V`` for the bound (default: the variance of the values at the
            points that did not fail).
    """
    A, _, _ = saltelli_sample(inputs, n, seed)
    values, jac, ok = grad_model(A.T)
    widths = np.array([i.z_range[1] - i.z_range[0] for i in inputs])
    rows = []
    for s, metric in enumerate(metrics):
        g = jac[ok, s, :]
        nu = np.mean(g**2, axis=0)
        V = (variance or {}).get(metric, float(np.var(values[ok, s])))
        for k, inp in enumerate(inputs):
            rows.append(
                {
                    "metric": metric,
                    "input": inp.name,
                    "nu": float(nu[k]),
                    "ST_bound": float(widths[k] ** 2 * nu[k] / (math.pi**2 * V))
                    if V > 0
                    else np.nan,
                    "n_used": int(ok.sum()),
                    "failures": int((~ok).sum()),
                }
            )
    return pd.DataFrame(rows)


_BASE = SweepDesign(seeds=1)


def _design(points: pd.DataFrame, controller, base: SweepDesign | None) -> SweepDesign:
    """One rollout per row of ``points`` (a zip design over its columns)."""
    base = base or _BASE
    for name in points.columns:
        space.info(name, controller)  # the names must be parameters of this controller
    axes = tuple(Axis(name, values=tuple(points[name])) for name in points.columns)
    return dataclasses.replace(base, axes=axes, kind="zip", controllers=(controller,), seeds=1)


def simulator_model(controller: str, base: SweepDesign | None = None) -> Callable:
    """The closed loop as a model for :func:`sobol_analysis`: every point is one rollout of
    ``controller`` (seed ``base.first_seed``), run by the sweep engine in one design whose
    scenario, horizon and fixed values come from ``base``."""

    base = base or _BASE

    def model(points: pd.DataFrame) -> pd.DataFrame:
        return evaluate_points(base, controller, points).drop(columns=["rollout"])

    return model


def simulator_gradients(
    controller: str,
    inputs: Sequence[Input],
    metrics: Sequence[str],
    base: SweepDesign | None = None,
    batch: int = 32,
) -> Callable:
    """Exact gradients of the metrics in each input's uniform coordinate, for :func:`dgsm`."""
    spec = ControllerSpec(controller)

    def model(z: np.ndarray):
        values = {i.name: i.from_z(z[:, k]) for k, i in enumerate(inputs)}
        design = _design(pd.DataFrame(values), controller, base)
        table = rollout_table(design)
        params = params_for_rows(design, spec, table)
        keys = row_keys(table)
        config = design.sim_config(spec, surrogates=True)
        names, logs = [i.name for i in inputs], [i.log for i in inputs]
        # the one derivative path (sensitivity.local): in each input's uniform coordinate
        V, J, failed = metric_jacobians(config, names, metrics, params, keys, z, logs, batch)
        return V, J, ~failed

    return model


def global_sensitivity(
    controller: str,
    inputs: Sequence[Input],
    *,
    n: int = 256,
    metrics: Sequence[str] = ("rms_theta", "rms_x"),
    base: SweepDesign | None = None,
    seed: int = 0,
) -> pd.DataFrame:
    """Sobol indices (penalty policy) of ``metrics`` and of the failure indicator, and the
    DGSM of ``metrics`` with their bound on the total index, over one sample."""
    sob, evals = sobol_analysis(
        inputs, simulator_model(controller, base), n=n, metrics=("failed", *metrics), seed=seed
    )
    dg = dgsm(
        inputs,
        simulator_gradients(controller, inputs, metrics, base),
        n=n,
        metrics=metrics,
        seed=seed,
    )
    table = sob.merge(dg, on=["metric", "input"], how="left", suffixes=("", "_dgsm"))
    table.insert(0, "controller", controller)
    table["bound_applies"] = table["failures"] == 0
    return table
