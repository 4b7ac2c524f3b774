"""How much does the random ELM initialisation matter? Thousands of ELM seeds for the two
ELM controllers in each of the paper's four scenarios.

    python studies/seed_sweep.py [--full]

Writes results/seed_sweep/<scenario>/.
"""

import sys

from _study import run

from ipcjax.design import Axis, SweepDesign

SCENARIO = {"name": "nominal"}


def design(full: bool, args) -> SweepDesign:
    # theta0 is the one axis: the paper's -0.05 rad; the sweep is over seeds.
    return SweepDesign(
        axes=(Axis("theta0", values=(-0.05,)),),
        controllers=("elm-hntsm", "elm-hnftsm"),
        seeds=10_000 if full else 1000,
        scenario=SCENARIO["name"],
        T=10.0,
    )


if __name__ == "__main__":
    status = 0
    argv = sys.argv[1:]
    for name in ("nominal", "uncertainty", "shock", "periodic"):
        SCENARIO["name"] = name
        extra = [] if "--out" in argv else ["--out", f"results/seed_sweep/{name}"]
        status = status or run(__doc__.splitlines()[0], f"seed_sweep/{name}", design, argv + extra)
    sys.exit(status)
