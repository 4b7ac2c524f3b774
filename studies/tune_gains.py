"""Tune HNFTSM and ELM-HNFTSM gains through the closed loop, and ask the paper's question.

    python studies/tune_gains.py [--steps 40] [--out results/tuning] [--skip-paper]

1. For HNFTSM and ELM-HNFTSM: Adam through ``jax.grad`` on the default training design
   (16 Latin-hypercube points of mass, shock and sinusoid; 4 s), against random search
   and CMA-ES at the same rollout budget; every gain set is evaluated on held-out designs
   (the paper's four scenarios with other seeds, and a different robustness set, 10 s).
2. The paper's question: can tuned ELM-HNFTSM gains reach Table 3's 0.0030 m / 0.0035 rad
   (nominal) without failing the other scenarios? Training on the four scenarios
   themselves (10 s, seeds 0-1) with the cost ``(rms_x / 0.0030)^2 + (rms_theta /
   0.0035)^2`` (plus small energy and chattering terms); held out: the same scenarios,
   seeds 1000-1015.

Writes ``OUT/<controller>/`` and ``OUT/paper_targets/`` (reports, gains files, figures) and
``OUT/summary.md``; prints the held-out tables. About two minutes on 2 cores.
"""

from __future__ import annotations

import ipcjax.interrupt  # first: the imports below take seconds

ipcjax.interrupt.quit_while_importing()  # a signal meanwhile: one line, not a traceback

import sys
import time
from pathlib import Path

from ipcjax.cli._common import Parser, count, first_paragraph, path_text
from ipcjax.paper import TABLE3
from ipcjax.report import number_text
from ipcjax.sweep.design import Axis, SweepDesign
from ipcjax.tuning.config import default_config, default_heldout
from ipcjax.tuning.objective import Weights
from ipcjax.tuning.run import run_tuning, settling_text

SCENARIOS = ("nominal", "uncertainty", "shock", "periodic")


def paper_training(controller: str) -> SweepDesign:
    """The paper's four scenarios as one design (zip: nominal, x3 masses, 7 N shock at
    5-6 s, sin(t) N), 10 s, two seeds each."""
    return SweepDesign(
        axes=(
            Axis("mass_scale", values=(1.0, 3.0, 1.0, 1.0)),
            Axis("shock_amplitude", values=(0.0, 0.0, 7.0, 0.0)),
            Axis("periodic_amplitude", values=(0.0, 0.0, 0.0, 1.0)),
        ),
        controllers=(controller,),
        kind="zip",
        seeds=2,
        T=10.0,
    )


# (rms_x / 0.0030)^2 + (rms_theta / 0.0035)^2: 2 at the paper's nominal figures.
PAPER_WEIGHTS = Weights(
    theta=1 / 0.0035**2,
    x=1 / 0.0030**2,
    energy=1e-2,
    chattering=2e-2,
    barrier=10.0,
    failure=100.0,
)


def _table(result, designs=("robust", *SCENARIOS)) -> str:
    s = result.summary
    lines = [
        "| design | gains | failed | angle RMS median / p95 (rad) | position RMS median / p95 "
        "(m) | settling median (s) | energy (N^2 s) | chattering (N) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for d in designs:
        for _, r in s[s.design == d].iterrows():
            lines.append(
                f"| {d} | {r.method} | {r.failed}/{r.rollouts} | "
                f"{number_text(r.rms_theta_median)} / {number_text(r.rms_theta_p95)} | "
                f"{number_text(r.rms_x_median)} / "
                f"{number_text(r.rms_x_p95)} | "
                f"{settling_text(r.settling_time_theta_median, r.horizon)} | "
                f"{number_text(r.control_energy_median, 3)} | "
                f"{number_text(r.chattering_median, 3)} |"
            )
    return "\n".join(lines)


def _paper_table(result) -> str:
    s = result.summary
    lines = [
        "| scenario | gains | failed | position RMS (m): ours / paper | angle RMS (rad): ours "
        "/ paper |",
        "|---|---|---|---|---|",
    ]
    for sc in SCENARIOS:
        px, pt = TABLE3[("elm-hnftsm", sc)]
        for _, r in s[s.design == sc].iterrows():
            lines.append(
                f"| {sc} | {r.method} | {r.failed}/{r.rollouts} | {number_text(r.rms_x_median, 3)} "
                f"/ {px} | {number_text(r.rms_theta_median, 3)} / {pt} |"
            )
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = Parser(prog="python studies/tune_gains.py", description=first_paragraph(__doc__))
    ap.add_argument("--steps", type=count("steps"), default=40, help="Adam iterations per run")
    ap.add_argument("--out", type=path_text, default="results/tuning", help="output folder")
    ap.add_argument("--skip-paper", action="store_true", help="skip part 2")
    ap.add_argument("-q", "--quiet", action="store_true", help="no per-iteration lines")
    args = ap.parse_args(argv)
    if args.steps < 1:
        print(f"tune_gains: error: --steps = {args.steps}: must be >= 1", file=sys.stderr)
        return 2
    out = Path(args.out)
    start = time.perf_counter()

    def log(line):
        if not (args.quiet and line.startswith("  ")):
            print(line, flush=True)

    parts = []
    for controller in ("hnftsm", "elm-hnftsm"):
        r = run_tuning(default_config(controller, steps=args.steps), out / controller, log=log)
        text = f"## {controller}: held out\n\n{_table(r)}\n"
        print("\n" + text, flush=True)
        parts.append(text)
    if not args.skip_paper:
        cfg = default_config(
            "elm-hnftsm",
            steps=args.steps,
            train=paper_training("elm-hnftsm"),
            heldout={k: v for k, v in default_heldout("elm-hnftsm").items() if k in SCENARIOS},
            weights=PAPER_WEIGHTS,
        )
        r = run_tuning(cfg, out / "paper_targets", log=log)
        text = f"## The paper's question: ELM-HNFTSM tuned towards Table 3\n\n{_paper_table(r)}\n"
        print("\n" + text, flush=True)
        parts.append(text)
    summary = (
        "# Gain tuning: held-out results\n\n"
        f"Generated by `python studies/tune_gains.py --steps {args.steps}` in "
        f"{time.perf_counter() - start:.0f} s. Medians and 95th percentiles over the rollouts "
        "that did not fail (n/a: all failed); failures counted. Settling: the Kaplan-Meier "
        "median, failed rollouts counted as never settled; '> 10' where half or more never "
        "settled within the 10 s horizon.\n\n" + "\n".join(parts)
    )
    (out / "summary.md").write_text(summary)
    print(f"wrote {out}/summary.md and one folder per run ({time.perf_counter() - start:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(ipcjax.interrupt.run_interruptibly(main, "tune_gains"))
