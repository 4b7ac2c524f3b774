"""How long one update of the notebook explorer takes (issue 21), after compilation.

For each controller, an explorer on the shock scenario (T = 10 s; the strip: 9 mass
scales x 4 ELM seeds = 36 rollouts, 9 without an ELM), then ``--moves`` moves of its first
reaching gain ``k1`` across its slider, each run to the end (no debounce wait): the
rollout, the response figure's drawing (matplotlib, PNG), the strip's batch and its
drawing, and the whole update as a hand waits for it; with the traces and compilations
the moves caused (should be none). Also the first update, which compiles.

    python benchmarks/explorer_latency.py [--moves 10] [--T 10] [--write]

``--write`` puts the table into benchmarks/RESULTS.md ("Explorer latency on CPU").
"""

from __future__ import annotations

import argparse
import platform
import statistics
import sys
import time
from pathlib import Path

import jax
import numpy as np

import ipcjax
from ipcjax import _compiles
from ipcjax.errors import BadInput
from ipcjax.explorer.app import Explorer

sys.path.insert(0, str(Path(__file__).parent))
from _results import write_section  # noqa: E402

CONTROLLERS = ("elm-hnftsm", "hnftsm", "lqr")


def measure(controller: str, moves: int, T: float) -> dict:
    start = time.perf_counter()
    app = Explorer(controller, "shock", T=T, delay=None, strip_delay=None)
    first = time.perf_counter() - start
    name = next(n for n in app.sliders if n.endswith(("k1", "q_x")))
    s = app.sliders[name]
    rows = {k: [] for k in ("response", "response_draw", "strip", "strip_draw", "update")}
    with _compiles.counting() as c:
        for v in np.linspace(s.min, s.max, moves + 2)[1:-1]:
            t0 = time.perf_counter()
            app.set(name, float(v))
            rows["update"].append(time.perf_counter() - t0)
            for k in ("response", "response_draw", "strip", "strip_draw"):
                rows[k].append(app.timings[k])
    med = {k: 1e3 * statistics.median(v) for k, v in rows.items()}
    worst = {k: 1e3 * max(v) for k, v in rows.items()}
    return {
        "controller": controller,
        "gain": name,
        "first": first,
        "median": med,
        "max": worst,
        "rollouts": len(app.session.points),
        "traces": c.traces,
        "compiles": c.compiles,
    }


def table(results, moves: int, T: float) -> str:
    cpu = platform.processor() or platform.machine()
    lines = [
        f"`python benchmarks/explorer_latency.py --write` on {jax.device_count()} "
        f"{jax.devices()[0].platform} device(s) ({cpu}); jax {jax.__version__}, "
        f"ipcjax {ipcjax.__version__}. Shock scenario, T = {T:g} s, dt = 1 ms, the response "
        "recorded (every sample of 5 signals); the strip is 9 mass scales x 4 ELM seeds (x 1 "
        "seed for a controller without random features). Median (max) of "
        f"{moves} moves of the gain across its slider, ms, after the first update compiled:",
        "",
        "| controller | one rollout | draw response | strip (rollouts) | draw strip "
        "| whole update | first update (compiles) | traces, compilations in the moves |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        m, w = r["median"], r["max"]
        cells = [f"{m[k]:.0f} ({w[k]:.0f})" for k in m]
        cells[2] += f", {r['rollouts']} rollouts"
        lines.append(
            f"| {r['controller']} | {' | '.join(cells)} | {r['first']:.1f} s "
            f"| {r['traces']}, {r['compiles']} |"
        )
    lines += [
        "",
        "The response follows a dragged slider after it rests 0.15 s and the strip after "
        "0.6 s (the application's default debounce), so a hand sees the response about "
        "0.15 s + one rollout + its drawing after it stops.",
    ]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python benchmarks/explorer_latency.py")
    ap.add_argument("--moves", type=int, default=10, help="slider moves per controller")
    ap.add_argument("--T", type=float, default=10.0, help="horizon, s")
    ap.add_argument("--controllers", default=",".join(CONTROLLERS))
    ap.add_argument("--write", action="store_true", help="write into benchmarks/RESULTS.md")
    args = ap.parse_args(argv)
    if args.moves < 1:
        ap.error(f"--moves {args.moves}: must be >= 1")
    if not args.T > 0:
        ap.error(f"--T {args.T:g}: must be > 0 s")
    try:
        results = [measure(c, args.moves, args.T) for c in args.controllers.split(",")]
    except BadInput as exc:
        print(f"explorer_latency: error: {exc}", file=sys.stderr)
        return 2
    text = table(results, args.moves, args.T)
    print(text)
    if args.write:
        write_section(Path(__file__).parent / "RESULTS.md", "Explorer latency on CPU", text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
