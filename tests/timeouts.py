"""Time limits of the tests' subprocesses and notebooks, scaled for slow machines.

A limit only catches a hang: no test asserts how long something took (performance is
measured in ``benchmarks/``). ``IPCJAX_TEST_TIMEOUT_SCALE=3`` triples every limit, for a
loaded or slow runner.
"""

import os

SCALE = float(os.environ.get("IPCJAX_TEST_TIMEOUT_SCALE", "1"))


def scaled(seconds: float) -> float:
    """``seconds`` times :data:`SCALE`."""
    return seconds * SCALE
