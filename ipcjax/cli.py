"""Command line: ``ipcjax simulate ...`` (also ``python -m ipcjax``).

Bad input never produces a traceback: every error is one line on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import json
import math
import sys

__all__ = ["main", "build_parser"]


class _Parser(argparse.ArgumentParser):
    """argparse that reports errors on one line (no usage dump) and exits 2."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message}\n")


def _float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if math.isnan(value):
        raise argparse.ArgumentTypeError(f"{text!r} is not a number")
    return value


def _add_simulate(sub):
    from ipcjax.controllers import COMPOSITIONS, CONTROLLERS, ELM_LAWS, SWITCHINGS
    from ipcjax.scenarios import SCENARIOS

    p = sub.add_parser("simulate", help="run one closed-loop rollout and print its metrics")
    p.add_argument("--controller", choices=tuple(CONTROLLERS), default="elm-hnftsm")
    p.add_argument("--scenario", choices=tuple(SCENARIOS), default="nominal")
    p.add_argument("--composition", choices=COMPOSITIONS, default="hierarchical")
    p.add_argument("--elm-law", choices=ELM_LAWS, default="lyapunov")
    p.add_argument("--switching", choices=SWITCHINGS, default="sat")
    p.add_argument("--mass-scale", type=_float, help="scale both masses (overrides the scenario)")
    p.add_argument("--cart-mass-scale", type=_float)
    p.add_argument("--pole-mass-scale", type=_float)
    p.add_argument("--shock-amplitude", type=_float, help="N")
    p.add_argument("--shock-onset", type=_float, help="s")
    p.add_argument("--shock-duration", type=_float, help="s")
    p.add_argument("--periodic-amplitude", type=_float, help="N")
    p.add_argument("--periodic-frequency", type=_float, help="rad/s")
    p.add_argument("--theta0", type=_float, help="initial angle, rad")
    p.add_argument("--seed", type=int, default=0, help="ELM PRNG seed")
    p.add_argument("--dt", type=_float, default=1e-3, help="sample time, s")
    p.add_argument("--T", type=_float, default=10.0, help="horizon, s")
    p.add_argument("--phi", type=_float, help="boundary-layer width of sat(S/phi)")
    p.add_argument("--integrator", choices=("rk4", "euler"), default="rk4")
    p.add_argument("--substeps", type=int, default=1)
    p.add_argument("--disturbance-channel", choices=("force", "cart"), default="force")
    p.add_argument(
        "--known-plant", action="store_true", help="give the controller the true plant parameters"
    )
    p.add_argument("--float32", action="store_true", help="run in float32")
    p.add_argument("--json", action="store_true", help="print one JSON object of metrics")
    p.add_argument("--plot", metavar="FILE.png", help="write the four-panel response")
    p.set_defaults(func=_run_simulate)


def _run_simulate(args) -> int:
    import dataclasses

    from ipcjax import metrics
    from ipcjax.api import simulate
    from ipcjax.gains import Gains

    overrides = {}
    if args.mass_scale is not None:
        overrides.update(cart_mass_scale=args.mass_scale, pole_mass_scale=args.mass_scale)
    for name in (
        "cart_mass_scale",
        "pole_mass_scale",
        "shock_amplitude",
        "shock_onset",
        "shock_duration",
        "periodic_amplitude",
        "periodic_frequency",
        "theta0",
    ):
        value = getattr(args, name)
        if value is not None:
            overrides[name] = value
    gains = Gains() if args.phi is None else dataclasses.replace(Gains(), phi=args.phi)
    result = simulate(
        args.controller,
        args.scenario,
        seed=args.seed,
        composition=args.composition,
        elm_law=args.elm_law,
        switching=args.switching,
        T=args.T,
        dt=args.dt,
        gains=gains,
        integrator=args.integrator,
        substeps=args.substeps,
        disturbance_channel=args.disturbance_channel,
        controller_knows_plant=args.known_plant,
        dtype="float32" if args.float32 else "float64",
        record=args.plot is not None,
        **overrides,
    )
    values = metrics.to_dict(result.metrics)
    if args.plot:
        from ipcjax.plots import response_figure

        title = (
            f"{args.controller} ({args.composition}, ELM law {args.elm_law}), "
            f"scenario {args.scenario}, seed {args.seed}"
        )
        fig = response_figure(
            result.trajectory,
            args.controller,
            values["failed"],
            values["failure_time"] or math.inf,
            title,
        )
        fig.savefig(args.plot, dpi=120)
    if args.json:
        print(json.dumps(values))
    else:
        print(
            f"controller {args.controller}  scenario {args.scenario}  "
            f"composition {args.composition}  elm-law {args.elm_law}  seed {args.seed}"
        )
        for key, value in values.items():
            shown = (
                "n/a"
                if value is None
                else (f"{value:.6g}" if isinstance(value, float) else str(value))
            )
            print(f"  {key:<22}{shown}")
    return 0


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value} must be >= 1")
    return value


def _add_sweep(sub):
    p = sub.add_parser("sweep", help="run a Monte Carlo sweep described by a TOML file")
    p.add_argument("config", help="design file (TOML), see examples/")
    p.add_argument("--out", default=None, help="output folder (default results/<config name>)")
    p.add_argument("--resume", action="store_true", help="keep finished chunks in --out")
    p.add_argument("--chunk-size", type=_positive_int, default=1024)
    p.add_argument(
        "--devices",
        type=_positive_int,
        default=None,
        help="devices to shard over (default all; on CPU this also sets "
        "XLA_FLAGS=--xla_force_host_platform_device_count=N)",
    )
    p.add_argument("--csv", action="store_true", help="also write rollouts.csv")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_run_sweep)
    s = sub.add_parser("summarize", help="rebuild tables and figures of a finished sweep")
    s.add_argument("dir")
    s.set_defaults(func=_run_summarize)


def _run_sweep(args) -> int:
    from pathlib import Path

    from ipcjax.design import load_design

    design = load_design(args.config)  # checked before anything is written
    out = Path(args.out or Path("results") / Path(args.config).stem)
    from ipcjax.engine import run_sweep
    from ipcjax.report import write_report

    df = run_sweep(
        design,
        out,
        chunk_size=args.chunk_size,
        devices=args.devices,
        resume=args.resume,
        quiet=args.quiet,
        csv=args.csv,
    )
    from ipcjax.engine import read_rollouts

    df, meta = read_rollouts(out)
    print(write_report(df, meta, out))
    print(f"wrote {out}")
    return 0


def _run_summarize(args) -> int:
    from ipcjax.engine import read_rollouts
    from ipcjax.report import write_report

    df, meta = read_rollouts(args.dir)
    print(write_report(df, meta, args.dir))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="ipcjax", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    _add_simulate(sub)
    _add_sweep(sub)
    return parser


def _force_host_devices(argv):
    """``--devices N`` on CPU needs N host devices, fixed before JAX starts its backend."""
    import os

    argv = list(sys.argv[1:] if argv is None else argv)
    for i, arg in enumerate(argv):
        value = (
            arg.split("=", 1)[1]
            if arg.startswith("--devices=")
            else (argv[i + 1] if arg == "--devices" and i + 1 < len(argv) else None)
        )
        if value and value.isdigit() and int(value) > 1:
            flags = os.environ.get("XLA_FLAGS", "")
            if "xla_force_host_platform_device_count" not in flags:
                os.environ["XLA_FLAGS"] = (
                    f"{flags} --xla_force_host_platform_device_count={value}"
                ).strip()


def main(argv=None) -> int:
    _force_host_devices(argv)
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (ValueError, OSError) as exc:
        print(f"ipcjax: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
