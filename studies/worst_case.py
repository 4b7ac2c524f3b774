"""Worst cases and failure boundaries of the paper's five controllers and LQR.

    python studies/worst_case.py [--starts 8] [--steps 10] [--seeds 2] [--out results/worst_case]

1. Worst case inside the paper's uncertainty set (mass x0.25-x4, a 0-10 N shock of
   0.2-1.5 s at 1-8 s, a 0-2 N sinusoid of 0.5-6 rad/s, theta0 within 0.1 rad; 10 s), by
   gradient ascent on the soft maximum of |theta| plus the failure barrier, against
   two baselines at the same cost (a gradient evaluation = 8 rollouts): Latin-hypercube
   Monte Carlo, and the box's 2^d corners followed by Latin-hypercube points, for
   ``--seeds`` search seeds. The ELM controllers never fail there, so they are searched
   again in a wider box with the pendulum length off by x0.5-x2.2 (the controller keeps
   the nominal length), where failures are rare.
2. The critical mass scale of each controller in the paper's four scenarios, by
   bracketing and bisection to 0.1 %, over 4 ELM seeds.
3. The failure boundary over mass scale x shock amplitude for HNFTSM and LQR, on a grid.

Writes ``OUT/`` (per-controller search folders, ``critical_mass.csv``, figures,
``summary.md``). About four minutes on 2 cores.
"""

from __future__ import annotations

import ipcjax.interrupt  # first: the imports below take seconds

ipcjax.interrupt.quit_while_importing()  # a signal meanwhile: one line, not a traceback

import sys
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import pandas as pd

from ipcjax.cli._common import Parser, count, first_paragraph, path_text
from ipcjax.control import CONTROLLERS
from ipcjax.figures import save_figure
from ipcjax.figures.worstcase import critical_figure
from ipcjax.sensitivity import Input
from ipcjax.sweep.design import SweepDesign
from ipcjax.worstcase import PAPER_BOX, Box
from ipcjax.worstcase.boundary import critical_values, summarize_critical
from ipcjax.worstcase.run import compare_searches, run_boundary, write_worst_case

SCENARIOS = ("nominal", "uncertainty", "shock", "periodic")
WIDE_BOX = Box((*PAPER_BOX.dims, Input("length_scale", 0.5, 2.2, log=True)))


def _base(scenario="nominal", seeds=8):
    return SweepDesign(scenario=scenario, T=10.0, seeds=seeds)


def _critical(controller: str, scenario: str, seeds: int) -> dict:
    """Walking up from the nominal mass; a controller that fails there is walked up from
    x0.05 instead (where it is safe, if anywhere); the others are walked down from the
    nominal mass too (a light plant can fail)."""
    base = _base(scenario, seeds)
    up = summarize_critical(critical_values(controller, "mass_scale", 0.05, 20.0, base=base))
    row = {"controller": controller, "scenario": scenario, **up, "fails_at_nominal": False}
    if up.get("fails_at_start") is not None:
        low = summarize_critical(
            critical_values(controller, "mass_scale", 0.05, 20.0, start=0.05, base=base)
        )
        keys = ("critical", "critical_min", "critical_max", "lower", "upper", "status")
        row.update({k: low[k] for k in keys})
        row["fails_at_nominal"] = True
        row["fails_everywhere"] = low.get("fails_at_start") is not None
        return row
    down = summarize_critical(
        critical_values(controller, "mass_scale", 0.05, 20.0, direction="down", base=base)
    )
    row["critical_down"] = down["critical"]
    return row


def _fmt_mass(row) -> str:
    if row.get("fails_everywhere") is True:
        return "fails at every mass from x0.05"
    if row["critical"] is None or pd.isna(row["critical"]):
        return f"> x{row.get('no_failure_to', 20):g} (no failure)"
    text = f"x{row['critical']:.3g}"
    lo, hi = row["critical_min"], row["critical_max"]
    if lo is not None and hi is not None and hi > lo:
        text += f" (x{lo:.3g}-x{hi:.3g} over seeds)"
    if row["fails_at_nominal"]:
        text = f"fails at x1; safe only below {text}"
    return text


