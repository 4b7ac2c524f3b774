"""Interrupts of a long sweep: Ctrl-C and SIGTERM end it between two chunks, cleanly.

A signal that arrives while XLA compiles or runs can leave the process in a state where a
Python exception unwinds through C++ frames (a ``KeyboardInterrupt`` traceback, and in
some tries a segmentation fault). So, while a sweep runs, SIGINT and SIGTERM only set a
flag; the sweep checks it after each chunk is on disk and raises :class:`Interrupted`,
whose message says how many rollouts are saved and how to resume. A second signal ends
the process at once (exit status ``128 + signal``), for a user who will not wait for the
chunk in flight; the chunks already written stay valid, since each is written atomically.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading

__all__ = ["Interrupted", "deferred_interrupts", "raise_if_interrupted"]

_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Interrupted(Exception):
    """A sweep stopped by a signal after ``saved`` of ``total`` rollouts were written."""

    def __init__(self, signum: int, saved: int, total: int, out, resume_hint: str | None = None):
        self.signum, self.saved, self.total, self.out = signum, saved, total, out
        self.resume_hint = resume_hint
        super().__init__(signum, saved, total, out)

    @property
    def exit_status(self) -> int:
        return 128 + self.signum  # the shell's convention: 130 for SIGINT, 143 for SIGTERM

    def __str__(self) -> str:
        how = self.resume_hint or "run_sweep(..., resume=True) with the same design and out"
        return (
            f"interrupted by {signal.Signals(self.signum).name}: {self.saved} of {self.total} "
            f"rollouts saved in {self.out}; continue with: {how}"
        )


class _Flag:
    signum: int | None = None


@contextlib.contextmanager
def deferred_interrupts():
    """While inside, SIGINT/SIGTERM set ``flag.signum`` instead of raising; a second one
    exits at once. Outside the main thread (where Python cannot set handlers) a no-op."""
    flag = _Flag()
    if threading.current_thread() is not threading.main_thread():
        yield flag
        return

    def handler(signum, frame):
        if flag.signum is not None:  # the second one: the user will not wait
            os.write(2, b"\nipcjax: interrupted again: stopping now (saved chunks are kept)\n")
            os._exit(128 + signum)
        flag.signum = signum
        if sys.stderr.isatty():  # someone is watching: say that it was heard
            print(
                f"\nipcjax: {signal.Signals(signum).name}: stopping after the chunk in flight "
                "(again to stop now)",
                file=sys.stderr,
                flush=True,
            )

    old = {s: signal.signal(s, handler) for s in _SIGNALS}
    try:
        yield flag
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def raise_if_interrupted(flag: _Flag, saved: int, total: int, out) -> None:
    """Raise :class:`Interrupted` if a signal arrived."""
    if flag.signum is not None:
        raise Interrupted(flag.signum, saved, total, out)
