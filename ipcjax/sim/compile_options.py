"""XLA compiler options of the lane-block programs, per platform. What each one bought,
measured, is in docs/performance.md; none of them changes the arithmetic.

- The start program (initial carries) of a controller with ``quick_init`` is compiled for
  speed of compilation on CPU (no LLVM optimisation, no fusion emitters): it compiles
  sooner and runs a few milliseconds longer per chunk.
- The run program (steps and metrics) is compiled without XLA:CPU's YNNPACK fusions: the
  one it forms, the ELM's output ``H . beta``, runs slower than XLA's own loop.
- The run program and the scalar program of one rollout are compiled with XLA's region
  analysis in copy insertion (``xla_cpu_copy_insertion_use_region_analysis``): without it
  XLA copies several of the ``while_loop``'s carried vectors at every step.
- On a CPU with AVX-512 the run program uses 512-bit vectors (XLA:CPU prefers 256-bit
  ones by default). Elementwise arithmetic rounds the same at any vector width.

Every option is an XLA ``DebugOptions`` field, and such fields come and go between jaxlib
releases (``pyproject.toml`` allows any jax from 0.4.30): an option this jaxlib does not know
is dropped after one tiny test compilation, not passed on to fail every sweep.
"""

from __future__ import annotations

import functools
import platform

import jax
import numpy as np

from ipcjax.control.base import Controller

__all__ = [
    "start_compiler_options",
    "run_compiler_options",
    "rollout_compiler_options",
    "known",
    "avx512",
    "cpu",
]

_QUICK_START = {"cpu": {"xla_backend_optimization_level": 0, "xla_cpu_use_fusion_emitters": False}}
# Every program that steps the loop forward: the lane blocks' run program and the scalar
# program of one rollout.
_FORWARD_LOOP = {"cpu": {"xla_cpu_copy_insertion_use_region_analysis": True}}
_RUN = {"cpu": {"xla_cpu_experimental_ynn_fusion_type": "", **_FORWARD_LOOP["cpu"]}}


@functools.cache
def _probe():
    """A tiny lowered program to try options on (lowered once; NumPy input, so nothing
    else compiles)."""
    return jax.jit(lambda x: x + 1).lower(np.zeros((), np.float32))


@functools.cache
def _knows(options: frozenset) -> bool:
    try:
        _probe().compile(compiler_options=dict(options))
    except Exception:  # an unknown option: XLA names it in its own error type
        return False
    return True


def known(options: dict) -> dict:
    """The ``options`` that this jaxlib's XLA knows: all of them tried together once per
    process, and one by one only if that fails."""
    if _knows(frozenset(options.items())):
        return dict(options)
    return {name: value for name, value in options.items() if _knows(frozenset({(name, value)}))}


def start_compiler_options(platform: str, controller: Controller) -> dict:
    """XLA options for the start program of ``controller`` on ``platform``: compiled for
    speed of compilation where its ``quick_init`` says its numbers cannot change by it
    (and only on CPU), the defaults otherwise."""
    return known(_QUICK_START.get(platform, {})) if controller.quick_init else {}


@functools.cache
def cpu() -> tuple[str, str | None]:
    """This CPU's model name and its widest vector instructions (``"AVX-512"``,
    ``"AVX2"`` or ``"no AVX2"``), from ``/proc/cpuinfo``; where there is no such file,
    ``platform.processor()`` and ``None``. The model name alone ("AMD EPYC") names CPUs
    with and without AVX-512, for which the run program is compiled differently."""
    try:
        with open("/proc/cpuinfo") as f:
            lines = f.read().splitlines()
    except OSError:
        return platform.processor(), None
    name = next(
        (line.split(":", 1)[1].strip() for line in lines if line.startswith("model name")),
        platform.processor(),
    )
    flags = next((line.split() for line in lines if line.startswith("flags")), [])
    return name, "AVX-512" if "avx512f" in flags else "AVX2" if "avx2" in flags else "no AVX2"


def avx512() -> bool:
    """Whether this CPU has AVX-512 (``avx512f`` in ``/proc/cpuinfo``)."""
    return cpu()[1] == "AVX-512"


def run_compiler_options(platform: str) -> dict:
    """XLA options for the run program on ``platform``."""
    options = dict(_RUN.get(platform, {}))
    if platform == "cpu" and avx512():
        options["xla_cpu_prefer_vector_width"] = 512
    return known(options)


def rollout_compiler_options(platform: str) -> dict:
    """XLA options for the scalar program of one rollout (``ipcjax.jit_rollout``) on
    ``platform``: region analysis in copy insertion, as for the run program. The
    differentiated programs keep XLA's defaults (their gradients ran no faster with it)."""
    return known(_FORWARD_LOOP.get(platform, {}))
