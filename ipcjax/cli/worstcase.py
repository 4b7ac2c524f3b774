"""``ipcjax worst-case`` and ``ipcjax boundary``: falsification and failure boundaries."""

from __future__ import annotations

import json
from pathlib import Path

from ipcjax.cli._common import (
    LazyChoices,
    add_implausible_option,
    add_setting_flags,
    count,
    number,
    path_text,
    setting_of,
)
from ipcjax.cli._options import add_option_flags, controller_spec
from ipcjax.errors import BadInput

__all__ = ["add_parsers"]


def _range(text: str) -> tuple[float, float]:
    import argparse

    lo, sep, hi = text.partition(":")
    try:
        if not sep:
            raise ValueError
        return number(lo), number(hi)
    except (ValueError, argparse.ArgumentTypeError):
        raise argparse.ArgumentTypeError(f"{text!r}: must be LOW:HIGH, e.g. 0.25:4") from None


def _common(p):
    from ipcjax.control.registry import registered
    from ipcjax.model.scenarios import SCENARIOS

    p.add_argument("--controller", choices=registered(), required=True, help="controller to test")
    p.add_argument(
        "--scenario",
        choices=tuple(SCENARIOS),
        default="nominal",
        help="the preset the searched parameters modify",
    )
    p.add_argument("--T", type=number, default=10.0, help="horizon of every rollout, s")
    p.add_argument("--out", type=path_text, default=None, help="output folder")
    add_implausible_option(p)
    add_option_flags(p)  # the controller's own static options, from its declaration
    add_setting_flags(p)  # integrator, substeps, disturbance channel, --known-plant


def _severity_names() -> tuple[str, ...]:
    from ipcjax.worstcase.search import severity_names

    return severity_names()


def add_parsers(sub) -> None:
    w = sub.add_parser(
        "worst-case",
        help="search a box of parameters for the worst case (gradient ascent, vs Monte Carlo)",
        description="Falsification: many starts of gradient ascent (Adam through jax.grad) "
        "on a smooth severity inside a box of named parameters; every reported point is "
        "confirmed by an ordinary rollout. With --compare, Latin-hypercube Monte Carlo of "
        "the same box at the same rollout cost.",
    )
    _common(w)
    w.add_argument(
        "--box",
        required=True,
        metavar="FILE.toml",
        help="one [NAME] table with low, high (and log = true) per parameter",
    )
    w.add_argument("--starts", type=count("starts"), default=16, help="starts, one batch")
    w.add_argument("--steps", type=count("steps"), default=20, help="Adam steps per start")
    w.add_argument(
        "--severity",
        choices=LazyChoices(_severity_names),
        metavar="SEVERITY",  # a metavar, or argparse lists the choices while it builds
        default="max_theta",
        help="what to maximise, one of %(choices)s (max_theta: soft max |theta| + failure barrier)",
    )
    w.add_argument("--seeds", type=count("seeds"), default=1, help="search seeds (0, 1, ...)")
    w.add_argument(
        "--grad-cost",
        type=count("grad_cost"),
        default=8,
        help="rollouts a gradient evaluation counts as, for the equal-cost baseline",
    )
    w.add_argument(
        "--compare",
        action="store_true",
        help="also Latin-hypercube Monte Carlo at the same rollout cost",
    )
    w.set_defaults(func=run_worst_case)

    b = sub.add_parser(
        "boundary",
        help="where a controller starts to fail: bisection on one or two parameters",
        description="One parameter: the critical value where failure starts, walking from "
        "its nominal value up (or down) the range, bracketed and bisected for every seed. "
        "Two parameters: the boundary curve, bisected along rays from the low corner, on a "
        "grid sweep's failure map.",
    )
    _common(b)
    b.add_argument("--param", required=True, help="the parameter, e.g. mass_scale")
    b.add_argument(
        "--range",
        type=_range,
        default=None,
        metavar="LOW:HIGH",
        help="its range (default for mass and length scales, shocks, theta0 ...); a "
        "negative LOW needs an equals sign: --range=-0.5:0.5",
    )
    b.add_argument("--param2", default=None, help="a second parameter: trace a curve")
    b.add_argument(
        "--range2",
        type=_range,
        default=None,
        metavar="LOW:HIGH",
        help="with --param2: the second parameter's range to trace the boundary over",
    )
    b.add_argument(
        "--direction",
        choices=("up", "down"),
        default=None,
        help="one parameter: walk from the nominal value up (default) or down the range",
    )
    b.add_argument(
        "--seeds",
        type=count("seeds"),
        default=None,
        help="one parameter: ELM seeds (default 8; controllers without a key run one)",
    )
    b.add_argument(
        "--tolerance", type=number, default=1e-3, help="relative bracket width, 1e-12 ... 1"
    )
    b.add_argument(
        "--rays", type=count("rays"), default=None, help="with --param2: rays (default 24)"
    )
    b.add_argument("--json", action="store_true", help="print one JSON object")
    b.set_defaults(func=run_boundary)