def main(argv=None) -> int:
    ap = Parser(prog="python studies/worst_case.py", description=first_paragraph(__doc__))
    ap.add_argument("--starts", type=count("starts"), default=8, help="gradient starts per search")
    ap.add_argument("--steps", type=count("steps"), default=10, help="Adam steps per start")
    ap.add_argument("--seeds", type=count("seeds"), default=2, help="search seeds per controller")
    ap.add_argument(
        "--critical-seeds", type=count("seeds"), default=4, help="ELM seeds per critical mass"
    )
    ap.add_argument("--out", type=path_text, default="results/worst_case", help="output folder")
    args = ap.parse_args(argv)
    for name in ("starts", "steps", "seeds", "critical_seeds"):
        if getattr(args, name) < 1:
            flag = name.replace("_", "-")
            print(
                f"worst_case: error: --{flag} = {getattr(args, name)}: must be >= 1",
                file=sys.stderr,
            )
            return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    kw = {"starts": args.starts, "steps": args.steps, "seeds": range(args.seeds)}

    comparisons = []
    searches = [(c, "paper box", PAPER_BOX) for c in CONTROLLERS]
    wide = "wide box (length x0.5-x2.2)"
    searches += [(c, wide, WIDE_BOX) for c in ("elm-hntsm", "elm-hnftsm")]
    for controller, label, box in searches:
        print(f"{controller}, {label}", flush=True)
        comp, outcomes = compare_searches(controller, box, base=_base(seeds=1), **kw)
        folder = out / ("wide" if box is WIDE_BOX else "paper") / controller
        write_worst_case(controller, box, comp, outcomes, "max_theta", folder)
        comparisons.append(comp.assign(box=label))
    comparison = pd.concat(comparisons, ignore_index=True)
    comparison.to_csv(out / "comparison.csv", index=False)

    print("critical mass scales", flush=True)
    rows = [_critical(c, sc, args.critical_seeds) for c in CONTROLLERS for sc in SCENARIOS]
    critical = pd.DataFrame(rows)
    critical.to_csv(out / "critical_mass.csv", index=False)
    fig = critical_figure(critical[critical.critical.notna()])
    save_figure(fig, out / "critical_mass.png")
    plt.close(fig)

    print("boundaries", flush=True)
    for c in ("hnftsm", "lqr"):
        run_boundary(
            c,
            Input("mass_scale", 0.25, 4.0, log=True),
            Input("shock_amplitude", 0.0, 10.0),
            base=_base("shock", 1),
            rays=16,
            grid=14,
            out=out / "boundary" / c,
        )

    text = _summary(comparison, critical, args, time.perf_counter() - t0)
    (out / "summary.md").write_text(text)
    print(text)
    print(f"wrote {out}/ ({time.perf_counter() - t0:.0f} s)")
    return 0


def _summary(comparison, critical, args, seconds) -> str:
    lines = [
        "# Worst cases and failure boundaries",
        "",
        f"Generated by `python studies/worst_case.py --starts {args.starts} --steps "
        f"{args.steps} --seeds {args.seeds}` in {seconds:.0f} s. Every point is confirmed by "
        "an ordinary 10 s rollout. Severity: max |theta| over the horizon (a failure ranks "
        "first, earliest first). Equal cost: a gradient evaluation counts as 8 rollouts.",
        "",
        "## Worst case found: gradient ascent, Monte Carlo and the box's corners at equal cost",
        "",
        "| controller | box | search seed | method | rollouts | worst (confirmed) | failing "
        "points (distinct) | rollouts to first failure |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for _, r in comparison.iterrows():
        worst = (
            f"failed at {r.worst_failure_time:.3g} s"
            if r.worst_failed
            else f"max abs theta {r.worst_severity:.3g} rad"
        )
        first = "none" if pd.isna(r.first_failure_rollouts) else int(r.first_failure_rollouts)
        lines.append(
            f"| {r.controller} | {r.box} | {r.search_seed} | {r.method} | {r.rollouts} | "
            f"{worst} | {r.failing_distinct} | {first} |"
        )
    lines += [
        "",
        "## Critical mass scale (failure starts above it), the paper's four scenarios",
        "",
        f"Bisection to 0.1 % on the failure flag, median over {args.critical_seeds} ELM seeds "
        "(their spread in brackets). The mass scale replaces the scenario's own masses, so "
        "the 'uncertainty' column (the x3 scenario) equals the nominal one: a check, not a "
        "finding.",
        "",
        "| controller | " + " | ".join(SCENARIOS) + " | light-plant failure below (nominal) |",
        "|---|" + "---|" * (len(SCENARIOS) + 1),
    ]
    for c in CONTROLLERS:
        r = critical[critical.controller == c].set_index("scenario")
        down = r.loc["nominal"].get("critical_down")
        if r.loc["nominal", "fails_at_nominal"]:
            down = "n/a: fails at x1"
        elif down is None or pd.isna(down):
            down = "none down to x0.05"
        else:
            down = f"x{down:.3g}"
        lines.append(
            f"| {c} | " + " | ".join(_fmt_mass(r.loc[sc]) for sc in SCENARIOS) + f" | {down} |"
        )
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    sys.exit(ipcjax.interrupt.run_interruptibly(main, "worst_case"))
