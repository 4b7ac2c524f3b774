"""Sensitivity analysis: which gain, physical parameter or disturbance drives each metric,
and where. Local derivatives over a population (autodiff), one-at-a-time curves, Sobol
indices from the sweep engine with SciPy's estimators, and DGSM from exact gradients."""

from ipcjax.sensitivity.globalsa import (
    autodiff_model,
    dgsm,
    global_sensitivity,
    saltelli_sample,
    simulator_gradients,
    simulator_model,
    sobol_analysis,
)
from ipcjax.sensitivity.inputs import Input
from ipcjax.sensitivity.local import DEFAULT_METRICS, default_names, local_sensitivities
from ipcjax.sensitivity.oat import one_at_a_time

__all__ = [
    "DEFAULT_METRICS",
    "Input",
    "autodiff_model",
    "default_names",
    "dgsm",
    "global_sensitivity",
    "local_sensitivities",
    "one_at_a_time",
    "saltelli_sample",
    "simulator_gradients",
    "simulator_model",
    "sobol_analysis",
]
