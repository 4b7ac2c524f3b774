"""``ipcjax reliability``: the failure probability of a model file, by one method."""

from __future__ import annotations

import json

from ipcjax.cli._common import (
    add_implausible_option,
    add_setting_flags,
    count,
    number,
    seed,
    setting_of,
)

__all__ = ["add_parser"]

# the sample size when --n is not given: crude MC, importance sampling, subset (per level)
_DEFAULT_N = {"mc": 10_000, "is": 1000, "subset": 2000}
# each method option of the command line: its flag, the methods that take it, its default
_METHOD_OPTIONS = {
    "n": ("--n", ("mc", "is", "subset"), None),
    "seed": ("--seed", ("mc", "is", "subset"), 0),
    "p0": ("--p0", ("subset",), 0.1),
    "max_levels": ("--max-levels", ("subset",), 10),
    "sampler": ("--sampler", ("subset",), "mma"),
    "r_max": ("--r-max", ("form", "sorm", "is"), 8.0),
}


def add_parser(sub) -> None:
    p = sub.add_parser(
        "reliability",
        help="failure probability under a model of uncertainty (MC, FORM, SORM, IS, subset)",
        description="The probability that the controller of CONFIG.toml fails when its "
        "random inputs ([inputs.NAME] tables, each with a distribution) vary, with a 95 %% "
        "interval and the rollouts it cost (docs/reliability.md). An option the chosen "
        "method does not use is refused.",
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
        type=count("samples"),
        default=None,
        help="samples: mc 10000, is 1000, subset 2000 per level (FORM/SORM take none)",
    )
    p.add_argument("--seed", type=seed, default=None, help="mc, is, subset: seed of the draws (0)")
    p.add_argument(
        "--elm-seeds",
        type=count("elm_seeds"),
        default=None,
        help="average over this many ELM seeds from the model's seed (the random features "
        "as part of the uncertainty; the interval from the seeds' spread)",
    )
    p.add_argument("--p0", type=number, default=None, help="subset: conditional probability (0.1)")
    p.add_argument("--max-levels", type=count("levels"), default=None, help="subset: levels (10)")
    p.add_argument(
        "--sampler",
        choices=("mma", "acs"),
        default=None,
        help="subset: the chains' sampler, modified Metropolis (mma, the default) or adaptive "
        "conditional sampling (acs)",
    )
    p.add_argument(
        "--r-max", type=number, default=None, help="form, sorm, is: how far a ray looks, |u| (8)"
    )
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    add_implausible_option(p)
    add_setting_flags(p)  # override the model file's integrator, substeps ...
    p.set_defaults(func=run)


def _options(args) -> dict:
    """The method's options: those given, refused where the method does not take them,
    and the method's defaults for the rest."""
    from ipcjax.errors import BadInput

    m = args.method
    opts: dict = {}
    for name, (flag, methods, default) in _METHOD_OPTIONS.items():
        given = getattr(args, name)
        if given is not None and m not in methods:
            raise BadInput(
                f"{flag} {given}: method {m} does not use it ({flag} is for "
                f"{', '.join(methods)}); leave it out"
            )
        if m in methods:
            value = given if given is not None else default
            if name == "n" and value is None:
                value = _DEFAULT_N[m]
            opts[name] = value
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
    import dataclasses
    import time

    from ipcjax.reliability import analyse, load_model

    model = load_model(args.config)
    setting = setting_of(args)
    if setting:  # the flags win over the file's keys, as a flag does everywhere
        model = dataclasses.replace(model, design=dataclasses.replace(model.design, **setting))
    options = _options(args)
    start = time.perf_counter()
    estimate = analyse(model, args.method, elm_seeds=args.elm_seeds, **options)
    result = estimate.to_dict(model.names)
    result["model"] = model.describe()
    result["options"] = {**options, **({"elm_seeds": args.elm_seeds} if args.elm_seeds else {})}
    result["seconds"] = time.perf_counter() - start
    print(json.dumps(result, indent=2) if args.json else _text(result))
    return 0
