"""Reliability of the pendulum itself, against a closed form (docs/reliability.md).

HNTSM in the nominal scenario fails exactly when its mass scale exceeds a critical value
``c`` (the failure-boundary search, :func:`ipcjax.worstcase.boundary.critical_values`,
finds it by bisection of the flag, independently of the reliability code). With
``log(mass_scale) ~ Normal(mu, sigma)`` the failure probability is therefore
``Phi((mu - log c) / sigma)`` in closed form -- here 6.7e-6 and 3.3e-3, where crude Monte
Carlo cannot and can follow.
"""

import functools

import numpy as np
import pytest
from inprocess import cli_here
from scipy import stats
from timeouts import scaled

from ipcjax import reliability as rel
from ipcjax.worstcase.boundary import critical_values

SIGMA_RARE, SIGMA_COMMON = 0.25, 0.4


@functools.lru_cache(maxsize=1)
def critical():
    row = critical_values("hntsm", "mass_scale", 1.0, 6.0, tolerance=1e-5).iloc[0]
    assert row.status == "boundary"
    return row.lower, row.upper


def closed_form(sigma):
    """``(p_low, p_high)``: the exact probability for the bracket of ``c``."""
    lo, hi = critical()
    return stats.norm.cdf(-np.log(hi) / sigma), stats.norm.cdf(-np.log(lo) / sigma)


@functools.lru_cache(maxsize=2)
def limit_state(sigma):
    model = rel.model_from_dict(
        {
            "controller": "hntsm",
            "inputs": {"mass_scale": {"dist": "lognormal", "mu": 0.0, "sigma": sigma}},
        }
    )
    return rel.PendulumLimitState(model)


def overlaps(ci, exact):
    return ci[0] <= exact[1] and exact[0] <= ci[1]


