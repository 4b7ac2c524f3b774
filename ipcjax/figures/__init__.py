"""Figures: single-rollout responses (the paper's Figs. 3-16) and sweep summaries."""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["save_figure"]


def save_figure(fig, path: str | Path, **kwargs) -> Path:
    """``fig.savefig(path)`` written atomically: an interrupted run leaves the old file or
    the whole new one, never half an image (``dpi=120`` unless given)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    kwargs.setdefault("dpi", 120)
    try:
        fig.savefig(tmp, format=path.suffix.lstrip(".") or "png", **kwargs)
        os.replace(tmp, path)
    except OSError as e:  # no temporary file left, and the message names the user's file
        tmp.unlink(missing_ok=True)
        raise type(e)(e.errno, e.strerror, str(path)) from None
    except BaseException:  # an interrupt: no temporary file left
        tmp.unlink(missing_ok=True)
        raise
    return path
