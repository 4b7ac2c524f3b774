"""The explorer's computations, without any widget: one controller structure on one
scenario, a response and a robustness strip for the current named values.

Both run programs compiled once per structure (SPEC §6: the controller and its static
options) and fed the values as traced numbers, so moving a value never re-traces:

- the response is :func:`ipcjax.api.run_one` of the recorded rollout, the program
  :func:`ipcjax.simulate` runs (the same numbers, bit for bit);
- the strip is the population evaluator (:func:`ipcjax.sweep.population.evaluate_points`)
  over a grid of one named axis (default ``mass_scale``) times a few ELM seeds, in one lane
  block per device, summarised as the sweeps are (:func:`ipcjax.sweep.stats.summarize`:
  failures counted with Wilson intervals, the median angle RMS over the rollouts that did
  not fail).

A scenario is values too (SPEC §7), so changing it does not re-trace either; a controller
or an option does (a new :class:`Session`).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Mapping

import jax
import numpy as np
import pandas as pd

from ipcjax import _compiles, space
from ipcjax.api import build, run_one
from ipcjax.control.registry import ControllerSpec
from ipcjax.counts import check_count
from ipcjax.errors import BadInput
from ipcjax.explorer.controls import slider_range
from ipcjax.setting import SETTING_KEYS
from ipcjax.sim.batch import lanes_for
from ipcjax.sim.loop import RolloutResult
from ipcjax.sim.params import check_seed
from ipcjax.sweep.design import SweepDesign
from ipcjax.sweep.population import evaluate_points, local_devices
from ipcjax.sweep.stats import summarize
from ipcjax.uncertain import Uncertain

__all__ = ["Session", "Response", "Strip", "DEFAULT_AXIS"]

# The strip's default axis: the paper's "masses up to 300 % off", both ways, log-spaced.
DEFAULT_AXIS = Uncertain("mass_scale", 0.25, 4.0, num=9, log=True)


@dataclasses.dataclass(frozen=True)
class Response:
    """One recorded rollout and what it cost.

    Attributes:
        result: metrics and trajectory (:class:`~ipcjax.sim.loop.RolloutResult`).
        values: the named values it ran with.
        seconds: wall time of the rollout (compiled), s.
        compilations: traces and compilations it caused (none after the first).
    """

    result: RolloutResult
    values: dict
    seconds: float
    compilations: _compiles.Compilations


@dataclasses.dataclass(frozen=True)
class Strip:
    """The robustness strip: one row per axis value (``summary``: ``n_rollouts``,
    ``n_failed``, ``failure_rate`` and its Wilson ``_lo``/``_hi``, ``rms_theta_median``
    over the survivors ...), from ``rows`` (one per rollout)."""

    axis: str
    current: float  # the axis's value with the other values set (the response's)
    summary: pd.DataFrame
    rows: pd.DataFrame
    seconds: float
    compilations: _compiles.Compilations


class Session:
    """One controller structure on one scenario, explored by named values.

    Args:
        controller: a registered name or a :class:`ControllerSpec` (its options fixed).
        scenario: a preset of SPEC §7 (:meth:`replace` switches it without a
            re-trace).
        T, dt: horizon and sample time, s.
        seed: the response's ELM seed (``jax.random.key(seed)``).
        axis: the strip's axis, an :class:`Uncertain` with values or a range and ``num``,
            or a name (its default slider range, 9 values; default :data:`DEFAULT_AXIS`).
        seeds: ELM seeds per axis value in the strip (``0 .. seeds - 1``); 1 for a
            controller that draws no random features (its rollouts do not depend on it).
        **setting: ``integrator``, ``substeps``, ``disturbance_channel``,
            ``controller_knows_plant``, as :func:`ipcjax.build` takes them (the response
            and the strip both).
    """

    def __init__(
        self,
        controller: str | ControllerSpec = "elm-hnftsm",
        scenario: str = "nominal",
        *,
        T: float = 10.0,
        dt: float = 1e-3,
        seed: int = 0,
        axis: Uncertain | None = None,
        seeds: int = 4,
        **setting,
    ):
        self.spec = ControllerSpec.of(controller)
        axis = DEFAULT_AXIS if axis is None else axis
        unknown = sorted(set(setting) - set(SETTING_KEYS))
        if unknown:
            raise BadInput(
                f"explore: unknown keyword {unknown[0]!r}: allowed besides T, dt, seed, axis "
                f"and seeds are {', '.join(SETTING_KEYS)}"
            )
        self.setting = setting
        # Validates the scenario, T, dt and the setting once, here, with one-line messages.
        self.config, self.base = build(self.spec, scenario, T=T, dt=dt, record=True, **setting)
        if isinstance(axis, str):  # a name: its slider's range, 9 values
            value = float(space.get(self.base, axis))
            axis = dataclasses.replace(slider_range(axis, value, self.spec), num=9)
        if not isinstance(axis, Uncertain):
            raise BadInput(f"explore axis = {axis!r}: a parameter name or an Uncertain range")
        if axis.size is None:
            raise BadInput(f"explore axis {axis.name}: needs values, or low, high and num")
        space.info(axis.name, self.spec)  # a name this controller lacks fails here
        check_count("n_points", axis.size, f"explore axis {axis.name}: num")
        seeds = check_count("elm_seeds", seeds, "explore seeds")
        check_count("rollouts", axis.size * seeds, "explore axis values x seeds")
        seed = check_seed(seed, "explore seed")
        self.scenario, self.T, self.dt, self.seed = scenario, T, dt, seed
        # A controller that draws nothing from its key (no ELM) gives one rollout per
        # value whatever the seed: repeating it would count one rollout several times.
        self.axis, self.seeds = axis, seeds if self.spec.uses_key else 1
        self._seeds_asked = seeds  # for another controller (replace)
        grid = np.asarray(axis.grid(), float)
        self.points = pd.DataFrame(
            {
                axis.name: np.repeat(grid, self.seeds),
                "seed": np.tile(np.arange(self.seeds), grid.size),
            }
        )
        # The one rule of a batch evaluated on its own: the strip's numbers do not depend
        # on the number of devices, and one program serves every update.
        self.lanes = lanes_for(len(self.points), local_devices(None)[0].platform)

    def replace(self, *, controller=None, scenario: str | None = None) -> Session:
        """The same horizon, grid and seeds with another controller or scenario. Another
        scenario shares the compiled programs (the structure is unchanged); another
        controller compiles its own, once."""
        return Session(
            self.spec if controller is None else controller,
            self.scenario if scenario is None else scenario,
            T=self.T,
            dt=self.dt,
            seed=self.seed,
            axis=self.axis,
            seeds=self._seeds_asked,
            **self.setting,
        )

    def params(self, values: Mapping[str, float]):
        """The rollout's parameters with ``values`` set (checked: one line per bad value)."""
        return build(
            self.spec, self.scenario, T=self.T, dt=self.dt, values=_floats(values), **self.setting
        )[1]

    def response(self, values: Mapping[str, float], seed: int | None = None) -> Response:
        """The recorded rollout with ``values`` (the numbers ``ipcjax.simulate(controller,
        scenario, T=, dt=, values=values, record=True, seed=seed)`` gives)."""
        values = _floats(values)
        params = self.params(values)
        key = jax.random.key(self.seed if seed is None else seed)
        with _compiles.counting() as c:
            start = time.perf_counter()
            result = jax.block_until_ready(run_one(self.config, params, key))
            seconds = time.perf_counter() - start
        return Response(result, values, seconds, c)

    def strip(self, values: Mapping[str, float]) -> Strip:
        """The axis grid times the seeds with the other ``values`` fixed."""
        values = _floats(values)
        params = self.params(values)  # bad values fail here, with their own message
        axis = space.sets_of(self.axis.name)
        fixed = {n: v for n, v in values.items() if not space.sets_of(n) & axis}
        design = SweepDesign(
            controllers=(self.spec.name,),
            scenario=self.scenario,
            T=self.T,
            dt=self.dt,
            seeds=self.seeds,
            values=fixed,
            **self.setting,
        )
        with _compiles.counting() as c:
            start = time.perf_counter()
            rows = evaluate_points(design, self.spec, self.points, lanes=self.lanes)
            seconds = time.perf_counter() - start
        rows["controller"] = self.spec.name
        summary = summarize(rows, by=[self.axis.name]).sort_values(self.axis.name)
        current = float(space.get(params, self.axis.name))
        return Strip(self.axis.name, current, summary.reset_index(drop=True), rows, seconds, c)


def _floats(values: Mapping[str, float]) -> dict[str, float]:
    """Python floats: the traced leaves keep one type, so no value re-traces (an int
    slider value would otherwise be a new input type)."""
    out = {}
    for name, v in values.items():
        try:
            out[name] = float(v)
        except (TypeError, ValueError):
            raise BadInput(f"{name} = {v!r}: must be a number") from None
    return out
