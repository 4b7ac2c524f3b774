"""ipcjax: JAX-vectorised Monte Carlo robustness analysis of inverted-pendulum controllers.

Importing the package enables 64-bit floats in JAX (``jax_enable_x64``): the simulator
runs in float64 by default and in float32 on request (``SimConfig(dtype="float32")``).
"""

import jax

jax.config.update("jax_enable_x64", True)

from ipcjax import elm, metrics  # noqa: E402
from ipcjax.api import build, jit_rollout, simulate  # noqa: E402
from ipcjax.controllers import CONTROLLERS, ControllerSpec, control  # noqa: E402
from ipcjax.gains import Gains  # noqa: E402
from ipcjax.lqr import lqr_gain  # noqa: E402
from ipcjax.metrics import METRIC_NAMES, Metrics  # noqa: E402
from ipcjax.plant import PlantParams, accelerations, affine_terms, vector_field  # noqa: E402
from ipcjax.powers import abs_power, signed_power  # noqa: E402
from ipcjax.scenarios import SCENARIOS, Scenario, disturbance, scenario  # noqa: E402
from ipcjax.simulate import RolloutResult, SimConfig, SimParams, Trajectory, rollout  # noqa: E402
from ipcjax.surfaces import equivalent_control, surface  # noqa: E402

__version__ = "0.1.0"

__all__ = [
    "CONTROLLERS",
    "METRIC_NAMES",
    "SCENARIOS",
    "ControllerSpec",
    "Gains",
    "Metrics",
    "PlantParams",
    "RolloutResult",
    "Scenario",
    "SimConfig",
    "SimParams",
    "Trajectory",
    "abs_power",
    "accelerations",
    "affine_terms",
    "build",
    "control",
    "disturbance",
    "elm",
    "equivalent_control",
    "jit_rollout",
    "lqr_gain",
    "metrics",
    "rollout",
    "scenario",
    "signed_power",
    "simulate",
    "surface",
    "vector_field",
]
