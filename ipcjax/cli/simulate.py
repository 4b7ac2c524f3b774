"""``ipcjax simulate``: one closed-loop rollout, its metrics, optionally its response."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

from ipcjax.cli._common import (
    add_set_option,
    add_setting_flags,
    number,
    path_text,
    seed,
    setting_of,
)
from ipcjax.cli._options import add_option_flags, controller_spec
from ipcjax.cli._options import flag as flag_of
from ipcjax.errors import BadInput

__all__ = ["add_parser", "SHORTCUTS"]

# convenience flag -> parameter name (its help text and range come from the declaration)
SHORTCUTS = {
    "mass_scale": "mass_scale",
    "cart_mass_scale": "cart_mass_scale",
    "pole_mass_scale": "pole_mass_scale",
    "shock_amplitude": "shock_amplitude",
    "shock_onset": "shock_onset",
    "shock_duration": "shock_duration",
    "periodic_amplitude": "periodic_amplitude",
    "periodic_frequency": "periodic_frequency",
    "theta0": "theta0",
    "phi": "gains.phi",
}


def add_parser(sub) -> None:
    from ipcjax import space
    from ipcjax.control.registry import registered
    from ipcjax.model.scenarios import SCENARIOS

    p = sub.add_parser(
        "simulate",
        help="run one closed-loop rollout and print its metrics",
        description="Run one closed-loop rollout and print its SPEC §8 metrics.",
    )
    p.add_argument(
        "--controller", choices=registered(), default="elm-hnftsm", help="controller (SPEC §6)"
    )
    p.add_argument(
        "--scenario",
        choices=tuple(SCENARIOS),
        default="nominal",
        help="preset of SPEC §7 that the other flags modify",
    )
    add_option_flags(p)
    for dest, name in SHORTCUTS.items():
        decl = space.info(name)
        p.add_argument(
            flag_of(dest),
            dest=dest,
            type=number,
            default=None,
            # argparse formats help with %: a literal one in a description must be doubled
            help=f"{decl.doc} [{decl.unit}] (sets {name})".replace("%", "%%"),
        )
    add_set_option(p)
    p.add_argument(
        "--gains",
        metavar="FILE.json",
        help="gains file (as `ipcjax tune` writes it) for this controller; --set wins over it",
    )
    p.add_argument(
        "--seed", type=seed, default=0, help="PRNG seed, 0 ... 2^63 - 1 (draws the ELM features)"
    )
    p.add_argument(
        "--dt", type=number, default=None, help="sample time, s (default 0.001; = --set dt=)"
    )
    p.add_argument("--T", type=number, default=10.0, help="horizon, s")
    add_setting_flags(p)
    p.add_argument("--float32", action="store_true", help="run in float32")
    p.add_argument("--json", action="store_true", help="print one JSON object of metrics")
    p.add_argument(
        "--plot", type=path_text, metavar="FILE.png", help="write the four-panel response"
    )
    p.set_defaults(func=run)


def run(args) -> int:
    from ipcjax import space
    from ipcjax.api import build, run_one
    from ipcjax.gainsfile import read_gains
    from ipcjax.sim import metrics
    from ipcjax.sim.params import check_initial_state

    spec = controller_spec(args)
    values, labels = {}, {}
    if args.gains:
        _, values = read_gains(args.gains, controller=args.controller)
        labels = {n: f"--gains {args.gains}: {n}" for n in values}
    typed = {}  # name -> value, from the flags and --set (a gains file may be overridden)
    for dest, name in SHORTCUTS.items():
        if getattr(args, dest) is not None:
            typed[name], labels[name] = getattr(args, dest), flag_of(dest)
    for name, value in args.values:
        if name in typed:
            raise BadInput(f"--set {name}={value:g}: {name} is already set by {labels[name]}")
        typed[name], labels[name] = value, f"--set {name}"
    space.check_distinct(typed, labels)
    values.update(typed)
    if "dt" in values:  # the sample time also fixes the number of samples, T / dt
        if args.dt is not None and args.dt != values["dt"]:
            raise BadInput(f"--dt {args.dt:g} and --set dt={values['dt']:g} disagree: use one")
        args.dt = values.pop("dt")
        dt_flag = "--set dt"
    else:
        dt_flag = "--dt"
    args.dt = 1e-3 if args.dt is None else args.dt
    for flag, value in ((dt_flag, args.dt), ("--T", args.T)):
        if not value > 0 or math.isinf(value):
            raise BadInput(f"{flag} = {value:g}: must be > 0 s and finite")
    space.info("dt").check(args.dt, dt_flag)  # its plausible range too, before any work
    if args.plot:  # checked before the rollout, not after it
        folder = Path(args.plot).parent
        if not folder.is_dir():
            raise BadInput(f"--plot {args.plot}: folder {str(folder)!r} does not exist")
        if Path(args.plot).is_dir():
            raise BadInput(f"--plot {args.plot}: is a folder; give a file name, e.g. response.png")
        probe = folder / f".{Path(args.plot).name}.tmp"  # the name save_figure writes first
        try:  # os.access says yes where a write still fails (/proc, a read-only mount)
            probe.touch()
            probe.unlink()
        except OSError as e:
            raise BadInput(
                f"--plot {args.plot}: cannot write into folder {str(folder)!r} ({e.strerror})"
            ) from None
        from matplotlib.figure import Figure

        kinds = Figure().canvas.get_supported_filetypes()
        suffix = Path(args.plot).suffix.lstrip(".").lower()
        if suffix and suffix not in kinds:
            raise BadInput(
                f"--plot {args.plot}: {suffix!r} is not an image format "
                f"(use one of {', '.join(sorted(kinds))})"
            )
    config, params = build(
        spec,
        args.scenario,
        T=args.T,
        dt=args.dt,
        dtype="float32" if args.float32 else "float64",
        record=args.plot is not None,
        **setting_of(args),
    )
    params = space.update(params, values, labels)
    check_initial_state(params, labels)
    import jax

    result = run_one(config, params, jax.random.key(args.seed))
    out = metrics.to_dict(result.metrics)
    shown = {n: v for n, v in values.items() if not labels[n].startswith("--gains")}
    changed = ", ".join(f"{n}={v:g}" for n, v in shown.items())
    if args.gains:
        changed = f"gains from {args.gains}" + (f", {changed}" if changed else "")
    header = (
        f"controller {spec.label}  scenario {args.scenario}  seed {args.seed}  "
        f"T {args.T:g} s  dt {args.dt:g} s"
    ) + (f"  set {changed}" if changed else "")
    if args.json:
        print(json.dumps(out))
    else:
        print(header)
        if not config.surrogates:  # not computed in a plain rollout: no row of n/a
            out = {k: v for k, v in out.items() if k not in metrics.surrogate_names()}
        width = max(map(len, out)) + 2
        for key, value in out.items():
            shown = (
                "n/a"
                if value is None
                else (f"{value:.6g}" if isinstance(value, float) else str(value))
            )
            print(f"  {key:<{width}}{shown}")
    if args.plot:  # after the metrics: a figure that cannot be written loses nothing
        sys.stdout.flush()
        from ipcjax.figures import save_figure
        from ipcjax.figures.response import response_figure

        has_s = "gains.phi" in space.names(spec)  # a sliding surface has a boundary layer
        fig = response_figure(
            result.trajectory,
            spec.label,
            out["failed"],
            out["failure_time"] or math.inf,
            header.replace("  ", ", "),
            s_unit=space.info("gains.phi", spec).unit if has_s else None,
            params=params,
        )
        save_figure(fig, args.plot)
        # on stderr with --json, so stdout stays one JSON object
        print(f"wrote {args.plot}", file=sys.stderr if args.json else sys.stdout)
    return 0
