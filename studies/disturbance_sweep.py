"""Robustness against disturbances: shock amplitude x onset, and periodic amplitude x
frequency, for the five paper controllers and LQR.

    python studies/disturbance_sweep.py [--full]

Writes results/disturbance_sweep/shock/ and results/disturbance_sweep/periodic/.
"""

import sys

from _study import run_variants

from ipcjax.control import CONTROLLERS
from ipcjax.sweep.design import Axis, SweepDesign


def design(which: str, full: bool, args) -> SweepDesign:
    n = 12 if full else 6
    if which == "shock":
        axes = (Axis("shock_amplitude", 0.0, 30.0, num=n), Axis("shock_onset", 1.0, 8.0, num=n))
    else:
        axes = (
            Axis("periodic_amplitude", 0.0, 10.0, num=n),
            Axis("periodic_frequency", 0.5, 20.0, num=n, log=True),
        )
    return SweepDesign(
        axes=axes,
        controllers=tuple(CONTROLLERS),
        seeds=64 if full else 4,
        scenario=which,
        T=10.0,
    )


if __name__ == "__main__":
    sys.exit(run_variants(__doc__, "disturbance_sweep", ("shock", "periodic"), design))
