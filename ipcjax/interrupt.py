"""Interrupts of a long run: Ctrl-C and SIGTERM stop it within seconds, cleanly.

A signal that arrives while XLA compiles or runs can leave the process in a state where a
Python exception unwinds through C++ frames (a ``KeyboardInterrupt`` traceback, and in
some tries a segmentation fault). So, while a sweep runs, SIGINT and SIGTERM only set a
flag, and Python code decides what to do with it:

- while a chunk computes (JAX dispatches it asynchronously; :func:`wait_for` polls it),
  the chunk is kept if it finishes within :data:`GRACE_S` seconds of the signal, and is
  otherwise given up: a batch scheduler's grace period (SIGTERM, then SIGKILL) or
  ``timeout`` costs seconds, not the minutes a long chunk may take;
- while a file is written, the write finishes first (every file is written atomically,
  so a kill leaves the old file or the whole new one);
- the run then raises :class:`Interrupted`, whose message says how many rollouts are on
  disk and how to go on. A second signal ends the process at once (exit status ``128 +
  signal``); the chunks already written stay valid.

Outside a sweep, the command line turns SIGTERM into the same exit as Ctrl-C
(:func:`terminate_like_ctrl_c`): a one-line message and status 143.

Python runs a signal's handler in the main thread, between two bytecodes: while the main
thread is inside one long C++ call (XLA compiling a program, a synchronous wait for a
batch of rollouts, a large write) the handler waits for it, however long it takes. So a
command line (or a study) also keeps a *watchdog* thread: the C-level handler writes each
signal's number to a pipe at once (:func:`signal.set_wakeup_fd`), the watchdog reads it,
and if the main thread has not run the Python handler within :data:`STUCK_S` seconds, the
watchdog writes the same one-line message and ends the process with status ``128 +
signal`` (a handler that ran but whose exception was lost: after :data:`_FALLBACK_S`, or
in a sweep after the chunk's grace, :data:`GRACE_S` + :data:`STUCK_S`). Nothing is lost
that was saved: every file ipcjax writes is written to a temporary name and renamed, so
an end at any instant leaves the old file or the whole new one.

Before that, while ``import ipcjax`` runs (JAX, SciPy and pandas take seconds, more on a
loaded machine), :func:`quit_while_importing` makes both signals end the process with the
same one line: nothing has been computed or written yet. Without it, a Ctrl-C in those
seconds printed a ``KeyboardInterrupt`` traceback from deep inside JAX's import and a
SIGTERM ended the process without a word (measured: a SIGTERM 4 s after start killed
``ipcjax simulate`` silently on a slow machine, status -15).

Standard library only: ``ipcjax/__init__.py`` imports this module before anything else.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
import time

__all__ = [
    "GRACE_S",
    "Interrupted",
    "deferred_interrupts",
    "raise_if_interrupted",
    "wait_for",
    "Terminated",
    "terminate_like_ctrl_c",
    "raise_pending",
    "on_lost_signal",
    "lost_signal_note",
    "report_and_exit",
    "quit_while_importing",
    "restore_after_import",
    "run_interruptibly",
    "STUCK_S",
]

_SIGNALS = (signal.SIGINT, signal.SIGTERM)

# How long a chunk in flight may still run after a signal before it is given up, s.
# Slurm waits 30 s between SIGTERM and SIGKILL by default, `timeout -k` as long as asked.
GRACE_S = 3.0

# How long the main thread may stay inside one C++ call after a signal before the watchdog
# ends the process, s: well above a Python handler's usual delay (milliseconds), well below
# the 5 s some schedulers and `timeout -k 5` give before SIGKILL.
STUCK_S = 1.5


class Interrupted(Exception):
    """A run stopped by a signal after ``saved`` of ``total`` rollouts were written.

    ``lost``: rollouts of the chunk in flight that were given up (0 if it finished).
    ``in_flight``: a computation may still be running on a device thread (a command
    line then ends the process without waiting for it). ``resume_hint``: the command that
    goes on; ``done_hint``: what to do when every rollout is saved already.
    """

    def __init__(
        self,
        signum: int,
        saved: int,
        total: int,
        out,
        resume_hint: str | None = None,
        *,
        lost: int = 0,
        in_flight: bool = False,
        done_hint: str | None = None,
        text: str | None = None,
    ):
        self.signum, self.saved, self.total, self.out = signum, saved, total, out
        self.text = text  # what was kept and how to go on, for runs that are not sweeps
        self.resume_hint, self.done_hint = resume_hint, done_hint
        self.lost, self.in_flight = lost, in_flight
        super().__init__(signum, saved, total, out)

    @property
    def exit_status(self) -> int:
        return 128 + self.signum  # the shell's convention: 130 for SIGINT, 143 for SIGTERM

    def __str__(self) -> str:
        name = signal.Signals(self.signum).name
        if self.text:
            return f"interrupted by {name}: {self.text}"
        if self.saved >= self.total:
            then = f"; {self.done_hint}" if self.done_hint else ""
            return f"interrupted by {name}: all {self.total} rollouts are saved in {self.out}{then}"
        how = self.resume_hint or "run_sweep(..., resume=True) with the same design and out"
        lost = f" (the chunk in flight, {self.lost} rollouts, was given up)" if self.lost else ""
        return (
            f"interrupted by {name}: {self.saved} of {self.total} rollouts saved in "
            f"{self.out}{lost}; continue with: {how}"
        )


class _Flag:
    signum: int | None = None
    when: float = 0.0  # time.monotonic() of the signal
    # the last progress raise_if_interrupted saw, for the watchdog's message
    progress: tuple | None = None
    frame = None  # the frame of the run that entered deferred_interrupts
    polled: float | None = None  # time.monotonic() of wait_for's latest poll, while it waits


# wait_for polls every 10 ms; a poll older than this means the main thread is elsewhere, s
_POLL_LATE_S = 0.25
# After a chunk is computed, the time the watchdog leaves for writing it (milliseconds for
# a chunk of thousands of rows), s
_WRITE_S = 1.0


# ---- the watchdog ---------------------------------------------------------------------------


class _Watchdog:
    """Sees every SIGINT/SIGTERM when it arrives (the wakeup pipe), not when the main thread
    next runs Python, and ends the process if the main thread does not act on it in time.

    ``heard()`` is called by our Python handlers: the main thread got the signal. Armed
    only by a program that owns its process (:func:`terminate_like_ctrl_c`); a library
    caller's process is never ended by it."""

    def __init__(self, read_fd: int):
        self.read_fd = read_fd
        self.handlers: set = set()  # the Python handlers of ours it answers for
        self.arrived: tuple[int, float] | None = None  # the first signal and when
        self.heard_at: float | None = None
        self.flag: _Flag | None = None  # the sweep's flag, while inside deferred_interrupts
        self.reported: int | None = None  # the exit status, once the message is printed
        self.lock = threading.Lock()
        threading.Thread(target=self._read, name="ipcjax-signal-watchdog", daemon=True).start()

    def heard(self) -> None:
        with self.lock:
            if self.heard_at is None:
                self.heard_at = time.monotonic()

    def _read(self) -> None:
        while True:
            try:
                data = os.read(self.read_fd, 64)
            except InterruptedError:
                continue
            except OSError:
                return
            for signum in data:
                if signum in _SIGNALS and signal.getsignal(signum) in self.handlers:
                    self._arrived(signum)

    def _arrived(self, signum: int) -> None:
        now = time.monotonic()
        with self.lock:
            first = self.arrived is None
            if first:
                self.arrived = (signum, now)
            flag = self.flag
        if flag is not None and flag.signum is None:
            # the grace of a chunk in flight counts from the signal, not from the moment
            # the main thread got round to its handler (after a compilation, say)
            flag.when = now
        if not first:  # a second signal: the user will not wait for anything
            if flag is not None:
                os.write(2, b"\nipcjax: interrupted again: stopping now (saved chunks are kept)\n")
                os._exit(128 + signum)
            self._end(signum)
            return
        threading.Thread(target=self._deadline, args=(signum, now), daemon=True).start()

    def _deadline(self, signum: int, since: float) -> None:
        # The main thread's handler must run within STUCK_S: a sweep waiting for its chunk
        # polls in Python (wait_for), so a handler that has not run means a C++ call (a
        # compilation, a write) that no grace is worth waiting for. Outside a sweep, the
        # exception the handler raised must then end the process within _FALLBACK_S
        # (Python drops it in some callbacks). Inside one, only a chunk being waited for
        # is given its grace; a main thread gone into C++ again (the compilation after
        # the tracing in which the handler ran) is not waited for.
        time.sleep(STUCK_S)
        with self.lock:
            heard, flag = self.heard_at is not None, self.flag
        if not heard:
            self._end(signum)
        if flag is None:
            time.sleep(max(0.0, since + _FALLBACK_S - time.monotonic()))
            self._end(signum)
        while time.monotonic() < since + GRACE_S + STUCK_S:
            polled = flag.polled
            if polled is None or time.monotonic() - polled > _POLL_LATE_S:
                self._end(signum)
            time.sleep(0.05)
        self._end(signum)

    def _end(self, signum: int) -> None:
        if self.reported is not None:  # the message is out; the teardown is what waits
            os._exit(self.reported)
        # the command's own words first (a tuning run's held-out sweeps are not sweeps
        # to resume), then a sweep's progress, then the bare signal
        flag, text = self.flag, None
        if _LOST_NOTE:
            try:
                text = _LOST_NOTE[0](signum)
            except Exception:  # noqa: BLE001 - the process ends now whatever happens
                pass
        if text is None:
            name = signal.Signals(signum).name
            text = _flag_text(signum, flag) if flag is not None else f"interrupted by {name}"
        os.write(2, f"ipcjax: {text}\n".encode())
        os._exit(128 + signum)


