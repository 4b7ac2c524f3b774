"""The setting of a rollout: what it is, apart from the numbers being varied.

A :class:`Setting` is the controller with its static options, the scenario preset, the
horizon and sample time, how the plant is integrated and what the controller is told
(SPEC §1-2, §7), the fixed values and the failure limits. It is the one place a
:class:`~ipcjax.sim.params.SimConfig` and a :class:`~ipcjax.sim.params.SimParams` are
made: :func:`ipcjax.build`, a sweep design, a reliability model, a tuning file, a
worst-case box and the explorer all describe their rollouts by these keys, with the same
names (the keywords of :func:`ipcjax.build`, the flags of ``ipcjax simulate``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

from ipcjax import space
from ipcjax.control.registry import ControllerSpec
from ipcjax.errors import BadInput
from ipcjax.model.failure import Limits
from ipcjax.model.plant import PlantParams
from ipcjax.model.scenarios import scenario as named_scenario
from ipcjax.sim.params import SimConfig, SimParams, n_steps_for

__all__ = ["Setting", "SETTING_KEYS"]

# How a rollout is integrated and what its controller knows: keys of every file that
# describes rollouts (designs, models, tuning files, boxes), beside T, dt and dtype.
SETTING_KEYS = ("integrator", "substeps", "disturbance_channel", "controller_knows_plant")


@dataclasses.dataclass(frozen=True)
class Setting:
    """What one rollout is, apart from the numbers varied (checked by :meth:`config`).

    Attributes:
        controller: the controller and its static options.
        T, dt: horizon and sample time, s (``T`` a whole number of samples).
        integrator: ``"rk4"`` or ``"euler"`` (SPEC §2).
        substeps: integration steps per control sample.
        disturbance_channel: ``"force"`` (SPEC §1) or ``"cart"`` (eq. 3 as printed).
        controller_knows_plant: give the controller the true (scaled) plant.
        dtype: ``"float64"`` or ``"float32"``.
        scenario: the preset of SPEC §7 the values modify.
        values: named values (``{"gains.k1": 12.0, "mass_scale": 2.0}``, :mod:`ipcjax.space`),
            set in order on top of the preset.
        gains: the controller's gains pytree (default: its Table 2 values).
        plant: the nominal plant (default: Table 1).
        theta_fail, x_fail: failure limits, rad and m (SPEC §2).
        allow_implausible: accept values outside a name's plausible range.
    """

    controller: ControllerSpec
    T: float = 10.0
    dt: float = 1e-3
    integrator: str = "rk4"
    substeps: int = 1
    disturbance_channel: str = "force"
    controller_knows_plant: bool = False
    dtype: str = "float64"
    scenario: str = "nominal"
    values: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    gains: Any = None
    plant: PlantParams | None = None
    theta_fail: float = 1.0
    x_fail: float = float("inf")
    allow_implausible: bool = False

    def config(
        self, *, record: bool = False, surrogates: bool = False, checkpoint: bool = False
    ) -> SimConfig:
        """The :class:`SimConfig` of these rollouts; ``record`` keeps the trajectory,
        ``surrogates`` adds the smooth surrogate metrics, ``checkpoint`` rematerialises
        each sample in reverse mode. One-line errors name the key and what is allowed."""
        if not isinstance(self.controller_knows_plant, bool):
            raise BadInput(
                f"controller_knows_plant = {self.controller_knows_plant!r}: must be true or false"
            )
        return SimConfig(
            controller=self.controller,
            n_steps=n_steps_for(self.T, self.dt),
            integrator=self.integrator,
            substeps=self.substeps,
            disturbance_channel=self.disturbance_channel,
            controller_knows_plant=self.controller_knows_plant,
            dtype=self.dtype,
            record=record,
            surrogates=surrogates,
            checkpoint=checkpoint,
        )

    def params(self, labels: Mapping[str, str] | None = None) -> SimParams:
        """The :class:`SimParams` of these rollouts: the gains (Table 2 unless given), the
        plant, the scenario preset, ``dt`` and the limits, then :attr:`values` by name;
        ``labels`` maps a name to what the user typed, for the messages."""
        with space.implausible_allowed(self.allow_implausible):
            params = SimParams(
                gains=self.gains if self.gains is not None else self.controller.entry.gains(),
                plant=self.plant if self.plant is not None else PlantParams(),
                scenario=named_scenario(self.scenario),
                dt=self.dt,
                limits=Limits(theta_fail=self.theta_fail, x_fail=self.x_fail),
            )
            return space.update(params, dict(self.values), labels)
