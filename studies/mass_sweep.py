"""Robustness against mass variation: all five paper controllers and the LQR baseline
over cart-and-pendulum mass scales x0.25 ... x4 (the paper's "up to 300 %" and beyond).

    python studies/mass_sweep.py          # about a minute on 2 cores
    python studies/mass_sweep.py --full   # thousands of ELM seeds per point

Writes results/mass_sweep/ (rollouts Parquet, summary CSV/Markdown, figures) and prints
the summary. Each ELM controller runs every ELM seed at every mass point; the others are
deterministic and run once per point.
"""

import sys

from _study import run

from ipcjax.control import CONTROLLERS
from ipcjax.sweep.design import Axis, SweepDesign


def design(full: bool, args) -> SweepDesign:
    return SweepDesign(
        axes=(Axis("mass_scale", 0.25, 4.0, num=25 if full else 16, log=True),),
        controllers=tuple(CONTROLLERS),
        seeds=2000 if full else 200,
        scenario="nominal",
        T=10.0,
    )


if __name__ == "__main__":
    sys.exit(run(__doc__, "mass_sweep", design))