def _flag_text(signum: int, flag: _Flag) -> str:
    """What a sweep stopped by the watchdog leaves, in :class:`Interrupted`'s words: the
    chunks written so far stay.

    The main thread cannot say it (it is inside a C++ call), so the progress is read from
    the run's own frame (the one that entered :func:`deferred_interrupts`): ``saved``,
    ``total``, ``chunk_dir`` and the chunk in flight, ``block``, as
    :func:`ipcjax.sweep.engine.run_sweep` names them; else the last progress
    :func:`raise_if_interrupted` saw."""
    name = signal.Signals(signum).name
    try:
        seen = dict(flag.frame.f_locals) if flag.frame is not None else {}
    except Exception:  # noqa: BLE001 - a message with less in it, never none
        seen = {}
    saved, total, out = flag.progress or (None, None, None)
    saved, total = seen.get("saved", saved), seen.get("total", total)
    out = seen.get("chunk_dir", out)
    if not (isinstance(saved, int) and isinstance(total, int) and out is not None):
        return f"interrupted by {name}; the chunks already saved are kept (rerun with --resume)"
    block = seen.get("block")
    lost = len(block) if block is not None and saved < total else 0
    how = "the same command with --resume"
    done = f"the final table was not finished: continue with: {how}"
    return str(Interrupted(signum, saved, total, out, how, lost=lost, done_hint=done))


