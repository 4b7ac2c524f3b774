"""``ipcjax metrics``: every declared metric, with its unit and how it is used."""

from __future__ import annotations

import json

__all__ = ["add_parser"]


def add_parser(sub) -> None:
    p = sub.add_parser(
        "metrics",
        help="list every per-rollout metric (sweep table columns, objectives, severities)",
        description="List the declared metrics (ipcjax.sim.metrics): name, unit, direction, "
        "whether a gradient may use it (smooth), whether only gradient methods compute it "
        "(surrogate), whether summaries give its quantiles, and what it measures.",
    )
    p.add_argument("--json", action="store_true", help="print a JSON list instead of a table")
    p.set_defaults(func=run)


def _direction(m) -> str:
    return {True: "lower", False: "higher", None: "-"}[m.lower_is_better]


def run(args) -> int:
    from ipcjax.sim.metrics import declared

    metrics = declared()
    if args.json:
        print(json.dumps([m.as_dict() for m in metrics], indent=1))
        return 0
    width = max(len(m.name) for m in metrics) + 2
    print(f"  {'name':<{width}}{'unit':<8}{'better':<8}{'smooth':<8}{'table':<7}description")
    for m in metrics:
        table = "no" if m.surrogate else ("summ." if m.summary else "yes")
        print(
            f"  {m.name:<{width}}{m.unit or '-':<8}{_direction(m):<8}"
            f"{'yes' if m.smooth else 'no':<8}{table:<7}{m.description}"
        )
    print(
        "\nbetter: which values are better (- : a flag, a reason or a time, no ordering). "
        "smooth: a gradient may use it (tuning weights, local sensitivities, worst-case "
        "severities). table: a sweep table column (summ.: the summary also gives its "
        "quantiles; no: a smooth surrogate only gradient methods compute). A new metric is "
        "declared once with ipcjax.register_metric (docs/extending.md)."
    )
    return 0
