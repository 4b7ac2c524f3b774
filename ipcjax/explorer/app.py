"""The explorer as an ipywidgets application: sliders over named parameters, a controller
and scenario picker, the response figure, the robustness strip, the time and compilations
of every update, and a button that writes the gains to a file ``ipcjax simulate --gains``
reads.

The computations are :class:`~ipcjax.explorer.session.Session`'s; the figures are
:mod:`ipcjax.explorer.figure`'s, updated in place. The response follows a dragged slider
(debounced, ``delay``); the strip, a batch, is recomputed once the slider has rested for
``strip_delay`` (on release). Every widget is an attribute, so a script or a test drives
the application exactly as a hand does: ``app.sliders["gains.k1"].value = 12`` (or
:meth:`Explorer.set`), then :meth:`Explorer.flush` to run what is waiting.
"""

from __future__ import annotations

import html
import math
import time
from pathlib import Path

import ipywidgets as widgets

from ipcjax import _compiles, space
from ipcjax.control.registry import ControllerSpec, make, registered
from ipcjax.errors import BadInput
from ipcjax.explorer.controls import slider_ranges
from ipcjax.explorer.debounce import Debounced
from ipcjax.explorer.figure import ResponseFigure, StripFigure
from ipcjax.explorer.session import Session
from ipcjax.gainsfile import write_gains
from ipcjax.model.scenarios import SCENARIOS
from ipcjax.uncertain import Uncertain

__all__ = ["Explorer"]

_STEPS = 200  # about this many slider positions between its ends
_DIGITS = 12  # significant digits a slider's value is read to (module docstring of _slider)


def _nice(step: float) -> float:
    """The 1, 2 or 5 times a power of ten nearest above ``step``."""
    power = 10.0 ** math.floor(math.log10(step))
    return next(m * power for m in (1, 2, 5, 10) if m * power >= step * (1 - 1e-9))


def _grid(low: float, high: float, value: float) -> tuple[float, float, float]:
    """``(min, max, step)`` of a slider over ``[low, high]`` whose positions include
    ``value``: the step a round number, the ends whole steps away from ``value``. A
    browser's slider moves to positions ``min + k step`` and sends its position back at
    once: a value off that grid would be moved (k1 = 10 shown as 10.06) before the user
    touched anything."""
    step = _nice((high - low) / _STEPS)
    below = math.floor((value - low) / step * (1 + 1e-12))
    above = math.floor((high - value) / step * (1 + 1e-12))
    return value - below * step, value + above * step, step


def _slider(r: Uncertain, value: float, unit: str):
    """A slider over ``r`` at ``value``; logarithmic (in ``log10``) if ``r.log``."""
    description = r.name.removeprefix("gains.")
    common = dict(
        description=description,
        tooltip=f"{r.name} ({unit})",
        continuous_update=True,
        readout_format=".4g",
        style={"description_width": "110px"},
        layout=widgets.Layout(width="460px"),
    )
    if r.log:
        lo, hi, step = _grid(math.log10(r.low), math.log10(r.high), math.log10(value))
        return widgets.FloatLogSlider(value=value, base=10, min=lo, max=hi, step=step, **common)
    lo, hi, step = _grid(r.low, r.high, value)
    return widgets.FloatSlider(value=value, min=lo, max=hi, step=step, **common)


def _read(value: float) -> float:
    """A slider's value to :data:`_DIGITS` significant digits: a browser's arithmetic of
    ``min + k step`` leaves residues of 1e-16 (10 read as 9.999999999999998), which would
    otherwise reach the rollout and the gains file."""
    return float(f"{float(value):.{_DIGITS}g}")


