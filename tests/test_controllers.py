"""The composed laws of SPEC §4-5 against direct transcriptions."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ipcjax import ControllerSpec, Gains, PlantParams, affine_terms, control, elm, surface

G = Gains()
P = PlantParams()


def _features(n=20):
    return elm.init(jax.random.key(3), n)


@pytest.mark.parametrize("name", ["hsmc", "hntsm", "hnftsm"])
def test_hierarchical_law_imposes_reaching_law_on_bracket(name):
    """g1 (u - ueq1) + mu g2 (u - ueq2) = -K sat(S/phi), SPEC §4."""
    feats, st = _features()
    rng = np.random.default_rng(0)
    for s in rng.uniform(-0.3, 0.3, (10, 4)):
        state = jnp.asarray(s)
        out = control(ControllerSpec(name), G, P, state, 0.0, feats, st, jnp.zeros(4))
        t = affine_terms(P, state)
        a1 = surface(name, G, 0, state[0], state[1]).a
        a2 = surface(name, G, 1, state[2], state[3]).a
        ueq1, ueq2 = (a1 - t.f1) / t.g1, (a2 - t.f2) / t.g2
        lhs = t.g1 * (out.u - ueq1) + G.mu * t.g2 * (out.u - ueq2)
        K = G.k[0] + G.mu * G.k[1]
        rhs = -K * np.clip(float(out.S) / G.phi, -1, 1)
        np.testing.assert_allclose(lhs, rhs, rtol=1e-9, atol=1e-9)


def test_paper_composition_is_eq_27_to_34():
    feats, st = _features()
    state = jnp.array([0.01, -0.02, 0.03, 0.1])
    out = control(
        ControllerSpec("hnftsm", composition="paper", switching="sign"),
        G,
        P,
        state,
        0.0,
        feats,
        st,
        jnp.zeros(4),
    )
    t = affine_terms(P, state)
    a1 = surface("hnftsm", G, 0, state[0], state[1]).a
    a2 = surface("hnftsm", G, 1, state[2], state[3]).a
    sgn = np.sign(float(out.S))
    expected = (a1 - t.f1) / t.g1 - G.k[0] / t.g1 * sgn + (a2 - t.f2) / t.g2 - G.k[1] / t.g2 * sgn
    np.testing.assert_allclose(out.u, expected, rtol=1e-12)


def test_elm_laws_compensate_and_adapt_as_specified():
    feats, _ = _features()
    beta = elm.ElmState(jnp.linspace(-1, 1, 20))
    state = jnp.array([0.01, -0.02, 0.03, 0.1])
    base = control(ControllerSpec("hnftsm"), G, P, state, 0.0, feats, beta, jnp.zeros(4))
    H = elm.hidden(feats, state)
    t = affine_terms(P, state)

    lyap = control(ControllerSpec("elm-hnftsm"), G, P, state, 0.0, feats, beta, jnp.zeros(4))
    np.testing.assert_allclose(lyap.d_hat, H @ beta.beta)
    np.testing.assert_allclose(lyap.u, base.u - H @ beta.beta)
    np.testing.assert_allclose(lyap.elm_rate, G.eta * (t.g1 + G.mu * t.g2) * base.S)

    paper = control(
        ControllerSpec("elm-hnftsm", elm_law="paper"), G, P, state, 0.0, feats, beta, jnp.zeros(4)
    )
    np.testing.assert_allclose(paper.u, base.u - (H @ beta.beta) / t.g1)
    psi1 = G.sigma[0] * G.zeta[0] * abs(float(state[1])) ** (G.zeta[0] - 1)
    np.testing.assert_allclose(paper.elm_rate, G.eta * psi1 * abs(float(base.S)))


def test_elm_features_drawn_from_key_in_spec_ranges():
    f1, s1 = elm.init(jax.random.key(0), 20)
    f2, _ = elm.init(jax.random.key(1), 20)
    assert f1.gamma.shape == (20, 4) and f1.alpha.shape == (20,)
    assert np.all(np.abs(f1.gamma) <= 1) and np.all((f1.alpha >= 0) & (f1.alpha <= 1))
    assert np.all(s1.beta == 0)
    assert not np.allclose(f1.gamma, f2.gamma)
    np.testing.assert_array_equal(f1.gamma, elm.init(jax.random.key(0), 20)[0].gamma)


@pytest.mark.parametrize(
    "kw,message",
    [
        ({"name": "pid"}, "controller = 'pid': must be one of"),
        ({"composition": "flat"}, "composition = 'flat'"),
        ({"elm_law": "x"}, "elm_law = 'x'"),
        ({"n_hidden": 0}, "n_hidden = 0"),
    ],
)
def test_bad_structure_rejected(kw, message):
    with pytest.raises(ValueError, match=message):
        ControllerSpec(**kw)
