"""Wall time and peak memory of a sweep's phases, from a thousand to a million rollouts.

    python benchmarks/scale.py [--sizes 1e3,1e4,1e5,1e6] [--T 0.02] [--out benchmarks/RESULTS.md]

The design is ELM-HNFTSM at one mass scale with N ELM seeds (N rollouts), float64, a short
horizon (``--T``, default 20 samples) so that the simulation does not hide the rest. Each
phase runs in a fresh process, so that its peak RSS is its own:

- **simulate + write**: ``ipcjax sweep DESIGN --out DIR -q`` up to the chunks and the
  streamed ``rollouts.parquet`` (no summary);
- **write**: the final table streamed again from the chunks alone;
- **summarize**: ``summary.csv/.md``, ``worst.csv``, ``margins.csv`` (no figures);
- **figures**: the summary and every figure, minus the summarize phase's time.

A process that only imports ipcjax and compiles one small rollout gives the JAX runtime's
own RSS, so memory *beyond the runtime* can be read per rollout. Appends a section to
``--out``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).parent
sys.path.insert(0, str(HERE))
from _results import write_section  # noqa: E402

PHASE = r"""
import json, resource, sys, time
t0 = time.perf_counter()
phase, folder, design = sys.argv[1], sys.argv[2], sys.argv[3]
import ipcjax
if phase == "runtime":
    ipcjax.simulate("elm-hnftsm", T=0.02)
elif phase == "simulate":
    from ipcjax.sweep.design import load_design
    from ipcjax.sweep.engine import run_sweep
    run_sweep(load_design(design), folder, chunk_size=16384, quiet=True, load=False)
elif phase == "write":
    import pyarrow.parquet as pq
    from pathlib import Path
    from ipcjax.sweep.store import rollouts_dataset, write_final
    _, meta = rollouts_dataset(folder)
    chunks = sorted(Path(folder, "chunks").glob("*.parquet"))
    write_final(chunks, Path(folder, "again.parquet"), meta)
else:
    from ipcjax.report import write_report
    write_report(folder, figures=phase == "figures")
wall = time.perf_counter() - t0
try:  # this process's own high-water mark (ru_maxrss can carry the parent's across fork)
    hwm = [l for l in open("/proc/self/status") if l.startswith("VmHWM")][0]
    rss = int(hwm.split()[1]) * 1024
except OSError:
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
print(json.dumps({"wall": wall, "rss": rss}))
"""

DESIGN = """controllers = ["elm-hnftsm"]
seeds = {n}
T = {T}
[axes.mass_scale]
values = [1.0]
"""


def _phase(phase: str, folder: Path, design: Path) -> dict:
    r = subprocess.run(
        [sys.executable, "-c", PHASE, phase, str(folder), str(design)],
        capture_output=True,
        text=True,
        check=False,
    )
    if r.returncode:
        raise SystemExit(f"phase {phase} failed:\n{r.stderr[-2000:]}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--sizes", default="1e3,1e4,1e5,1e6", help="rollout counts, comma-separated")
    p.add_argument("--T", type=float, default=0.02, help="horizon, s (dt = 1 ms)")
    p.add_argument("--out", default=str(HERE / "RESULTS.md"), help="results file to update")
    args = p.parse_args(argv)
    sizes = [int(float(s)) for s in args.sizes.split(",")]
    started = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        runtime = _phase("runtime", tmp, tmp)
        rows = []
        for n in sizes:
            design = tmp / f"d{n}.toml"
            design.write_text(DESIGN.format(n=n, T=args.T))
            folder = tmp / f"s{n}"
            row = {"rollouts": n}
            for phase in ("simulate", "write", "summarize", "figures"):
                row[phase] = _phase(phase, folder, design)
            row["figures"]["wall"] -= row["summarize"]["wall"]
            rows.append(row)
            print(
                f"{n:>9,} rollouts: "
                + ", ".join(
                    f"{ph} {row[ph]['wall']:.1f} s / {row[ph]['rss'] / 2**20:.0f} MiB"
                    for ph in ("simulate", "write", "summarize", "figures")
                ),
                flush=True,
            )
    base = runtime["rss"]
    table = [
        "| rollouts | simulate + write | write (stream) | summarize | figures | peak RSS "
        "| beyond the runtime, per rollout |",
        "|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        peak = max(row[ph]["rss"] for ph in ("simulate", "write", "summarize", "figures"))
        per = (peak - base) / row["rollouts"]
        table.append(
            f"| {row['rollouts']:,} | "
            + " | ".join(
                f"{row[ph]['wall']:.1f} s, {row[ph]['rss'] / 2**20:.0f} MiB"
                for ph in ("simulate", "write", "summarize", "figures")
            )
            + f" | {peak / 2**20:.0f} MiB | {per:.0f} B |"
        )
    if len(rows) >= 2:
        a, b = rows[0], rows[-1]
        peak = {r["rollouts"]: max(r[ph]["rss"] for ph in r if ph != "rollouts") for r in rows}
        growth = (peak[b["rollouts"]] - peak[a["rollouts"]]) / (b["rollouts"] - a["rollouts"])
        slope = f"Peak RSS grows by {growth:.0f} bytes per rollout from {a['rollouts']:,} to "
        slope += f"{b['rollouts']:,} rollouts (the last column is dominated by compiled code "
        slope += "at small sizes; this growth is the per-rollout cost)."
    else:
        slope = ""
    body = "\n".join(
        [
            f"`python benchmarks/scale.py --sizes {args.sizes} --T {args.T:g}` on "
            f"{os.cpu_count()} cores ({platform.processor() or platform.machine()}). "
            f"ELM-HNFTSM, one mass scale, N ELM seeds, T = {args.T:g} s, chunks of 16 384. "
            "Each phase in its own process (wall time, peak RSS); the JAX runtime alone "
            f"(import, one compiled rollout): {base / 2**20:.0f} MiB.",
            "",
            *table,
            "",
            slope,
            f"Run time {time.perf_counter() - started:.0f} s.",
        ]
    )
    print(body)
    write_section(args.out, f"Scale on CPU ({os.cpu_count()} cores)", body)
    return 0


if __name__ == "__main__":
    sys.exit(main())
