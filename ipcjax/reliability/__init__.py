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
  what ``ipcjax reliability`` runs.

docs/reliability.md shows them on the six controllers and says how far each can be
trusted.
"""

from __future__ import annotations

from ipcjax.errors import BadInput
from ipcjax.reliability.estimate import DesignPoint, Estimate, clopper_pearson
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
    "Estimate",
    "DesignPoint",
    "clopper_pearson",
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


def analyse(model: ReliabilityModel | LimitState, method: str = "subset", **options) -> Estimate:
    """The failure probability of ``model`` (or of any limit state) by ``method``, one of
    :data:`METHODS`; ``options`` go to the method (``n``, ``seed``, ``r_max`` ...)."""
    if method not in METHODS:
        raise BadInput(f"method = {method!r}: must be one of {', '.join(METHODS)}")
    ls = model if isinstance(model, LimitState) else PendulumLimitState(model)
    try:
        return METHODS[method](ls, **options)
    except TypeError as exc:  # an option this method does not take
        raise BadInput(f"method {method}: {exc}") from None
