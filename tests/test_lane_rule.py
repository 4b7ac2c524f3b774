"""One lane rule for a batch evaluated on its own (issue 37): the explorer's strip and the
reliability limit state give the same numbers on one device as on every device."""

import jax
import numpy as np
import pandas as pd
import pytest

from ipcjax.sim.batch import LANES, NARROW_LANES, lanes_for
from ipcjax.sweep.design import SweepDesign
from ipcjax.sweep.population import evaluate_points

needs_two = pytest.mark.skipif(len(jax.local_devices()) < 2, reason="needs two devices")


def test_the_rule_depends_on_the_batch_and_the_platform_alone():
    assert lanes_for(36, "cpu") == NARROW_LANES
    assert lanes_for(2 * LANES["cpu"] - 1, "cpu") == NARROW_LANES
    assert lanes_for(2 * LANES["cpu"], "cpu") == LANES["cpu"]
    assert lanes_for(10, "gpu") == NARROW_LANES and lanes_for(10**6, "gpu") == LANES["gpu"]


@needs_two
def test_the_explorer_strip_is_the_same_on_one_device_and_on_two():
    from ipcjax.explorer.session import Session

    session = Session("elm-hnftsm", T=0.3, seeds=3)
    assert session.lanes == lanes_for(len(session.points))  # not points / devices
    strip = session.strip({"gains.eta": 90.0})
    design = SweepDesign(controllers=("elm-hnftsm",), T=0.3, seeds=3, values={"gains.eta": 90.0})
    one = evaluate_points(design, session.spec, session.points, devices=1, lanes=session.lanes)
    for name in ("rms_theta", "rms_x", "control_energy", "failed"):
        np.testing.assert_array_equal(strip.rows[name].to_numpy(), one[name].to_numpy())


@needs_two
def test_the_reliability_limit_state_is_the_same_on_one_device_and_on_two():
    from ipcjax.reliability import model_from_dict
    from ipcjax.reliability.limit import PendulumLimitState

    model = model_from_dict(
        {
            "controller": "hnftsm",
            "T": 0.3,
            "limit": "rms_theta > 0.04",
            "inputs": {"mass_scale": {"dist": "lognormal", "mu": 0.0, "sigma": 0.3}},
        }
    )
    u = np.linspace(-2.0, 2.0, 50)[:, None]
    g, _ = PendulumLimitState(model).values(u)  # every device
    x = pd.DataFrame({"mass_scale": np.exp(0.3 * u[:, 0])})
    one = evaluate_points(
        PendulumLimitState(model).design, "hnftsm", x, devices=1, lanes=lanes_for(len(u))
    )
    np.testing.assert_array_equal(g, 0.04 - one.rms_theta.to_numpy())
