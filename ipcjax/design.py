"""Experiment designs for Monte Carlo sweeps: axes x controllers x ELM seeds (issue 3).

A :class:`SweepDesign` names axes over traced :class:`~ipcjax.scenarios.Scenario` numbers,
how to fill them (full grid, uniform random, Latin hypercube, Sobol; all seeded), the
controllers to compare and how many ELM seeds per point. :func:`rollout_table` expands it
into one row per rollout. Designs come from Python or from a TOML file
(:func:`load_design`); both are checked here, once, with messages naming the bad value.

Seeds: ELM controllers are run with seeds ``0 .. seeds-1`` at every point; controllers
without an ELM are deterministic, so they run once per point (seed 0).
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.stats import qmc

from ipcjax.controllers import COMPOSITIONS, CONTROLLERS, ELM_LAWS, ControllerSpec
from ipcjax.scenarios import SCENARIOS

__all__ = ["Axis", "SweepDesign", "AXES", "load_design", "design_from_dict", "rollout_table"]

# axis name -> (Scenario fields it sets, allowed range text, predicate)
AXES = {
    "mass_scale": (("cart_mass_scale", "pole_mass_scale"), "> 0", lambda v: v > 0),
    "cart_mass_scale": (("cart_mass_scale",), "> 0", lambda v: v > 0),
    "pole_mass_scale": (("pole_mass_scale",), "> 0", lambda v: v > 0),
    "shock_amplitude": (("shock_amplitude",), "finite (N)", lambda v: np.isfinite(v)),
    "shock_onset": (("shock_onset",), ">= 0 s", lambda v: v >= 0),
    "shock_duration": (("shock_duration",), ">= 0 s", lambda v: v >= 0),
    "periodic_amplitude": (("periodic_amplitude",), "finite (N)", lambda v: np.isfinite(v)),
    "periodic_frequency": (("periodic_frequency",), ">= 0 rad/s", lambda v: v >= 0),
    "theta0": (("theta0",), "finite (rad)", lambda v: np.isfinite(v)),
}
KINDS = ("grid", "random", "lhs", "sobol")


@dataclasses.dataclass(frozen=True)
class Axis:
    """One swept quantity: explicit ``values``, or a range ``[low, high]``.

    For a grid, a range needs ``num`` points (``log=True``: geometric spacing); random
    designs draw in ``[low, high]`` (uniformly, or log-uniformly with ``log=True``).
    """

    name: str
    low: float | None = None
    high: float | None = None
    num: int | None = None
    values: tuple[float, ...] | None = None
    log: bool = False

    def __post_init__(self):
        if self.name not in AXES:
            raise ValueError(f"axis {self.name!r}: unknown; must be one of {', '.join(AXES)}")
        _, allowed, ok = AXES[self.name]
        if self.values is not None:
            vals = np.asarray(self.values, float)
            if vals.size == 0:
                raise ValueError(f"axis {self.name}: values = []: must not be empty")
            object.__setattr__(self, "values", tuple(float(v) for v in vals))
            bad = [v for v in self.values if not ok(v)]
            if bad:
                raise ValueError(f"axis {self.name}: value {bad[0]:g}: must be {allowed}")
            return
        if self.low is None or self.high is None:
            raise ValueError(f"axis {self.name}: needs values = [...] or low and high")
        for end in ("low", "high"):
            v = float(getattr(self, end))
            if not ok(v):
                raise ValueError(f"axis {self.name}: {end} = {v:g}: must be {allowed}")
        if not self.high > self.low:
            raise ValueError(
                f"axis {self.name}: range [{self.low:g}, {self.high:g}] is empty "
                "or reversed: high must be > low"
            )
        if self.log and self.low <= 0:
            raise ValueError(f"axis {self.name}: log = true needs low > 0, got {self.low:g}")
        if self.num is not None and not (isinstance(self.num, int) and self.num >= 1):
            raise ValueError(f"axis {self.name}: num = {self.num!r}: must be an integer >= 1")

    def grid(self) -> np.ndarray:
        if self.values is not None:
            return np.asarray(self.values)
        if self.num is None:
            raise ValueError(f"axis {self.name}: a grid needs num (or values)")
        space = np.geomspace if self.log else np.linspace
        return space(self.low, self.high, self.num)

    def scale(self, unit: np.ndarray) -> np.ndarray:
        """Map samples in [0, 1) onto the axis."""
        if self.values is not None:
            idx = np.minimum((unit * len(self.values)).astype(int), len(self.values) - 1)
            return np.asarray(self.values)[idx]
        if self.log:
            return np.exp(np.log(self.low) + unit * (np.log(self.high) - np.log(self.low)))
        return self.low + unit * (self.high - self.low)


@dataclasses.dataclass(frozen=True)
class SweepDesign:
    """A full experiment.

    Attributes:
        axes: the swept quantities.
        controllers: controller names (SPEC §6).
        kind: ``grid`` (full factorial), ``random`` (uniform), ``lhs`` or ``sobol``.
        n_points: number of points for the random kinds (Sobol: a power of 2 is balanced).
        seeds: ELM seeds per point (>= 1).
        scenario: the preset the axes modify (SPEC §7).
        compositions, elm_laws: crossed with the controllers (ELM laws only for ELM ones).
        T, dt: horizon and sample time, s.
        design_seed: seed of the random designs.
    """

    axes: tuple[Axis, ...]
    controllers: tuple[str, ...] = tuple(CONTROLLERS)
    kind: str = "grid"
    n_points: int | None = None
    seeds: int = 16
    scenario: str = "nominal"
    compositions: tuple[str, ...] = ("hierarchical",)
    elm_laws: tuple[str, ...] = ("lyapunov",)
    T: float = 10.0
    dt: float = 1e-3
    design_seed: int = 0

    def __post_init__(self):
        object.__setattr__(self, "axes", tuple(self.axes))
        object.__setattr__(self, "controllers", tuple(self.controllers))
        object.__setattr__(self, "compositions", tuple(self.compositions))
        object.__setattr__(self, "elm_laws", tuple(self.elm_laws))
        if not self.axes:
            raise ValueError("axes: at least one axis is needed")
        names = [a.name for a in self.axes]
        if len(set(names)) != len(names):
            raise ValueError(f"axes = {names}: each axis may appear once")
        if "mass_scale" in names and {"cart_mass_scale", "pole_mass_scale"} & set(names):
            raise ValueError(
                "axes: mass_scale sets both masses; do not combine it with "
                "cart_mass_scale or pole_mass_scale"
            )
        if not self.controllers:
            raise ValueError("controllers = []: must name at least one controller")
        for c in self.controllers:
            if c not in CONTROLLERS:
                raise ValueError(f"controller = {c!r}: must be one of {', '.join(CONTROLLERS)}")
        for label, vals, allowed in (
            ("composition", self.compositions, COMPOSITIONS),
            ("elm_law", self.elm_laws, ELM_LAWS),
        ):
            if not vals:
                raise ValueError(f"{label}s = []: must not be empty")
            for v in vals:
                if v not in allowed:
                    raise ValueError(f"{label} = {v!r}: must be one of {', '.join(allowed)}")
        if self.kind not in KINDS:
            raise ValueError(f"design = {self.kind!r}: must be one of {', '.join(KINDS)}")
        if self.kind != "grid":
            if not (isinstance(self.n_points, int) and self.n_points >= 1):
                raise ValueError(
                    f"n_points = {self.n_points!r}: a {self.kind} design needs an integer >= 1"
                )
            for a in self.axes:
                if a.values is None and a.num is not None:
                    raise ValueError(
                        f"axis {a.name}: num applies to grids; a {self.kind} design uses n_points"
                    )
        else:
            for a in self.axes:
                a.grid()  # raises if a range has no num
        if not (isinstance(self.seeds, int) and self.seeds >= 1):
            raise ValueError(f"seeds = {self.seeds!r}: must be an integer >= 1")
        if self.scenario not in SCENARIOS:
            raise ValueError(f"scenario = {self.scenario!r}: must be one of {', '.join(SCENARIOS)}")
        if not (math.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"dt = {self.dt!r}: must be > 0 s")
        if not (math.isfinite(self.T) and self.T >= self.dt):
            raise ValueError(f"T = {self.T!r}: must be >= dt = {self.dt:g} s")

    def points(self) -> pd.DataFrame:
        """The design points, one column per axis."""
        names = [a.name for a in self.axes]
        if self.kind == "grid":
            grid = list(itertools.product(*(a.grid() for a in self.axes)))
            return pd.DataFrame(grid, columns=names)
        d = len(self.axes)
        if self.kind == "random":
            unit = np.random.default_rng(self.design_seed).random((self.n_points, d))
        elif self.kind == "lhs":
            unit = qmc.LatinHypercube(d=d, seed=self.design_seed).random(self.n_points)
        else:
            unit = qmc.Sobol(d=d, scramble=True, seed=self.design_seed).random(self.n_points)
        return pd.DataFrame({a.name: a.scale(unit[:, i]) for i, a in enumerate(self.axes)})

    def structures(self) -> list[ControllerSpec]:
        """Every controller structure in the design (one compilation each)."""
        out = []
        for name in self.controllers:
            for comp in self.compositions:
                laws = self.elm_laws if CONTROLLERS[name][1] else ("lyapunov",)
                out.extend(ControllerSpec(name, comp, law) for law in laws)
        return out

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["axes"] = [dataclasses.asdict(a) for a in self.axes]
        return d

    def fingerprint(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)


def rollout_table(design: SweepDesign) -> pd.DataFrame:
    """One row per rollout: ``rollout`` id, controller structure, ``seed``, axis values."""
    pts = design.points().reset_index(names="point")
    frames = []
    for spec in design.structures():
        seeds = np.arange(design.seeds if spec.uses_elm else 1)
        block = pts.merge(pd.DataFrame({"seed": seeds}), how="cross")
        block.insert(0, "elm_law", spec.elm_law if spec.uses_elm else "n/a")
        block.insert(0, "composition", spec.composition)
        block.insert(0, "controller", spec.name)
        frames.append(block)
    table = pd.concat(frames, ignore_index=True)
    table.insert(0, "rollout", np.arange(len(table)))
    return table


_TOP_KEYS = {
    "design",
    "controllers",
    "compositions",
    "elm_laws",
    "n_points",
    "seeds",
    "scenario",
    "T",
    "dt",
    "design_seed",
    "axes",
}
_AXIS_KEYS = {"low", "high", "num", "values", "log"}


def design_from_dict(raw: dict) -> SweepDesign:
    """A design from a parsed TOML/JSON mapping (see ``examples/mass_sweep.toml``)."""
    unknown = set(raw) - _TOP_KEYS
    if unknown:
        raise ValueError(
            f"unknown key {sorted(unknown)[0]!r}: allowed keys are {', '.join(sorted(_TOP_KEYS))}"
        )
    axes_raw = raw.get("axes")
    if not isinstance(axes_raw, dict) or not axes_raw:
        raise ValueError("axes: the config needs at least one [axes.NAME] table")
    axes = []
    for name, spec in axes_raw.items():
        if not isinstance(spec, dict):
            raise ValueError(f"axis {name}: must be a table with low/high/num or values")
        bad = set(spec) - _AXIS_KEYS
        if bad:
            raise ValueError(
                f"axis {name}: unknown key {sorted(bad)[0]!r}: allowed keys are "
                f"{', '.join(sorted(_AXIS_KEYS))}"
            )
        axes.append(
            Axis(name=name, **{k: tuple(v) if k == "values" else v for k, v in spec.items()})
        )
    kw = {k: v for k, v in raw.items() if k not in ("axes", "design")}
    for key in ("controllers", "compositions", "elm_laws"):
        if key in kw:
            if not isinstance(kw[key], list):
                raise ValueError(f"{key} = {kw[key]!r}: must be a list")
            kw[key] = tuple(kw[key])
    for key in ("T", "dt"):
        if key in kw:
            kw[key] = float(kw[key])
    return SweepDesign(axes=tuple(axes), kind=raw.get("design", "grid"), **kw)


def load_design(path: str | Path) -> SweepDesign:
    """Read and check a TOML design file."""
    path = Path(path)
    try:
        raw = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ValueError(f"config {str(path)!r}: no such file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"config {str(path)!r}: malformed TOML: {exc}") from None
    return design_from_dict(raw)
