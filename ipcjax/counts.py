"""Every count a user can give, with its limit, declared once.

A count (hidden nodes, rays, starts, samples, points, levels ...) decides how much memory
and time a command takes before any of it is spent, so each one is checked against its
limit from the count alone, at the boundary: the command line's parser
(:func:`ipcjax.cli._common.count`) and the Python functions that take it
(:func:`check_count`). A limit is where a value stops being an experiment on one machine
and becomes a typo: each entry says why it sits where it does.
"""

from __future__ import annotations

import dataclasses
import numbers

from ipcjax.errors import BadInput

__all__ = ["Count", "COUNTS", "check_count"]


@dataclasses.dataclass(frozen=True)
class Count:
    """A count's allowed range ``minimum ... maximum`` and why the maximum is there."""

    what: str
    maximum: int
    why: str
    minimum: int = 1


COUNTS: dict[str, Count] = {
    c.what: c
    for c in (
        # Each hidden node costs a weight row and an update per sample and per rollout: 10^4
        # nodes is 500x the paper's ELM and about 1 MB of state per rollout.
        Count("n_hidden", 10_000, "ELM hidden nodes; the paper uses 20"),
        Count("rays", 10_000, "boundary rays, each a bisection of rollouts"),
        Count("starts", 10_000, "worst-case starts, one batch of rollouts each step"),
        Count("steps", 100_000, "optimiser steps"),
        Count("seeds", 10_000, "search seeds, one search each"),
        Count("bisections", 64, "bisection steps; 52 halve a float64 interval to its last bit"),
        Count("grad_cost", 1_000, "rollouts a gradient counts as; measured 7-8"),
        Count("grid", 1_000, "points per parameter of a scan; a 2-D grid is its square"),
        # A sweep keeps its rows in memory (about 200 bytes each in the table) and on disk.
        Count("rollouts", 10**8, "rollouts of one sweep, each a row of its table"),
        Count("n_points", 10**8, "points of a design, each a row of its table"),
        Count("samples", 10**8, "reliability samples, each a rollout"),
        Count("rollout_steps", 10**12, "rollouts x samples of one run; ~10 h at 27 M/s on 2 cores"),
        Count("levels", 100, "subset-simulation levels; 100 levels of p0 = 0.1 reach 1e-100"),
        Count("chunk_size", 10**6, "rollouts per chunk, held in memory at once"),
        Count("elm_seeds", 10**6, "ELM seeds per design point"),
        Count("substeps", 1_000, "integration steps per control sample"),
        Count("num_processes", 4_096, "processes of one distributed run"),
        Count("budget", 10**6, "rollouts a search may spend"),
    )
}


def check_count(what: str, value, label: str | None = None) -> int:
    """``value`` as an int if it is a whole number in ``COUNTS[what]``'s range, else
    :class:`~ipcjax.errors.BadInput` naming ``label`` (default ``what``), the value and the
    range. ``True`` and ``False`` are not counts."""
    spec = COUNTS[what]
    label = label or what
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        if isinstance(value, numbers.Real) and not isinstance(value, bool):
            whole = float(value).is_integer()
        else:
            whole = False
        if not whole:
            raise BadInput(
                f"{label} = {value!r}: must be a whole number in "
                f"{spec.minimum:,} ... {spec.maximum:,} ({spec.why})"
            )
        value = int(value)
    value = int(value)
    if not spec.minimum <= value <= spec.maximum:
        raise BadInput(
            f"{label} = {value:,}: must be in {spec.minimum:,} ... {spec.maximum:,} ({spec.why})"
        )
    return value
