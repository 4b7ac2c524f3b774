"""Surfaces, brackets and equivalent controls against the SPEC §3 formulas, and the
defining identity ds_i/dt = 0 under u = ueq_i."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ipcjax import Gains, PlantParams, affine_terms, equivalent_control, surface, vector_field

G = Gains()
P = PlantParams()
LAWS = ("hsmc", "hntsm", "hnftsm")


def spow(a, p):
    return np.abs(a) ** p * np.sign(a)


def spec_formula(law, i, e, ed):
    zeta, sigma, delta, lam, c = (
        np.asarray(getattr(G, n))[i] for n in ("zeta", "sigma", "delta", "Lambda", "c")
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
            s, a = surface(law, G, i, jnp.asarray(e), jnp.asarray(ed))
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
        a = surface(law, G, i, state[e_idx], state[ed_idx]).a
        u = equivalent_control(a, f, g)
        field = vector_field(P, state, u, 0.0)

        def s_of(x, e_idx=e_idx, ed_idx=ed_idx):
            return surface(law, G, i, x[e_idx], x[ed_idx]).s

        _, s_dot = jax.jvp(s_of, (state,), (field,))
        scale = abs(float(jax.grad(s_of)(state)[ed_idx] * field[ed_idx])) + 1.0
        assert abs(float(s_dot)) < 1e-10 * scale
        # and a different input does move the surface
        _, s_dot_off = jax.jvp(s_of, (state,), (vector_field(P, state, u + 1.0, 0.0),))
        assert abs(float(s_dot_off)) > 1e-6


@pytest.mark.parametrize(
    "field,value,message",
    [
        ("zeta", (2.5, 1.15), r"zeta_1 = 2.5: must be in \(1, 2\)"),
        ("zeta", (1.05, 1.0), r"zeta_2 = 1: must be in \(1, 2\)"),
        ("Lambda", (1.0, 2.0), r"Lambda_1 = 1: must be > zeta_1"),
        ("sigma", (-6.0, 1.8), r"sigma_1 = -6: must be > 0"),
        ("delta", (10.0, 0.0), r"delta_2 = 0: must be > 0"),
        ("k", (10.0, -1.0), r"k_2 = -1: must be > 0"),
        ("c", (0.0, 1.5), r"c_1 = 0: must be > 0"),
        ("mu", -1.0, r"mu = -1: must be > 0"),
        ("phi", 0.0, r"phi = 0: must be > 0"),
        ("eta", -70.0, r"eta = -70: must be > 0"),
        ("lqr_r", 0.0, r"lqr_r = 0: must be > 0"),
        ("k", (1.0, 2.0, 3.0), r"k = .*must have 2 values"),
    ],
)
def test_invalid_gain_rejected_with_name_value_and_range(field, value, message):
    with pytest.raises(ValueError, match=message):
        Gains(**{field: value})


def test_default_gains_are_table2():
    np.testing.assert_array_equal(G.zeta, [1.05, 1.15])
    np.testing.assert_array_equal(G.Lambda, [10, 2])
    assert G.mu == 1.0 and G.eta == 70.0 and G.phi == 0.05
