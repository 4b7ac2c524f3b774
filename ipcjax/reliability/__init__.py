"""Failure probabilities: how likely a controller is to lose the pendulum under a stated
model of uncertainty, with an interval and the rollouts it cost.

- :mod:`~ipcjax.reliability.model`: the uncertainty model (random inputs with
  distributions, fixed settings, the limit state) and its TOML file;
- :mod:`~ipcjax.reliability.limit`: the limit state ``g(u)`` in standard-normal space,
  values through the population evaluator, derivatives by autodiff;
- the methods, each returning an :class:`~ipcjax.reliability.estimate.Estimate`:
  :func:`monte_carlo` (the baseline, exact binomial interval), :func:`form` and
  :func:`sorm` (design points by gradient steps), :func:`importance_sampling` (around the
  design points) and :func:`subset_simulation` (Au and Beck);
- :func:`analyse`: a model (or a limit state) and a method's name in, an estimate out --
  what ``ipcjax reliability`` runs; with ``elm_seeds`` the mean over ELM seeds
  (:func:`~ipcjax.reliability.estimate.over_seeds`).

docs/reliability.md shows them on the six controllers and says how far each can be
trusted.
"""

from __future__ import annotations

import dataclasses
import inspect

from ipcjax.counts import check_count
from ipcjax.errors import BadInput
from ipcjax.reliability.estimate import DesignPoint, Estimate, clopper_pearson, over_seeds
from ipcjax.reliability.form import design_points, form, sorm
from ipcjax.reliability.importance import importance_sampling
from ipcjax.reliability.limit import FunctionLimitState, LimitState, PendulumLimitState
from ipcjax.reliability.mc import monte_carlo, rollouts_needed
from ipcjax.reliability.model import (
    Limit,
    RandomInput,
    ReliabilityModel,
    load_model,
    model_from_dict,
)
from ipcjax.reliability.subset import subset_simulation

__all__ = [
    "METHODS",
    "analyse",
    "check_options",
    "work_bound",
    "Estimate",
    "DesignPoint",
    "clopper_pearson",
    "over_seeds",
    "design_points",
    "form",
    "sorm",
    "importance_sampling",
    "monte_carlo",
    "rollouts_needed",
    "subset_simulation",
    "LimitState",
    "FunctionLimitState",
    "PendulumLimitState",
    "Limit",
    "RandomInput",
    "ReliabilityModel",
    "load_model",
    "model_from_dict",
]

METHODS = {
    "mc": monte_carlo,
    "form": form,
    "sorm": sorm,
    "is": importance_sampling,
    "subset": subset_simulation,
}


def _keywords(fn) -> set[str]:
    return {
        name
        for name, p in inspect.signature(fn).parameters.items()
        if p.kind in (p.KEYWORD_ONLY, p.POSITIONAL_OR_KEYWORD) and name != "ls"
    }


def _method_options() -> dict[str, frozenset[str]]:
    """The options each method takes: its keywords, and FORM's for those that run FORM
    first (``is`` and ``sorm``; ``is`` keeps its own ``seed``, that of its draws)."""
    search = _keywords(design_points)
    return {
        "mc": frozenset(_keywords(monte_carlo)),
        "form": frozenset(search),
        "sorm": frozenset(_keywords(sorm) | search),
        "is": frozenset(_keywords(importance_sampling) | search),  # seed: its draws
        "subset": frozenset(_keywords(subset_simulation)),
    }


def check_options(method: str, options) -> None:
    """Refuse an option ``method`` does not take, naming the methods that take it (an
    option silently ignored would answer another question than the one asked)."""
    taken = _method_options()
    for name in options:
        if name not in taken[method]:
            others = [m for m, names in taken.items() if name in names]
            where = f"an option of {', '.join(others)}" if others else "no method takes it"
            raise BadInput(f"method {method} does not take the option {name} ({where})")


def work_bound(model: ReliabilityModel, method: str, options: dict, elm_seeds=None) -> int:
    """Rollouts times samples per rollout that ``method`` may spend on ``model``, from the
    counts alone: ``n`` (mc, is: FORM's search besides), ``n (max_levels + 1)`` (subset),
    times ``elm_seeds``; 0 for FORM and SORM, whose search is bounded by its own settings."""

    defaults = {m: inspect.signature(fn).parameters for m, fn in METHODS.items()}

    def get(name):
        return options.get(name, defaults[method][name].default)

    if method in ("mc", "is"):
        rollouts = check_count("samples", get("n"), "n")
    elif method == "subset":
        n = check_count("samples", get("n"), "n")
        rollouts = n * (check_count("levels", get("max_levels"), "max_levels") + 1)
    else:
        return 0
    seeds = 1 if elm_seeds is None else elm_seeds
    return rollouts * seeds * model.design.n_steps


def analyse(
    model: ReliabilityModel | LimitState,
    method: str = "subset",
    elm_seeds: int | None = None,
    **options,
) -> Estimate:
    """The failure probability of ``model`` (or of any limit state) by ``method``, one of
    :data:`METHODS`; ``options`` go to the method (``n``, ``seed``, ``r_max`` ...): one it
    does not take is refused (:func:`check_options`), and so is a run whose rollouts times
    samples exceed ``COUNTS["rollout_steps"]`` (:func:`work_bound`), before any rollout.

    ``elm_seeds = K`` makes the ELM's random features part of the uncertainty: the model is
    analysed at ELM seeds ``model.seed .. model.seed + K - 1`` (each with its own sampling
    seed, ``seed + k``) and the estimates averaged (:func:`over_seeds`); the limit state
    stays a deterministic function of the inputs at each seed."""
    if method not in METHODS:
        raise BadInput(f"method = {method!r}: must be one of {', '.join(METHODS)}")
    check_options(method, options)
    if elm_seeds is not None:
        elm_seeds = check_count("elm_seeds", elm_seeds)
    if isinstance(model, ReliabilityModel):
        work = work_bound(model, method, options, elm_seeds)
        if work:
            check_count("rollout_steps", work, f"rollouts x samples per rollout of {method}")
    if elm_seeds is not None:
        return _over_elm_seeds(model, method, elm_seeds, options)
    ls = model if isinstance(model, LimitState) else PendulumLimitState(model)
    return METHODS[method](ls, **options)


def _over_elm_seeds(model, method: str, k, options: dict) -> Estimate:
    if isinstance(model, LimitState):
        raise BadInput("elm_seeds: a limit state has no ELM seed; give a ReliabilityModel")
    if k > 1 and not model.structure.uses_key:
        raise BadInput(
            f"elm_seeds = {k}: {model.structure.name} draws no random features, every seed "
            "is the same rollout; leave elm_seeds out"
        )
    seeds = [model.seed + j for j in range(k)]
    estimates = []
    for j, s in enumerate(seeds):
        design = dataclasses.replace(model.design, first_seed=s)
        opts = dict(options)
        if method not in ("form", "sorm"):  # independent draws per seed: their spread counts
            opts["seed"] = options.get("seed", 0) + j
        estimates.append(analyse(dataclasses.replace(model, design=design), method, **opts))
    return over_seeds(estimates, seeds)
