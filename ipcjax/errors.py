"""The one exception ipcjax raises for bad input.

:class:`BadInput` is a ``ValueError``, so ``except ValueError`` keeps working in user code.
The command line reports it (and ``OSError``) as one line with exit status 2; any other
exception is a bug of ours and is reported as an internal error, with its traceback kept in
a log file (:mod:`ipcjax.cli`).
"""

from __future__ import annotations

__all__ = ["BadInput"]


class BadInput(ValueError):
    """A value outside its allowed range, an unknown name, a malformed file: the message
    names the value and what is allowed, in one line."""
