"""Surfaces, brackets and equivalent controls against the SPEC §3 formulas, and the
defining identity ds_i/dt = 0 under u = ueq_i."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ipcjax.control.gains import HnftsmGains, HntsmGains, HsmcGains, LqrGains
from ipcjax.control.surfaces import equivalent_control
from ipcjax.model import PlantParams, affine_terms, vector_field

P = PlantParams()
LAWS = ("hsmc", "hntsm", "hnftsm")
GAINS = {"hsmc": HsmcGains(), "hntsm": HntsmGains(), "hnftsm": HnftsmGains()}


def surface(law, i, e, ed):
    return GAINS[law].surface(i, e, ed)


def spow(a, p):
    return np.abs(a) ** p * np.sign(a)


def spec_formula(law, i, e, ed):
    """SPEC §3's table, transcribed with NumPy and Table 2's numbers."""
    zeta, sigma, delta, lam, c = (
        (1.05, 1.15)[i],
        (6.0, 1.8)[i],
        (10.0, 7.0)[i],
        (10.0, 2.0)[i],
        (4.0, 1.5)[i],
    )
    if law == "hsmc":
        return ed + c * e, -c * ed
    if law == "hntsm":
        return e + sigma * spow(ed, zeta), -spow(ed, 2 - zeta) / (sigma * zeta)
    s = e + delta * spow(e, lam) + sigma * spow(ed, zeta)
    a = -(1 + delta * lam * np.abs(e) ** (lam - 1)) * spow(ed, 2 - zeta) / (sigma * zeta)
    return s, a


def random_states(n=30, seed=0):
    rng = np.random.default_rng(seed)
    states = rng.uniform(-0.5, 0.5, (n, 4))
    states[:5, 0] = 0.0  # zero errors are part of the domain
    states[3:8, 1] = 0.0
    states[6:10, 3] = 0.0
    states[10] = 0.0
    return states


@pytest.mark.parametrize("law", LAWS)
def test_surface_and_bracket_match_spec(law):
    for st in random_states():
        for i, (e, ed) in enumerate([(st[0], st[1]), (st[2], st[3])]):
            s, a = surface(law, i, jnp.asarray(e), jnp.asarray(ed))
            s_ref, a_ref = spec_formula(law, i, e, ed)
            np.testing.assert_allclose([s, a], [s_ref, a_ref], rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("law", LAWS)
@pytest.mark.parametrize("i", [0, 1])
def test_equivalent_control_holds_its_surface_still(law, i):
    """d s_i/dt along the plant's vector field under u = ueq_i vanishes (eq. 33)."""
    for st in random_states(seed=1)[12:]:  # need edot != 0 for a nonsingular psi
        state = jnp.asarray(st)
        t = affine_terms(P, state)
        f, g = (t.f1, t.f2)[i], (t.g1, t.g2)[i]
        e_idx, ed_idx = (0, 1) if i == 0 else (2, 3)
        a = surface(law, i, state[e_idx], state[ed_idx]).a
        u = equivalent_control(a, f, g)
        field = vector_field(P, state, u, 0.0)

        def s_of(x, e_idx=e_idx, ed_idx=ed_idx):
            return surface(law, i, x[e_idx], x[ed_idx]).s

        _, s_dot = jax.jvp(s_of, (state,), (field,))
        scale = abs(float(jax.grad(s_of)(state)[ed_idx] * field[ed_idx])) + 1.0
        assert abs(float(s_dot)) < 1e-10 * scale
        # and a different input does move the surface
        _, s_dot_off = jax.jvp(s_of, (state,), (vector_field(P, state, u + 1.0, 0.0),))
        assert abs(float(s_dot_off)) > 1e-6


@pytest.mark.parametrize(
    "cls,field,value,message",
    [
        (HnftsmGains, "zeta1", 2.5, r"gains.zeta1 = 2.5: must be in \(1, 2\) \(eq. 25\)"),
        (HntsmGains, "zeta2", 1.0, r"gains.zeta2 = 1: must be in \(1, 2\)"),
        (HnftsmGains, "Lambda1", 1.0, r"gains.Lambda1 = 1: must be > gains.zeta1 = 1.05"),
        (HnftsmGains, "sigma1", -6.0, r"gains.sigma1 = -6: must be > 0"),
        (HnftsmGains, "delta2", 0.0, r"gains.delta2 = 0: must be > 0"),
        (HntsmGains, "k2", -1.0, r"gains.k2 = -1: must be > 0 rad/s\^2"),
        (HsmcGains, "c1", 0.0, r"gains.c1 = 0: must be > 0 1/s"),
        (HsmcGains, "mu", -1.0, r"gains.mu = -1: must be > 0"),
        (HnftsmGains, "phi", 0.0, r"gains.phi = 0: must be > 0 m"),
        (HnftsmGains, "k1", float("nan"), r"gains.k1 = nan: must be > 0"),
        (LqrGains, "r", 0.0, r"gains.r = 0: must be > 0"),
        (LqrGains, "q_theta", -1.0, r"gains.q_theta = -1: must be >= 0"),
    ],
)
def test_invalid_gain_rejected_with_name_value_and_range(cls, field, value, message):
    with pytest.raises(ValueError, match=message):
        cls(**{field: value})


def test_batched_gains_are_checked_element_by_element():
    HnftsmGains(zeta1=np.array([1.1, 1.5]), Lambda1=np.array([2.0, 3.0]))
    with pytest.raises(ValueError, match=r"gains.Lambda1 = 1.2: must be > gains.zeta1 = 1.5"):
        HnftsmGains(zeta1=np.array([1.1, 1.5]), Lambda1=np.array([2.0, 1.2]))


def test_default_gains_are_table2():
    g = HnftsmGains()
    assert (g.zeta1, g.zeta2, g.sigma1, g.sigma2) == (1.05, 1.15, 6.0, 1.8)
    assert (g.delta1, g.delta2, g.Lambda1, g.Lambda2) == (10.0, 7.0, 10.0, 2.0)
    assert (g.k1, g.k2, g.mu, g.phi) == (10.0, 10.0, 1.0, 0.05)
    assert (HsmcGains().c1, HsmcGains().c2) == (4.0, 1.5)
