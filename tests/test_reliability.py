"""Reliability methods on limit states with known answers (docs/reliability.md).

In standard-normal space a linear limit state ``g = beta - a . u`` (``|a| = 1``) fails
with probability exactly ``Phi(-beta)``; a parabolic one ``g = beta - u2 + kappa/2 u1^2``
has the exact probability ``int phi(u1) Phi(-(beta + kappa/2 u1^2)) du1`` (quadrature,
independent of every method) and the SORM value ``Phi(-beta) / sqrt(1 + beta kappa)``
(Breitung's formula is exact in its asymptotics, not here: SORM is tested against its own
formula, the sampling methods against the exact value). The sampling methods' 95 %
intervals are tested for coverage over many seeds, not on one seed that happens to pass.
"""

import jax.numpy as jnp
import numpy as np
import pytest
from scipy import integrate, stats

from ipcjax import reliability as rel
from ipcjax.errors import BadInput

BETA = 3.5
A = np.array([0.6, 0.8])


def linear(beta=BETA, a=A):
    a = jnp.asarray(a)
    return rel.FunctionLimitState(lambda u: beta - a @ u, len(a))


def parabolic(beta=3.0, kappa=0.2):
    return rel.FunctionLimitState(lambda u: beta - u[1] + 0.5 * kappa * u[0] ** 2, 2)


def parabolic_exact(beta=3.0, kappa=0.2):
    f = lambda x: stats.norm.pdf(x) * stats.norm.sf(beta + 0.5 * kappa * x * x)  # noqa: E731
    return integrate.quad(f, -30, 30, epsabs=0, epsrel=1e-12)[0]


def test_form_brackets_the_exact_linear_probability():
    e = rel.form(linear())
    exact = stats.norm.sf(BETA)
    assert e.ci[0] <= exact <= e.ci[1]
    assert e.beta == pytest.approx(BETA, abs=1e-3)
    dp = e.design_points[0]
    np.testing.assert_allclose(dp.alpha, A, atol=1e-3)  # the direction of the half-space
    imp = e.to_dict(["u1", "u2"])["design_point"]["importance"]
    assert imp["u1"] == pytest.approx(0.36, abs=2e-3) and imp["u2"] == pytest.approx(0.64, abs=2e-3)
    assert e.rollouts == e.cost["rollouts"] > 0


def test_sorm_is_breitung_on_a_parabola_and_form_on_a_plane():
    kappa, beta = 0.2, 3.0
    e = rel.sorm(parabolic(beta, kappa))
    assert e.details["curvatures"] == pytest.approx([kappa], rel=1e-3)
    breitung = stats.norm.sf(beta) / np.sqrt(1 + beta * kappa)
    assert e.p_failure == pytest.approx(breitung, rel=2e-3)
    assert e.ci[0] <= breitung <= e.ci[1]
    assert e.details["p_form"] == pytest.approx(stats.norm.sf(beta), rel=2e-3)
    # SORM corrects FORM towards the exact value (which lies below FORM's 1.35e-3)
    exact = parabolic_exact(beta, kappa)
    assert abs(e.p_failure - exact) < 0.1 * abs(e.details["p_form"] - exact)
    plane = rel.sorm(linear())
    assert plane.details["curvatures"] == pytest.approx([0.0], abs=1e-9)
    assert plane.p_failure == pytest.approx(stats.norm.sf(BETA), rel=1e-3)


def test_a_surface_curving_towards_the_origin_moves_the_design_point_off_axis():
    # u2 = 3 - u1^2 / 4: the nearest points are (+-2, 2), beta = sqrt(8), not (0, 3)
    e = rel.sorm(parabolic(beta=3.0, kappa=-0.5))
    assert e.beta == pytest.approx(np.sqrt(8.0), abs=2e-3)
    assert sorted(round(p.u[0], 1) for p in e.design_points) == [-2.0, 2.0]
    assert all(p.converged for p in e.design_points)
    # at a true minimum of |u| the surface never curves more than the sphere |u| = beta
    assert 1 + e.beta * min(e.details["curvatures"]) > 0 and np.isfinite(e.p_failure)
    assert e.to_dict(["u1", "u2"])["design_point"]["beta"] == pytest.approx(e.beta)


