"""Three ways to lower an :class:`~ipcjax.tuning.objective.Objective` at a fixed budget.

- :func:`gradient_descent`: Adam through the closed loop (``jax.value_and_grad``), with
  global-norm clipping; a non-finite loss or gradient skips the update
  (``optax.apply_if_finite``) and is counted.
- :func:`random_search`: Gaussian samples around the start, in the same parametrization.
- :func:`cma_es`: CMA-ES from the ``cma`` package; each generation is one vmapped batch.

The budget is counted in rollouts: a gradient step on ``B`` training rollouts costs ``B``
(its backward pass is reported as wall time, not hidden); a candidate evaluated by a
gradient-free method costs ``B`` too. Every method returns the best point it evaluated.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
import optax

from ipcjax.errors import BadInput

__all__ = ["Step", "SearchResult", "gradient_descent", "random_search", "cma_es"]


@dataclasses.dataclass(frozen=True)
class Step:
    """One iteration (or generation) of a search."""

    iteration: int
    loss: float  # the objective at the evaluated point (best of a generation)
    grad_norm: float  # global gradient norm (nan for gradient-free methods)
    rollouts: int  # rollouts used so far
    seconds: float  # wall time so far
    skipped: bool = False  # a non-finite loss or gradient: the update was not applied
    theta: np.ndarray | None = None  # the point evaluated (best of a generation)


@dataclasses.dataclass(frozen=True)
class SearchResult:
    method: str
    theta: np.ndarray  # the best point evaluated
    loss: float  # its objective
    history: tuple[Step, ...]
    rollouts: int
    seconds: float
    skipped: int  # updates skipped for a non-finite loss or gradient


def gradient_descent(
    objective: Callable,
    theta0,
    *,
    steps: int = 40,
    learning_rate: float = 0.05,
    clip: float = 1.0,
    rollouts_per_eval: int = 1,
    on_step: Callable[[Step], None] | None = None,
) -> SearchResult:
    """Adam with global-norm clipping; the best evaluated iterate is returned.

    Args:
        objective: ``theta -> scalar`` (traceable).
        theta0: the start, shape ``(d,)``.
        steps: the fixed iteration budget.
        learning_rate, clip: Adam's step size and the global-norm clip of the gradient.
        rollouts_per_eval: rollouts one evaluation costs (for the budget count).
        on_step: called with each :class:`Step` (progress lines).
    """
    _positive_int("steps", steps)
    # Cosine decay to a tenth: large early steps, then a settle (the loss surface of a
    # sliding-mode loop is rough, and the best iterate is kept in any case).
    schedule = optax.cosine_decay_schedule(learning_rate, steps, alpha=0.1)
    inner = optax.chain(optax.clip_by_global_norm(clip), optax.adam(schedule))
    opt = optax.apply_if_finite(inner, max_consecutive_errors=steps + 1)
    value_and_grad = jax.jit(jax.value_and_grad(objective))

    @jax.jit
    def update(theta, grad, state, loss):
        # A non-finite loss makes the whole gradient non-finite, so apply_if_finite skips
        # it: the parameters stay where they are.
        grad = jnp.where(jnp.isfinite(loss), grad, jnp.nan)
        updates, state = opt.update(grad, state, theta)
        return optax.apply_updates(theta, updates), state

    theta = jnp.asarray(theta0, float)
    with jax.numpy_dtype_promotion("standard"):
        state = opt.init(theta)
    start = time.perf_counter()
    history, best, skipped = [], (np.inf, np.asarray(theta)), 0
    for i in range(steps + 1):
        evaluated = theta
        loss, grad = value_and_grad(theta)
        loss = float(loss)
        finite = np.isfinite(loss) and bool(jnp.all(jnp.isfinite(grad)))
        if np.isfinite(loss) and loss < best[0]:
            best = (loss, np.asarray(theta))
        if i < steps:  # the last evaluation only scores the final iterate
            # optax's schedules mix an int32 step count with floats: standard promotion
            with jax.numpy_dtype_promotion("standard"):
                theta, state = update(theta, grad, state, loss)
            skipped += not finite
        step = Step(
            i,
            loss,
            float(optax.tree.norm(grad)),
            (i + 1) * rollouts_per_eval,
            time.perf_counter() - start,
            skipped=not finite,
            theta=np.asarray(evaluated),
        )
        history.append(step)
        if on_step is not None:
            on_step(step)
    return SearchResult(
        "gradient (Adam)",
        best[1],
        best[0],
        tuple(history),
        (steps + 1) * rollouts_per_eval,
        time.perf_counter() - start,
        skipped,
    )


def _batched(objective: Callable) -> Callable:
    return jax.jit(jax.vmap(objective))


def random_search(
    objective: Callable,
    theta0,
    *,
    budget: int,
    rollouts_per_eval: int,
    sigma: float = 0.5,
    batch: int = 8,
    seed: int = 0,
    on_step: Callable[[Step], None] | None = None,
) -> SearchResult:
    """Gaussian samples ``theta0 + sigma N(0, I)``, ``batch`` candidates per vmapped call,
    until ``budget`` rollouts are spent; the start itself is the first candidate."""
    return _population_search(
        "random search",
        objective,
        theta0,
        budget=budget,
        rollouts_per_eval=rollouts_per_eval,
        batch=batch,
        propose=_random_proposals(np.asarray(theta0, float), sigma, seed),
        on_step=on_step,
    )


def _random_proposals(theta0, sigma, seed):
    rng = np.random.default_rng(seed)
    first = [True]

    def ask(n):
        x = theta0 + sigma * rng.standard_normal((n, theta0.size))
        if first[0]:
            x[0] = theta0
            first[0] = False
        return x

    return ask, lambda x, f: None


def cma_es(
    objective: Callable,
    theta0,
    *,
    budget: int,
    rollouts_per_eval: int,
    sigma: float = 0.5,
    popsize: int = 8,
    seed: int = 0,
    on_step: Callable[[Step], None] | None = None,
) -> SearchResult:
    """CMA-ES (the ``cma`` package's ask/tell loop); each generation is one vmapped batch."""
    import cma

    es = cma.CMAEvolutionStrategy(
        np.asarray(theta0, float),
        sigma,
        {"popsize": popsize, "seed": seed + 1, "verbose": -9},  # cma: seed 0 means "random"
    )

    def ask(n):
        del n
        return np.asarray(es.ask())

    def tell(x, f):
        # cma needs finite values: a non-finite candidate is ranked last
        es.tell(list(x), [float(v) if np.isfinite(v) else 1e300 for v in f])

    return _population_search(
        "CMA-ES",
        objective,
        theta0,
        budget=budget,
        rollouts_per_eval=rollouts_per_eval,
        batch=popsize,
        propose=(ask, tell),
        on_step=on_step,
    )


def _population_search(
    method, objective, theta0, *, budget, rollouts_per_eval, batch, propose, on_step
) -> SearchResult:
    _positive_int("budget", budget)
    ask, tell = propose
    evaluate = _batched(objective)
    start = time.perf_counter()
    best = (np.inf, np.asarray(theta0, float))
    history, used, i = [], 0, 0
    while used + rollouts_per_eval <= budget:
        n = min(batch, (budget - used) // rollouts_per_eval)
        x = ask(batch)
        f = np.asarray(evaluate(jnp.asarray(x)))  # one compiled batch shape
        if n == batch:
            tell(x, f)
        else:  # the budget's last, partial generation: only n candidates are counted
            x, f = x[:n], f[:n]
        used += n * rollouts_per_eval
        j = int(np.nanargmin(np.where(np.isfinite(f), f, np.inf)))
        if np.isfinite(f[j]) and f[j] < best[0]:
            best = (float(f[j]), np.asarray(x[j]))
        step = Step(i, float(f[j]), float("nan"), used, time.perf_counter() - start, theta=x[j])
        history.append(step)
        if on_step is not None:
            on_step(step)
        i += 1
    return SearchResult(
        method, best[1], best[0], tuple(history), used, time.perf_counter() - start, 0
    )


def _positive_int(name, v):
    if isinstance(v, bool) or not isinstance(v, int) or v < 1:
        raise BadInput(f"{name} = {v!r}: must be an integer >= 1")
