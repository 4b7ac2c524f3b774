"""Interactive exploration in a notebook: move a gain, see the loop and its robustness.

``ipcjax.explore("elm-hnftsm", scenario="shock")`` returns an ipywidgets application
(:class:`~ipcjax.explorer.app.Explorer`; ipywidgets comes with the ``notebook`` extra,
``pip install "ipcjax[notebook]"``). Its computations are
:class:`~ipcjax.explorer.session.Session`'s and need no widgets.

- :mod:`ipcjax.explorer.controls` -- what each slider covers, from the declarations;
- :mod:`ipcjax.explorer.session` -- the response and the robustness strip, compiled once
  per structure;
- :mod:`ipcjax.explorer.figure` -- the two figures, updated in place;
- :mod:`ipcjax.explorer.debounce` -- an update once a dragged slider rests;
- :mod:`ipcjax.explorer.app` -- the widgets.
"""

from __future__ import annotations

from ipcjax.errors import BadInput
from ipcjax.explorer.session import DEFAULT_AXIS, Response, Session, Strip

__all__ = ["explore", "Session", "Response", "Strip", "DEFAULT_AXIS"]


def explore(controller="elm-hnftsm", scenario: str = "nominal", params=None, **kwargs):
    """The explorer application for ``controller`` on ``scenario`` with sliders over
    ``params`` (names or :class:`~ipcjax.uncertain.Uncertain` ranges); keywords as
    :class:`~ipcjax.explorer.app.Explorer`. Shown by ending a notebook cell with it."""
    try:
        from ipcjax.explorer.app import Explorer
    except ImportError as exc:
        if "ipywidgets" not in str(exc):
            raise
        raise BadInput('ipcjax.explore needs ipywidgets: pip install "ipcjax[notebook]"') from None
    return Explorer(controller, scenario, params, **kwargs)
