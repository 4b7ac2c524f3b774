"""How likely is each controller to lose the pendulum? Failure probabilities of the paper's
five controllers and LQR under one stated model of uncertainty, by five methods.

    python studies/reliability.py [--n-mc 10000] [--n-is 1000] [--n-subset 2000]
                                  [--controllers hsmc,...] [--out results/reliability]

The model (``INPUTS`` below, also ``examples/reliability_paper.toml``): the nominal
scenario for 10 s (theta0 = -0.05 rad, the shock at 5-6 s, the sinusoid at 1 rad/s), with
four independent random inputs -- the mass scale log-normal (sigma 0.3 in log: the paper's
x3 is 3.7 sigma out), the pendulum length log-normal (sigma 0.2; the controller keeps the
nominal length), the shock's amplitude normal (0 +- 2 N) and the sinusoid's amplitude
normal (0 +- 0.5 N). ELM seed 0. Failure: |theta| > 1 rad or a non-finite state (SPEC §2).

For each controller: crude Monte Carlo (the baseline, exact binomial interval), FORM and
SORM (design points by gradient steps, multistart), importance sampling around FORM's
design points (FORM's rollouts counted in its cost) and subset simulation (p0 = 0.1).
Writes ``OUT/summary.csv``, ``OUT/summary.md``, ``OUT/estimates.json``,
``OUT/design_points.png`` and ``OUT/convergence.png``; the tables after every controller
(an interruption loses at most the one in flight). About 6 minutes on 2 cores.
"""

from __future__ import annotations

import ipcjax.interrupt  # first: the imports below take seconds

ipcjax.interrupt.quit_while_importing()  # a signal meanwhile: one line, not a traceback

import json
import sys
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import pandas as pd

from ipcjax import reliability as rel
from ipcjax.cli._common import Parser, count, first_paragraph
from ipcjax.control import CONTROLLERS
from ipcjax.figures import save_figure
from ipcjax.figures.reliability import convergence_figure, design_point_figure
from ipcjax.reliability.mc import rollouts_needed
from ipcjax.sweep.store import write_text

INPUTS = {
    "mass_scale": {"dist": "lognormal", "mu": 0.0, "sigma": 0.3},
    "length_scale": {"dist": "lognormal", "mu": 0.0, "sigma": 0.2},
    "shock_amplitude": {"dist": "normal", "mu": 0.0, "sigma": 2.0},
    "periodic_amplitude": {"dist": "normal", "mu": 0.0, "sigma": 0.5},
}
UNITS = {"mass_scale": "x", "length_scale": "x", "shock_amplitude": "N", "periodic_amplitude": "N"}


def model(controller: str) -> rel.ReliabilityModel:
    return rel.model_from_dict(
        {"controller": controller, "scenario": "nominal", "T": 10.0, "seed": 0, "inputs": INPUTS}
    )


def _row(controller, e: rel.Estimate) -> dict:
    p, (lo, hi) = e.p_failure, e.ci
    cov = e.cov
    # what crude MC would need for the same relative precision (sampling methods only)
    needed = rollouts_needed(p, cov) if (cov and p > 0 and e.method != "mc") else None
    return {
        "controller": controller,
        "method": e.method,
        "p_failure": p,
        "ci_low": lo,
        "ci_high": hi,
        "cov": cov,
        "beta": e.beta,
        "rollouts": e.rollouts,
        "with_gradient": e.cost.get("with_gradient", 0),
        "mc_rollouts_for_same_cov": needed,
        "share_of_mc": e.rollouts / needed if needed else None,
        "design_points": len(e.design_points),
        "note": e.note,
    }


def _fmt(v) -> str:
    if v is None or (isinstance(v, float) and v != v):
        return "n/a"
    return f"{v:.2g}"


def _agreement(rows) -> str:
    """Which sampling estimates' intervals exclude each other (a warning, not a vote)."""
    sampling = [r for r in rows if r["method"] in ("mc", "is", "subset") and r["p_failure"] > 0]
    clashes = [
        f"{a['method']} and {b['method']}"
        for i, a in enumerate(sampling)
        for b in sampling[i + 1 :]
        if a["ci_high"] < b["ci_low"] or b["ci_high"] < a["ci_low"]
    ]
    return "; ".join(clashes)


