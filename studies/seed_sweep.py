"""How much does the random ELM initialisation matter? Thousands of ELM seeds for the two
ELM controllers in each of the paper's four scenarios.

    python studies/seed_sweep.py [--full]

Writes results/seed_sweep/<scenario>/.
"""

import sys

from _study import run_variants

from ipcjax.sweep.design import SweepDesign


def design(scenario: str, full: bool, args) -> SweepDesign:
    # no axis: the scenario as the paper sets it (theta0 = -0.05 rad); the sweep is over seeds
    return SweepDesign(
        controllers=("elm-hntsm", "elm-hnftsm"),
        seeds=10_000 if full else 1000,
        scenario=scenario,
        T=10.0,
    )


if __name__ == "__main__":
    sys.exit(
        run_variants(
            __doc__,
            "seed_sweep",
            ("nominal", "uncertainty", "shock", "periodic"),
            design,
        )
    )
