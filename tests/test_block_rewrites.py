"""The lane block's rewrites for speed compute what the plain code computes.

Each rewrite (docs/performance.md, "Sixth round") is either exact, and tested bit for bit
here, or a choice between two fusions of the same arithmetic, and tested to the rounding
tolerances of tests/test_reference.py with every flag, reason and time identical.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from test_reference import RTOL, RTOL_FLOAT32

import ipcjax
from ipcjax import space
from ipcjax.control.elm import _own_kernel
from ipcjax.sim import batch, loop
from ipcjax.sim.compile_options import avx512

SPECIAL = [0.0, -0.0, 1.5, -2.25, 1e-30, -3e30, np.inf, -np.inf, np.nan]


def _bits(x):
    x = np.asarray(x)
    return x.view(np.int32 if x.dtype == np.float32 else np.int64)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_hold_is_where_bit_for_bit_and_in_its_derivative(dtype):
    """``loop._hold`` (a bit-mask blend for float arrays) against ``jnp.where`` for every
    pair of special values, per rollout under ``vmap`` as in a lane block."""
    rng = np.random.default_rng(0)
    old = rng.choice(SPECIAL, size=(64, 24)).astype(dtype)
    new = rng.choice(SPECIAL, size=(64, 24)).astype(dtype)
    keep = rng.random(64) < 0.5

    held = jax.vmap(loop._hold)(keep, old, new)
    plain = jax.vmap(jnp.where)(keep, old, new)
    assert held.dtype == dtype
    np.testing.assert_array_equal(_bits(held), _bits(plain))
    # a scalar leaf and an integer leaf take jnp.where itself
    np.testing.assert_array_equal(jax.vmap(loop._hold)(keep, old[:, 0], new[:, 0]), plain[:, 0])
    ints = jax.vmap(loop._hold)(keep, np.zeros((64, 3), np.int32), np.ones((64, 3), np.int32))
    np.testing.assert_array_equal(ints, np.where(keep[:, None], np.zeros((64, 3)), 1))

    a, b = rng.normal(size=(2, 64, 24)).astype(dtype)

    def loss(hold, a, b):
        return jnp.sum(jax.vmap(hold)(keep, jnp.sin(a), b**2))

    for g_held, g_plain in zip(
        jax.grad(lambda a, b: loss(loop._hold, a, b), argnums=(0, 1))(a, b),
        jax.grad(lambda a, b: loss(jnp.where, a, b), argnums=(0, 1))(a, b),
        strict=True,
    ):
        np.testing.assert_array_equal(g_held, g_plain)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_the_update_rate_in_its_own_kernel_is_the_rate(dtype):
    """``elm._own_kernel(x)`` is ``x`` bit for bit (``-0`` becomes ``+0``), also under
    ``jit`` and ``vmap``, and its derivative is 1."""
    x = np.array([v for v in SPECIAL if not (v == 0 and np.signbit(v))], dtype)
    out = jax.jit(jax.vmap(_own_kernel))(x)
    np.testing.assert_array_equal(_bits(out), _bits(x))
    assert not np.signbit(_own_kernel(jnp.asarray(-0.0, dtype)))
    assert jax.grad(lambda v: 3.0 * _own_kernel(v))(jnp.asarray(0.7, dtype)) == 3.0


def test_a_block_carries_one_sample_index():
    """The block's ``while_loop`` carries the sample index once, not once per lane (a
    per-lane int64 index halved the float32 vector width of every kernel that read t)."""
    config, params = ipcjax.build("hnftsm", "shock", T=0.01)
    lanes = 8
    keys = jax.vmap(jax.random.key)(np.arange(lanes))
    params = jax.tree.map(lambda x: np.repeat(np.asarray(x)[None], lanes, 0), params)
    carry = batch.block_start(config, params, keys)
    jaxpr = jax.make_jaxpr(lambda p, c: batch.block_run(config, p, c))(params, carry)
    (loop_eqn,) = [e for e in jaxpr.jaxpr.eqns if e.primitive.name == "while"]
    ints = [v.aval for v in loop_eqn.outvars if jnp.issubdtype(v.aval.dtype, jnp.integer)]
    assert [a.shape for a in ints if a.dtype == jnp.int_] == [()]  # k; failure_reason is int32


def _agree_to_rounding(a, b, dtype):
    """Two blocks' metrics: flags, reasons and failure times identical, settling times
    within a sample, the rest to the reference tolerances; some lanes failed and some not."""
    assert 0 < int(np.sum(a.failed)) < len(a.failed)  # both outcomes are compared
    rtol = RTOL_FLOAT32 if dtype == "float32" else RTOL
    for name in a._fields:
        x, y = np.asarray(getattr(a, name)), np.asarray(getattr(b, name))
        if name in ("failed", "failure_reason", "failure_time") or x.dtype.kind != "f":
            np.testing.assert_array_equal(x, y, err_msg=name)
        elif name.startswith("settling_time"):
            np.testing.assert_allclose(x, y, rtol=0, atol=1.001 * 1e-3, err_msg=name)
        else:
            np.testing.assert_allclose(x, y, rtol=rtol, atol=0, err_msg=name)


@pytest.mark.parametrize("dtype", ["float64", "float32"])
@pytest.mark.parametrize("controller", ["hnftsm", "elm-hnftsm"])
def test_the_two_state_layouts_agree(monkeypatch, controller, dtype):
    """A block carries the plant state as four lane vectors in float32 (and in float64 on
    AVX-512), and as one ``(lanes, 4)`` array otherwise (``batch._state_by_component``, a
    speed choice). Each layout, forced in either precision, gives the same flags, reasons
    and times and the continuous metrics to the reference tolerances."""
    config, params = ipcjax.build(controller, "shock", T=1.5, dtype=dtype, shock_onset=0.2)
    lanes = 128
    keys = jax.vmap(jax.random.key)(np.arange(lanes))
    params = jax.tree.map(lambda x: np.repeat(np.asarray(x)[None], lanes, 0), params)
    params = space.update(
        params,
        {
            "length_scale": np.geomspace(0.5, 4.0, lanes),  # the ELM loses long pendulums
            "mass_scale": np.geomspace(4.0, 0.3, lanes),
            "shock_amplitude": np.linspace(0.0, 20.0, lanes),
        },
    )

    def run(by_component):
        monkeypatch.setattr(batch, "_state_by_component", lambda config, platform: by_component)
        # a new function each time: jit's cache would return the other layout's trace
        return jax.jit(lambda p, k: batch.metrics_in_lanes(config, p, k, lanes))(params, keys)

    a, b = run(True), run(False)
    _agree_to_rounding(a, b, dtype)


@pytest.mark.parametrize("platform", ["cpu", "gpu"])
@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_the_state_layout_follows_the_platform_the_block_is_compiled_for(platform, dtype):
    """The float64 state is carried as four lane vectors only where the run program uses
    512-bit vectors, which is a CPU with AVX-512: a GPU behind such a host keeps the
    ``(lanes, 4)`` array. float32 is carried as four vectors everywhere. Read from the
    block's ``while_loop`` (tracing only: no GPU is needed)."""
    config, params = ipcjax.build("hnftsm", "shock", T=0.01, dtype=dtype)
    lanes = 8
    keys = jax.vmap(jax.random.key)(np.arange(lanes))
    params = jax.tree.map(lambda x: np.repeat(np.asarray(x)[None], lanes, 0), params)
    carry = batch.block_start(config, params, keys)
    jaxpr = jax.make_jaxpr(lambda p, c: batch.block_run(config, p, c, platform=platform))(
        params, carry
    )
    (loop_eqn,) = [e for e in jaxpr.jaxpr.eqns if e.primitive.name == "while"]
    by_component = dtype == "float32" or (platform == "cpu" and avx512())
    shapes = [v.aval.shape for v in loop_eqn.outvars]
    assert ((lanes, 4) in shapes) == (not by_component)
    assert batch._state_by_component(config, platform) == by_component


