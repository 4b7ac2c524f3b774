"""Monte Carlo sweeps: designs, the sharded resumable engine, statistics and reports."""

from ipcjax.sweep.design import Axis, SweepDesign, design_from_dict, load_design, rollout_table
from ipcjax.sweep.engine import run_sweep
from ipcjax.sweep.stats import summarize
from ipcjax.sweep.store import read_rollouts

__all__ = [
    "Axis",
    "SweepDesign",
    "design_from_dict",
    "load_design",
    "read_rollouts",
    "rollout_table",
    "run_sweep",
    "summarize",
]
