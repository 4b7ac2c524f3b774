"""Run an update once a burst of slider moves has settled.

A dragged slider sends dozens of values a second; computing every one would queue work
behind the hand. :class:`Debounced` waits until no call has come for ``delay`` seconds and
then runs once, on the event loop the calls came from (a Jupyter kernel's). Without a
running loop (a plain script, a test) or with ``delay=None`` it runs at once.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable

__all__ = ["Debounced"]


class Debounced:
    """``fn`` run ``delay`` s after the last call (module docstring).

    Attributes:
        runs: how many times ``fn`` has run.
    """

    def __init__(self, fn: Callable[[], None], delay: float | None):
        if delay is not None and not delay >= 0:
            raise ValueError(f"debounce delay = {delay!r}: must be >= 0 s, or None")
        self.fn, self.delay, self.runs = fn, delay, 0
        self._pending: asyncio.TimerHandle | None = None

    def __call__(self) -> None:
        loop = _running_loop()
        if self.delay is None or loop is None:
            self._run()
            return
        self.cancel()
        self._pending = loop.call_later(self.delay, self._run)

    @property
    def pending(self) -> bool:
        return self._pending is not None

    def cancel(self) -> None:
        if self._pending is not None:
            self._pending.cancel()
            self._pending = None

    def flush(self) -> None:
        """Run now if a run is waiting."""
        if self._pending is not None:
            self._run()

    def _run(self) -> None:
        self.cancel()
        self.runs += 1
        self.fn()


def _running_loop() -> asyncio.AbstractEventLoop | None:
    try:
        return asyncio.get_running_loop()
    except RuntimeError:
        return None