def test_an_unchanged_leaf_is_not_held():
    """A leaf the step returns as it was (the ELM's fixed features) is passed through, not
    blended with itself: XLA does not see that the blend of a value with itself is the
    value, and rewrote the features every step."""
    x = jnp.arange(6.0).reshape(2, 3)
    assert loop._hold(jnp.asarray(True), x, x) is x


@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_the_elm_block_layout_agrees_with_the_rollout_layout(monkeypatch, dtype):
    """A block carries the ELM with the lanes innermost (the controller's ``block_layout``,
    a speed choice). Without it, the same flags, reasons and times and the continuous
    metrics to the reference tolerances; and the block's loop does carry that layout."""
    config, params = ipcjax.build("elm-hnftsm", "shock", T=1.5, dtype=dtype, shock_onset=0.2)
    lanes = 128
    keys = jax.vmap(jax.random.key)(np.arange(lanes))
    params = jax.tree.map(lambda x: np.repeat(np.asarray(x)[None], lanes, 0), params)
    params = space.update(
        params,
        {
            "length_scale": np.geomspace(0.5, 4.0, lanes),
            "mass_scale": np.geomspace(4.0, 0.3, lanes),
        },
    )
    carry = batch.block_start(config, params, keys)
    jaxpr = jax.make_jaxpr(lambda p, c: batch.block_run(config, p, c))(params, carry)
    (loop_eqn,) = [e for e in jaxpr.jaxpr.eqns if e.primitive.name == "while"]
    assert (20, lanes) in [v.aval.shape for v in loop_eqn.outvars]  # beta_hat, lanes last
    # the fixed features, lanes last too (a loop constant, since the steps keep them)
    assert (4, 20, lanes) in [v.aval.shape for v in loop_eqn.invars]

    def run(layout):
        controller = batch.make(config.controller)
        monkeypatch.setattr(batch, "make", lambda spec: controller._replace(block_layout=layout))
        return jax.jit(lambda p, k: batch.metrics_in_lanes(config, p, k, lanes))(params, keys)

    a, b = run(ipcjax.control.elm.lanes_last), run(None)
    _agree_to_rounding(a, b, dtype)


def test_a_block_takes_typed_keys_raw_keys_or_their_seeds():
    """The start program makes ``jax.random.key(seed)`` from integer seeds (what a sweep
    passes); typed keys and raw ``(B, 2)`` uint32 keys still work, with the same numbers."""
    config, params = ipcjax.build("elm-hnftsm", "shock", T=0.2)
    params = jax.tree.map(lambda x: np.repeat(np.asarray(x)[None], 3, 0), params)
    seeds = np.array([0, 7, 12])
    runs = [
        batch.batch_metrics(config, params, keys, lanes=8)
        for keys in (
            jax.vmap(jax.random.key)(seeds),
            jax.vmap(jax.random.PRNGKey)(seeds),
            seeds,
        )
    ]
    assert len(set(np.asarray(runs[0].estimation_rms).tolist())) == 3  # the seeds differ
    for other in runs[1:]:
        for name in runs[0]._fields:
            np.testing.assert_array_equal(getattr(runs[0], name), getattr(other, name))
