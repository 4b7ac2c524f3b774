"""The paper's reported numbers (Table 3, SPEC §9), for side-by-side comparison only.

Nothing here is used to compute anything: these are the values printed in the paper.
"""

from __future__ import annotations

__all__ = ["TABLE3", "REPRODUCTION_TOLERANCE"]

# A figure counts as reproduced when ours is within 25 % of the paper's (issue 2).
REPRODUCTION_TOLERANCE = 0.25

_SCENARIOS = ("nominal", "uncertainty", "shock", "periodic")
_ROWS = {
    "hsmc": ((0.0120, 0.0121, 0.0146, 0.0124), (0.0171, 0.0171, 0.0182, 0.0169)),
    "hntsm": ((0.0075, 0.0087, 0.0080, 0.0070), (0.0140, 0.0141, 0.0161, 0.0129)),
    "elm-hntsm": ((0.0070, 0.0075, 0.0069, 0.0060), (0.0060, 0.0090, 0.0060, 0.0066)),
    "hnftsm": ((0.0050, 0.0051, 0.0060, 0.0052), (0.0130, 0.0129, 0.0140, 0.0120)),
    "elm-hnftsm": ((0.0030, 0.0040, 0.0036, 0.0037), (0.0035, 0.0041, 0.0030, 0.0035)),
}

# (controller, scenario) -> (position RMS m, angle RMS rad)
TABLE3: dict[tuple[str, str], tuple[float, float]] = {
    (name, sc): (xs[i], ths[i])
    for name, (xs, ths) in _ROWS.items()
    for i, sc in enumerate(_SCENARIOS)
}
