"""Counting JAX's traces and compilations, so that "nothing re-traced" can be shown and
tested (the explorer prints the count of every update).

JAX reports every trace of a Python function to a jaxpr and every backend compilation as a
duration event (:mod:`jax.monitoring`); one listener, registered on first use, counts them
for the whole process. The event names are JAX's own (``jax/_src/dispatch.py``).
"""

from __future__ import annotations

import contextlib
import dataclasses
import threading

import jax

__all__ = ["Compilations", "counting", "totals"]

_TRACE = "/jax/core/compile/jaxpr_trace_duration"
_COMPILE = "/jax/core/compile/backend_compile_duration"

_totals = {"traces": 0, "compiles": 0}
_lock = threading.Lock()
_registered = False


def _listen(event: str, duration_secs: float, **kwargs) -> None:
    del duration_secs, kwargs
    key = "traces" if event == _TRACE else "compiles" if event == _COMPILE else None
    if key is not None:
        with _lock:
            _totals[key] += 1


def _register() -> None:
    global _registered
    with _lock:
        if not _registered:
            jax.monitoring.register_event_duration_secs_listener(_listen)
            _registered = True


def totals() -> tuple[int, int]:
    """``(traces, compilations)`` in this process since counting started."""
    _register()
    with _lock:
        return _totals["traces"], _totals["compiles"]


@dataclasses.dataclass
class Compilations:
    """What ran inside a :func:`counting` block (read after it ends)."""

    traces: int = 0
    compiles: int = 0

    def __str__(self) -> str:
        return f"{self.compiles} compilation{'s' * (self.compiles != 1)}"


@contextlib.contextmanager
def counting():
    """``with counting() as c: ...`` -- then ``c.traces`` and ``c.compiles`` are the
    traces and backend compilations the block caused (any thread's: run nothing else)."""
    _register()
    start = totals()
    out = Compilations()
    try:
        yield out
    finally:
        end = totals()
        out.traces, out.compiles = end[0] - start[0], end[1] - start[1]