def _base(args, setting: dict | None = None):
    """The rollouts' setting: the command's scenario and horizon, a box file's setting
    keys, and the setting flags over them."""
    import math

    from ipcjax.sweep.design import SweepDesign

    if not (args.T > 0 and math.isfinite(args.T)):
        raise BadInput(f"--T = {args.T:g}: must be > 0 s and finite")
    return SweepDesign(
        scenario=args.scenario,
        T=args.T,
        seeds=1,  # the ELM seed of a search is first_seed; a boundary passes its own seeds
        **{**(setting or {}), **setting_of(args)},
    )


def run_worst_case(args) -> int:
    from ipcjax.cli.sweep import check_output_folder
    from ipcjax.worstcase.box import load_box
    from ipcjax.worstcase.run import compare_searches, write_worst_case
    from ipcjax.worstcase.search import check_search

    check_search(args.starts, args.steps, args.grad_cost)  # the budget, before anything
    box = load_box(args.box)
    base = _base(args, box.setting)
    spec = controller_spec(args)
    box.check(spec, base)  # at its corners: before any work
    out = Path(args.out or Path("results") / "worst_case" / args.controller)
    check_output_folder(out, "--out")
    comparison, outcomes = compare_searches(
        spec,
        box,
        starts=args.starts,
        steps=args.steps,
        kind=args.severity,
        base=base,
        seeds=range(args.seeds),
        grad_cost=args.grad_cost,
        compare=args.compare,
    )
    write_worst_case(spec.label, box, comparison, outcomes, args.severity, out)
    g = outcomes[("gradient", 0)].points
    cols = [d.name for d in box.dims] + ["failed", "failure_time", "max_abs_theta", "rms_theta"]
    print(g[cols].head(5).to_string(index=False))
    print(comparison.drop(columns=["controller"]).to_string(index=False))
    print(f"wrote {out}/ (worst.csv, comparison.csv, summary.json, search_seed*.png)")
    return 0


def run_boundary(args) -> int:
    from ipcjax import space
    from ipcjax.sensitivity.inputs import Input
    from ipcjax.worstcase.box import Box
    from ipcjax.worstcase.run import DEFAULT_RANGES, run_boundary

    def dim(name, given, flag):
        space.info(name, args.controller)
        if given is None:
            if name not in DEFAULT_RANGES:
                raise BadInput(f"{flag}: {name} has no default range; give LOW:HIGH")
            lo, hi, log = DEFAULT_RANGES[name]
        else:
            lo, hi = given
            log = name.endswith("scale") and lo > 0
        if not hi > lo:
            raise BadInput(f"{flag} {lo:g}:{hi:g}: inverted or empty: HIGH must be > LOW")
        decl = space.info(name, args.controller)
        for v in (lo, hi):
            if not (decl.range.contains(v) or v == decl.range.low):
                raise BadInput(f"{flag} {lo:g}:{hi:g}: {v:g} outside {name}'s range {decl.allowed}")
            decl.check_plausible(v, f"{flag} {lo:g}:{hi:g}: {name}")
        return Input(name, lo, hi, log=log)

    from ipcjax.worstcase.boundary import TOLERANCE_MIN

    if not TOLERANCE_MIN <= args.tolerance < 1:
        raise BadInput(f"--tolerance = {args.tolerance:g}: must be in [{TOLERANCE_MIN:g}, 1)")
    if args.range2 is not None and args.param2 is None:
        raise BadInput("--range2 needs --param2 (the parameter it is the range of)")
    if args.rays is not None and args.param2 is None:
        raise BadInput("--rays needs --param2: the rays of a 2-D boundary")
    for flag, value in (("--seeds", args.seeds), ("--direction", args.direction)):
        if value is not None and args.param2 is not None:
            raise BadInput(
                f"{flag}: applies to one parameter; a 2-D boundary (--param2) walks rays "
                "from the low corner with one seed"
            )
    x = dim(args.param, args.range, "--range")
    y = dim(args.param2, args.range2, "--range2") if args.param2 else None
    if y is not None and y.name == x.name:
        raise BadInput(f"--param2 {y.name}: must differ from --param")
    from ipcjax.cli.sweep import check_output_folder

    out = args.out or str(Path("results") / "boundary" / args.controller)
    check_output_folder(Path(out), "--out")
    ranges = Box((x,) if y is None else (x, y))
    spec = controller_spec(args)
    ranges.check(spec, _base(args), label="range corner")  # before any work
    result = run_boundary(
        spec,
        x,
        y,
        base=_base(args),
        seeds=(args.seeds or 8) if y is None else None,
        direction=args.direction or "up",
        tolerance=args.tolerance,
        rays=args.rays or 24,
        out=out,
    )
    if args.json:
        print(json.dumps(result))
        return 0
    if y is None:
        width = max(map(len, result)) + 2
        for k, v in result.items():
            shown = "n/a" if v is None else (f"{v:.6g}" if isinstance(v, float) else v)
            print(f"  {k:<{width}}{shown}")
    else:
        print(f"boundary of {spec.label} over {x.name} x {y.name}: {len(result['boundary'])} rays")
    print(f"wrote {out}/")
    return 0
