"""Worst-case search and failure boundaries on the nonlinear closed loop: gradient ascent
against the uncertainty (falsification), Latin-hypercube Monte Carlo and the box's corners
at equal cost, and critical values by bracketing and bisection."""

from ipcjax.worstcase.box import PAPER_BOX, Box, box_from_dict, load_box
from ipcjax.worstcase.search import (
    SEVERITIES,
    SearchOutcome,
    distinct,
    gradient_search,
    monte_carlo,
    severity,
)

__all__ = [
    "PAPER_BOX",
    "SEVERITIES",
    "Box",
    "SearchOutcome",
    "box_from_dict",
    "distinct",
    "gradient_search",
    "load_box",
    "monte_carlo",
    "severity",
]