def test_the_limit_state_is_negative_exactly_on_failures():
    ls = limit_state(SIGMA_RARE)
    u = np.linspace(-8, 8, 161)[:, None]
    g, failed = ls.values(u)
    out = rel.PendulumLimitState(ls.model).physical(u)
    assert np.array_equal(g < 0, failed)
    assert failed.any() and (~failed).any()
    # and the failures are the masses above the critical one, as the closed form assumes
    lo, hi = critical()
    m = out.mass_scale.to_numpy()
    assert not failed[m <= lo].any() and failed[m >= hi].all()
    # safe rollouts' g moves with the mass (the soft maximum), so levels can follow it
    safe = g[~failed]
    assert np.all(np.diff(safe[len(safe) // 2 :]) < 0)


def test_form_finds_the_critical_mass_and_the_exact_probability():
    e = rel.form(limit_state(SIGMA_RARE))
    lo, hi = critical()
    beta_exact = (np.log(lo) / SIGMA_RARE, np.log(hi) / SIGMA_RARE)
    assert beta_exact[0] - 2e-3 <= e.beta <= beta_exact[1] + 2e-3
    assert e.design_points[0].x["mass_scale"] == pytest.approx(np.sqrt(lo * hi), rel=1e-3)
    assert e.p_failure == pytest.approx(np.mean(closed_form(SIGMA_RARE)), rel=1e-2)
    assert e.cost["with_gradient"] >= 1


def test_is_and_subset_contain_the_rare_closed_form_at_a_small_share_of_mc():
    exact = closed_form(SIGMA_RARE)
    assert 1e-6 < exact[0] < exact[1] < 1e-4
    ls = limit_state(SIGMA_RARE)
    for est in (rel.importance_sampling(ls, n=1000), rel.subset_simulation(ls, n=2000)):
        # 99.9 % from the estimator's own CoV for IS (one seed, never chosen); subset's
        # 95 % interval is already on the safe side (the upper bound of its CoV)
        half = 3.29 / 1.96 if est.method == "is" else 1.0
        ci = (
            est.p_failure - half * (est.p_failure - est.ci[0]),
            est.p_failure + half * (est.ci[1] - est.p_failure),
        )
        assert overlaps(ci, exact), (est.method, est.p_failure, est.ci, exact)
        mc = rel.rollouts_needed(est.p_failure, est.cov)
        assert est.rollouts <= 0.02 * mc, (est.method, est.rollouts, mc)


# Two 2-D FORM searches on the pendulum, about 27 s: with the slow tests, which CI runs too
# (the default suite measured 8.6-11.5 min on this 2-core machine with it).
@pytest.mark.slow
def test_two_masses_correlated_by_one_are_the_mass_scale_closed_form():
    """The copula's known answer: cart and pole mass scales, each log-normal, with
    correlation 1 are one mass scale, so FORM (gradients through the copula's mixing) gives
    the closed form; independent, the failure is rarer."""
    sigma = 0.3
    masses = {
        n: {"dist": "lognormal", "mu": 0.0, "sigma": sigma}
        for n in ("cart_mass_scale", "pole_mass_scale")
    }

    def model(tables):
        return rel.model_from_dict({"controller": "hntsm", "inputs": masses, "correlation": tables})

    lo, hi = critical()
    exact = (stats.norm.cdf(-np.log(hi) / sigma), stats.norm.cdf(-np.log(lo) / sigma))
    one = rel.form(rel.PendulumLimitState(model([{"between": list(masses), "rho": 1.0}])))
    assert one.p_failure == pytest.approx(np.mean(exact), rel=1e-2)
    x = one.design_points[0].x
    assert x["cart_mass_scale"] == pytest.approx(x["pole_mass_scale"], rel=1e-9)
    assert x["cart_mass_scale"] == pytest.approx(np.sqrt(lo * hi), rel=1e-3)
    # both masses push toward failure (a z1 + b z2 > c, a, b > 0): apart, the distance is
    # c / sqrt(a^2 + b^2) > c / (a + b), the distance at correlation 1
    apart = rel.form(rel.PendulumLimitState(model([])))
    assert apart.beta > one.beta and apart.p_failure < one.p_failure


def test_crude_mc_agrees_with_the_closed_form_and_subset_where_it_can_follow():
    exact = closed_form(SIGMA_COMMON)
    assert 1e-3 < exact[0] < 1e-1
    ls = limit_state(SIGMA_COMMON)
    mc = rel.monte_carlo(ls, n=8192)
    assert overlaps(mc.ci, exact)
    sub = rel.subset_simulation(ls, n=1000)
    assert overlaps(sub.ci, exact) and overlaps(sub.ci, mc.ci)


def test_a_metric_threshold_limit_counts_the_metric_and_the_failures():
    model = rel.model_from_dict(
        {
            "controller": "hntsm",
            "limit": "rms_theta > 0.03",
            "inputs": {"mass_scale": {"dist": "lognormal", "mu": 0.0, "sigma": 0.5}},
        }
    )
    ls = rel.PendulumLimitState(model)
    u = np.linspace(-3, 6, 37)[:, None]
    g, failed = ls.values(u)
    from ipcjax.sweep.population import evaluate_points

    out = evaluate_points(ls.design, ls.spec, ls.physical(u))
    expected = out.failed.to_numpy() | (out.rms_theta.to_numpy() > 0.03)
    assert np.array_equal(failed, expected) and np.array_equal(g < 0, expected)
    assert expected.any() and (~expected).any()


def test_the_command_line_prints_the_json_the_issue_names(tmp_path):
    cfg = tmp_path / "m.toml"
    cfg.write_text(
        'controller = "hntsm"\n[inputs.mass_scale]\ndist = "lognormal"\nmu = 0.0\n'
        f"sigma = {SIGMA_RARE}\n"
    )
    r = cli_here("reliability", cfg, "--method", "form", "--json")
    assert r.returncode == 0, r.stderr
    import json

    d = json.loads(r.stdout)
    for key in ("p_failure", "ci", "rollouts", "method", "beta", "design_point"):
        assert key in d
    assert d["method"] == "form" and d["model"]["controller"] == "hntsm"
    assert d["design_point"]["importance"] == {"mass_scale": pytest.approx(1.0)}
    text = cli_here("reliability", cfg, "--method", "form")
    assert "beta = " in text.stdout and "mass_scale" in text.stdout
    bad = cli_here("reliability", cfg, "--method", "form", "--n", "100")
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "--n 100" in bad.stderr
    seeds = cli_here("reliability", cfg, "--method", "form", "--elm-seeds", "2")
    assert seeds.returncode == 2 and "draws no random features" in seeds.stderr
    missing = cli_here("reliability", tmp_path / "none.toml")
    assert missing.returncode == 2 and "no such file" in missing.stderr
    cfg.write_text(
        'controller = "hntsm"\n[inputs.mass_scale]\ndist = "normal"\nmu = 1\nsigma = 1\n'
    )
    wrong = cli_here("reliability", cfg)
    assert wrong.returncode == 2 and "lognormal" in wrong.stderr and "Traceback" not in wrong.stderr
    gibbs = cli_here("reliability", cfg, "--method", "subset", "--sampler", "gibbs")
    assert gibbs.returncode == 2 and "--sampler" in gibbs.stderr and "acs" in gibbs.stderr


def test_the_subset_sampler_flag_reaches_the_method():
    import argparse

    from ipcjax.cli.reliability import _options

    args = argparse.Namespace(
        method="subset",
        n=None,
        seed=3,
        p0=0.1,
        max_levels=4,
        r_max=None,  # a FORM option, not given
        sampler="mma",
        elm_seeds=None,
    )
    assert _options(args) == {"n": 2000, "seed": 3, "p0": 0.1, "max_levels": 4, "sampler": "mma"}


def test_the_example_model_is_the_study_s():
    import importlib.util
    from pathlib import Path

    root = Path(__file__).parents[1]
    spec = importlib.util.spec_from_file_location("study", root / "studies" / "reliability.py")
    study = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(study)
    example = rel.load_model(root / "examples" / "reliability_paper.toml")
    ours = study.model("elm-hnftsm")
    assert example.describe() == ours.describe()


@pytest.mark.slow
def test_the_study_runs_small_and_writes_what_it_says(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).parents[1]
    r = subprocess.run(
        [
            sys.executable,
            str(root / "studies" / "reliability.py"),
            "--controllers",
            "lqr",
            "--n-mc",
            "500",
            "--n-is",
            "200",
            "--n-subset",
            "200",
            "--out",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    for f in (
        "summary.csv",
        "summary.md",
        "estimates.json",
        "design_points.png",
        "convergence.png",
    ):
        assert (tmp_path / f).stat().st_size > 0
    import pandas as pd

    table = pd.read_csv(tmp_path / "summary.csv")
    assert set(table.method) == {"mc", "form", "sorm", "is", "subset"}
    assert (table.ci_low <= table.p_failure).all() or table.p_failure.isna().any()
    bad = subprocess.run(
        [sys.executable, str(root / "studies" / "reliability.py"), "--controllers", "nope"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert bad.returncode == 2 and "nope" in bad.stderr and "Traceback" not in bad.stderr


@pytest.mark.slow
def test_sigterm_stops_a_reliability_run_within_seconds():
    import signal
    import subprocess
    import sys
    import time
    from pathlib import Path

    model = Path(__file__).parents[1] / "examples" / "reliability_paper.toml"
    p = subprocess.Popen(
        [sys.executable, "-m", "ipcjax", "reliability", str(model), "--method", "subset"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    time.sleep(15)  # compiled and running its chains
    sent = time.monotonic()
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 143 and time.monotonic() - sent < scaled(10)
    assert err.strip().splitlines() == ["ipcjax: interrupted by SIGTERM"]


@pytest.mark.heavy  # not in CI: tests/test_sweep.py checks one and two devices
def test_a_seed_gives_the_same_estimate_on_one_device_or_two(tmp_path):
    import json
    import os
    import subprocess
    import sys

    cfg = tmp_path / "m.toml"
    cfg.write_text(
        'controller = "hntsm"\n[inputs.mass_scale]\ndist = "lognormal"\nmu = 0.0\nsigma = 0.4\n'
    )
    out = {}
    for devices in ("1", "2"):
        env = {**os.environ, "IPCJAX_CPU_DEVICES": devices}
        r = subprocess.run(
            [sys.executable, "-m", "ipcjax", "reliability", str(cfg), "--method", "subset",
             "--n", "1000", "--json"],
            capture_output=True, text=True, env=env, timeout=600,
        )  # fmt: skip
        assert r.returncode == 0, r.stderr
        out[devices] = json.loads(r.stdout)
    for key in ("p_failure", "ci", "rollouts", "details"):
        assert out["1"][key] == out["2"][key], key


@pytest.mark.slow
def test_over_elm_seeds_the_mean_of_each_seed_s_closed_form():
    """The ELM's random features as part of the uncertainty: ELM-HNTSM fails above a
    critical pendulum length that depends on its seed (bisection of the flag per seed,
    independent of the reliability code); with a log-normal length the probability over
    seeds 0..2 is the mean of the three closed forms, which FORM per seed reproduces."""
    sigma = 0.2
    crit = critical_values("elm-hntsm", "length_scale", 1.0, 4.0, seeds=3, tolerance=1e-5)
    assert list(crit.status) == ["boundary"] * 3
    exact = [stats.norm.cdf(-np.log(np.sqrt(r.lower * r.upper)) / sigma) for r in crit.itertuples()]
    assert max(exact) > 1.3 * min(exact)  # the seeds differ: there is something to average
    model = rel.model_from_dict(
        {
            "controller": "elm-hntsm",
            "inputs": {"length_scale": {"dist": "lognormal", "mu": 0.0, "sigma": sigma}},
        }
    )
    e = rel.analyse(model, "form", elm_seeds=3)
    per_seed = [d["p_failure"] for d in e.details["per_seed"]]
    np.testing.assert_allclose(per_seed, exact, rtol=1e-2)
    assert e.p_failure == pytest.approx(np.mean(exact), rel=1e-2)
    assert e.ci[0] < np.mean(exact) < e.ci[1]
