"""Closed-loop steps per second of ipcjax's sweep path against NumPy, numba and SciPy, in
one run, and where the time goes.

    python benchmarks/throughput.py [--quick] [--out benchmarks/RESULTS.md]

For ELM-HNFTSM and HNFTSM (RK4, dt 1 ms), float64 and float32, at batch sizes 1 024 and
4 096 (and 16 384 without ``--quick``):

- **ipcjax**: ``ipcjax.sweep.engine.evaluate`` (the public sweep path, every device,
  the default lane width), timed as a *marginal* rate between two horizons, so start-up
  and compilation cancel out: rollouts x (n2 - n1) / (t2 - t1);
- **NumPy**: ``numpy_loop.py``, the same loop vectorised over the batch;
- **numba**: ``numba_loop.py``, ``prange`` over the batch on every core (optional: the
  ``bench`` extra);
- **SciPy**: one ``solve_ivp`` rollout (RK45 per sample under zero-order hold), for scale.

This machine's timings vary by 20 % from minute to minute, so each rate is the best of
several repeats, and ipcjax and numba are measured in turns, round after round, so that
their ratio compares the same minutes. The NumPy and numba loops are first checked against
ipcjax (float64). Then: the latency of one rollout after compilation, compilation time per
structure, that a second sweep does not compile again, peak memory against the horizon
and the batch, the sweep engine's host-side share (rows, Parquet), the speed-up from 1 to
all host devices, and the HLO of one step (what it computes, and the fraction of this
machine's measured arithmetic rate it reaches). Prints the tables and writes them, with the
machine, the versions and the command, to ``--out``.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).parent
sys.path.insert(0, str(HERE))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import numpy_loop  # noqa: E402
import pandas as pd  # noqa: E402
from _results import write_section  # noqa: E402

import ipcjax  # noqa: E402,F401  (one host device per core)
from ipcjax import _compiles  # noqa: E402
from ipcjax.control import elm  # noqa: E402
from ipcjax.sim import compile_options  # noqa: E402
from ipcjax.sweep import Axis, SweepDesign, run_sweep  # noqa: E402
from ipcjax.sweep.population import evaluate, evaluate_points, sweep_lanes  # noqa: E402

try:
    import numba
    import numba_loop
except ImportError:  # the bench extra is optional
    numba = numba_loop = None

SHOCK = {"shock_onset": 0.05, "shock_duration": 0.1, "shock_amplitude": 3.0}


def _design(controller, batch, T, dtype="float64"):
    seeds = 8 if controller.startswith("elm") else 1
    return SweepDesign(
        axes=(Axis("mass_scale", 0.5, 3.0, num=batch // seeds, log=True),),
        controllers=(controller,),
        seeds=seeds,
        T=T,
        dtype=dtype,
        values=SHOCK,
    )


def _features(batch):
    """ELM features of 8 seeds, repeated: ``gamma`` (B, N, 4) as eq. (35), ``alpha`` (N, B)."""
    st = [elm.init(jax.random.key(i), 20) for i in range(8)]
    gamma = np.stack([np.asarray(st[i % 8].gamma).T for i in range(batch)])
    alpha = np.stack([np.asarray(st[i % 8].alpha) for i in range(batch)], 1)
    return np.ascontiguousarray(gamma), np.ascontiguousarray(alpha)


def check_baselines() -> float:
    """Largest relative difference of the baselines' metrics from ipcjax's (float64)."""
    B = 16
    scales = np.geomspace(0.5, 3.0, B)
    base = SweepDesign(
        T=0.6,
        values={"shock_onset": 0.2, "shock_duration": 0.2},
    )
    worst = 0.0
    for c in ("hnftsm", "elm-hnftsm"):
        pts = pd.DataFrame({"mass_scale": scales, "shock_amplitude": 3.0, "seed": np.arange(B)})
        ref = evaluate_points(base, c, pts)
        st = [elm.init(jax.random.key(i), 20) for i in range(B)]
        gamma = np.ascontiguousarray(np.stack([np.asarray(s.gamma).T for s in st]))
        alpha = np.ascontiguousarray(np.stack([np.asarray(s.alpha) for s in st], 1))
        e = c.startswith("elm")
        features = {"gamma": gamma, "alpha": alpha} if e else {}
        outs = [
            numpy_loop.rollout(
                c,
                600,
                cart_mass_scale=scales,
                pole_mass_scale=scales,
                shock=(np.full(B, 3.0), 0.2, 0.2),
                **features,
            )
        ]
        if numba_loop is not None:
            r = numba_loop.rollout(600, scales, np.full(B, 3.0), 0.2, 0.2, gamma, alpha, e)
            outs.append(dict(zip(("rms_x", "rms_theta", "control_energy"), r[:3], strict=False)))
        for out in outs:
            for k in ("rms_x", "rms_theta", "control_energy"):
                worst = max(worst, float(np.max(np.abs(out[k] - ref[k]) / np.abs(ref[k]))))
    if worst > 1e-9:
        raise SystemExit(f"baselines disagree with ipcjax: {worst:.3g} > 1e-9")
    return worst


def _best(fn, repeats) -> float:
    """Shortest of ``repeats`` timed calls of ``fn``, s."""
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def jax_times(controller, batch, dtype, T1, T2, devices=None, repeats=3) -> dict:
    """``{T: shortest of repeats}`` for the two horizons (compiled first)."""
    designs = {T: _design(controller, batch, T, dtype) for T in (T1, T2)}
    for d in designs.values():  # compile both horizons
        evaluate(d, chunk_size=batch, devices=devices)
    return {
        T: _best(lambda d=d: evaluate(d, chunk_size=batch, devices=devices), repeats)
        for T, d in designs.items()
    }


def marginal_rate(batch, times: dict) -> float:
    """Steps per second between the two horizons of ``times`` (``{T: seconds}``)."""
    (T1, t1), (T2, t2) = sorted(times.items())
    return batch * round((T2 - T1) / 1e-3) / (t2 - t1)


def jax_rate(controller, batch, dtype, T1, T2, devices=None, repeats=3) -> float:
    return marginal_rate(batch, jax_times(controller, batch, dtype, T1, T2, devices, repeats))


def numpy_rate(controller, batch, n=200) -> float:
    scales = np.geomspace(0.5, 3.0, batch)
    e = controller.startswith("elm")
    g, a = _features(batch) if e else (None, None)
    t = time.perf_counter()
    numpy_loop.rollout(
        controller,
        n,
        cart_mass_scale=scales,
        pole_mass_scale=scales,
        shock=(np.full(batch, 3.0), 0.05, 0.1),
        gamma=g,
        alpha=a,
    )
    return batch * n / (time.perf_counter() - t)


def numba_rate(controller, batch, n=1000, repeats=3) -> float:
    scales = np.geomspace(0.5, 3.0, batch)
    g, a = _features(batch)
    e = controller.startswith("elm")
    numba_loop.rollout(10, scales, np.full(batch, 3.0), 0.05, 0.1, g, a, e)  # compile

    def run():
        numba_loop.rollout(n, scales, np.full(batch, 3.0), 0.05, 0.1, g, a, e)

    return batch * n / _best(run, repeats)


def single_latency(controller, T=10.0, repeats=5) -> tuple[float, float]:
    """``ipcjax.simulate`` of one rollout of ``T`` s after compilation: (s per call, the
    samples per second it runs)."""

    def one():  # simulate returns at once (JAX dispatches asynchronously): wait for it
        return jax.block_until_ready(ipcjax.simulate(controller, "shock", T=T).metrics)

    one()  # compile
    best = _best(one, repeats)
    return best, round(T / 1e-3) / best


def scipy_rate(n=200) -> float:
    from scipy.integrate import solve_ivp

    x = np.array([0.0, 0.0, -0.05, 0.0])
    beta = np.zeros((20, 1))
    g, a = _features(1)
    t0 = time.perf_counter()
    for _ in range(n):
        u, S, _, H, g_sum = numpy_loop.control("elm-hnftsm", x[:, None], beta, g, a)
        F = float(u[0])
        x = solve_ivp(
            lambda t, s, F=F: numpy_loop.field(s[:, None], F, **numpy_loop.PLANT)[:, 0],
            (0.0, 1e-3),
            x,
            rtol=1e-9,
            atol=1e-12,
        ).y[:, -1]
        beta = beta + 1e-3 * numpy_loop.G["eta"] * g_sum * S * H
    return n / (time.perf_counter() - t0)


def warm_sweep_seconds(controller) -> tuple[float, float, float, int]:
    """After a first sweep: the same sweep again, one with other values and one with another
    horizon, each of which must cost the run time only (neither compiled program depends on
    the values or on ``T``), and the programs the three compiled together. The first
    structure's compilation is timed in fresh processes (:func:`fresh_compile_seconds`):
    in this process the rate measurements have compiled its programs already."""
    d1 = _design(controller, 256, 0.37)
    evaluate(d1, chunk_size=256)
    d2 = SweepDesign(
        axes=(
            Axis(
                "shock_amplitude", 0.0, 9.0, num=256 // (8 if controller.startswith("elm") else 1)
            ),
        ),
        controllers=(controller,),
        seeds=d1.seeds,
        T=0.37,
        scenario="shock",
    )
    times = []
    with _compiles.counting() as compiled:
        for d in (d1, d2, dataclasses.replace(d1, T=0.41)):
            t = time.perf_counter()
            evaluate(d, chunk_size=256)
            times.append(time.perf_counter() - t)
    return (*times, compiled.compiles)


_FRESH_COMPILE = """
import sys, time
sys.path.insert(0, sys.argv[2])
from throughput import _design, evaluate
if len(sys.argv) > 3:  # another structure first, so that the process's own first calls are paid
    evaluate(_design(sys.argv[3], 256, 0.37, "float32"), chunk_size=256)