def _coverage(make, method, exact, seeds, **kw):
    hits, cost = [], []
    for s in range(seeds):
        e = rel.analyse(make(), method, seed=s, **kw)
        hits.append(e.ci[0] <= exact <= e.ci[1])
        cost.append(e.rollouts)
    return float(np.mean(hits)), cost


@pytest.mark.parametrize(
    "make,exact",
    [(linear, stats.norm.sf(BETA)), (parabolic, parabolic_exact())],
    ids=["linear", "parabolic"],
)
def test_importance_sampling_intervals_cover_the_exact_value(make, exact):
    design = rel.form(make()).design_points
    hits = []
    for s in range(100):
        e = rel.importance_sampling(make(), n=500, seed=s, design_points=design)
        hits.append(e.ci[0] <= exact <= e.ci[1])
    # a 95 % interval: 100 runs cover 89-99 times unless it is wrong (binomial, p < 0.01)
    assert 0.89 <= np.mean(hits) <= 1.0


@pytest.mark.parametrize(
    "make,exact",
    [(lambda: linear(4.0, [2**-0.5, 2**-0.5]), stats.norm.sf(4.0)), (parabolic, parabolic_exact())],
    ids=["linear", "parabolic"],
)
@pytest.mark.parametrize("sampler", ["mma", "acs"])
def test_subset_intervals_cover_the_exact_value(make, exact, sampler):
    coverage, cost = _coverage(make, "subset", exact, 30, n=1000, sampler=sampler)
    assert coverage >= 0.9  # Au and Beck's upper bound on the CoV: on the safe side
    assert max(cost) < 10_000


def test_adaptive_conditional_sampling_spreads_less_than_modified_metropolis():
    """The chains' sampler is what makes subset simulation's estimate spread: on a 1-D
    linear state at p = 1.4e-4, 30 runs each, aCS's estimates spread less than MMA's
    (0.17 against 0.29 at 2 000 points per level, 40 runs) and centre on the exact value."""
    ls, exact = linear(3.63), stats.norm.sf(3.63)
    runs = {
        s: np.array(
            [rel.subset_simulation(ls, n=1000, seed=k, sampler=s).p_failure for k in range(30)]
        )
        for s in ("acs", "mma")
    }
    spread = {s: p.std() / exact for s, p in runs.items()}
    assert spread["acs"] < 0.8 * spread["mma"], spread
    # its mean on the exact value: 30 runs of spread ~0.25 give a standard error of ~0.05
    assert abs(runs["acs"].mean() / exact - 1) < 0.15


def test_crude_monte_carlo_and_its_exact_binomial_interval():
    e = rel.monte_carlo(linear(2.0), n=20_000, seed=3)
    exact = stats.norm.sf(2.0)
    k = e.details["failures"]
    ref = stats.binomtest(k, 20_000).proportion_ci(0.95, method="exact")  # scipy's own
    assert e.ci == pytest.approx((ref.low, ref.high), rel=1e-9)
    assert e.ci[0] <= exact <= e.ci[1]
    assert e.history[-1][0] == 20_000 and e.rollouts == 20_000
    none = rel.monte_carlo(linear(9.0), n=1000)
    assert none.p_failure == 0 and none.ci[0] == 0 and "no failure" in none.note
    assert none.ci[1] == pytest.approx(1 - 0.025 ** (1 / 1000), rel=1e-9)


def test_two_failure_regions_give_two_design_points_and_is_covers_both():
    beta = 3.0
    two = rel.FunctionLimitState(lambda u: beta - jnp.abs(u[0]) + 0.0 * u[1], 2)
    f = rel.form(two)
    assert len(f.design_points) == 2
    assert sorted(round(p.u[0], 2) for p in f.design_points) == [-3.0, 3.0]
    assert f.p_failure == pytest.approx(2 * stats.norm.sf(beta), rel=2e-3)  # both regions
    assert f.details["p_most_probable"] == pytest.approx(stats.norm.sf(beta), rel=2e-3)
    e = rel.importance_sampling(two, n=4000, seed=0, design_points=f.design_points)
    z = (e.p_failure - 2 * stats.norm.sf(beta)) / ((e.ci[1] - e.p_failure) / 1.96)
    assert abs(z) < 3.3  # 99.9 %: one centre alone would miss half the probability


def test_an_origin_that_fails_gives_a_negative_beta():
    e = rel.form(linear(-1.0))
    assert e.beta == pytest.approx(-1.0, abs=1e-3)
    assert e.p_failure == pytest.approx(stats.norm.sf(-1.0), rel=1e-3)
    assert "origin" in e.note


