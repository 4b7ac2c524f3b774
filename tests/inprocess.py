"""``ipcjax ARGS`` run inside the test process: the same exit status and output as a
subprocess, without a new interpreter and JAX start (3-4 s each). The suite keeps a few
probes as real subprocesses (a user's view); the many others run here."""

import contextlib
import io
import os
import signal
import subprocess
import sys

from timeouts import scaled


def cli(*args, cwd=None, env=None, timeout=300):
    """``ipcjax ARGS`` as a user runs it: a new ``python -m ipcjax`` process (``timeout``
    seconds before :func:`~timeouts.scaled`)."""
    return subprocess.run(
        [sys.executable, "-m", "ipcjax", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=scaled(timeout),
        cwd=cwd,
        env=env,
    )


def run_python(code: str, *args, env=None, timeout=120):
    """``python -c CODE ARGS`` in a new process, output captured as text (``timeout``
    seconds before :func:`~timeouts.scaled`)."""
    return subprocess.run(
        [sys.executable, "-c", code, *map(str, args)],
        capture_output=True,
        text=True,
        timeout=scaled(timeout),
        env=env,
    )


def cli_here(*args, cwd=None):
    """``ipcjax ARGS`` run in this process (``ipcjax.cli.main``): the same exit status and
    output as :func:`cli`, without a new interpreter and JAX start (3-4 s each). Signal
    handlers the command installs are put back afterwards."""

    from ipcjax.cli import main

    out, err = io.StringIO(), io.StringIO()
    handlers = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    old = os.getcwd()
    try:
        if cwd is not None:
            os.chdir(cwd)
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = main(list(map(str, args)))
            except SystemExit as exc:  # argparse's own errors
                code = exc.code
    finally:
        os.chdir(old)
        for s, h in handlers.items():
            signal.signal(s, h)
    return subprocess.CompletedProcess(args, code, out.getvalue(), err.getvalue())