_WATCHDOG: list[_Watchdog] = []


def _arm_watchdog() -> _Watchdog | None:
    """The process's watchdog, started on first use; ``None`` where the wakeup pipe is
    another's (an event loop's) or this is not the main thread."""
    if _WATCHDOG:
        return _WATCHDOG[0]
    if threading.current_thread() is not threading.main_thread():
        return None
    r, w = os.pipe()
    os.set_blocking(w, False)  # the C handler must never block on a full pipe
    try:
        previous = signal.set_wakeup_fd(w, warn_on_full_buffer=False)
    except (ValueError, OSError):
        os.close(r)
        os.close(w)
        return None
    if previous != -1:  # someone else's: give it back and do without
        signal.set_wakeup_fd(previous)
        os.close(r)
        os.close(w)
        return None
    _WATCHDOG.append(_Watchdog(r))
    return _WATCHDOG[0]


def _heard() -> None:
    if _WATCHDOG:
        _WATCHDOG[0].heard()


@contextlib.contextmanager
def deferred_interrupts():
    """While inside, SIGINT/SIGTERM set ``flag.signum`` instead of raising; a second one
    exits at once. Outside the main thread (where Python cannot set handlers) a no-op."""
    flag = _Flag()
    if threading.current_thread() is not threading.main_thread():
        yield flag
        return

    def handler(signum, frame):
        _heard()
        if flag.signum is not None:  # the second one: the user will not wait
            os.write(2, b"\nipcjax: interrupted again: stopping now (saved chunks are kept)\n")
            os._exit(128 + signum)
        now = time.monotonic()
        # the watchdog saw it first where the main thread was busy in C++ (compiling)
        flag.signum, flag.when = signum, min(flag.when or now, now)
        if sys.stderr.isatty():  # someone is watching: say that it was heard
            print(
                f"\nipcjax: {signal.Signals(signum).name}: stopping (the chunk in flight is "
                f"kept if it ends within {GRACE_S:g} s; again to stop now)",
                file=sys.stderr,
                flush=True,
            )

    old = {s: signal.signal(s, handler) for s in _SIGNALS}
    flag.frame = sys._getframe(2)  # the caller of `with deferred_interrupts()`, for the watchdog
    dog = _WATCHDOG[0] if _WATCHDOG else None  # only where a program owns the process
    if dog is not None:
        dog.handlers.add(handler)
        dog.flag = flag
    try:
        yield flag
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        if dog is not None:
            dog.handlers.discard(handler)
            if dog.arrived is None:  # after a signal it stays: the sweep's words end it
                dog.flag, flag.frame = None, None