def test_no_failure_in_reach_is_reported_not_invented():
    far = linear(12.0)
    for method in ("form", "is"):
        e = rel.analyse(far, method)
        assert e.p_failure == 0.0 and "no" in e.note
    s = rel.subset_simulation(
        rel.FunctionLimitState(lambda u: 1.0 + 0.0 * u[0], 1), n=100, max_levels=2
    )
    assert s.p_failure == 0.0 and s.ci[1] > 0 and "no failure" in s.note


@pytest.mark.parametrize(
    "call,match",
    [
        (lambda ls: rel.monte_carlo(ls, n=0), "n = 0"),
        (lambda ls: rel.subset_simulation(ls, n=1000, p0=0.3), "p0 n chains"),
        (lambda ls: rel.subset_simulation(ls, p0=1.5), "p0 = 1.5"),
        (lambda ls: rel.subset_simulation(ls, sampler="gibbs"), "sampler = 'gibbs'"),
        (lambda ls: rel.form(ls, r_max=-1.0), "r_max = -1.0"),
        (lambda ls: rel.analyse(ls, "magic"), "method = 'magic'"),
        (lambda ls: rel.analyse(ls, "form", n=10), "method form"),
    ],
)
def test_bad_options_are_one_line_errors(call, match):
    with pytest.raises(BadInput, match=match):
        call(linear())


@pytest.mark.parametrize(
    "raw,match",
    [
        (
            {"inputs": {"mass_scale": {"dist": "lognormal", "mu": 0, "sigma": 0.3}}},
            "name the controller",
        ),
        ({"controller": "hntsm"}, "at least one random input"),
        ({"controller": "hntsm", "inputs": {"mass_scale": {"low": 0.5, "high": 2}}}, "needs dist"),
        (
            {
                "controller": "hntsm",
                "inputs": {"mass_scale": {"dist": "normal", "mu": 1, "sigma": 0.3}},
            },
            "use lognormal or truncnormal",
        ),
        (
            {
                "controller": "hntsm",
                "inputs": {"mass_scale": {"dist": "lognormal", "mu": 0, "sigma": -1}},
            },
            "sigma = -1",
        ),
        (
            {
                "controller": "hntsm",
                "inputs": {"gains.nope": {"dist": "normal", "mu": 0, "sigma": 1}},
            },
            "nope",
        ),
        (
            {
                "controller": "hntsm",
                "limit": "rms_theta >> 2",
                "inputs": {"mass_scale": {"dist": "lognormal", "mu": 0, "sigma": 0.3}},
            },
            "METRIC > VALUE",
        ),
        (
            {
                "controller": "hntsm",
                "limit": "wobble > 2",
                "inputs": {"mass_scale": {"dist": "lognormal", "mu": 0, "sigma": 0.3}},
            },
            "unknown metric",
        ),
        (
            {
                "controller": "hntsm",
                "limit": "failure_reason > 2",
                "inputs": {"mass_scale": {"dist": "lognormal", "mu": 0, "sigma": 0.3}},
            },
            "not a number",
        ),
        (
            {
                "controller": "hntsm",
                "colour": "red",
                "inputs": {"mass_scale": {"dist": "lognormal", "mu": 0, "sigma": 0.3}},
            },
            "unknown key 'colour'",
        ),
        (
            {
                "controller": "hntsm",
                "T": -1,
                "inputs": {"mass_scale": {"dist": "lognormal", "mu": 0, "sigma": 0.3}},
            },
            "T",
        ),
    ],
)
def test_malformed_models_name_the_value(raw, match):
    with pytest.raises(BadInput, match=match):
        rel.model_from_dict(raw)


THREE = {
    "mass_scale": {"dist": "lognormal", "mu": 0, "sigma": 0.3},
    "length_scale": {"dist": "lognormal", "mu": 0, "sigma": 0.2},
    "shock_amplitude": {"dist": "normal", "mu": 0, "sigma": 2.0},
}


def correlated(*tables):
    return {"controller": "hntsm", "inputs": THREE, "correlation": list(tables)}


