"""Gain tuning through the closed loop: parametrization (eq. 25 by construction), the
robust objective, and three optimizers at equal rollout budgets (Adam through
``jax.grad``, random search, CMA-ES)."""

from ipcjax.tuning.objective import Objective, TrainingSet, Weights, training_set
from ipcjax.tuning.optimize import SearchResult, cma_es, gradient_descent, random_search
from ipcjax.tuning.parametrize import Parametrization, make_parametrization

__all__ = [
    "Objective",
    "Parametrization",
    "SearchResult",
    "TrainingSet",
    "Weights",
    "cma_es",
    "gradient_descent",
    "make_parametrization",
    "random_search",
    "training_set",
]
