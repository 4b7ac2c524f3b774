"""Rollouts whose numbers must never change (issue 6: "every earlier number, bit for bit").

``CASES`` covers every controller and scenario and every structural and numerical option.
``python tests/data/reference_cases.py`` writes ``rollouts_before.csv`` from the code as it
stands; ``tests/test_reference.py`` recomputes every case and compares bit for bit. The
numbers were written by the code before the issue-6 refactor (commit cec5ac8, from
33121b7) and are rewritten only when an issue allows a number to change.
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
_STATIC_OPTIONS = ("composition", "elm_law", "switching", "n_hidden")
_GAINS = {  # gains other than Table 2 (the gains pytree is traced too)
    "hnftsm": {
        "gains.k1": 14.0,
        "gains.k2": 6.0,
        "gains.phi": 0.02,
        "gains.zeta1": 1.3,
        "gains.zeta2": 1.4,
        "gains.Lambda1": 3.0,
        "gains.Lambda2": 2.5,
    },
    "elm-hnftsm": {
        "gains.eta": 120.0,
        "gains.mu": 0.7,
        "gains.sigma1": 4.0,
        "gains.sigma2": 2.5,
        "gains.delta1": 5.0,
        "gains.delta2": 3.0,
    },
    "hsmc": {"gains.c1": 2.0, "gains.c2": 5.0, "gains.k1": 20.0, "gains.k2": 20.0},
    "lqr": {
        "gains.q_x": 1.0,
        "gains.q_xdot": 1.0,
        "gains.q_theta": 50.0,
        "gains.q_thetadot": 2.0,
        "gains.r": 0.5,
    },
}
GAIN_CASES = [
    {
        "controller": c,
        "scenario": "nominal" if c == "hsmc" else "shock",
        "seed": 0,
        **_BASE,
        "values": values,
    }
    for c, values in _GAINS.items()
]


def case_id(case: dict) -> str:
    return ";".join(f"{k}={case[k]}" for k in sorted(case))


def compute(case: dict) -> dict:
    """Every metric of one case, by the lane-block path (a batch of one, as sweeps
    compute) and by the scalar program (``jit_rollout``, as ``ipcjax.simulate`` computes)."""
    import dataclasses

    import jax
    import jax.numpy as jnp

    import ipcjax
    from ipcjax.control import entry
    from ipcjax.sim import batch_metrics, metrics

    # Before issue 6 a controller ignored options it does not take (LQR with
    # composition="paper"); now they are refused, so they are dropped here.
    kw = {
        k: v
        for k, v in case.items()
        if k not in ("controller", "scenario", "seed")
        and (k not in _STATIC_OPTIONS or k in entry(case["controller"]).options)
    }
    config, params = ipcjax.build(case["controller"], case["scenario"], **kw)
    config = dataclasses.replace(config, surrogates=True)  # the tables hold them too
    key = jax.random.key(case["seed"])
    one = batch_metrics(config, *jax.tree.map(lambda x: jnp.asarray(x)[None], (params, key)))
    lane = metrics.to_dict(jax.tree.map(lambda x: x[0], one))
    jit = ipcjax.jit_rollout(config, params, key).metrics
    row = {"case": case_id(case)}
    row.update({f"lanes.{k}": v for k, v in lane.items()})
    row.update({f"jit.{k}": v for k, v in metrics.to_dict(jit).items()})
    return row


def main() -> int:
    import pandas as pd

    rows = [compute(case) for case in CASES + GAIN_CASES]
    out = Path(__file__).with_name("rollouts_before.csv")
    pd.DataFrame(rows).to_csv(out, index=False)
    print(f"wrote {out} ({len(rows)} cases)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
