"""Uncertain inputs of a global sensitivity analysis: independent and uniform on a range,
in the value or in its logarithm."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ipcjax.errors import BadInput

__all__ = ["Input"]


@dataclasses.dataclass(frozen=True)
class Input:
    """An input uniform on ``[low, high]`` (``log=True``: ``log(value)`` is uniform).

    ``z`` is the uniform coordinate (the value, or its log); derivative-based measures are
    taken with respect to ``z``, so that the DGSM bound for uniform inputs applies.
    """

    name: str
    low: float
    high: float
    log: bool = False

    def __post_init__(self):
        if not (math.isfinite(self.low) and math.isfinite(self.high) and self.high > self.low):
            raise BadInput(
                f"input {self.name}: range [{self.low:g}, {self.high:g}] must be finite with "
                "high > low"
            )
        if self.log and self.low <= 0:
            raise BadInput(f"input {self.name}: log = true needs low > 0, got {self.low:g}")

    @property
    def z_range(self) -> tuple[float, float]:
        if self.log:
            return (math.log(self.low), math.log(self.high))
        return (self.low, self.high)

    def from_unit(self, u):
        """Values for points ``u`` in ``[0, 1)``."""
        lo, hi = self.z_range
        return self.from_z(lo + np.asarray(u) * (hi - lo))

    def from_z(self, z):
        return np.exp(z) if self.log else z

    def to_z(self, v):
        return np.log(v) if self.log else v
