"""ipcjax against an independent implementation of the whole closed loop.

``benchmarks/numpy_loop.py`` is written from docs/model.md in plain NumPy: its plant solves
the mass-matrix system of eq. (1), its gains are written out from Table 2, its LQR gain
comes from a hand-derived linearisation and SciPy's Riccati solver, and it uses NumPy's
``sin``, ``cos``, ``exp`` and ``**`` where ipcjax uses its own polynomials. Agreement here
says the answer is right, independently of any number ipcjax computed before.

Tolerances (measured over 2 s, every controller and scenario: largest relative difference
2e-12, in the control energy of a rollout that fails): 1e-9 relative for the RMS, energy,
peak and chattering metrics; failure flags identical; failure and settling times to the
sample.
"""

import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ipcjax
from ipcjax import space
from ipcjax.control import elm
from ipcjax.sim import batch_metrics

sys.path.insert(0, str(Path(__file__).parents[1] / "benchmarks"))
import numpy_loop  # noqa: E402

DT, T = 1e-3, 2.0
RTOL = 1e-9
CONTINUOUS = (
    "rms_x",
    "rms_theta",
    "control_energy",
    "max_abs_u",
    "chattering",
    "max_abs_x",
    "max_abs_theta",
    "estimation_rms",
)
TIMES = ("settling_time_x", "settling_time_theta", "failure_time")
# The paper's scenarios (SPEC §7) inside a 2 s horizon: (mass scale, shock, sinusoid).
SCENARIOS = {
    "nominal": (1.0, (0.0, 5.0, 1.0), (0.0, 1.0)),
    "uncertainty": (3.0, (0.0, 5.0, 1.0), (0.0, 1.0)),
    "shock": (1.0, (7.0, 0.8, 0.4), (0.0, 1.0)),
    "periodic": (1.0, (0.0, 5.0, 1.0), (1.0, 1.0)),
}
# Four rollouts per case: the paper's start, and perturbed masses and angles, one of which
# fails for several controllers (so failure freezing is compared too).
THETA0 = np.array([-0.05, 0.1, -0.2, 0.3])
SPREAD = np.array([1.0, 0.5, 2.0, 1.3])


def _ipcjax(controller, scale, shock, periodic):
    config, params = ipcjax.build(
        controller,
        "nominal",
        T=T,
        dt=DT,
        shock_amplitude=shock[0],
        shock_onset=shock[1],
        shock_duration=shock[2],
        periodic_amplitude=periodic[0],
        periodic_frequency=periodic[1],
    )
    B = len(THETA0)
    batch = jax.tree.map(lambda x: jnp.broadcast_to(jnp.asarray(x), (B,)), params)
    batch = space.set(batch, "cart_mass_scale", scale * SPREAD)
    batch = space.set(batch, "pole_mass_scale", scale * SPREAD[::-1])
    batch = space.set(batch, "theta0", THETA0)
    keys = jax.vmap(jax.random.key)(jnp.arange(B))
    return batch_metrics(config, batch, keys), keys


@pytest.mark.parametrize("scenario", sorted(SCENARIOS))
@pytest.mark.parametrize("controller", numpy_loop.CONTROLLERS)
def test_closed_loop_agrees_with_the_independent_numpy_loop(controller, scenario):
    scale, shock, periodic = SCENARIOS[scenario]
    got, keys = _ipcjax(controller, scale, shock, periodic)
    features = {}
    if controller.startswith("elm"):
        states = [elm.init(k, 20) for k in keys]
        features["gamma"] = np.stack([np.asarray(s.gamma).T for s in states])  # (B, N, 4)
        features["alpha"] = np.stack([np.asarray(s.alpha) for s in states], axis=1)
    ref = numpy_loop.rollout(
        controller,
        round(T / DT),
        cart_mass_scale=scale * SPREAD,
        pole_mass_scale=scale * SPREAD[::-1],
        shock=shock,
        periodic=periodic,
        theta0=THETA0,
        dt=DT,
        **features,
    )
    np.testing.assert_array_equal(np.asarray(got.failed), ref["failed"], err_msg="failed")
    for name in CONTINUOUS:
        np.testing.assert_allclose(
            np.asarray(getattr(got, name)), ref[name], rtol=RTOL, err_msg=name
        )
    for name in TIMES:  # the same sample (nan where not settled / not failed)
        np.testing.assert_allclose(
            np.asarray(getattr(got, name)), ref[name], atol=DT / 2, rtol=0, err_msg=name
        )


def test_the_reference_covers_every_builtin_controller():
    assert set(numpy_loop.CONTROLLERS) == set(ipcjax.CONTROLLERS)


def test_the_reference_plant_is_not_the_affine_form():
    """The reference solves the mass-matrix system; at a state where the two forms differ
    only by rounding, they agree, and a wrong mass matrix would not."""
    from ipcjax.model import PlantParams, accelerations

    rng = np.random.default_rng(0)
    for state in rng.uniform(-1, 1, (20, 4)):
        F = rng.uniform(-5, 5)
        xdd, thdd = numpy_loop.accelerations(state, F, **numpy_loop.PLANT)
        jx, jth = accelerations(PlantParams(), jnp.asarray(state), F, 0.0)
        np.testing.assert_allclose([xdd, thdd], [float(jx), float(jth)], rtol=1e-12)
