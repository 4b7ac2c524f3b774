"""ipcjax: JAX-vectorised Monte Carlo robustness analysis of inverted-pendulum controllers.

Importing the package enables 64-bit floats in JAX (``jax_enable_x64``): the simulator
runs in float64 by default and in float32 on request (``SimConfig(dtype="float32")``).

The layout follows the model specification (``docs/model.md``):

- :mod:`ipcjax.model` -- plant (§1), integration and failure (§2), scenarios (§7);
- :mod:`ipcjax.control` -- surfaces (§3), composition (§4), ELM (§5), the registry (§6);
- :mod:`ipcjax.sim` -- the rollout (§2) and its metrics (§8);
- :mod:`ipcjax.space` -- every traced number by name;
- :mod:`ipcjax.sweep` -- Monte Carlo designs, the sharded engine, statistics, reports;
- :mod:`ipcjax.figures`, :mod:`ipcjax.cli`.
"""

import os

import jax

jax.config.update("jax_enable_x64", True)


def _use_every_core() -> None:
    """One XLA CPU device per core, so that sweeps shard over all of them by default (XLA's
    own threads do not scale the scan; sharding over host devices does, about 2x on 2
    cores). ``IPCJAX_CPU_DEVICES=N`` chooses another number; an explicit
    ``--xla_force_host_platform_device_count`` in ``XLA_FLAGS`` wins; nothing changes if
    JAX's backend is already running when ipcjax is imported."""
    if "xla_force_host_platform_device_count" in os.environ.get("XLA_FLAGS", ""):
        return
    wanted = os.environ.get("IPCJAX_CPU_DEVICES") or os.cpu_count() or 1
    try:
        jax.config.update("jax_num_cpu_devices", int(wanted))
    except Exception:  # noqa: BLE001 -- the backend started before us: keep what it has
        pass


_use_every_core()

from ipcjax import space  # noqa: E402

# What a plugin declares its gains with (docs/extending.md): a pytree dataclass whose
# fields carry unit, range and description.
from ipcjax._pytree import (  # noqa: E402
    interval,
    nonnegative,
    param,
    positive,
    pytree_dataclass,
)
from ipcjax.api import build, jit_rollout, simulate  # noqa: E402
from ipcjax.control import (  # noqa: E402
    CONTROLLERS,
    ControlInfo,
    Controller,
    ControllerSpec,
    Model,
    Option,
    register,
    registered,
    unregister,
)
from ipcjax.model import SCENARIOS, PlantParams, Scenario  # noqa: E402
from ipcjax.model.scenarios import register_scenario  # noqa: E402
from ipcjax.sim import (  # noqa: E402
    Metric,
    Metrics,
    Reduction,
    RolloutResult,
    SimConfig,
    SimParams,
    Trajectory,
    metric_names,
    rollout,
)
from ipcjax.sim.metrics import register as register_metric  # noqa: E402

__version__ = "0.2.0"

__all__ = [
    "CONTROLLERS",
    "SCENARIOS",
    "ControlInfo",
    "Controller",
    "ControllerSpec",
    "Metric",
    "Metrics",
    "Reduction",
    "Model",
    "Option",
    "PlantParams",
    "RolloutResult",
    "Scenario",
    "SimConfig",
    "SimParams",
    "Trajectory",
    "build",
    "interval",
    "nonnegative",
    "param",
    "positive",
    "pytree_dataclass",
    "jit_rollout",
    "metric_names",
    "register",
    "register_metric",
    "register_scenario",
    "registered",
    "rollout",
    "simulate",
    "space",
    "unregister",
]
