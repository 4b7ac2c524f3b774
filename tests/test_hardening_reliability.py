"""Issue 36, the reliability items: limits on metrics that can be nan, importance sampling
where the median fails, intervals at zero and at every failure, plausible distributions,
bounded counts, options a method does not use, readable convergence ticks -- and the
probes of a new user beyond them. Each answer is checked against an independent one (an
exact probability, another method, the metrics themselves), never against a number copied
from a run."""

import json

import jax.numpy as jnp
import matplotlib
import numpy as np
import pytest
from inprocess import cli_here
from scipy import stats

from ipcjax import reliability as rel
from ipcjax import space
from ipcjax.errors import BadInput
from ipcjax.reliability.estimate import clopper_pearson
from ipcjax.sim import metrics as metrics_lib

matplotlib.use("Agg")

MASS = {"mass_scale": {"dist": "lognormal", "mu": 0.0, "sigma": 0.25}}


def model(limit="failure", controller="hntsm", T=0.2, inputs=None, **extra):
    return rel.model_from_dict(
        {"controller": controller, "T": T, "limit": limit, "inputs": inputs or MASS, **extra}
    )


def one_line_error(r, *fragments):
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    for f in fragments:
        assert f in lines[0], lines[0]


def write(tmp_path, text, name="m.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


HNTSM = 'controller = "hntsm"\nT = {T}\nlimit = "{limit}"\n[inputs.mass_scale]\n' + (
    'dist = "lognormal"\nmu = 0.0\nsigma = 0.25\n'
)


# -- item 1: a limit on a metric that can be nan -----------------------------------------


def _margin(limit: str, values, failed=None):
    """``g`` of ``limit`` on hand-made metrics: the rollouts safe in every other respect."""
    lim = rel.Limit.parse(limit)
    v = np.asarray(values, float)
    m = {
        "soft_max_abs_theta": np.full_like(v, 0.05),
        "max_abs_theta": np.full_like(v, 0.05),
        "max_abs_x": np.zeros_like(v),
        "failed": np.zeros(v.shape, bool) if failed is None else np.asarray(failed),
        lim.metric: v,
    }
    with np.errstate(invalid="ignore"):
        return lim.margin(m, 1.0, np.inf, np)


def test_an_unsettled_rollout_exceeds_every_settling_threshold_on_both_sides():
    v = [np.nan, 0.5, 1.5]  # not settled, settled early, settled late
    above, below = _margin("settling_time_theta > 1", v), _margin("settling_time_theta < 1", v)
    assert list(above < 0) == [True, False, True]
    assert list(below < 0) == [False, True, False]
    # every rollout that did not fail is on exactly one side of a threshold it does not touch
    assert np.all((above < 0) ^ (below < 0))
    # the same rule where g is traced (FORM's derivatives): jax.numpy agrees with numpy
    lim = rel.Limit.parse("settling_time_theta > 1")
    m = {k: jnp.asarray(0.05) for k in ("soft_max_abs_theta", "max_abs_theta")}
    m |= {"max_abs_x": jnp.asarray(0.0), "failed": jnp.asarray(False)}
    assert (
        float(lim.margin(m | {"settling_time_theta": jnp.asarray(jnp.nan)}, 1.0, jnp.inf, jnp)) < 0
    )


def test_a_nan_with_no_declared_meaning_is_a_failure_and_a_failed_rollout_always_fails():
    assert metrics_lib.metric("rms_theta").nan == "failure"
    for limit in ("rms_theta > 0.02", "rms_theta < 0.02"):
        assert _margin(limit, [np.nan])[0] < 0
    # a failed rollout fails whatever its metric says, on either side
    for limit in ("settling_time_theta > 1", "settling_time_theta < 1", "rms_theta < 9"):
        assert np.all(_margin(limit, [np.nan, 0.5, 2.0], failed=[True] * 3) < 0)


def test_the_declarations_say_what_each_nan_means():
    by_name = {m.name: m for m in metrics_lib.declared()}
    assert by_name["settling_time_theta"].nan == by_name["settling_time_x"].nan == "inf"
    assert by_name["failure_time"].nan == "inf"
    assert by_name["estimation_rms"].requires == "estimates_disturbance"
    assert by_name["estimation_rms"].as_dict()["requires"] == "estimates_disturbance"
    with pytest.raises(BadInput, match="nan = 'zero'"):
        metrics_lib.Metric("odd", "1", "an odd metric", nan="zero")


def test_no_rollout_settles_by_T_so_every_one_exceeds_a_settling_limit():
    from ipcjax.sweep.population import evaluate_points

    ls = rel.PendulumLimitState(model("settling_time_theta > 0.1", T=0.3))
    u = np.linspace(-2.0, 2.0, 9)[:, None]
    out = evaluate_points(ls.design, ls.spec, ls.physical(u))
    assert out.settling_time_theta.isna().all() and not out.failed.any()  # the premise
    _, failed = ls.values(u)
    assert failed.all()  # unsettled: beyond the threshold
    below = rel.PendulumLimitState(model("settling_time_theta < 0.1", T=0.3))
    assert not below.values(u)[1].any()
    e = rel.analyse(model("settling_time_theta > 0.1", T=0.3), "mc", n=20)
    assert e.p_failure == 1.0 and e.ci[0] == pytest.approx(clopper_pearson(20, 20)[0])


def test_a_metric_the_controller_does_not_have_is_a_one_line_error(tmp_path):
    with pytest.raises(BadInput, match="hntsm has no estimation_rms"):
        model("estimation_rms > 0.1")
    model("estimation_rms > 0.1", controller="elm-hntsm")  # an estimator: a real metric
    r = cli_here("reliability", write(tmp_path, HNTSM.format(T=2, limit="estimation_rms > 0.1")))
    one_line_error(r, "estimation_rms", "hntsm")


# -- item 2: importance sampling where the median already fails -----------------------------


def linear(beta, a=(0.6, 0.8)):
    a = jnp.asarray(a)
    return rel.FunctionLimitState(lambda u: beta - a @ u, len(a))


@pytest.mark.parametrize("beta", [-1.0, -5.0])
def test_importance_sampling_where_the_origin_fails_gives_the_exact_probability(beta):
    exact = stats.norm.sf(beta)  # 0.84 and 1 - 2.9e-7
    e = rel.importance_sampling(linear(beta), n=2000, seed=0)
    assert e.ci[0] <= exact <= e.ci[1]
    # the safe set's probability, the part that could be wrong, to a few per cent
    assert 1 - e.p_failure == pytest.approx(stats.norm.cdf(beta), rel=0.1)
    assert e.details["complement"] and "origin fails" in e.note


def test_importance_sampling_agrees_with_mc_on_the_issue_s_pendulum_case():
    m = model("rms_theta > 0.02", T=2.0)
    mc = rel.analyse(m, "mc", n=50)
    assert mc.p_failure == 1.0  # every rollout exceeds the RMS limit (the issue's case)
    e = rel.analyse(m, "is", n=100)
    assert e.p_failure > 0.99 and e.ci[1] == pytest.approx(1.0)
    assert e.ci[0] <= mc.ci[1] and mc.ci[0] <= e.ci[1]


def test_form_where_the_origin_fails_and_no_safe_point_is_in_reach_says_one():
    e = rel.form(linear(-20.0))
    assert e.p_failure == 1.0 and "safe point" in e.note
    assert rel.importance_sampling(linear(-20.0), n=10).p_failure == 1.0


# -- item 3: intervals at zero failures and at every rollout failing -------------------------


def _mc(k, n):
    return rel.Estimate(
        method="mc",
        p_failure=k / n,
        ci=clopper_pearson(k, n),
        cost={"rollouts": n},
        details={"failures": k},
    )


def test_zero_failures_over_seeds_is_a_one_sided_interval_not_a_point():
    e = rel.over_seeds([_mc(0, 100), _mc(0, 100)], [0, 1])
    assert e.p_failure == 0 and e.ci[0] == 0
    # zero failures in all 200 rollouts: 1 - 0.025^(1/200), the exact bound of the mean
    assert e.ci[1] == pytest.approx(1 - 0.025 ** (1 / 200), rel=1e-9)
    every = rel.over_seeds([_mc(100, 100), _mc(100, 100)], [0, 1])
    assert every.ci == pytest.approx((0.025 ** (1 / 200), 1.0), rel=1e-9)
    same = rel.over_seeds([_mc(3, 100), _mc(3, 100)], [0, 1])
    assert same.ci == pytest.approx(clopper_pearson(6, 200)) and same.ci[0] < 0.03 < same.ci[1]
    other = rel.over_seeds(
        [rel.Estimate("subset", 0.0, (0.0, 1e-6)), rel.Estimate("subset", 0.0, (0.0, 2e-6))],
        [0, 1],
    )
    assert other.ci == (0.0, 2e-6)  # the union of the seeds' own intervals


def test_zero_failures_over_elm_seeds_from_the_command_line(tmp_path):
    cfg = write(tmp_path, HNTSM.format(T=0.05, limit="failure").replace("hntsm", "elm-hntsm"))
    r = cli_here("reliability", cfg, "--method", "mc", "--n", "20", "--elm-seeds", "2", "--json")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["p_failure"] == 0 and d["ci"][1] == pytest.approx(clopper_pearson(0, 40)[1])


def test_every_method_s_interval_at_zero_and_at_every_failure():
    never = rel.FunctionLimitState(lambda u: 5.0 + 0.0 * u[0], 1)
    always = rel.FunctionLimitState(lambda u: -5.0 + 0.0 * u[0], 1)
    for ls in (never, always):
        p = 0.0 if ls is never else 1.0
        mc = rel.monte_carlo(ls, n=50)
        sub = rel.subset_simulation(ls, n=50, max_levels=2)
        assert mc.ci == pytest.approx(clopper_pearson(int(50 * p), 50))
        assert mc.p_failure == sub.p_failure == p
        assert sub.ci[1] > 0 and sub.ci[0] < 1  # never a zero-width [0, 0] or [1, 1]
    # sampling around a centre that sees no failure bounds nothing: no upper end invented
    far = rel.DesignPoint((3.0,), {}, 3.0, (3.0, 3.0), True)
    e = rel.importance_sampling(never, n=20, design_points=[far])
    assert e.p_failure == 0 and np.isnan(e.ci[1]) and "not bounded" in e.note


# -- item 5: distributions beyond a parameter's plausible range -----------------------------


def test_a_distribution_outside_the_plausible_range_is_refused_naming_it(tmp_path):
    huge = {"mass_scale": {"dist": "lognormal", "mu": 700.0, "sigma": 0.3}}
    with pytest.raises(BadInput) as exc:
        model(inputs=huge)
    text = str(exc.value)
    for fragment in ("mass_scale", "lognormal", "mu = 700", "99.9 %", "plausible range"):
        assert fragment in text, text
    assert "\n" not in text
    assert model(inputs=huge, allow_implausible=True).inputs[0].mu == 700.0
    with space.implausible_allowed():
        model(inputs=huge)
    wide = {"shock_amplitude": {"dist": "normal", "mu": 0.0, "sigma": 1e7}}
    with pytest.raises(BadInput, match="shock_amplitude"):
        model(inputs=wide)
    with pytest.raises(BadInput, match="floating-point range"):
        model(inputs={"mass_scale": {"dist": "lognormal", "mu": 1000.0, "sigma": 0.3}})
    for example in ("reliability_paper.toml", "reliability_hntsm.toml"):
        from pathlib import Path

        rel.load_model(Path(__file__).parents[1] / "examples" / example)  # both plausible
    cfg = write(tmp_path, HNTSM.format(T=0.05, limit="failure").replace("mu = 0.0", "mu = 700"))
    one_line_error(cli_here("reliability", cfg, "--method", "mc", "--n", "10"), "mass_scale")


# -- item 13: every count bounded before any work -------------------------------------------


@pytest.mark.parametrize(
    "args,fragment",
    [
        (("--method", "mc", "--n", "10000000000"), "--n"),
        (("--method", "subset", "--max-levels", "1000"), "--max-levels"),
        (("--method", "mc", "--elm-seeds", "100000000"), "--elm-seeds"),
        (("--method", "mc", "--n", "0"), "--n"),
    ],
)
def test_a_count_beyond_its_limit_is_refused_by_the_parser(tmp_path, args, fragment):
    r = cli_here("reliability", write(tmp_path, HNTSM.format(T=2, limit="failure")), *args)
    one_line_error(r, fragment)


def test_total_work_is_bounded_before_any_rollout():
    long = model(T=1000.0)  # 10^6 samples per rollout
    with pytest.raises(BadInput, match="rollouts x samples"):
        rel.analyse(long, "mc", n=10**7)
    with pytest.raises(BadInput, match="rollouts x samples"):
        rel.analyse(long, "subset", n=10**6, max_levels=100)
    with pytest.raises(BadInput, match="n = 10,000,000,000"):
        rel.analyse(linear(3.0), "mc", n=10**10)
    with pytest.raises(BadInput, match="max_levels"):
        rel.subset_simulation(linear(3.0), max_levels=10**6)
    assert rel.work_bound(model(T=2.0), "subset", {"n": 100, "max_levels": 3}) == 100 * 4 * 2000


# -- item 21: options the chosen method does not use ---------------------------------------


@pytest.mark.parametrize(
    "args,fragments",
    [
        (("--method", "mc", "--p0", "0.5"), ("--p0", "subset")),
        (("--method", "mc", "--sampler", "acs"), ("--sampler", "subset")),
        (("--method", "mc", "--max-levels", "3"), ("--max-levels", "subset")),
        (("--method", "mc", "--r-max", "4"), ("--r-max", "form")),
        (("--method", "form", "--seed", "3"), ("--seed", "mc")),
        (("--method", "sorm", "--n", "10"), ("--n", "is")),
        (("--method", "is", "--p0", "0.2"), ("--p0", "subset")),
    ],
)
def test_an_option_the_method_does_not_use_is_refused(tmp_path, args, fragments):
    r = cli_here("reliability", write(tmp_path, HNTSM.format(T=2, limit="failure")), *args)
    one_line_error(r, *fragments)


def test_the_python_api_refuses_an_option_the_method_does_not_take():
    with pytest.raises(
        BadInput, match=r"method mc does not take the option p0 \(an option of subset\)"
    ):
        rel.analyse(linear(3.0), "mc", p0=0.5, n=10)
    with pytest.raises(BadInput, match="no method takes it"):
        rel.analyse(linear(3.0), "subset", colour="red")


# -- item 33: the convergence figure's ticks ----------------------------------------------


def test_the_convergence_figure_s_rollout_labels_do_not_run_together():
    """The study's HNTSM panel: MC to 10 000 rollouts, FORM and IS beyond, so the axis
    runs from 100 to 20 000 with ticks at 1, 2, 5 per decade."""
    from ipcjax.figures.reliability import convergence_figure

    ns = [100, 200, 500, 1000, 2000, 5000, 10000]
    mc = rel.Estimate("mc", 0.15, (0.1, 0.2), history=tuple((n, 0.15, 0.1, 0.2) for n in ns))
    later = tuple((14000 + 500 * k, 0.14, 0.12, 0.16) for k in range(5))
    is_ = rel.Estimate("is", 0.14, (0.12, 0.16), history=later)
    form = rel.Estimate("form", 0.15, (0.15, 0.15), cost={"rollouts": 15000})
    fig = convergence_figure({c: {"mc": mc, "form": form, "is": is_} for c in ("hntsm", "lqr")})
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    for ax in fig.axes:
        lo, hi = ax.get_xlim()
        labels = [
            t for t in ax.get_xticklabels() if t.get_text() and lo <= t.get_position()[0] <= hi
        ]
        assert "10k" in [t.get_text() for t in labels]
        boxes = sorted((t.get_window_extent(renderer) for t in labels), key=lambda b: b.x0)
        gaps = [b.x0 - a.x1 for a, b in zip(boxes, boxes[1:], strict=False)]
        # at least half a character's height of space between two labels, in pixels
        half_em = 0.5 * labels[0].get_fontsize() * fig.dpi / 72
        assert min(gaps) > half_em, [t.get_text() for t in labels]


# -- probes beyond the list -----------------------------------------------------------------


@pytest.mark.parametrize(
    "extra,inputs,match",
    [
        ({"seed": -1}, None, "seed = -1: must be an integer"),  # the key the user wrote
        ({"seed": 1e30}, None, "seed = 1e"),
        ({"set": {"mass_scale": 2.0}}, None, "both a random input and a fixed value"),
        ({"set": {"cart_mass_scale": 2.0}}, None, "both set cart_mass_scale"),
        (
            {},
            MASS | {"cart_mass_scale": {"dist": "lognormal", "mu": 0.0, "sigma": 0.1}},
            "both set cart_mass_scale",
        ),
        ({}, {"dt": {"dist": "uniform", "low": 1e-4, "high": 1e-3}}, "random input dt"),
    ],
)
def test_odd_models_are_one_line_errors_at_load(extra, inputs, match):
    with pytest.raises(BadInput, match=match):
        model(inputs=inputs, **extra)


@pytest.mark.parametrize(
    "method,options,match",
    [
        ("mc", {"n": 10, "seed": -1}, "seed = -1"),
        ("mc", {"n": True}, "n = True"),
        ("is", {"n": 10, "design_points": [1, 2]}, "DesignPoint"),
        ("form", {"r_max": 1e6}, "r_max = 1e"),
        ("form", {"starts": 10**9}, "starts"),
        ("form", {"grid": 10**9}, "grid"),
        ("sorm", {"curvature": "x"}, "curvature = 'x'"),
        ("mc", {"elm_seeds": True}, "elm_seeds = True"),
    ],
)
def test_bad_python_options_are_one_line_errors_before_any_rollout(method, options, match):
    ls = linear(3.0)
    with pytest.raises(BadInput, match=match):
        rel.analyse(ls, method, **options)
    assert ls.cost["rollouts"] == 0
