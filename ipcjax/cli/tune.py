"""``ipcjax tune``: gain tuning through the closed loop, with held-out evaluation."""

from __future__ import annotations

import shlex
import signal
import sys
from pathlib import Path

from ipcjax.cli._common import add_setting_flags, count, number, path_text, setting_of
from ipcjax.cli._options import add_option_flags, controller_spec, given_options
from ipcjax.errors import BadInput

__all__ = ["add_parser"]


def add_parser(sub) -> None:
    from ipcjax.control.registry import registered

    p = sub.add_parser(
        "tune",
        help="tune a controller's gains with jax.grad + optax, against random search and CMA-ES",
        description="Tune a controller's gains by gradient descent (Adam) through the closed "
        "loop on a training design, compare with random search and CMA-ES at the same "
        "rollout budget, and evaluate every gain set on held-out designs through the sweep "
        "engine. Writes gains files, history, figures and report.md into --out.",
    )
    p.add_argument(
        "--controller",
        choices=registered(),
        default=None,
        help="the controller to tune (default: the config's, else elm-hnftsm)",
    )
    p.add_argument(
        "--config",
        metavar="FILE.toml",
        help="tuning config: [train], [heldout.NAME], [weights], [bounds], free, ...",
    )
    p.add_argument(
        "--free",
        metavar="NAME,NAME",
        help="the gains to tune, comma-separated (default: every gain)",
    )
    p.add_argument("--start", metavar="FILE.json", help="start from a gains file (default Table 2)")
    p.add_argument(
        "--steps", type=count("steps"), default=None, help="Adam iterations (default 40)"
    )
    p.add_argument("--learning-rate", type=number, default=None, help="Adam step (default 0.05)")
    p.add_argument(
        "--objective",
        choices=("mean", "cvar"),
        default=None,
        help="population measure over the training rollouts (default mean)",
    )
    p.add_argument("--cvar-level", type=number, default=None, help="CVaR level (default 0.9)")
    p.add_argument(
        "--no-baselines",
        action="store_true",
        help="skip random search and CMA-ES (the gradient run only)",
    )
    p.add_argument(
        "--out",
        type=path_text,
        default=None,
        help="output folder (default results/tuning/<controller>)",
    )
    p.add_argument("-q", "--quiet", action="store_true", help="no per-iteration lines")
    add_option_flags(p)  # the tuned structure's static options, from the declarations
    add_setting_flags(p)  # integrator, substeps ...: the training and held-out designs'
    p.set_defaults(func=run)


def run(args) -> int:
    import dataclasses

    from ipcjax.gainsfile import gain_name, read_gains
    from ipcjax.interrupt import Interrupted, on_lost_signal
    from ipcjax.tuning.config import default_config, load_config, with_setting
    from ipcjax.tuning.run import run_tuning

    if args.config:
        cfg = load_config(args.config, args.controller)
    else:
        cfg = default_config(args.controller or "elm-hnftsm")
    changes = {}
    if args.free:
        changes["free"] = tuple(gain_name(n) for n in args.free.split(",") if n.strip())
    if args.start:
        changes["start"] = read_gains(args.start, controller=cfg.controller)[1]
    for key in ("steps", "learning_rate", "objective", "cvar_level"):
        if getattr(args, key) is not None:
            changes[key] = getattr(args, key)
    if args.no_baselines:
        changes["baselines"] = False
    typed = given_options(args)
    if typed:  # the structure to tune: the training design's options, as a file gives them
        spec = controller_spec(args, cfg.controller)
        chosen = {k: (v,) for k, v in spec.options if k in typed}
        changes["train"] = dataclasses.replace(cfg.train, options={**cfg.train.options, **chosen})
    try:
        cfg = with_setting(dataclasses.replace(cfg, **changes), setting_of(args))
    except BadInput as exc:  # name the flag the user typed, not the config field
        text = str(exc)
        for key in changes:
            if text.startswith(f"{key} = "):
                text = f"--{key.replace('_', '-')}" + text[len(key) :]
        raise BadInput(text) from None
    if args.cvar_level is not None and cfg.objective != "cvar":
        raise BadInput(
            f"--cvar-level {args.cvar_level:g}: applies to --objective cvar only "
            f"(the objective is {cfg.objective})"
        )
    out = Path(args.out or Path("results") / "tuning" / cfg.controller)
    if out.exists() and not out.is_dir():
        raise BadInput(f"--out {out}: exists and is not a folder")

    def log(line: str) -> None:
        if not (args.quiet and line.startswith("  ")):
            print(line, flush=True)

    created = not out.exists()

    def stopped(signum) -> str:
        """What an interrupt leaves, in words; an empty folder of ours is removed."""
        del signum
        if created and not (out.is_dir() and any(out.iterdir())):
            if out.is_dir():
                out.rmdir()  # nothing was written: leave no empty folder behind
            kept = "nothing was saved"
        else:
            kept = f"what was finished is in {out}"
        again = shlex.join(["ipcjax", *sys.argv[1:]]) if sys.argv[1:] else "the same command"
        return f"tuning stopped, {kept}; to tune, run again: {again}"

    on_lost_signal(
        lambda signum: f"interrupted by {signal.Signals(signum).name}: " + stopped(signum)
    )
    try:
        result = run_tuning(cfg, out, log=log)
    except (Interrupted, KeyboardInterrupt) as exc:
        signum = getattr(exc, "signum", signal.SIGINT)
        raise Interrupted(signum, 0, 1, out, text=stopped(signum), in_flight=True) from None
    print(result.out.joinpath("report.md").read_text())
    print(f"wrote {out}/ (report.md, gains_*.json, history.csv, loss_curve.png, heldout*)")
    return 0
