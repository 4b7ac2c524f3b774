"""Simulation: the closed-loop rollout (SPEC §2), its online metrics (§8) and batches in
fixed-width lane blocks."""

from ipcjax.sim.batch import batch_metrics
from ipcjax.sim.loop import RolloutResult, Trajectory, rollout
from ipcjax.sim.metrics import Metric, Metrics, Reduction, metric_names
from ipcjax.sim.params import Settling, SimConfig, SimParams, n_steps_for

__all__ = [
    "Metric",
    "Metrics",
    "Reduction",
    "RolloutResult",
    "Settling",
    "SimConfig",
    "SimParams",
    "Trajectory",
    "batch_metrics",
    "metric_names",
    "n_steps_for",
    "rollout",
]
