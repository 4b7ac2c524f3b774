"""Subset simulation (Au and Beck, 2001): a small probability as a product of large ones.

Level 0 is crude Monte Carlo with ``n`` points. Each level then takes the ``p0 n`` points
with the lowest ``g`` (``p0 = 0.1``), sets the threshold ``b`` halfway between the last one
taken and the next, and grows a Markov chain of ``1 / p0`` states from each of them,
conditioned on ``g <= b``: the ``n`` new points are distributed as the inputs given
``g <= b``. The levels stop when at least ``p0 n`` points fail, and

    ``p = p0^L * (failures at level L) / n``.

Two samplers grow the chains; every level's chains step together, one batch of rollouts
per step:

- ``"mma"`` (default), the modified Metropolis algorithm (Au and Beck's component-wise
  sampler): every coordinate proposes ``u_k + spread * N(0, 1)`` and keeps it with
  probability ``min(1, phi(candidate) / phi(u_k))``; the moved point is kept if
  ``g <= b``. A point that no coordinate moved costs no rollout.
- ``"acs"``, adaptive conditional sampling (Papaioannou, Betz, Zwirglmaier and Straub,
  2015, Probabilistic Engineering Mechanics 41): the candidate ``v = rho u + sigma xi``,
  ``xi ~ N(0, I)``, ``rho = sqrt(1 - sigma^2)`` per coordinate, leaves the standard normal
  invariant, so it is kept if ``g(v) <= b`` alone; ``sigma_k = min(1, lambda s_k)`` with
  ``s_k`` the spread of the level's seeds in coordinate ``k``, and ``lambda`` adapted after
  every step toward 44 % of candidates kept (``log lambda += (kept - 0.44) / sqrt(step)``),
  carried from level to level. Every candidate costs a rollout.

Measured (linear limit states, 40 runs of 2 000 points per level at ``p = 1.42e-4``): the
estimates' spread (actual coefficient of variation) is 0.17 with ``"acs"`` against 0.29
with ``"mma"`` in one dimension, mean 0.98 against 0.90 of the exact value, for 7 535
against 5 709 rollouts: 3.2 % of crude MC's rollouts for the same actual spread against
7.0 %; in four dimensions 0.18 against 0.21 at equal cost; at ``p = 1e-6`` in two
dimensions (60 runs of 1 000) 0.45 against 0.65. ``"mma"`` stays the default because the
reported (upper-bound) coefficient of variation, which the intervals use, prices aCS's
extra rollouts higher than its smaller spread: on HNTSM's closed-form case (p = 6.73e-6)
aCS gives 6.56e-6 [2.29e-6, 1.88e-5] with 11 000 rollouts, MMA 4.70e-6 [1.17e-6,
1.88e-5] with 7 549. Neither finds the ELM controllers' long-pendulum failure
(docs/reliability.md): that is the limit state's doing, not the sampler's.

The coefficient of variation of each level, ``delta_i^2 = (1 - p_i) / (p_i n) (1 +
gamma_i)`` (Au and Beck's eqs. 28-29), counts the correlation within the chains
(``gamma_i``); the levels' are added as if fully correlated, ``delta = sum delta_i``, Au
and Beck's upper bound (:func:`_cov` says why). The interval ``p exp(+-1.96 delta)`` is a
log-normal one, approximate and on the safe side: subset simulation has no exact
interval.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import stats

from ipcjax.counts import check_count
from ipcjax.errors import BadInput
from ipcjax.reliability.estimate import Estimate, check_seed, clopper_pearson
from ipcjax.reliability.limit import LimitState

__all__ = ["subset_simulation", "chain_gamma", "SAMPLERS"]

_Z = stats.norm.ppf(0.975)
SAMPLERS = ("mma", "acs")
_ACS_START = 0.6  # aCS's first scale lambda (Papaioannou et al.'s choice)
_ACS_TARGET = 0.44  # the share of candidates aCS aims to keep


def chain_gamma(indicator: np.ndarray) -> float:
    """Au and Beck's ``gamma`` (eq. 29) of indicators ``(chains, states)``: how much the
    correlation along the chains inflates the variance of their mean."""
    nc, ns = indicator.shape
    p = indicator.mean()
    r0 = p * (1 - p)
    if r0 <= 0 or ns < 2:
        return 0.0
    gamma = 0.0
    n = nc * ns
    for k in range(1, ns):
        r = np.sum(indicator[:, : ns - k] * indicator[:, k:]) / (n - k * nc) - p**2
        gamma += 2 * (1 - k / ns) * r / r0
    return float(gamma)


def _cov(deltas) -> float:
    """The coefficient of variation of the product of the levels' estimates, their
    correlation taken as full (Au and Beck's upper bound, ``sum delta_i``): the bound
    without it (``sqrt(sum delta_i^2)``) covered the exact value in only 72 % of 60 runs
    of a linear limit state at ``p = 3.2e-5``, where a 95 % interval must (tested)."""
    return float(sum(deltas))


def _interval(p: float, deltas) -> tuple[float, float]:
    delta = _cov(deltas)
    return p * math.exp(-_Z * delta), p * math.exp(_Z * delta)


def subset_simulation(
    ls: LimitState,
    n: int = 2000,
    p0: float = 0.1,
    seed: int = 0,
    max_levels: int = 10,
    spread: float = 1.0,
    sampler: str = "mma",
) -> Estimate:
    """Subset simulation with ``n`` points per level (module docstring).

    Args:
        ls: the limit state.
        n: points per level; ``p0 n`` must be a whole number of chains and ``1 / p0`` a
            whole number of states.
        p0: the conditional probability of a level.
        seed: the ``numpy`` generator of every draw.
        max_levels: levels after level 0 before giving up (``p`` below ``p0^max_levels``
            is then reported as an upper estimate).
        spread: ``"mma"``: standard deviation of the proposal, per coordinate.
        sampler: ``"mma"`` (modified Metropolis) or ``"acs"`` (adaptive conditional
            sampling); see the module docstring.
    """
    n = check_count("samples", n, "n")
    if n < 10:
        raise BadInput(f"n = {n!r}: must be an integer >= 10 (points per level)")
    if isinstance(p0, bool) or not (isinstance(p0, float | int) and 0 < p0 < 1):
        raise BadInput(f"p0 = {p0!r}: must be in (0, 1)")
    nc, ns = round(p0 * n), round(1 / p0)
    if not (math.isclose(nc, p0 * n) and math.isclose(ns, 1 / p0) and nc * ns == n):
        raise BadInput(
            f"n = {n}, p0 = {p0:g}: p0 n chains of 1/p0 states must make n (e.g. n = 2000, "
            "p0 = 0.1)"
        )
    max_levels = check_count("levels", max_levels, "max_levels")
    seed = check_seed(seed)
    if not (isinstance(spread, float | int) and spread > 0 and math.isfinite(spread)):
        raise BadInput(f"spread = {spread!r}: must be a finite number > 0")
    if sampler not in SAMPLERS:
        raise BadInput(f"sampler = {sampler!r}: must be one of {', '.join(SAMPLERS)}")
    scale = _ACS_START
    start = ls.cost
    rng = np.random.default_rng(seed)
    d = ls.dim
    u = rng.standard_normal((n, d))
    g, failed = ls.values(u)
    chains_failed = failed.reshape(1, n)  # level 0: independent samples, gamma = 0
    levels, history = [], []
    p_level_product, deltas = 1.0, []
    level = 0
    while True:
        n_failed = int(np.sum(failed))
        gamma = 0.0 if level == 0 else chain_gamma(chains_failed)
        if n_failed >= nc or level == max_levels:
            p_last = n_failed / n
            break
        order = np.argsort(g, kind="stable")
        b = 0.5 * (g[order[nc - 1]] + g[order[nc]])
        if not b > 0:  # ties at the failure boundary: the failures are enough
            p_last = n_failed / n
            break
        # this level's conditional probability is p0 by construction; its variance counts
        # the chains that made its points
        below = (g <= b).reshape(chains_failed.shape)
        gamma_b = 0.0 if level == 0 else chain_gamma(below)
        deltas.append(math.sqrt((1 - p0) / (n * p0) * (1 + gamma_b)))
        p_level_product *= p0
        history.append(
            (ls.spent(start)["rollouts"], p_level_product, *_interval(p_level_product, deltas))
        )
        seeds, g_seeds = u[order[:nc]], g[order[:nc]]
        u_c = np.empty((nc, ns, d))
        g_c = np.empty((nc, ns))
        f_c = np.empty((nc, ns), bool)
        u_c[:, 0], g_c[:, 0], f_c[:, 0] = seeds, g_seeds, failed[order[:nc]]
        state, g_state, f_state = seeds.copy(), g_seeds.copy(), failed[order[:nc]].copy()
        accepted = proposed = 0
        seed_spread = np.std(seeds, axis=0)
        for k in range(1, ns):
            if sampler == "acs":
                sigma = np.minimum(1.0, scale * seed_spread)
                cand = np.sqrt(1 - sigma**2) * state + sigma * rng.standard_normal((nc, d))
                moved = np.arange(nc)
            else:
                cand = state + spread * rng.standard_normal((nc, d))
                keep = rng.random((nc, d)) < np.exp(-0.5 * (cand**2 - state**2))
                cand = np.where(keep, cand, state)
                moved = np.flatnonzero(keep.any(axis=1))  # an unmoved point needs no rollout
            if len(moved):
                g_new, f_new = ls.values(cand[moved])
                ok = g_new <= b
                rows = moved[ok]
                state[rows], g_state[rows], f_state[rows] = cand[rows], g_new[ok], f_new[ok]
                accepted += int(ok.sum())
                proposed += len(moved)
                if sampler == "acs":  # toward 44 % kept, in steps shrinking as 1 / sqrt(k)
                    scale *= math.exp((ok.mean() - _ACS_TARGET) / math.sqrt(k))
            u_c[:, k], g_c[:, k], f_c[:, k] = state, g_state, f_state
        levels.append(
            {
                "threshold": float(b),
                "acceptance": accepted / proposed if proposed else 0.0,
                "gamma_threshold": gamma_b,
            }
        )
        u, g, failed = u_c.reshape(n, d), g_c.reshape(n), f_c.reshape(n)
        chains_failed = f_c
        level += 1
    p = p_level_product * p_last
    note = ""
    if level == 0:  # level 0 is crude Monte Carlo: its exact interval (also for p = 0, 1)
        low, high = clopper_pearson(n_failed, n)
        cov = math.sqrt((1 - p) / (n * p)) if 0 < p < 1 else None
    elif p_last > 0:
        deltas.append(math.sqrt((1 - p_last) / (n * p_last) * (1 + gamma)))
        low, high = _interval(p, deltas)
        high = min(high, 1.0)
        cov = _cov(deltas)
    else:
        low, high = 0.0, p_level_product * clopper_pearson(0, n)[1]
        cov = None
        note = (
            f"no failure after {level} levels: p below about {high:.2g} (p0^L times the "
            "binomial 95 % bound of the last level; approximate)"
        )
    if level == max_levels and p_last > 0 and n_failed < nc:
        note = f"stopped at max_levels = {max_levels} with {n_failed} failures in the last level"
    history.append((ls.spent(start)["rollouts"], p, low, high))
    return Estimate(
        method="subset",
        p_failure=float(p),
        ci=(float(low), float(high)),
        cov=cov,
        history=tuple(history),
        cost=ls.spent(start),
        note=note,
        details={
            "levels": level,
            "n_per_level": n,
            "p0": p0,
            "sampler": sampler,
            "failures_last_level": n_failed,
            "gamma_last_level": gamma,
            "cov_uncorrelated": float(math.sqrt(sum(x * x for x in deltas))),
            "thresholds": [lv["threshold"] for lv in levels],
            "acceptance": [lv["acceptance"] for lv in levels],
        },
    )
