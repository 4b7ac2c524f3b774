"""Rollout throughput of the lane-block engine against a plain ``jit(vmap)`` baseline,
in the same run, and peak memory against the horizon.

    python benchmarks/throughput.py [--n 512] [--T 10]

Prints rollouts/s (10 000-sample rollouts at T = 10 s) for: the baseline (one vmap over
the whole batch, batch-size-dependent rounding), lane blocks of 8 and 32 on one device,
and lane blocks of 8 sharded over every host device. Then the peak resident memory of a
metrics-only batch at two horizons (flat in T by construction: metrics live in the carry).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

if "xla_force_host_platform_device_count" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (
        os.environ.get("XLA_FLAGS", "") + " --xla_force_host_platform"
        f"_device_count={os.cpu_count() or 1}"
    ).strip()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

import ipcjax  # noqa: E402
from ipcjax.sim.batch import pad_to_lanes  # noqa: E402
from ipcjax.sweep.engine import chunk_runner  # noqa: E402


def _batch(params, n):
    return jax.tree.map(lambda x: jnp.broadcast_to(jnp.asarray(x), (n,) + jnp.shape(x)), params)


def _time(fn, *args):
    jax.block_until_ready(fn(*args))  # compile and warm up
    start = time.perf_counter()
    jax.block_until_ready(fn(*args))
    return time.perf_counter() - start


def throughput(n: int, T: float):
    config, params = ipcjax.build("elm-hnftsm", "shock", T=T)
    P = _batch(params, n)
    keys = jax.random.split(jax.random.key(0), n)
    baseline = jax.jit(jax.vmap(lambda p, k: ipcjax.rollout(config, p, k).metrics))
    rows = [("baseline jit(vmap), 1 device", _time(baseline, P, keys))]
    dev = jax.devices()
    for lanes, devices in ((8, dev[:1]), (32, dev[:1]), (8, dev)):
        runner = chunk_runner(config, devices, lanes)
        p, k = pad_to_lanes((P, keys), lanes * len(devices))
        rows.append((f"lanes={lanes}, {len(devices)} device(s)", _time(runner, p, k)))
    print(
        f"elm-hnftsm, shock, {n} rollouts x {round(T / 1e-3)} samples, "
        f"{jax.devices()[0].platform}, {os.cpu_count()} cores"
    )
    for name, seconds in rows:
        print(f"  {name:34s} {n / seconds:9.1f} rollouts/s  ({seconds:.2f} s)")


def _peak_rss_child(n, T):
    code = (
        f"import jax, ipcjax; from ipcjax.sim.batch import batch_metrics; "
        f"c,p=ipcjax.build('elm-hnftsm','shock',T={T}); "
        f"P=jax.tree.map(lambda x: jax.numpy.broadcast_to(jax.numpy.asarray(x),"
        f"({n},)+jax.numpy.shape(x)),p); "
        f"jax.block_until_ready(batch_metrics(c,P,jax.random.split(jax.random.key(0),{n}))); "
        f"import resource; print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)"
    )
    env = dict(os.environ, XLA_FLAGS="")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    return int(out.stdout.strip().splitlines()[-1]) / 1024


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=512)
    ap.add_argument("--T", type=float, default=10.0)
    args = ap.parse_args(argv)
    throughput(args.n, args.T)
    for T in (2.0, 20.0):
        print(
            f"  peak RSS, {args.n} rollouts, T = {T:4.0f} s: {_peak_rss_child(args.n, T):7.0f} MiB"
        )


if __name__ == "__main__":
    main()
