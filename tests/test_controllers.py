"""The composed laws of SPEC §4-5 against direct transcriptions, and the registry."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ipcjax.control import ControllerSpec, Model, elm, entry, make, registered
from ipcjax.control.surfaces import terminal_psi
from ipcjax.model import PlantParams, affine_terms

P = PlantParams()
DT = 1e-3
MODEL = Model(P, jnp.asarray(DT), jnp.zeros(4))


def _elm_state(seed=3, n=20, beta=None):
    st = elm.init(jax.random.key(seed), n)
    return st if beta is None else st._replace(beta=beta)


@pytest.mark.parametrize("name", ["hsmc", "hntsm", "hnftsm"])
def test_hierarchical_law_imposes_reaching_law_on_bracket(name):
    """g1 (u - ueq1) + mu g2 (u - ueq2) = -K sat(S/phi), SPEC §4."""
    G = entry(name).gains()
    step = make(ControllerSpec(name)).step
    rng = np.random.default_rng(0)
    for s in rng.uniform(-0.3, 0.3, (10, 4)):
        x = jnp.asarray(s)
        u, state, info = step(G, MODEL, (), x, 0.0)
        assert state == ()
        t = affine_terms(P, x)
        a1 = G.surface(0, x[0], x[1]).a
        a2 = G.surface(1, x[2], x[3]).a
        ueq1, ueq2 = (a1 - t.f1) / t.g1, (a2 - t.f2) / t.g2
        lhs = t.g1 * (u - ueq1) + G.mu * t.g2 * (u - ueq2)
        K = G.k1 + G.mu * G.k2
        rhs = -K * np.clip(float(info.S) / G.phi, -1, 1)
        np.testing.assert_allclose(lhs, rhs, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(
            info.S, G.surface(0, x[0], x[1]).s + G.mu * G.surface(1, x[2], x[3]).s
        )


def test_paper_composition_is_eq_27_to_34():
    G = entry("hnftsm").gains()
    x = jnp.array([0.01, -0.02, 0.03, 0.1])
    step = make(ControllerSpec("hnftsm", composition="paper", switching="sign")).step
    u, _, info = step(G, MODEL, (), x, 0.0)
    t = affine_terms(P, x)
    a1 = G.surface(0, x[0], x[1]).a
    a2 = G.surface(1, x[2], x[3]).a
    sgn = np.sign(float(info.S))
    expected = (a1 - t.f1) / t.g1 - G.k1 / t.g1 * sgn + (a2 - t.f2) / t.g2 - G.k2 / t.g2 * sgn
    np.testing.assert_allclose(u, expected, rtol=1e-12)


def test_reference_shifts_the_cart_error_only():
    G = entry("hnftsm").gains()
    step = make(ControllerSpec("hnftsm")).step
    x = jnp.array([0.03, -0.02, 0.03, 0.1])
    shifted = Model(P, jnp.asarray(DT), jnp.array([0.02, 0.0, 0.0, 0.0]))
    u_ref, _, _ = step(G, shifted, (), x, 0.0)
    u_0, _, _ = step(G, MODEL, (), x.at[0].add(-0.02), 0.0)
    np.testing.assert_allclose(u_ref, u_0, rtol=1e-12)


def test_elm_laws_compensate_and_adapt_as_specified():
    G = entry("elm-hnftsm").gains()
    st = _elm_state(beta=jnp.linspace(-1, 1, 20))
    x = jnp.array([0.01, -0.02, 0.03, 0.1])
    base_u, _, base = make(ControllerSpec("hnftsm")).step(G, MODEL, (), x, 0.0)
    H = elm.hidden(st, x)
    t = affine_terms(P, x)

    u, new, info = make(ControllerSpec("elm-hnftsm")).step(G, MODEL, st, x, 0.0)
    np.testing.assert_allclose(info.d_hat, H @ st.beta)
    np.testing.assert_allclose(u, base_u - H @ st.beta)
    rate = G.eta * (t.g1 + G.mu * t.g2) * base.S
    np.testing.assert_allclose(new.beta, st.beta + DT * rate * H, rtol=1e-12)
    np.testing.assert_array_equal(new.gamma, st.gamma)  # the features stay fixed

    u, new, _ = make(ControllerSpec("elm-hnftsm", elm_law="paper")).step(G, MODEL, st, x, 0.0)
    np.testing.assert_allclose(u, base_u - (H @ st.beta) / t.g1)
    psi1 = G.sigma1 * G.zeta1 * abs(float(x[1])) ** (G.zeta1 - 1)
    np.testing.assert_allclose(psi1, terminal_psi(x[1], G.zeta1, G.sigma1))
    np.testing.assert_allclose(
        new.beta, st.beta + DT * G.eta * psi1 * abs(float(base.S)) * H, rtol=1e-12
    )


def test_elm_hidden_layer_matches_numpy_transcription():
    st = _elm_state(seed=11)
    gamma, alpha = np.asarray(st.gamma), np.asarray(st.alpha)
    rng = np.random.default_rng(4)
    for x in rng.uniform(-1, 1, (8, 4)):
        ref = 1.0 / (1.0 + np.exp(-(gamma.T @ x + alpha)))  # eq. (35); stored (4, N)
        np.testing.assert_allclose(elm.hidden(st, jnp.asarray(x)), ref, rtol=1e-14)
        beta = rng.normal(size=20)
        np.testing.assert_allclose(
            elm.estimate(st._replace(beta=jnp.asarray(beta)), jnp.asarray(ref)),
            ref @ beta,
            rtol=1e-13,
        )


def test_elm_features_drawn_from_key_in_spec_ranges():
    s1 = elm.init(jax.random.key(0), 20)
    s2 = elm.init(jax.random.key(1), 20)
    assert s1.gamma.shape == (4, 20) and s1.alpha.shape == (20,)  # input-major
    assert np.all(np.abs(s1.gamma) <= 1) and np.all((s1.alpha >= 0) & (s1.alpha <= 1))
    assert np.all(s1.beta == 0)
    assert not np.allclose(s1.gamma, s2.gamma)
    np.testing.assert_array_equal(s1.gamma, elm.init(jax.random.key(0), 20).gamma)


@pytest.mark.parametrize("dtype", [jnp.float32, jnp.float64])
def test_elm_lanes_last_layout_computes_what_the_rollout_layout_does(dtype):
    """A lane block carries the ELM with the lanes innermost (``elm.lanes_last``); under the
    block's ``vmap`` its batching rules give the hidden layer, the estimate and the update
    of the rollout layout's, to rounding, and the same numbers unbatched."""
    lanes = 16
    keys = jax.random.split(jax.random.key(3), lanes)
    block = jax.vmap(lambda k: elm.init(k, 20, 4, dtype))(keys)
    rng = np.random.default_rng(1)
    block = block._replace(beta=jnp.asarray(rng.normal(size=(lanes, 20)), dtype))
    x = jnp.asarray(rng.normal(size=(lanes, 4)), dtype)
    rate = jnp.asarray(rng.normal(size=lanes), dtype)
    dt = jnp.full(lanes, 1e-3, dtype)
    inner, axes = elm.lanes_last(block)
    assert isinstance(inner, elm.ElmLanes) and inner.gamma.shape == (4, 20, lanes)
    assert inner.alpha.shape == inner.beta.shape == (20, lanes)

    def step(state, x, rate, dt):
        H = elm.hidden(state, x)
        return H, elm.estimate(state, H), elm.update(state, H, rate, dt).beta

    H0, out0, beta0 = jax.jit(jax.vmap(step))(block, x, rate, dt)
    H1, out1, beta1 = jax.jit(jax.vmap(step, in_axes=(axes, 0, 0, 0), out_axes=(0, 0, 1)))(
        inner, x, rate, dt
    )
    tol = 1e-6 if dtype == jnp.float32 else 1e-14
    np.testing.assert_allclose(H1, H0, rtol=tol)
    np.testing.assert_allclose(out1, out0, rtol=tol, atol=tol)
    np.testing.assert_allclose(beta1.T, beta0, rtol=tol)  # out_axes=1: lanes last
    assert not np.allclose(beta1.T, block.beta)  # the update did something
    one = elm.ElmLanes(*(leaf[0] for leaf in block))  # unbatched: the plain formulas
    H, out, beta = step(one, x[0], rate[0], dt[0])
    np.testing.assert_allclose(H, H0[0], rtol=tol)
    np.testing.assert_allclose(out, out0[0], rtol=tol, atol=tol)
    np.testing.assert_allclose(beta, beta0[0], rtol=tol)
    assert make(ControllerSpec("elm-hnftsm")).block_layout is elm.lanes_last
    assert make(ControllerSpec("hnftsm")).block_layout is None


