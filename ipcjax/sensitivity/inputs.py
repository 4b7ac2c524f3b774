"""Uncertain inputs of a sensitivity analysis: the package's one uncertain-parameter type,
:class:`~ipcjax.uncertain.Uncertain`, here uniform on a range, in the value or in its
logarithm."""

from __future__ import annotations

from typing import ClassVar

from ipcjax.errors import BadInput
from ipcjax.uncertain import Uncertain

__all__ = ["Input"]


class Input(Uncertain):
    """An input uniform on ``[low, high]`` (``log=True``: ``log(value)`` is uniform).

    ``z`` is the uniform coordinate (the value, or its log); derivative-based measures are
    taken with respect to ``z``, so that the DGSM bound for uniform inputs applies.
    Messages call it an input.
    """

    ROLE: ClassVar[str] = "input"

    def __post_init__(self):
        super().__post_init__()
        if not self.bounded or self.dist not in (None, "uniform", "loguniform"):
            raise BadInput(f"input {self.name}: needs a range low, high (uniform in z)")