def wait_for(tree, flag: _Flag, grace: float = GRACE_S, poll: float = 0.01) -> bool:
    """Wait until every JAX array of ``tree`` is computed; ``False`` if a signal arrived
    and ``grace`` seconds passed after it first (the computation is then given up)."""
    import jax

    leaves = [x for x in jax.tree.leaves(tree) if hasattr(x, "is_ready")]
    while not all(x.is_ready() for x in leaves):
        flag.polled = time.monotonic()  # the watchdog: this chunk is being waited for
        if flag.signum is not None and flag.polled - flag.when > grace:
            flag.polled = None
            return False
        time.sleep(poll)
    flag.polled = time.monotonic() + _WRITE_S  # a chunk that is kept is written first
    return True


def raise_if_interrupted(flag: _Flag, saved: int, total: int, out, **kwargs) -> None:
    """Raise :class:`Interrupted` if a signal arrived."""
    flag.progress = (saved, total, out)
    if flag.signum is not None:
        raise Interrupted(flag.signum, saved, total, out, **kwargs)


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised like Ctrl-C's ``KeyboardInterrupt`` (``signum`` says which)."""

    signum = signal.SIGTERM


# After a signal, the seconds the main thread has to unwind before the process ends anyway.
_FALLBACK_S = 4.0
_PENDING: list[int] = []  # a signal whose exception may have been dropped (see below)
_LOST_NOTE: list = []  # what the fallback says (and cleans up): set by on_lost_signal


def on_lost_signal(note) -> None:
    """``note(signum) -> str``: the message (after ``"ipcjax: "``) that the fallback of
    :func:`terminate_like_ctrl_c` prints, doing any cleanup first, when a signal's
    exception was dropped; the same words a command prints when it catches the exception."""
    _LOST_NOTE[:] = [note]


@contextlib.contextmanager
def lost_signal_note(note):
    """:func:`on_lost_signal` inside the block, and the note before it again after (a
    later sweep of the same process, a study's next variant, keeps its own)."""
    before = list(_LOST_NOTE)
    on_lost_signal(note)
    try:
        yield
    finally:
        _LOST_NOTE[:] = before


def raise_pending() -> None:
    """Raise the exception of a signal that :func:`terminate_like_ctrl_c`'s handler could
    not deliver. Long loops (a tuning run's steps) call it at each step."""
    if _PENDING:
        signum = _PENDING.pop()
        _PENDING.clear()
        raise Terminated if signum == signal.SIGTERM else KeyboardInterrupt


def terminate_like_ctrl_c() -> None:
    """Make SIGINT and SIGTERM raise ``KeyboardInterrupt`` (:class:`Terminated` for
    SIGTERM) in the main thread: Python's default for SIGTERM ends the process without a
    word. The exception is not always delivered: Python drops it inside a
    garbage-collector callback (JAX installs one), and JAX's C++ dispatch drops it inside
    the Python callbacks it makes (measured: a SIGTERM during ``ipcjax tune`` was lost and
    tuning went on). So the signal is also kept for :func:`raise_pending`, which long loops
    call, and the watchdog ends the process :data:`_FALLBACK_S` seconds after the signal,
    with the same message, if neither got through (a timer, where the wakeup pipe is
    another's); :data:`STUCK_S` after it if the handler could not even run."""

    started = []
    dog = None

    def handler(signum, frame):
        _heard()

        def fallback():
            text = f"interrupted by {signal.Signals(signum).name}"
            if _LOST_NOTE:
                try:
                    text = _LOST_NOTE[0](signum)
                except Exception:  # noqa: BLE001 - the process ends now whatever happens
                    pass
            os.write(2, f"ipcjax: {text}\n".encode())
            os._exit(128 + signum)

        _PENDING[:] = [signum]
        if dog is None and not started:
            started.append(threading.Timer(_FALLBACK_S, fallback))
            started[0].daemon = True
            started[0].start()
        if frame is not None and frame.f_code.co_name == "_xla_gc_callback":
            # an exception here would be dropped (and printed): deliver the signal again
            again = threading.Timer(0.05, os.kill, (os.getpid(), signum))
            again.daemon = True
            again.start()
            return
        # kept in _PENDING: if this exception is dropped, the next raise_pending() raises
        raise Terminated if signum == signal.SIGTERM else KeyboardInterrupt

    if threading.current_thread() is threading.main_thread():
        installed = False
        for s in _SIGNALS:
            if signal.getsignal(s) is not signal.SIG_IGN:  # `nohup`, `cmd &`: left ignored
                signal.signal(s, handler)
                installed = True
        if installed:
            dog = _arm_watchdog()
            if dog is not None:
                dog.handlers.add(handler)


