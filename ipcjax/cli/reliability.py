"""``ipcjax reliability``: the failure probability of a model file, by one method."""

from __future__ import annotations

import json

from ipcjax.cli._common import number, positive_int, seed

__all__ = ["add_parser"]

# the sample size when --n is not given: crude MC, importance sampling, subset (per level)
_DEFAULT_N = {"mc": 10_000, "is": 1000, "subset": 2000}


def add_parser(sub) -> None:
    p = sub.add_parser(
        "reliability",
        help="failure probability under a model of uncertainty (MC, FORM, SORM, IS, subset)",
        description="The probability that the controller of CONFIG.toml fails when its "
        "random inputs ([inputs.NAME] tables, each with a distribution) vary, with a 95 %% "
        "interval and the rollouts it cost (docs/reliability.md).",
    )
    p.add_argument("config", metavar="CONFIG.toml", help="the model: controller, inputs, limit")
    p.add_argument(
        "--method",
        choices=("mc", "form", "sorm", "is", "subset"),
        default="subset",
        help="crude Monte Carlo, FORM, SORM (Breitung), importance sampling around FORM's "
        "design points, or subset simulation",
    )
    p.add_argument(
        "--n",
        type=positive_int,
        default=None,
        help="samples: mc 10000, is 1000, subset 2000 per level (FORM/SORM take none)",
    )
    p.add_argument("--seed", type=seed, default=0, help="seed of the random draws")
    p.add_argument(
        "--elm-seeds",
        type=positive_int,
        default=None,
        help="average over this many ELM seeds from the model's seed (the random features "
        "as part of the uncertainty; the interval from the seeds' spread)",
    )
    p.add_argument("--p0", type=number, default=0.1, help="subset: conditional probability")
    p.add_argument("--max-levels", type=positive_int, default=10, help="subset: levels at most")
    p.add_argument(
        "--sampler",
        choices=("mma", "acs"),
        default="mma",
        help="subset: the chains' sampler, modified Metropolis or adaptive conditional sampling",
    )
    p.add_argument("--r-max", type=number, default=8.0, help="FORM: how far a ray looks, |u|")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(func=run)


def _options(args) -> dict:
    from ipcjax.errors import BadInput

    m = args.method
    opts: dict = {}
    if args.n is not None:
        if m in ("form", "sorm"):
            raise BadInput(f"--n {args.n}: {m} draws no samples; leave --n out")
        opts["n"] = args.n
    elif m in _DEFAULT_N:
        opts["n"] = _DEFAULT_N[m]
    if m not in ("form", "sorm"):
        opts["seed"] = args.seed
    if m == "subset":
        opts.update(p0=args.p0, max_levels=args.max_levels, sampler=args.sampler)
    if m in ("form", "sorm", "is"):
        opts["r_max"] = args.r_max
    return opts


def _text(result: dict) -> str:
    def p(v):
        return "n/a" if v is None else f"{v:.3g}"

    lo, hi = result["ci"]
    what = "bracket of the bisection" if result["method"] in ("form", "sorm") else "95 % interval"
    lines = [
        f"{result['model']['controller']} ({result['model']['scenario']}, "
        f"T = {result['model']['T']:g} s, limit: {result['model']['limit']}), "
        f"method {result['method']}:",
        f"  p_failure = {p(result['p_failure'])}   {what} [{p(lo)}, {p(hi)}]"
        + (f"   cov {result['cov']:.2f}" if result.get("cov") else ""),
        f"  rollouts {result['rollouts']} ({result['cost']['with_gradient']} with a gradient, "
        f"{result['cost']['with_hessian']} with a Hessian), {result['seconds']:.1f} s",
    ]
    if "beta" in result and result["beta"] is not None:
        dp = result["design_point"]
        where = ", ".join(f"{k} = {v:.4g}" for k, v in dp["x"].items())
        imp = ", ".join(f"{k} {v:.2f}" for k, v in dp["importance"].items())
        lines.append(f"  beta = {result['beta']:.4f} at {where}; importance: {imp}")
        if len(result.get("design_points", [])) > 1:
            lines.append(f"  {len(result['design_points'])} distinct design points")
    if result.get("note"):
        lines.append(f"  note: {result['note']}")
    return "\n".join(lines)


def run(args) -> int:
    import time

    from ipcjax.reliability import analyse, load_model

    model = load_model(args.config)
    options = _options(args)
    start = time.perf_counter()
    estimate = analyse(model, args.method, elm_seeds=args.elm_seeds, **options)
    result = estimate.to_dict(model.names)
    result["model"] = model.describe()
    result["options"] = {**options, **({"elm_seeds": args.elm_seeds} if args.elm_seeds else {})}
    result["seconds"] = time.perf_counter() - start
    print(json.dumps(result, indent=2) if args.json else _text(result))
    return 0