def test_a_gaussian_copula_correlates_the_scores_and_keeps_the_marginals():
    model = rel.model_from_dict(
        correlated(
            {"between": ["mass_scale", "length_scale"], "rho": 0.6},
            {"between": ["shock_amplitude", "mass_scale"], "rho": -0.3},
        )
    )
    ls = rel.PendulumLimitState(model)
    u = np.random.default_rng(0).standard_normal((40_000, 3))
    x = ls.physical(u)  # no rollout: the inputs only
    scores = np.column_stack([np.log(x.mass_scale), np.log(x.length_scale), x.shock_amplitude]) / [
        0.3,
        0.2,
        2.0,
    ]
    R = np.corrcoef(scores.T)
    np.testing.assert_allclose(R, np.asarray(model.correlation), atol=0.015)
    np.testing.assert_allclose(scores.std(axis=0), 1.0, atol=0.015)  # marginals unchanged
    # u_1 is the first input's own score (the factor is lower triangular)
    np.testing.assert_allclose(np.log(x.mass_scale) / 0.3, u[:, 0], rtol=1e-12, atol=1e-14)
    A = model.mixing
    np.testing.assert_allclose(A @ A.T, np.asarray(model.correlation), atol=1e-12)
    assert model.describe()["correlation"][0][1] == 0.6
    independent = rel.PendulumLimitState(rel.model_from_dict(correlated()))
    assert independent.model.correlation is None  # no tables: independent, as before
    np.testing.assert_array_equal(independent.physical(u[:5]).mass_scale, x.mass_scale[:5])


def test_a_correlation_of_one_makes_one_score_follow_the_other():
    model = rel.model_from_dict(correlated({"between": ["mass_scale", "length_scale"], "rho": 1}))
    x = rel.PendulumLimitState(model).physical(np.random.default_rng(1).standard_normal((50, 3)))
    np.testing.assert_allclose(np.log(x.length_scale) / 0.2, np.log(x.mass_scale) / 0.3)


@pytest.mark.parametrize(
    "tables,match",
    [
        ([{"between": ["mass_scale", "plant.L"], "rho": 0.5}], "'plant.L' is not a random input"),
        ([{"between": ["mass_scale", "mass_scale"], "rho": 0.5}], "two different inputs"),
        ([{"between": ["mass_scale"], "rho": 0.5}], "must name two inputs"),
        ([{"between": ["mass_scale", "length_scale"], "rho": 1.5}], "rho = 1.5"),
        ([{"between": ["mass_scale", "length_scale"], "rho": "high"}], "rho = 'high'"),
        ([{"between": ["mass_scale", "length_scale"], "r": 0.5}], "unknown key 'r'"),
        (
            [
                {"between": ["mass_scale", "length_scale"], "rho": 0.5},
                {"between": ["length_scale", "mass_scale"], "rho": 0.2},
            ],
            "given twice",
        ),
        (
            [
                {"between": ["mass_scale", "length_scale"], "rho": 0.9},
                {"between": ["mass_scale", "shock_amplitude"], "rho": 0.9},
                {"between": ["length_scale", "shock_amplitude"], "rho": -0.9},
            ],
            "not a correlation matrix",
        ),
    ],
)
def test_a_malformed_correlation_is_one_line(tables, match):
    with pytest.raises(BadInput, match=match):
        rel.model_from_dict(correlated(*tables))
    with pytest.raises(BadInput, match="correlation"):
        rel.model_from_dict({**correlated(), "correlation": {"rho": 1}})


def test_a_model_reads_its_toml_and_describes_itself(tmp_path):
    f = tmp_path / "m.toml"
    f.write_text(
        'controller = "hntsm"\nscenario = "shock"\nT = 4.0\nlimit = "rms_theta > 0.05"\n'
        "[set]\nshock_onset = 1.0\n"
        '[inputs.mass_scale]\ndist = "lognormal"\nmu = 0.0\nsigma = 0.3\n'
        '[inputs.gains.k1]\ndist = "truncnormal"\nmu = 10.0\nsigma = 2.0\nlow = 5.0\nhigh = 15.0\n'
    )
    m = rel.load_model(f)
    assert m.names == ("mass_scale", "gains.k1")
    d = m.describe()
    assert d["scenario"] == "shock" and d["set"] == {"shock_onset": 1.0}
    assert d["limit"] == "rms_theta > 0.05" and d["inputs"]["gains.k1"]["dist"] == "truncnormal"
    bad = tmp_path / "bad.toml"
    bad.write_text("controller = ")
    with pytest.raises(BadInput, match="malformed TOML"):
        rel.load_model(bad)


