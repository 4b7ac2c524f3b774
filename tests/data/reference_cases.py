"""Rollouts whose numbers must never change (issue 6: "every earlier number, bit for bit").

``CASES`` covers every controller and scenario and every structural and numerical option.
``python tests/data/reference_cases.py`` writes ``rollouts_before.csv`` from the code as it
stands; ``tests/test_reference.py`` recomputes every case and compares bit for bit. The file
was first written by the code before the issue-6 refactor (commit message says so), and is
rewritten only when an issue allows a number to change.
"""

from __future__ import annotations

import sys
from pathlib import Path

CONTROLLERS = ("hsmc", "hntsm", "elm-hntsm", "hnftsm", "elm-hnftsm", "lqr")
SCENARIOS = ("nominal", "uncertainty", "shock", "periodic")
ELM = ("elm-hntsm", "elm-hnftsm")

# Short horizons keep the test fast; the shock is moved inside them.
_BASE = {"T": 2.0, "shock_onset": 0.8, "shock_duration": 0.4}


def _cases():
    cases = []
    for c in CONTROLLERS:
        for s in SCENARIOS:
            for seed in (0, 1) if c in ELM else (0,):
                cases.append({"controller": c, "scenario": s, "seed": seed})
    options = [
        {"composition": "paper"},
        {"switching": "sign"},
        {"integrator": "euler"},
        {"substeps": 3},
        {"disturbance_channel": "cart"},
        {"controller_knows_plant": True, "cart_mass_scale": 2.0, "pole_mass_scale": 2.0},
        {"dtype": "float32"},
        {"dt": 2e-3},
        {"theta_fail": 0.06},
        {"x_fail": 0.004},
        {"theta0": 0.2, "x0": 0.05, "x_ref": 0.02},
        {"cart_mass_scale": 3.5},
        {"pole_mass_scale": 0.3},
        {"periodic_amplitude": 2.0, "periodic_frequency": 7.0},
        {"shock_amplitude": 40.0},
        {"n_hidden": 7},
    ]
    for opt in options:
        for c in ("hsmc", "hnftsm", "elm-hnftsm", "lqr"):
            if "n_hidden" in opt and c not in ELM:
                continue
            cases.append({"controller": c, "scenario": "shock", "seed": 3, **opt})
    for c in ELM:
        cases.append({"controller": c, "scenario": "shock", "seed": 5, "elm_law": "paper"})
        cases.append(
            {
                "controller": c,
                "scenario": "nominal",
                "seed": 5,
                "elm_law": "paper",
                "composition": "paper",
            }
        )
    return [{**_BASE, **case} for case in cases]


CASES = _cases()
GAIN_CASES = [  # gains other than Table 2 (the gains pytree is traced too)
    {
        "controller": "hnftsm",
        "scenario": "shock",
        "seed": 0,
        **_BASE,
        "gains": {"k": (14.0, 6.0), "phi": 0.02, "zeta": (1.3, 1.4), "Lambda": (3.0, 2.5)},
    },
    {
        "controller": "elm-hnftsm",
        "scenario": "shock",
        "seed": 0,
        **_BASE,
        "gains": {"eta": 120.0, "mu": 0.7, "sigma": (4.0, 2.5), "delta": (5.0, 3.0)},
    },
    {
        "controller": "hsmc",
        "scenario": "nominal",
        "seed": 0,
        **_BASE,
        "gains": {"c": (2.0, 5.0), "k": (20.0, 20.0)},
    },
    {
        "controller": "lqr",
        "scenario": "shock",
        "seed": 0,
        **_BASE,
        "gains": {"lqr_q": (1.0, 1.0, 50.0, 2.0), "lqr_r": 0.5},
    },
]


def case_id(case: dict) -> str:
    return ";".join(f"{k}={case[k]}" for k in sorted(case))


def main() -> int:
    import dataclasses

    import jax
    import pandas as pd

    import ipcjax
    from ipcjax import metrics

    rows = []
    for case in CASES + GAIN_CASES:
        kw = {k: v for k, v in case.items() if k not in ("controller", "scenario", "seed")}
        if "gains" in kw:
            kw["gains"] = dataclasses.replace(ipcjax.Gains(), **kw["gains"])
        r = ipcjax.simulate(case["controller"], case["scenario"], seed=case["seed"], **kw)
        lane = metrics.to_dict(r.metrics)
        config, params = ipcjax.build(case["controller"], case["scenario"], **kw)
        jit = metrics.to_dict(
            ipcjax.jit_rollout(config, params, jax.random.key(case["seed"])).metrics
        )
        row = {"case": case_id(case)}
        row.update({f"lanes.{k}": v for k, v in lane.items()})
        row.update({f"jit.{k}": v for k, v in jit.items()})
        rows.append(row)
    out = Path(__file__).with_name("rollouts_before.csv")
    pd.DataFrame(rows).to_csv(out, index=False)
    print(f"wrote {out} ({len(rows)} cases)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