class Explorer:
    """Move a parameter, see the loop and its robustness at once.

    Args:
        controller: the controller first shown (a name or a :class:`ControllerSpec`).
        scenario: its scenario (SPEC §7).
        params: the sliders: names (``"gains.k1"``) or :class:`Uncertain` ranges; default
            every gain of the controller and ``mass_scale``. The default range of a name
            comes from its declaration (:mod:`ipcjax.explorer.controls`).
        axis: the strip's axis (default ``mass_scale`` x0.25 .. x4, 9 values, log).
        seeds: ELM seeds per strip value.
        T, dt: horizon and sample time, s.
        seed: the response's ELM seed.
        delay: seconds a dragged slider must rest before the response is recomputed
            (None: at once).
        strip_delay: the same for the strip (None: at once).
        gains_file: where the button writes the gains.
        **setting: ``integrator``, ``substeps``, ``disturbance_channel``,
            ``controller_knows_plant`` (:class:`~ipcjax.explorer.session.Session`).
    """

    def __init__(
        self,
        controller: str | ControllerSpec = "elm-hnftsm",
        scenario: str = "nominal",
        params=None,
        *,
        axis: Uncertain | None = None,
        seeds: int = 4,
        T: float = 10.0,
        dt: float = 1e-3,
        seed: int = 0,
        delay: float | None = 0.15,
        strip_delay: float | None = 0.6,
        gains_file: str | Path = "explore_gains.json",
        **setting,
    ):
        self._params = params
        self.session = Session(
            controller, scenario, T=T, dt=dt, seed=seed, axis=axis, seeds=seeds, **setting
        )
        self._response_soon = Debounced(self._update_response, delay)
        self._strip_soon = Debounced(self._update_strip, strip_delay)
        self.response = self.strip = None  # the last Response and Strip computed
        self.timings: dict[str, float] = {}
        self._compiled = _compiles.Compilations()

        spec = self.session.spec
        self.controller = widgets.Dropdown(
            options=list(registered()), value=spec.name, description="controller"
        )
        self.scenario = widgets.Dropdown(
            options=list(SCENARIOS), value=scenario, description="scenario"
        )
        self.seed = widgets.BoundedIntText(
            value=seed, min=0, max=2**31 - 1, description="ELM seed",
            layout=widgets.Layout(width="180px"),
        )  # fmt: skip
        self.gains_path = widgets.Text(value=str(gains_file), description="gains file")
        self.write_button = widgets.Button(description="write gains", icon="save")
        self.status = widgets.HTML()
        self.saved = widgets.HTML()
        # at the figures' own size (a flex box would stretch them to the page's width)
        self.response_image = widgets.Image(format="png", layout=widgets.Layout(width="720px"))
        self.strip_image = widgets.Image(format="png", layout=widgets.Layout(width="720px"))
        self.slider_box = widgets.VBox()
        self.sliders: dict[str, widgets.FloatSlider | widgets.FloatLogSlider] = {}

        self.controller.observe(self._structure_changed, names="value")
        self.scenario.observe(self._scenario_changed, names="value")
        self.seed.observe(lambda _: self._response_soon(), names="value")
        self.write_button.on_click(lambda _: self._write_clicked())
        self.widget = widgets.VBox(
            [
                widgets.HBox([self.controller, self.scenario, self.seed]),
                widgets.HBox(
                    [
                        self.slider_box,
                        widgets.VBox([self.strip_image, self.status]),
                    ]
                ),
                self.response_image,
                widgets.HBox([self.gains_path, self.write_button, self.saved]),
            ]
        )
        self._rebuild({})

    # -- what a user reads ------------------------------------------------------------

    @property
    def values(self) -> dict[str, float]:
        """The sliders' current values by name."""
        return {name: _read(s.value) for name, s in self.sliders.items()}

    def _repr_mimebundle_(self, **kwargs):
        return self.widget._repr_mimebundle_(**kwargs)

    # -- what a hand (or a test) does -------------------------------------------------

    def set(self, name: str, value: float) -> None:
        """Move ``name``'s slider to ``value`` (clipped to its ends, as a hand would be)."""
        if name not in self.sliders:
            raise BadInput(f"explore: no slider {name!r} (sliders: {', '.join(self.sliders)})")
        self.sliders[name].value = value

    def flush(self) -> None:
        """Run the updates that are waiting for a slider to rest."""
        self._response_soon.flush()
        self._strip_soon.flush()

    def write_gains(self, path: str | Path | None = None) -> Path:
        """Write the controller's gains, as the sliders set them, to ``path`` (default the
        gains-file box): a file ``ipcjax simulate --controller NAME --gains FILE`` reads."""
        path = Path(path if path is not None else self.gains_path.value)
        s = self.session
        values = self.values
        gains = s.params(values).gains
        others = {n: v for n, v in values.items() if not n.startswith("gains.")}
        provenance = {
            "written_by": "ipcjax.explore",
            "scenario": s.scenario,
            "seed": int(self.seed.value),
            "T": s.T,
            "dt": s.dt,
            "options": dict(s.spec.options),
            "other_values": others,  # not gains: pass them with --set NAME=VALUE
        }
        write_gains(path, s.spec.name, gains, provenance)
        return path

    # -- updates ----------------------------------------------------------------------

    def _rebuild(self, keep: dict[str, float]) -> None:
        """Sliders for the current session (ranges around its defaults, values ``keep``
        where a name stays), new figures, and both updates at once."""
        s = self.session
        ranges = slider_ranges(self._params, s.spec, s.base)
        sliders = {}
        for name, r in ranges.items():
            value = keep.get(name, float(space.get(s.base, name)))
            sliders[name] = _slider(
                r, min(max(value, r.low), r.high), space.info(name, s.spec).unit
            )
            sliders[name].observe(self._moved, names="value")
        self.sliders = sliders
        self.slider_box.children = list(sliders.values())
        has_s = "gains.phi" in space.names(s.spec)  # a sliding surface has a boundary layer
        self.response_figure = ResponseFigure(
            space.info("gains.phi", s.spec).unit if has_s else None,
            make(s.spec).estimates_disturbance,
        )
        a = s.axis
        grid = a.grid()
        self.strip_figure = StripFigure(a.name, float(min(grid)), float(max(grid)))
        self._update_response()
        self._update_strip()

    def _structure_changed(self, change) -> None:
        self._status(f"compiling {change['new']} (once per controller structure) ...")
        self.session = self.session.replace(controller=change["new"])
        self._rebuild({n: v for n, v in self.values.items() if not n.startswith("gains.")})

    def _scenario_changed(self, change) -> None:
        # The scenario's own numbers (shock amplitude, mass scales ...) start from the new
        # preset; the gains the user set stay.
        self.session = self.session.replace(scenario=change["new"])
        self._rebuild({n: v for n, v in self.values.items() if n.startswith("gains.")})

    def _moved(self, _change) -> None:
        self._response_soon()
        self._strip_soon()

    def _update_response(self) -> None:
        try:
            r = self.session.response(self.values, seed=int(self.seed.value))
        except BadInput as exc:
            self._status(str(exc), error=True)
            return
        start = time.perf_counter()
        self.response_figure.update(r, self._title())
        self.response_image.value = self.response_figure.png()
        self.response, self._compiled = r, r.compilations
        self.timings.update(response=r.seconds, response_draw=time.perf_counter() - start)
        self._status()

    def _update_strip(self) -> None:
        try:
            st = self.session.strip(self.values)
        except BadInput as exc:
            self._status(str(exc), error=True)
            return
        start = time.perf_counter()
        s = self.session
        seeds = f"{s.seeds} ELM seed{'s' * (s.seeds != 1)}"
        title = f"{s.spec.label}: {s.axis.size} values of {s.axis.name} \u00d7 {seeds}"
        self.strip_figure.update(st, st.current, title)
        self.strip_image.value = self.strip_figure.png()
        self.strip = st
        self.timings.update(strip=st.seconds, strip_draw=time.perf_counter() - start)
        self._status()

    def _title(self) -> str:
        s = self.session
        changed = [
            f"{n.removeprefix('gains.')} = {v:.4g}"
            for n, v in self.values.items()
            if not math.isclose(v, float(space.get(s.base, n)), rel_tol=1e-12)
        ]
        head = f"{s.spec.label}, {s.scenario}, seed {int(self.seed.value)}"
        if len(changed) > 4:
            changed = changed[:4] + [f"{len(changed) - 4} more changed"]
        return head + (f"  ({', '.join(changed)})" if changed else "")

    def _status(self, message: str = "", error: bool = False) -> None:
        t = self.timings
        parts = []
        if "response" in t:
            parts.append(
                f"response {1e3 * t['response']:.0f} ms + draw {1e3 * t['response_draw']:.0f} ms"
            )
        if "strip" in t:
            n = len(self.session.points)
            parts.append(
                f"strip ({n} rollouts) {1e3 * t['strip']:.0f} ms + draw "
                f"{1e3 * t['strip_draw']:.0f} ms"
            )
        last = self.strip.compilations.compiles if self.strip else 0
        parts.append(f"compilations in the last update: {self._compiled.compiles + last}")
        text = " &middot; ".join(parts)
        if message:
            color = "#b00" if error else "#555"
            text = f'<span style="color:{color}">{html.escape(message)}</span><br>{text}'
        self.status.value = f'<div style="font-size:12px">{text}</div>'

    def _write_clicked(self) -> None:
        try:
            path = self.write_gains()
        except (BadInput, OSError) as exc:
            self.saved.value = f'<span style="color:#b00">{html.escape(str(exc))}</span>'
            return
        self.saved.value = (
            f"wrote {html.escape(str(path))}: <code>ipcjax simulate --controller "
            f"{self.session.spec.name} --gains {html.escape(str(path))}</code>"
        )