def test_lqr_gain_is_solved_once_in_init():
    from ipcjax.control.lqr import lqr_gain

    G = entry("lqr").gains()
    ctrl = make(ControllerSpec("lqr"))
    K = ctrl.init(G, MODEL, jax.random.key(0))
    np.testing.assert_allclose(K, lqr_gain(P, G.q, G.r), rtol=1e-12)
    x = jnp.array([0.01, -0.02, 0.03, 0.1])
    u, K2, _ = ctrl.step(G, MODEL, K, x, 0.0)
    np.testing.assert_allclose(u, -np.dot(np.asarray(K), np.asarray(x)), rtol=1e-12)
    assert K2 is K


def test_registry_knows_the_paper_controllers_and_which_draw_a_key():
    assert registered()[:6] == ("hsmc", "hntsm", "elm-hntsm", "hnftsm", "elm-hnftsm", "lqr")
    assert [ControllerSpec(n).uses_key for n in registered()[:6]] == [
        False,
        False,
        True,
        False,
        True,
        False,
    ]
    assert ControllerSpec("elm-hnftsm") == ControllerSpec("elm-hnftsm", composition="hierarchical")
    assert hash(ControllerSpec("hnftsm")) == hash(ControllerSpec("hnftsm", switching="sat"))
    assert ControllerSpec("hnftsm", composition="paper").label == "hnftsm (composition paper)"
    assert make(ControllerSpec("hnftsm")) is make(ControllerSpec("hnftsm"))
    assert make(ControllerSpec("elm-hntsm")).estimates_disturbance
    assert not make(ControllerSpec("lqr")).estimates_disturbance


@pytest.mark.parametrize(
    "name,kw,message",
    [
        ("pid", {}, "controller = 'pid': must be one of"),
        ("hnftsm", {"composition": "flat"}, "composition = 'flat'"),
        ("elm-hnftsm", {"elm_law": "x"}, "elm_law = 'x'"),
        ("elm-hnftsm", {"n_hidden": 0}, "n_hidden = 0"),
        ("hsmc", {"elm_law": "paper"}, "controller hsmc has no option 'elm_law'"),
        ("lqr", {"composition": "paper"}, "controller lqr has no option 'composition'"),
    ],
)
def test_bad_structure_rejected(name, kw, message):
    with pytest.raises(ValueError, match=message):
        ControllerSpec(name, **kw)