def test_the_traced_standard_normal_map_is_the_numpy_one():
    import jax

    from ipcjax.uncertain import Uncertain

    z = np.linspace(-4, 4, 17)
    for u in (
        Uncertain("mass_scale", dist="lognormal", mu=0.1, sigma=0.3),
        Uncertain("shock_amplitude", dist="normal", mu=1.0, sigma=2.0),
        Uncertain("mass_scale", dist="loguniform", low=0.5, high=2.0),
        Uncertain("shock_amplitude", dist="uniform", low=-1.0, high=3.0),
        Uncertain("mass_scale", dist="truncnormal", mu=1.0, sigma=0.5, low=0.5, high=2.0),
    ):
        np.testing.assert_allclose(
            np.asarray(u.from_normal(jnp.asarray(z))), u.from_normal(z), rtol=1e-9, err_msg=u.dist
        )
        # the derivative is the density ratio phi(z) / f(x): checked by differences
        grad = jax.vmap(jax.grad(lambda t, u=u: u.from_normal(t)))(jnp.asarray(z))
        h = 1e-6
        fd = (u.from_normal(z + h) - u.from_normal(z - h)) / (2 * h)
        np.testing.assert_allclose(np.asarray(grad), fd, rtol=1e-5, err_msg=u.dist)


@pytest.mark.parametrize("how", ["hessian", "fit"])
def test_both_curvature_paths_find_a_known_curvature_matrix(how):
    # u3 = beta + (0.3 u1^2 + 0.2 u1 u2 + 0.1 u2^2) / 2 ... in rotated form: K = [[.3,.1],[.1,.1]]
    K = np.array([[0.3, 0.1], [0.1, 0.1]])
    beta = 2.5
    ls = rel.FunctionLimitState(lambda u: beta - u[2] + 0.5 * (u[:2] @ jnp.asarray(K) @ u[:2]), 3)
    e = rel.sorm(ls, curvature=how)
    assert e.details["curvature_from"] == how
    np.testing.assert_allclose(sorted(e.details["curvatures"]), np.linalg.eigvalsh(K), atol=5e-3)
    breitung = stats.norm.sf(beta) / np.sqrt(np.linalg.det(np.eye(2) + beta * K))
    assert e.p_failure == pytest.approx(breitung, rel=5e-3)


def _estimate(p, rollouts, ci=None):
    return rel.Estimate(
        method="is", p_failure=p, ci=ci or (0.5 * p, 1.5 * p), cost={"rollouts": rollouts}
    )


def test_over_elm_seeds_is_the_mean_with_a_student_interval():
    ps = [1e-4, 3e-4, 2e-4, 6e-4]
    e = rel.over_seeds([_estimate(p, 100 + k) for k, p in enumerate(ps)], [5, 6, 7, 8])
    mean, sem = np.mean(ps), stats.sem(ps)  # scipy's own standard error of the mean
    lo, hi = stats.t.interval(0.95, len(ps) - 1, loc=mean, scale=sem)
    assert e.p_failure == pytest.approx(mean, rel=1e-12)
    assert e.ci == pytest.approx((max(lo, 0.0), hi), rel=1e-12)
    assert e.rollouts == 406 and e.details["elm_seeds"] == [5, 6, 7, 8]
    assert [d["p_failure"] for d in e.details["per_seed"]] == ps
    assert len(e.history) == 4 and e.history[-1][0] == 406
    assert "ELM seeds 5..8" in e.note
    one = _estimate(2e-4, 10)
    assert rel.over_seeds([one], [0]) is one  # one seed: that seed's own estimate


def test_elm_seeds_are_refused_where_there_is_nothing_to_average():
    model = rel.model_from_dict(
        {
            "controller": "hntsm",
            "inputs": {"mass_scale": {"dist": "lognormal", "mu": 0, "sigma": 0.3}},
        }
    )
    with pytest.raises(BadInput, match="draws no random features"):
        rel.analyse(model, "mc", elm_seeds=2, n=10)
    with pytest.raises(BadInput, match="elm_seeds = 0"):
        rel.analyse(model, "mc", elm_seeds=0)
    with pytest.raises(BadInput, match="no ELM seed"):
        rel.analyse(linear(), "mc", elm_seeds=2)