def report_and_exit(exc: BaseException, prog: str) -> int:
    """Print one line ``prog: ...`` for an :class:`Interrupted` or ``KeyboardInterrupt``
    (:class:`Terminated`) and return its exit status (``128 + signal``).

    Where a computation may still run on XLA's threads (a given-up chunk, or an exception
    raised anywhere in JAX's code), the process ends at once instead (``os._exit``): the
    interpreter's shutdown would wait for it or crash (a segmentation fault after the
    message, measured). Every file ipcjax writes is complete or absent (atomic writes), so
    skipping the teardown loses nothing.
    """
    if isinstance(exc, Interrupted):
        text, status, now = str(exc), exc.exit_status, exc.in_flight
    else:
        signum = getattr(exc, "signum", signal.SIGINT)
        text, status, now = f"interrupted by {signal.Signals(signum).name}", 128 + signum, True
    print(f"{prog}: {text}", file=sys.stderr, flush=True)
    if _WATCHDOG:  # the message is out: a teardown that hangs ends without a second one
        _WATCHDOG[0].reported = status
    if now:
        sys.stdout.flush()
        os._exit(status)
    return status


# ---- while ipcjax is imported -------------------------------------------------------------

_PYTHON_DEFAULTS = {signal.SIGINT: signal.default_int_handler, signal.SIGTERM: signal.SIG_DFL}
_BEFORE_IMPORT: dict = {}


def _quit_now(signum, frame):
    del frame
    os.write(2, f"ipcjax: interrupted by {signal.Signals(signum).name}\n".encode())
    os._exit(128 + signum)


def quit_while_importing() -> None:
    """Make SIGINT and SIGTERM end the process with one line until
    :func:`restore_after_import` (or a command's own handlers) replaces them.

    Only where Python's own handlers are in place, in the main thread of a program that
    is not interactive: a notebook kernel, an interactive interpreter, ``nohup`` or a
    caller's own handlers keep their behaviour.
    """
    if sys.flags.interactive or hasattr(sys, "ps1"):
        return
    if threading.current_thread() is not threading.main_thread():
        return
    if any(signal.getsignal(s) is not _PYTHON_DEFAULTS[s] for s in _SIGNALS):
        return
    for s in _SIGNALS:
        _BEFORE_IMPORT[s] = signal.signal(s, _quit_now)


def restore_after_import() -> None:
    """Give back the handlers :func:`quit_while_importing` replaced, so that importing
    ipcjax as a library leaves the process's signal handling as it found it. A program
    whose own imports take seconds more (the studies) calls :func:`quit_while_importing`
    again, until it installs its own handlers (:func:`terminate_like_ctrl_c`)."""
    for s, previous in _BEFORE_IMPORT.items():
        if signal.getsignal(s) is _quit_now:
            signal.signal(s, previous)
    _BEFORE_IMPORT.clear()


def run_interruptibly(main, prog: str, argv=None) -> int:
    """``main(argv)`` with Ctrl-C and SIGTERM ending it in one line ``prog: interrupted by
    ...`` and status ``128 + signal`` (:func:`terminate_like_ctrl_c`): a study's entry
    point. What was written stays: every file ipcjax writes is written atomically."""
    terminate_like_ctrl_c()
    try:
        return main(argv)
    except KeyboardInterrupt as exc:  # SIGTERM too (terminate_like_ctrl_c)
        return report_and_exit(exc, prog)
