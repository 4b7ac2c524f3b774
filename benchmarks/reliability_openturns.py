"""ipcjax's reliability methods beside OpenTURNS's on the same limit states.

    pip install -e ".[bench]"      # openturns is a bench extra only
    python benchmarks/reliability_openturns.py [--quick]

Each limit state is wrapped for OpenTURNS as an ``ot.PythonFunction`` of the inputs'
own values (with a vectorised ``func_sample``, so that OpenTURNS may batch its calls as
we do): OpenTURNS's FORM (Cobyla, no gradient; AbdoRackwitz with its finite-difference
gradient) and its subset sampling (p0 = 0.1, the same number of points per level) against
ours, with the model calls each needed. Cases:

- ``linear``: ``g = 3.5 - 0.6 u1 - 0.8 u2`` in standard-normal space, p = Phi(-3.5);
- ``hntsm-mass``: HNTSM, nominal, 10 s, log(mass_scale) ~ N(0, 0.25^2): p =
  Phi(-log c / 0.25) with the critical mass c found by bisection of the flag (6.7e-6).

Prints a table and writes ``benchmarks/results/reliability_openturns.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
from scipy import stats

try:
    import openturns as ot
except ImportError:  # pragma: no cover - a bench extra
    sys.exit("reliability_openturns: needs openturns: pip install -e '.[bench]'")

import jax.numpy as jnp  # noqa: E402

from ipcjax import reliability as rel  # noqa: E402
from ipcjax.worstcase.boundary import critical_values  # noqa: E402


class Counted:
    """A limit state ``g(x)`` on the inputs' values, for OpenTURNS, counting its calls."""

    def __init__(self, ls, to_normal):
        self.ls, self.to_normal, self.calls = ls, to_normal, 0

    def sample(self, xs):
        x = np.asarray(xs, float)
        self.calls += len(x)
        g, _ = self.ls.values(self.to_normal(x))
        # OpenTURNS' optimisers cannot take -inf: a non-finite state is "far failed"
        return np.maximum(np.nan_to_num(g, neginf=-1e3), -1e3)[:, None]

    def function(self, d):
        return ot.PythonFunction(d, 1, func=lambda x: self.sample([x])[0], func_sample=self.sample)


def ot_form(counted, dist, solver):
    counted.calls = 0
    event = ot.ThresholdEvent(
        ot.CompositeRandomVector(counted.function(dist.getDimension()), ot.RandomVector(dist)),
        ot.Less(),
        0.0,
    )
    solver.setMaximumIterationNumber(200)
    solver.setStartingPoint(dist.getMean())
    algo = ot.FORM(solver, event)
    t = time.perf_counter()
    try:
        algo.run()
    except RuntimeError as exc:  # reported as OpenTURNS says it, not hidden
        text = str(exc).split("Exception : ")[-1].split(":")[0]
        return {
            "p": float("nan"),
            "beta": None,
            "calls": counted.calls,
            "seconds": time.perf_counter() - t,
            "failed": text,
        }
    res = algo.getResult()
    return {
        "beta": res.getHasoferReliabilityIndex(),
        "p": res.getEventProbability(),
        "calls": counted.calls,
        "seconds": time.perf_counter() - t,
    }


def ot_subset(counted, dist, n, seed):
    counted.calls = 0
    ot.RandomGenerator.SetSeed(seed)
    event = ot.ThresholdEvent(
        ot.CompositeRandomVector(counted.function(dist.getDimension()), ot.RandomVector(dist)),
        ot.Less(),
        0.0,
    )
    algo = ot.SubsetSampling(event)
    algo.setConditionalProbability(0.1)
    algo.setBlockSize(n)  # one batch per step, as ours
    algo.setMaximumOuterSampling(1)  # n points per level
    t = time.perf_counter()
    algo.run()
    res = algo.getResult()
    p, cov = res.getProbabilityEstimate(), res.getCoefficientOfVariation()
    return {
        "p": p,
        "cov": cov,
        "ci": [p * np.exp(-1.96 * cov), p * np.exp(1.96 * cov)],
        "calls": counted.calls,
        "seconds": time.perf_counter() - t,
    }


def ours(ls, method, **kw):
    start = ls.cost["rollouts"]
    t = time.perf_counter()
    e = rel.analyse(ls, method, **kw)
    return {
        "p": e.p_failure,
        "ci": list(e.ci),
        "beta": e.beta,
        "cov": e.cov,
        "calls": ls.cost["rollouts"] - start,
        "seconds": time.perf_counter() - t,
    }


def cases(quick):
    beta = 3.5
    a = np.array([0.6, 0.8])
    lin = rel.FunctionLimitState(lambda u: beta - jnp.asarray(a) @ u, 2)
    yield ("linear", lin, ot.Normal(2), lambda x: x, stats.norm.sf(beta))
    if quick:
        return
    sigma = 0.25
    model = rel.model_from_dict(
        {
            "controller": "hntsm",
            "inputs": {"mass_scale": {"dist": "lognormal", "mu": 0.0, "sigma": sigma}},
        }
    )
    ls = rel.PendulumLimitState(model)
    row = critical_values("hntsm", "mass_scale", 1.0, 6.0, tolerance=1e-5).iloc[0]
    exact = stats.norm.cdf(-np.log(np.sqrt(row.lower * row.upper)) / sigma)
    inp = model.inputs[0]
    dist = ot.JointDistribution([ot.LogNormal(0.0, sigma, 0.0)])
    yield ("hntsm-mass", ls, dist, lambda x: inp.to_normal(x[:, :1]), exact)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python benchmarks/reliability_openturns.py")
    ap.add_argument("--quick", action="store_true", help="the analytic case only")
    ap.add_argument("--n", type=int, default=2000, help="subset points per level (both)")
    args = ap.parse_args(argv)
    out = []
    for name, ls, dist, to_normal, exact in cases(args.quick):
        counted = Counted(ls, to_normal)
        rows = {
            "ipcjax form": ours(ls, "form"),
            "openturns form (cobyla)": ot_form(counted, dist, ot.Cobyla()),
            "openturns form (abdo-rackwitz, fd gradient)": ot_form(
                counted, dist, ot.AbdoRackwitz()
            ),
            "ipcjax subset": ours(ls, "subset", n=args.n),
            "openturns subset": ot_subset(counted, dist, args.n, 0),
        }
        print(f"\n{name}: exact p = {exact:.4g}, beta = {-stats.norm.ppf(exact):.4f}")
        print(f"  {'':46s} {'p':>10s} {'95 % interval':>23s} {'beta':>7s} {'calls':>7s} {'s':>6s}")
        for k, r in rows.items():
            ci = r.get("ci")
            ci_text = f"[{ci[0]:.3g}, {ci[1]:.3g}]" if ci else ""
            beta = f"{r['beta']:.4f}" if r.get("beta") is not None else ""
            print(
                f"  {k:46s} {r['p']:10.4g} {ci_text:>23s} {beta:>7s} {r['calls']:7d} "
                f"{r['seconds']:6.1f}" + (f"  failed: {r['failed']}" if "failed" in r else "")
            )
        out.append({"case": name, "exact": exact, "results": rows})
    path = Path(__file__).parent / "results" / "reliability_openturns.json"
    path.parent.mkdir(exist_ok=True)
    path.write_text(
        json.dumps({"openturns": ot.__version__, "cases": out}, indent=1, default=float)
    )
    print(f"\nwrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