d = _design(sys.argv[1], 256, 0.37)  # warm_sweep_seconds' design
t = time.perf_counter(); evaluate(d, chunk_size=256); first = time.perf_counter() - t
t = time.perf_counter(); evaluate(d, chunk_size=256); second = time.perf_counter() - t
print(first - second)
"""


def fresh_compile_seconds(controller, runs=3, after=None) -> list[float]:
    """Compilation of a structure in ``runs`` fresh processes, one after another (first
    sweep minus the second; everything the first sweep compiles): the process's first
    structure, which also pays JAX's and XLA's first calls in a process, or with ``after``
    (a controller) a further one, after a float32 sweep of ``after`` (no trace of the
    plant in float64 to reuse). On this machine one measurement wanders by up to 30 %."""
    out = []
    for _ in range(runs):
        r = subprocess.run(
            [sys.executable, "-c", _FRESH_COMPILE, controller, str(HERE)]
            + ([after] if after else []),
            capture_output=True,
            text=True,
            check=True,
        )
        out.append(float(r.stdout.strip().splitlines()[-1]))
    return out


_RSS = """
import sys, ipcjax
from ipcjax.sweep import Axis, SweepDesign
from ipcjax.sweep.population import evaluate
B, T = int(sys.argv[1]), float(sys.argv[2])
evaluate(SweepDesign(axes=(Axis("mass_scale", 0.5, 3.0, num=B // 8, log=True),),
                     controllers=("elm-hnftsm",), seeds=8, T=T), chunk_size=B)
# VmHWM: this process's own peak (ru_maxrss would carry this benchmark's, its parent's)
print([l for l in open("/proc/self/status") if l.startswith("VmHWM")][0].split()[1])
"""


def cpu_name() -> str:
    """The CPU's model name and its widest vector instructions (the model name alone does
    not tell two AMD EPYCs with and without AVX-512 apart, and their last bits differ)."""
    name, isa = compile_options.cpu()
    return name if isa is None else f"{name}, {isa}"


def peak_rss_mib(batch, T) -> float:
    out = subprocess.run(
        [sys.executable, "-c", _RSS, str(batch), str(T)], capture_output=True, text=True, check=True
    )
    return int(out.stdout.strip().splitlines()[-1]) / 1024


def host_overhead(batch=8192, T=2.0, repeats=3) -> tuple[float, float]:
    """Best of ``repeats``: the engine in memory, and ``run_sweep`` writing its files."""
    d = _design("elm-hnftsm", batch, T)
    evaluate(d, chunk_size=1024)
    compute, full = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(repeats):
            t = time.perf_counter()
            evaluate(d, chunk_size=1024)
            compute.append(time.perf_counter() - t)
            t = time.perf_counter()
            run_sweep(d, Path(tmp) / f"run{i}", chunk_size=1024, quiet=True)
            full.append(time.perf_counter() - t)
    return min(compute), min(full)


def step_cost(controller) -> dict:
    """XLA's cost analysis and op counts of one closed-loop step (metrics, control,
    disturbance, RK4, failure test) on one lane block, compiled with the run program's
    options (in the rollout layout: the block's own layouts of the state and the ELM
    move data, not arithmetic)."""
    import functools

    from ipcjax.sim import loop

    config, params = ipcjax.build(controller, "shock", T=0.5)
    lanes = sweep_lanes(jax.devices())
    batch = jax.tree.map(lambda x: jnp.full((lanes,), x), params)
    keys = jax.vmap(jax.random.key)(jnp.arange(lanes))
    batch = jax.vmap(functools.partial(loop.cast, config))(batch)
    carry = jax.vmap(functools.partial(loop.init, config))(batch, keys)
    one = jax.jit(jax.vmap(lambda p, c: loop.step(config, p, c)[0]))
    options = compile_options.run_compiler_options(jax.default_backend())
    compiled = one.lower(batch, carry).compile(compiler_options=options)
    text = compiled.as_text()
    ops = ("round-nearest-even", "tanh", "exponential", "log", "power", "divide", "sine")
    counts = {op: len(re.findall(rf" {op}\(", text)) for op in ops}
    counts["kernels"] = len(re.findall(r"= \S+ fusion\(", text))
    cost = compiled.cost_analysis()
    cost = cost[0] if isinstance(cost, list) else cost
    counts["flops"] = float(cost.get("flops", 0.0)) / lanes
    counts["transcendentals"] = float(cost.get("transcendentals", 0.0)) / lanes
    return counts


def peak_flops() -> float:
    """The rate of vectorised float64 multiply-adds on every device, 16 independent chains
    per element (so the FMA latency is hidden, as in a step's many independent terms):
    this machine's practical arithmetic limit for XLA code, compiled with the run
    program's options (512-bit vectors on AVX-512)."""
    n_dev, chains, depth = len(jax.devices()), 16, 16
    x = jnp.ones((n_dev, 4096), jnp.float64)

    @jax.pmap
    def run(v):
        def body(_, v):
            acc = jnp.zeros_like(v)
            for j in range(chains):
                y = v + j * 1e-3
                for _ in range(depth):
                    y = y * 0.9999999 + 1e-7
                acc = acc + y
            return acc * (1.0 / chains)

        return jax.lax.fori_loop(0, 500, body, v)

    options = compile_options.run_compiler_options(jax.default_backend())
    run = run.lower(x).compile(compiler_options=options)
    run(x).block_until_ready()
    seconds = _best(lambda: run(x).block_until_ready(), 5)
    return n_dev * 4096 * 500 * chains * (2 * depth + 2) / seconds


def _rate(r: float) -> str:
    """``12.34 M``; ``n/a`` where a marginal rate came out <= 0 (two timings too close to
    tell apart: the smoke run's tiny horizons on a loaded machine)."""
    return f"{r / 1e6:.2f} M" if r > 0 else "n/a"


def _ratio(a: float, b: float, digits: int = 2) -> str:
    return f"{a / b:.{digits}f}x" if a > 0 and b > 0 else "n/a"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="two batch sizes, short horizons (~3 min)")
    ap.add_argument(
        "--smoke",
        action="store_true",
        help="a tiny run that only checks the script works (CI); its rates mean nothing",
    )
    ap.add_argument("--out", default=str(HERE / "RESULTS.md"), help="Markdown file to write")
    args = ap.parse_args(argv)
    t_start = time.perf_counter()
    batches = (1024, 4096) if args.quick else (1024, 4096, 16384)
    T1, T2 = (0.25, 2.25) if args.quick else (0.5, 4.0)
    ref_batch, rss_batches = 4096, (1024, 16384)
    rounds = 5
    if args.smoke:
        batches, (T1, T2), ref_batch, rss_batches = (64,), (0.02, 0.05), 64, (64, 128)
        rounds = 1
    if numba is not None:
        numba.set_num_threads(os.cpu_count() or 1)
    lines = []

    def say(text=""):
        print(text, flush=True)
        lines.append(text)

    cpu = cpu_name()
    devices = jax.devices()
    say(
        f"`python benchmarks/throughput.py{' --quick' if args.quick else ''}` on {os.cpu_count()} "
        f"cores ({cpu}), {len(devices)} {devices[0].platform} device(s); jax {jax.__version__}, "
        f"numpy {np.__version__}, numba {numba.__version__ if numba else 'not installed'}, "
        f"python {platform.python_version()}. Lane width {sweep_lanes(devices)}. Marginal "
        f"rates between T = {T1:g} s and {T2:g} s (ipcjax), dt = 1 ms, RK4."
    )
    say()
    say(
        f"Baselines checked against ipcjax first: largest relative difference "
        f"{check_baselines():.1e} (rms_x, rms_theta, control energy; float64)."
    )
    say()
    say(
        f"{rounds} rounds; in each round ipcjax (float64 and float32, in turn first) and "
        "numba run in turn. ipcjax's rate is the marginal one between each horizon's "
        "shortest time over every round (3 calls per round); numba's the best of its rounds."
    )
    say()
    say(
        "| controller | batch | ipcjax float64 | ipcjax float32 | NumPy | numba (all cores) |"
        " ipcjax / NumPy | ipcjax / numba | float32 / float64 |"
    )
    say("|---|---|---|---|---|---|---|---|---|")
    rates = {}
    for c in ("elm-hnftsm", "hnftsm"):
        for b in batches:
            # each horizon's shortest time over every round, then one marginal rate: the
            # largest of per-round rates would pick a round whose short horizon ran slow
            # (float32 HNFTSM once read 4.4x float64 that way)
            times = {"float64": {T1: np.inf, T2: np.inf}, "float32": {T1: np.inf, T2: np.inf}}
            nba = 0.0
            for r in range(rounds):
                for dtype in ("float64", "float32")[:: 1 if r % 2 == 0 else -1]:
                    best = times[dtype]
                    for T, t in jax_times(c, b, dtype, T1, T2).items():
                        best[T] = min(best[T], t)
                if numba:
                    nba = max(nba, numba_rate(c, b, 50 if args.smoke else 1000))
            j64, j32 = (marginal_rate(b, times[dt]) for dt in ("float64", "float32"))
            nba = nba or float("nan")
            npy = numpy_rate(c, b, 20 if args.smoke else 200)
            rates[(c, b)] = (j64, j32, npy, nba)
            say(
                f"| {c} | {b} | {_rate(j64)} | {_rate(j32)} | {_rate(npy)} | {_rate(nba)} | "
                f"{_ratio(j64, npy, 1)} | {_ratio(j64, nba)} | {_ratio(j32, j64)} |"
            )
    say()
    T_one = 1.0 if args.smoke else 10.0
    for c in ("elm-hnftsm", "hnftsm"):
        latency, per_s = single_latency(c, T_one)
        say(
            f'- One rollout, `ipcjax.simulate("{c}", "shock", T={T_one:g})` after '
            f"compilation: {latency * 1e3:.1f} ms ({per_s / 1e6:.2f} M samples/s; the scalar "
            "program, no padded lane block)."
        )
    say()
    say(
        f"SciPy `solve_ivp`, one rollout, RK45 per 1 ms sample under zero-order hold: "
        f"{scipy_rate(20 if args.smoke else 200):.0f} steps/s."
    )
    say()
    say("### Compilation, recompilation, host overhead, devices, memory")
    say()
    for c in ("elm-hnftsm", "hnftsm"):
        again, other, horizon, n_compiled = warm_sweep_seconds(c)
        say(
            f"- {c}: the same sweep again {again:.2f} s, one of other values of the same "
            f"structure {other:.2f} s, one with another horizon {horizon:.2f} s ("
            + (
                "no recompilation: the two programs are cached per structure, and neither "
                "depends on the values or T)."
                if n_compiled == 0
                else f"{n_compiled} programs compiled for the three)."
            )
        )
        runs = 1 if args.smoke else 5
        fresh = sorted(fresh_compile_seconds(c, runs))
        other = "hnftsm" if c == "elm-hnftsm" else "elm-hnftsm"
        further = sorted(fresh_compile_seconds(c, runs, after=other))
        say(
            f"  In {runs} fresh processes, the first structure: median "
            f"{fresh[runs // 2]:.2f} s (" + ", ".join(f"{x:.2f}" for x in fresh) + " s); "
            f"in {runs} more, after a float32 {other} sweep (a further structure): median "
            f"{further[runs // 2]:.2f} s (" + ", ".join(f"{x:.2f}" for x in further) + " s)."
        )
    compute, full = host_overhead(256, 0.1, 1) if args.smoke else host_overhead()
    share = max(full - compute, 0.0) / full
    say(
        f"- Host side of `run_sweep` (rows, chunk and final Parquet files) for 8 192 rollouts "
        f"of 2 s, best of 3: {full:.2f} s against {compute:.2f} s in memory "
        f"({share:.0%} of the run)."
    )
    one = jax_rate("elm-hnftsm", ref_batch, "float64", T1, T2, devices=1)
    allr = rates[("elm-hnftsm", ref_batch)][0]
    say(
        f"- 1 -> {len(devices)} host devices (ELM-HNFTSM, batch {ref_batch}): "
        f"{_rate(one)} -> {_rate(allr)} steps/s ({_ratio(allr, one)})."
    )
    horizons = (0.1, 0.5) if args.smoke else (2.0, 20.0)
    rss = {T: peak_rss_mib(ref_batch, T) for T in horizons}
    rssb = {b: peak_rss_mib(b, horizons[0]) for b in rss_batches}
    say(
        f"- Peak RSS, {ref_batch} rollouts: {rss[horizons[0]]:.0f} MiB at T = {horizons[0]:g} s, "
        f"{rss[horizons[1]]:.0f} MiB at T = {horizons[1]:g} s (flat in the horizon: metrics "
        f"live in the scan carry); at T = {horizons[0]:g} s: "
        + ", ".join(f"{v:.0f} MiB for {b} rollouts" for b, v in rssb.items())
        + " (the JAX runtime and compiled code dominate)."
    )
    say()
    say("### What one step computes")
    say()
    limit = peak_flops()
    for c in ("elm-hnftsm", "hnftsm"):
        h = step_cost(c)
        flops, trans, kernels = h.pop("flops"), h.pop("transcendentals"), h.pop("kernels")
        ops = ", ".join(f"{v} {k}" for k, v in h.items())
        rate = rates[(c, ref_batch)][0]
        floor_rate = limit / flops
        say(
            f"- {c}: one step on a lane block compiles to {kernels} kernels (XLA fusions) "
            f"with {ops} (round-nearest-even: one per sin/cos polynomial, which XLA "
            f"duplicates into the kernels that need it); cost analysis {flops:.0f} flops "
            f"and {trans:.0f} transcendentals per lane. The arithmetic limit of this machine "
            f"({limit / 1e9:.0f} GFLOP/s of vectorised multiply-adds, 16 independent chains, "
            f"over every device) allows {floor_rate / 1e6:.0f} M steps/s of {flops:.0f} "
            f"flops; {rate / 1e6:.2f} M is {rate / floor_rate:.0%} of it."
        )
    say()
    say(f"Run time {time.perf_counter() - t_start:.0f} s.")
    if args.smoke:
        title = "Smoke run (tiny sizes; the rates mean nothing)"
    else:
        title = f"Throughput on {devices[0].platform.upper()} ({os.cpu_count()} cores)"
    write_section(args.out, title, "\n".join(lines))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
