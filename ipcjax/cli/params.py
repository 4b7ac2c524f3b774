"""``ipcjax params``: every named parameter, with unit, default and allowed range."""

from __future__ import annotations

import json

__all__ = ["add_parser"]


def add_parser(sub) -> None:
    from ipcjax.control.registry import registered

    p = sub.add_parser(
        "params",
        help="list every named parameter (for --set, sweep axes, tuning)",
        description="List the named parameters of the parameter space: every traced "
        "number of a rollout, with its unit, default, allowed and plausible range. Without "
        "--controller, the gains of every controller are listed after the common names.",
    )
    p.add_argument(
        "--controller",
        choices=registered(),
        default=None,
        help="only this controller's names (its gains, then the common ones)",
    )
    p.add_argument("--json", action="store_true", help="print a JSON list instead of a table")
    p.set_defaults(func=run)


def _rows(controller):
    from ipcjax import space
    from ipcjax.control.registry import registered

    if controller is not None:
        return [(controller, i) for i in space.names(controller).values()]
    rows = [(None, i) for i in space.names().values()]
    for c in registered():
        rows += [(c, i) for i in space.names(c).values() if i.group == "gains"]
    return rows


def _options(controller):
    from ipcjax.control.registry import entry, registered

    names = [controller] if controller else list(registered())
    return [(c, k, o) for c in names for k, o in entry(c).options.items()]


def run(args) -> int:
    rows = _rows(args.controller)
    if args.json:
        out = [
            {
                "name": i.name,
                "controller": c if i.group == "gains" else None,
                "group": i.group,
                "unit": i.unit,
                "default": i.default,
                "allowed": i.allowed,
                "plausible": i.plausible.text(i.unit) if i.plausible else i.allowed,
                "sets": list(i.sets),
                "description": i.doc,
            }
            for c, i in rows
        ]
        print(json.dumps(out, indent=1))
        return 0
    width = max(len(i.name) for _, i in rows) + 2
    current = object()
    for c, i in rows:
        heading = f"gains of {c}" if i.group == "gains" else "plant, scenario, sample, limits"
        if heading != current:
            print(f"\n{heading}:")
            print(
                f"  {'name':<{width}}{'unit':<22}{'default':<10}{'allowed':<24}"
                f"{'plausible':<26}description"
            )
            current = heading
        default = f"{i.default:g}"
        plausible = i.plausible.text() if i.plausible else i.range.text()
        print(
            f"  {i.name:<{width}}{i.unit:<22}{default:<10}{i.range.text():<24}"
            f"{plausible:<26}{i.doc}"
        )
    print("\nstatic options (structure; a change re-traces):")
    for c, k, o in _options(args.controller):
        allowed = ", ".join(map(str, o.choices)) if o.choices else o.allowed
        print(f"  {c:<12}{k:<14}default {o.default!s:<14}{allowed}")
    from ipcjax.counts import COUNTS

    print("\ncounts (checked before any work):")
    name_w = max(len(c.what) for c in COUNTS.values()) + 2
    range_w = max(len(f"{c.minimum:,} ... {c.maximum:,}") for c in COUNTS.values()) + 2
    for c in COUNTS.values():
        print(f"  {c.what:<{name_w}}{f'{c.minimum:,} ... {c.maximum:,}':<{range_w}}{c.why}")
    print(
        "\nSet any name with `ipcjax simulate --set NAME=VALUE`, or sweep it as an axis "
        '(`[axes."gains.k1"]` in a design file). mass_scale sets both mass scales. A value '
        "outside the plausible range is refused unless --allow-implausible (or "
        "allow_implausible = true in a design file) says it is meant."
    )
    return 0
