"""ipcjax: JAX-vectorised Monte Carlo robustness analysis of inverted-pendulum controllers.

The layout follows the model specification (``docs/model.md``):

- :mod:`ipcjax.model` -- plant (§1), integration and failure (§2), scenarios (§7);
- :mod:`ipcjax.control` -- surfaces (§3), composition (§4), ELM (§5), the registry (§6);
- :mod:`ipcjax.sim` -- the rollout (§2) and its metrics (§8);
- :mod:`ipcjax.space` -- every traced number by name; :mod:`ipcjax.uncertain` -- one
  uncertain parameter (values, range or distribution);
- :mod:`ipcjax.sweep` -- Monte Carlo designs, the sharded engine, statistics, reports;
- :mod:`ipcjax.figures`, :mod:`ipcjax.cli`, :mod:`ipcjax.plugins`;
- :mod:`ipcjax.explorer` -- ``ipcjax.explore(...)``, the notebook explorer (ipywidgets).

**What importing ipcjax changes in JAX.** A JAX library would rather leave process-wide
flags to its user (equinox and diffrax do). ipcjax is as much an application as a library:
its reference numbers are float64 and its sweeps shard over the CPU's cores, so on import
it sets two flags, openly, and records what it did in :data:`JAX_SETUP`:

1. ``jax_enable_x64 = True``: float64 is the default precision (``SimConfig(dtype=
   "float32")`` runs in float32). Everything else in the process then gets 64-bit types by
   default too, as with ``jax.config.update("jax_enable_x64", True)``.
2. ``jax_num_cpu_devices`` = the number of cores (``IPCJAX_CPU_DEVICES=N`` chooses another
   number; an explicit ``--xla_force_host_platform_device_count`` in ``XLA_FLAGS`` wins). It
   can only be set before JAX's backend starts: if something ran a JAX computation before
   ``import ipcjax``, the devices stay as they are and :data:`JAX_SETUP` says so.

``IPCJAX_KEEP_JAX_CONFIG=1`` before the import leaves both flags alone; a float64 rollout
is then refused with a message unless the caller enables 64-bit types itself.
"""

import os

from ipcjax import interrupt

interrupt.quit_while_importing()  # a signal during the seconds of imports: one line, no traceback

import jax  # noqa: E402

# What ipcjax set in JAX's configuration at import (see the module docstring).
JAX_SETUP: dict[str, object] = {}


def _configure_jax() -> None:
    if os.environ.get("IPCJAX_KEEP_JAX_CONFIG", "") not in ("", "0"):
        JAX_SETUP.update(x64="left to the user", cpu_devices="left to the user")
        return
    jax.config.update("jax_enable_x64", True)
    JAX_SETUP["x64"] = True
    if "xla_force_host_platform_device_count" in os.environ.get("XLA_FLAGS", ""):
        JAX_SETUP["cpu_devices"] = "XLA_FLAGS"
        return
    wanted = int(os.environ.get("IPCJAX_CPU_DEVICES") or os.cpu_count() or 1)
    try:
        jax.config.update("jax_num_cpu_devices", wanted)
        JAX_SETUP["cpu_devices"] = wanted
    except RuntimeError:  # JAX's backend started before ipcjax was imported: keep its devices
        JAX_SETUP["cpu_devices"] = "kept (JAX's backend had started)"


_configure_jax()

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


def __getattr__(name: str):
    # ipcjax.explore (the notebook explorer, ipcjax.explorer) is imported on first use: it
    # brings the sweep machinery and ipywidgets, which ``import ipcjax`` does not need.
    if name == "explore":
        from ipcjax.explorer import explore

        return explore
    if name == "register_design_kind":  # the sweep machinery, on first use as well
        from ipcjax.sweep.design import register_design_kind

        return register_design_kind
    raise AttributeError(f"module 'ipcjax' has no attribute {name!r}")


__all__ = [
    "CONTROLLERS",
    "JAX_SETUP",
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
    "explore",
    "interval",
    "nonnegative",
    "param",
    "positive",
    "pytree_dataclass",
    "jit_rollout",
    "metric_names",
    "register",
    "register_design_kind",
    "register_metric",
    "register_scenario",
    "registered",
    "rollout",
    "simulate",
    "space",
    "unregister",
]

interrupt.restore_after_import()