def summary_markdown(table: pd.DataFrame, seconds: float, clashes: dict) -> str:
    lines = [
        "# Failure probabilities under the stated uncertainty (studies/reliability.py)",
        "",
        "Model: nominal scenario, 10 s; mass scale log-normal (sigma 0.3), length scale "
        "log-normal (sigma 0.2), shock amplitude N(0, 2 N), sinusoid amplitude N(0, 0.5 N); "
        "ELM seed 0. Intervals are 95 %: exact binomial (mc), standard error (is), the "
        "upper bound of the CoV (subset), the bisection bracket of beta (form, sorm: "
        "their approximation error is not in it).",
        "",
        "| controller | method | p_failure | 95 % interval | CoV | beta | rollouts "
        "| share of MC for the same CoV |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for _, r in table.iterrows():
        share = (
            ""
            if r.share_of_mc is None or r.share_of_mc != r.share_of_mc
            else f"{100 * r.share_of_mc:.2g} %"
        )
        lines.append(
            f"| {r.controller.upper()} | {r.method} | {_fmt(r.p_failure)} | "
            f"[{_fmt(r.ci_low)}, {_fmt(r.ci_high)}] | {_fmt(r['cov'])} | {_fmt(r.beta)} | "
            f"{r.rollouts} | {share} |"
        )
    notes = table[table.note.astype(bool)]
    if len(notes):
        lines += ["", "Notes:", ""]
        lines += [f"- {r.controller.upper()} {r.method}: {r.note}" for _, r in notes.iterrows()]
    clashing = {c: v for c, v in clashes.items() if v}
    if clashing:
        lines += ["", "Intervals that exclude each other (at least one of the two is wrong):", ""]
        lines += [f"- {c.upper()}: {v}" for c, v in clashing.items()]
    lines += ["", f"Computed in {seconds:.0f} s."]
    return "\n".join(lines) + "\n"


def _write_tables(out: Path, rows, records, seconds, first, complete: bool) -> None:
    """summary.csv, summary.md and estimates.json of the controllers finished so far,
    each written atomically."""
    table = pd.DataFrame(rows)
    text = summary_markdown(
        table, seconds, {c: r["disagreeing_intervals"] for c, r in records.items()}
    )
    if not complete:
        text += f"\nIncomplete: {len(records)} controller(s) so far.\n"
    manifest = {
        "model": model(first).describe() | {"controller": "each"},
        "estimates": records,
        "seconds": seconds,
        "complete": complete,
    }
    write_text(out / "summary.csv", table.to_csv(index=False))
    write_text(out / "summary.md", text)
    write_text(out / "estimates.json", json.dumps(manifest, indent=1))


def main(argv=None) -> int:
    ap = Parser(prog="python studies/reliability.py", description=first_paragraph(__doc__))
    ap.add_argument("--n-mc", type=count("samples"), default=10_000, help="crude MC rollouts")
    ap.add_argument("--n-is", type=count("samples"), default=1000, help="importance samples")
    ap.add_argument("--n-subset", type=count("samples"), default=2000, help="subset: per level")
    ap.add_argument("--controllers", default=",".join(CONTROLLERS), help="comma-separated")
    ap.add_argument("--out", default="results/reliability", help="output folder")
    args = ap.parse_args(argv)
    controllers = [c.strip() for c in args.controllers.split(",") if c.strip()]
    unknown = [c for c in controllers if c not in CONTROLLERS]
    if unknown:
        print(
            f"reliability: error: --controllers {unknown[0]!r}: must be among "
            f"{', '.join(CONTROLLERS)}",
            file=sys.stderr,
        )
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    results, rows, records = {}, [], {}
    for c in controllers:
        ls = rel.PendulumLimitState(model(c))
        t = time.perf_counter()
        f = rel.form(ls)
        by_method = {
            "mc": rel.monte_carlo(ls, n=args.n_mc),
            "form": f,
            "sorm": rel.sorm(ls, form_estimate=f),
            "is": rel.importance_sampling(ls, n=args.n_is, form_estimate=f),
            "subset": rel.subset_simulation(ls, n=args.n_subset),
        }
        results[c] = by_method
        these = [_row(c, e) for e in by_method.values()]
        clash = _agreement(these)
        if clash:
            print(f"  {c}: the intervals of {clash} exclude each other", flush=True)
        rows += these
        records[c] = {m: e.to_dict(ls.names) for m, e in by_method.items()}
        records[c]["disagreeing_intervals"] = clash
        line = ", ".join(f"{m} {_fmt(e.p_failure)}" for m, e in by_method.items())
        print(f"{c}: {line}  ({time.perf_counter() - t:.0f} s)", flush=True)
        # after every controller: an interruption loses at most the one in flight
        done = len(records) == len(controllers)
        _write_tables(out, rows, records, time.perf_counter() - t0, controllers[0], done)
    seconds = time.perf_counter() - t0
    names = tuple(INPUTS)
    fig = design_point_figure({c: r["sorm"] for c, r in results.items()}, names, UNITS)
    save_figure(fig, out / "design_points.png")
    plt.close(fig)
    fig = convergence_figure(results)
    save_figure(fig, out / "convergence.png")
    plt.close(fig)
    print(
        f"wrote {out}/summary.md, summary.csv, estimates.json, design_points.png, "
        f"convergence.png ({seconds:.0f} s)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(ipcjax.interrupt.run_interruptibly(main, "reliability"))
