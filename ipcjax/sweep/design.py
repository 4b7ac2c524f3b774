"""Experiment designs for Monte Carlo sweeps: axes x controllers x seeds.

A :class:`SweepDesign` names axes over any traced number of the parameter space
(:mod:`ipcjax.space`: ``mass_scale``, ``shock_amplitude``, ``gains.eta``, ``plant.L`` ...),
how to fill them (full grid, uniform random, Latin hypercube, Sobol; all seeded), fixed
values for other names, the controllers to compare (crossed with the values of their
static options: a composition, an ELM law, a plugin's own option) and how many seeds per
point. :func:`rollout_table` expands it into one row per rollout. Designs come from
Python or from a TOML file (:func:`load_design`); both are checked here, once, with
messages naming the key.

Seeds: controllers that draw from a PRNG key (the ELM ones) run seeds ``0 .. seeds-1`` at
every point; the others are deterministic, so they run once per point (seed 0).
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import warnings
from pathlib import Path
from typing import ClassVar

import numpy as np
import pandas as pd
from scipy.stats import qmc

from ipcjax import plugins, space
from ipcjax._toml import check_keys, read_toml
from ipcjax.control.registry import CONTROLLERS, ControllerSpec, entry
from ipcjax.counts import COUNTS, check_count
from ipcjax.errors import BadInput
from ipcjax.gainsfile import gain_name, gains_from_values, read_gains
from ipcjax.model.scenarios import SCENARIOS
from ipcjax.setting import SETTING_KEYS, Setting
from ipcjax.sim.params import MAX_SEED, SimConfig, n_steps_for
from ipcjax.uncertain import TABLE_KEYS, Uncertain, from_table, is_number

__all__ = [
    "Axis",
    "SweepDesign",
    "KINDS",
    "kinds",
    "register_design_kind",
    "load_design",
    "design_from_dict",
    "rollout_table",
    "option_columns",
    "flatten_tables",
]


def _random(n: int, d: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).random((n, d))


def _lhs(n: int, d: int, seed: int) -> np.ndarray:
    return qmc.LatinHypercube(d=d, seed=seed).random(n)


def _sobol(n: int, d: int, seed: int) -> np.ndarray:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # balance: see sobol_warning
        return qmc.Sobol(d=d, scramble=True, seed=seed).random(n)


# The sampled kinds: ``sample(n_points, d, design_seed)`` -> ``n_points`` points of the
# unit cube ``[0, 1)^d``, which each axis maps onto its range or distribution. A plugin
# adds one with register_design_kind; grid and zip are built from the axes themselves.
SAMPLERS = {"random": _random, "lhs": _lhs, "sobol": _sobol}
# Keys of a design that only the sampled kinds use: given to another kind, they would be
# ignored.
SAMPLED_KEYS = ("n_points", "design_seed")


def kinds() -> tuple[str, ...]:
    """Every design kind: ``grid``, ``zip`` and the sampled ones (:data:`SAMPLERS`)."""
    return ("grid", "zip", *SAMPLERS)


KINDS = kinds()  # the built-in kinds


def register_design_kind(name: str, sample) -> None:
    """Add a sampled design kind (``docs/extending.md``): ``design = "NAME"`` then draws
    ``n_points`` points of the unit cube with ``sample(n_points, d, design_seed)``, an
    array of shape ``(n_points, d)`` in ``[0, 1)``, checked at each draw."""
    if not (isinstance(name, str) and name) or name in kinds():
        raise BadInput(f"design kind {name!r}: must be a new, non-empty name")
    if not callable(sample):
        raise BadInput(f"design kind {name!r}: sample = {sample!r} must be callable")
    SAMPLERS[name] = sample


def check_kind(kind) -> str:
    """``kind`` if it is one of :func:`kinds`, else a one-line :class:`BadInput`."""
    if not isinstance(kind, str) or kind not in kinds():
        raise BadInput(f"design = {kind!r}: must be one of {', '.join(kinds())}")
    return kind


def _unit_points(kind: str, n: int, d: int, seed: int) -> np.ndarray:
    """The sampler's points, checked: a plugin's wrong shape or a value outside the unit
    cube is named as the kind's, not met later as a wrong table."""
    unit = np.asarray(SAMPLERS[kind](n, d, seed), float)
    if unit.shape != (n, d):
        raise BadInput(
            f"design kind {kind!r}: its sampler returned shape {unit.shape}, not ({n}, {d}) "
            "(n_points, axes)"
        )
    if not np.all((unit >= 0.0) & (unit < 1.0)):
        raise BadInput(f"design kind {kind!r}: its sampler returned points outside [0, 1)")
    return unit


def check_seed(key: str, value, last: int = MAX_SEED, why: str = "") -> int:
    """A seed: an integer in ``0 ... last`` (:data:`~ipcjax.sim.params.MAX_SEED`, 2^63 - 1,
    the range of ``--seed``). A float is refused even when whole (``1.0``): a seed names
    one random stream, and a float above 2^53 cannot even hold every integer."""
    if (
        isinstance(value, bool)
        or not isinstance(value, int | np.integer)
        or not (0 <= value <= last)
    ):
        whole = isinstance(value, float) and value.is_integer() and 0 <= value <= last
        hint = " (write it without a decimal point)" if whole else ""
        raise BadInput(f"{key} = {value!r}: must be an integer in 0 ... {last}{why}{hint}")
    return int(value)


class Axis(Uncertain):
    """One swept name: an :class:`~ipcjax.uncertain.Uncertain` -- explicit ``values``, a
    range ``[low, high]`` (a grid needs ``num`` points; ``log=True``: geometric spacing,
    log-uniform draws), or a distribution that random designs sample and a grid takes
    ``num`` quantiles of. Messages call it an axis."""

    ROLE: ClassVar[str] = "axis"

    def __post_init__(self):
        if isinstance(self.values, list | tuple):  # NumPy would take "1", [1, 2] and true
            bad = [v for v in self.values if not is_number(v)]
            if bad:
                raise BadInput(f"axis {self.name}: values: {bad[0]!r} is not a number")
        super().__post_init__()
        if self.values is not None:  # a set of values has no points to count, no spacing
            for key in ("num", "log"):
                if getattr(self, key) not in (None, False):
                    raise BadInput(
                        f"axis {self.name}: {key} with values = [...]: {key} applies to a "
                        "range (low, high); give one of them"
                    )
        if self.num is not None:
            object.__setattr__(
                self, "num", check_count("n_points", self.num, f"axis {self.name}: num")
            )


@dataclasses.dataclass(frozen=True)
class SweepDesign:
    """A full experiment.

    Attributes:
        axes: the swept names.
        controllers: controller names (SPEC §6, or any registered one).
        kind: ``grid`` (full factorial), ``zip`` (the axes' ``values`` side by side: point
            ``j`` takes every axis's ``j``-th value), ``random`` (uniform), ``lhs``, ``sobol``.
        n_points: number of points for the random kinds (Sobol: a power of 2 is balanced).
        seeds: seeds per point for controllers that draw from a key (>= 1).
        scenario: the preset the axes modify (SPEC §7).
        options: static options of the controllers, each crossed with the controllers
            that take it (``{"composition": ("hierarchical", "paper")}``; any option a
            registered controller declares, ``ipcjax params`` lists them); an option not
            given takes its default.
        T, dt: horizon and sample time, s.
        design_seed: seed of the random designs.
        values: fixed values of other names (``{"plant.L": 0.2}``), applied before the axes.
        gains: per controller, gains other than Table 2 (``{"elm-hnftsm": {"gains.k1":
            12.0}}``, as a gains file holds them: :mod:`ipcjax.gainsfile`).
        first_seed: seeds run are ``first_seed .. first_seed + seeds - 1`` (held-out
            evaluations use other seeds than training).
        dtype: ``"float64"`` (default) or ``"float32"`` (faster; metrics agree with
            float64 to the tolerances in the README's Precision section).
        surrogates: also compute the smooth surrogate metrics (columns
            ``soft_max_abs_theta`` ...; the worst-case search's Monte Carlo baseline ranks
            by them); off by default, a sweep's table holds SPEC §8's metrics.
        allow_implausible: accept values outside a name's plausible range (``ipcjax
            params`` lists them; a mass scale of 10^4 is refused unless this is on), as
            long as they are inside its allowed range.
        integrator, substeps, disturbance_channel, controller_knows_plant: how every
            rollout is integrated and what its controller is told, as the keywords of
            :func:`ipcjax.build` and the flags of ``ipcjax simulate`` (SPEC §1-2;
            :class:`~ipcjax.sim.params.SimConfig`).
    """

    axes: tuple[Axis, ...] = ()
    controllers: tuple[str, ...] = CONTROLLERS
    kind: str = "grid"
    n_points: int | None = None
    seeds: int = 16
    scenario: str = "nominal"
    options: dict = dataclasses.field(default_factory=dict)
    T: float = 10.0
    dt: float = 1e-3
    design_seed: int = 0
    values: dict = dataclasses.field(default_factory=dict)
    gains: dict = dataclasses.field(default_factory=dict)
    first_seed: int = 0
    dtype: str = "float64"
    surrogates: bool = False
    allow_implausible: bool = False
    integrator: str = "rk4"
    substeps: int = 1
    disturbance_channel: str = "force"
    controller_knows_plant: bool = False

    def __post_init__(self):
        check_kind(self.kind)  # first: the checks below depend on it
        for key in ("surrogates", "allow_implausible"):  # controller_knows_plant: Setting
            if not isinstance(getattr(self, key), bool):
                raise BadInput(f"{key} = {getattr(self, key)!r}: must be true or false")
        for name in ("axes", "controllers"):
            object.__setattr__(self, name, tuple(getattr(self, name)))
        if not isinstance(self.options, dict):
            raise BadInput(f"options = {self.options!r}: must be a table of option = [values]")
        object.__setattr__(
            self,
            "options",
            {k: tuple(v) if isinstance(v, list | tuple) else (v,) for k, v in self.options.items()},
        )
        object.__setattr__(self, "values", {k: float(v) for k, v in dict(self.values).items()})
        gains = {}
        for c, vals in dict(self.gains).items():
            if c not in self.controllers:
                raise BadInput(f"gains for {c}: {c} is not among the controllers")
            gains_from_values(c, vals, f"gains of {c}: ")
            gains[c] = {gain_name(k): float(v) for k, v in vals.items()}
        object.__setattr__(self, "gains", gains)
        if not self.axes and self.kind != "grid":
            raise BadInput(
                f"design = {self.kind!r} needs at least one axis (a design without axes is "
                "one point, the scenario with its fixed values: kind grid)"
            )
        names = [a.name for a in self.axes]
        if len(set(names)) != len(names):
            raise BadInput(f"axes = {names}: each axis may appear once")
        both = set(names) & set(self.values)
        if both:
            raise BadInput(f"{sorted(both)[0]} is both an axis and a fixed value: use one")
        if "dt" in names or "dt" in self.values:  # n_steps = T / dt is one per sweep
            raise BadInput(
                "dt: the sample time is the design's own dt key (it fixes the number of "
                "samples T/dt, one per sweep), not an axis or a set value; run one sweep per dt"
            )
        space.check_distinct(names + list(self.values))
        with space.implausible_allowed(self.allow_implausible):
            for a in self.axes:  # the ends (or values) of each axis: every row lies within
                ends = a.values if a.values is not None else (a.low, a.high) if a.bounded else ()
                space.info(a.name).check(np.asarray(ends, float), f"axis {a.name}")
            for name, value in self.values.items():
                space.info(name).check(value, f"set {name}")
        if not self.controllers:
            raise BadInput("controllers = []: must name at least one controller")
        for c in self.controllers:
            entry(c)  # raises for an unknown name
        for option, vals in self.options.items():
            owners = [c for c in self.controllers if option in entry(c).options]
            if not owners:
                raise BadInput(
                    f"options.{option}: none of the controllers ({', '.join(self.controllers)}) "
                    "takes it; ipcjax params lists each controller's options"
                )
            if not vals:
                raise BadInput(f"options.{option} = []: must not be empty")
            if len(set(vals)) != len(vals):
                raise BadInput(f"options.{option} = {list(vals)}: each value may appear once")
            for c in owners:
                for v in vals:
                    entry(c).options[option].validate(f"options.{option} ({c})", v)
        if self.kind == "zip":
            lengths = {a.name: len(a.values) for a in self.axes if a.values is not None}
            if len(lengths) != len(self.axes) or len(set(lengths.values())) != 1:
                raise BadInput(
                    "design = 'zip': every axis needs values = [...] of one common length "
                    f"(got {lengths or 'ranges'})"
                )
        elif self.kind != "grid":
            if self.n_points is None:
                raise BadInput(f"n_points: a {self.kind} design needs the number of its points")
            object.__setattr__(self, "n_points", check_count("n_points", self.n_points))
            for a in self.axes:
                if a.values is None and a.num is not None:
                    raise BadInput(
                        f"axis {a.name}: num applies to grids; a {self.kind} design uses n_points"
                    )
        else:
            for a in self.axes:  # from the counts: a grid of 10^9 points is never built here
                if a.size is None:
                    raise BadInput(f"axis {a.name}: a grid needs num (or values)")
            check_count(
                "n_points",
                math.prod(a.size for a in self.axes),
                "grid points (the product of the axis sizes "
                f"{' x '.join(str(a.size) for a in self.axes) or '1'})",
            )
        seeds = COUNTS["elm_seeds"]
        if isinstance(self.seeds, bool) or not isinstance(self.seeds, int) or self.seeds < 1:
            raise BadInput(
                f"seeds = {self.seeds!r}: must be an integer >= 1, at most "
                f"{seeds.maximum:,} ({seeds.why})"
            )
        check_count("elm_seeds", self.seeds, "seeds")
        object.__setattr__(self, "design_seed", check_seed("design_seed", self.design_seed))
        last = MAX_SEED - (self.seeds - 1)  # the seeds run are first_seed ... + seeds - 1
        object.__setattr__(
            self,
            "first_seed",
            check_seed(
                "first_seed",
                self.first_seed,
                last,
                " (the seeds first_seed ... first_seed + seeds - 1 must be <= 2^63 - 1)",
            ),
        )
        if self.scenario not in SCENARIOS:
            raise BadInput(f"scenario = {self.scenario!r}: must be one of {', '.join(SCENARIOS)}")
        if self.dtype not in ("float64", "float32"):
            raise BadInput(f"dtype = {self.dtype!r}: must be one of float64, float32")
        if not (math.isfinite(self.dt) and self.dt > 0):
            raise BadInput(f"dt = {self.dt!r}: must be > 0 s")
        if not (math.isfinite(self.T) and self.T >= self.dt):
            raise BadInput(f"T = {self.T!r}: must be >= dt = {self.dt:g} s")
        _ = self.n_steps  # dt within its (plausible) range, T a whole number of samples
        for spec in self.structures():
            for n in names + list(self.values):
                space.info(n, spec)  # raises if this controller has no such name
            self.sim_config(spec)  # integrator, substeps (and their work), channel, dtype
        check_count("rollouts", self.n_rollouts())  # from the counts, before any row exists

    @property
    def n_steps(self) -> int:
        """Samples per rollout, ``T / dt`` (:func:`ipcjax.sim.params.n_steps_for`), with
        ``dt`` checked against its plausible range unless ``allow_implausible``."""
        with space.implausible_allowed(self.allow_implausible):
            return n_steps_for(self.T, self.dt)

    def n_design_points(self) -> int:
        """Rows of :meth:`points`, counted without drawing them."""
        if self.kind == "grid":
            return math.prod(a.size or 0 for a in self.axes)
        if self.kind == "zip":
            return self.axes[0].size
        return self.n_points

    def rollouts_per_structure(self) -> list[int]:
        """Rollouts of each of :meth:`structures` (its seeds, if it draws any, per point)."""
        n = self.n_design_points()
        return [n * (self.seeds if s.uses_key else 1) for s in self.structures()]

    def n_rollouts(self) -> int:
        """Rows of :func:`rollout_table`, counted without building it (a 10^9-row design
        is refused in milliseconds, not after minutes and gigabytes)."""
        return sum(self.rollouts_per_structure())

    def points(self) -> pd.DataFrame:
        """The design points, one column per axis."""
        names = [a.name for a in self.axes]
        if self.kind == "grid":  # itertools.product's order (the last axis fastest) in
            # NumPy: 8 bytes per value, not a Python tuple per point
            grids = [np.asarray(a.grid(), float) for a in self.axes]
            n = math.prod(len(g) for g in grids)
            cols, inner = {}, n
            for name, g in zip(names, grids, strict=True):
                inner //= len(g)
                cols[name] = np.tile(np.repeat(g, inner), n // (len(g) * inner))
            return pd.DataFrame(cols, index=pd.RangeIndex(n))
        if self.kind == "zip":
            return pd.DataFrame({a.name: np.asarray(a.values) for a in self.axes})
        unit = _unit_points(self.kind, self.n_points, len(self.axes), self.design_seed)
        return pd.DataFrame({a.name: a.from_unit(unit[:, i]) for i, a in enumerate(self.axes)})

    def structures(self) -> list[ControllerSpec]:
        """Every controller structure in the design (one compilation each)."""
        out = []
        for name in self.controllers:
            takes = entry(name).options
            crossed = [
                [(option, v) for v in vals]
                for option, vals in self.options.items()
                if option in takes
            ]
            for combo in itertools.product(*crossed):
                out.append(ControllerSpec(name, **dict(combo)))
        return out

    def sim_config(
        self, spec: ControllerSpec, *, surrogates: bool | None = None, checkpoint: bool = False
    ) -> SimConfig:
        """The static structure of this design's rollouts of ``spec``: horizon, ``dtype``,
        integrator, substeps, disturbance channel, what the controller knows, the surrogate
        metrics if the design asks (or ``surrogates``: the gradient modes always do), and
        ``checkpoint`` per sample for reverse-mode gradients. Every analysis that builds
        rollouts of a design takes its structure from here, so a float32 design is
        float32 everywhere and an Euler design is Euler everywhere."""
        return self.setting(spec).config(
            surrogates=self.surrogates if surrogates is None else surrogates,
            checkpoint=checkpoint,
        )

    def setting(self, spec: ControllerSpec) -> Setting:
        """The :class:`~ipcjax.setting.Setting` of this design's rollouts of ``spec``: its
        scenario, horizon, ``dt``, structure keys, ``dtype``, fixed values and the gains it
        gives ``spec``'s controller (after the fixed values)."""
        return Setting(
            spec,
            T=self.T,
            dt=self.dt,
            **{key: getattr(self, key) for key in SETTING_KEYS},
            dtype=self.dtype,
            scenario=self.scenario,
            values={**self.values, **self.gains.get(spec.name, {})},
            allow_implausible=self.allow_implausible,
        )

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["axes"] = [a.as_dict() for a in self.axes]
        return d

    def fingerprint(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)


def option_columns(structures) -> list[str]:
    """The option columns of a rollout table: every option any of the structures takes."""
    cols: list[str] = []
    for spec in structures:
        for key, _ in spec.options:
            if key not in cols:
                cols.append(key)
    return cols


def rollout_table(design: SweepDesign) -> pd.DataFrame:
    """One row per rollout: ``rollout`` id, controller and its options (empty where a
    controller does not take one), design ``point``, axis values, ``seed``."""
    pts = design.points().reset_index(names="point")
    structures = design.structures()
    options = option_columns(structures)
    frames = []
    for spec in structures:
        first = design.first_seed
        # int64 throughout: first + seeds may pass 2^63 - 1 (numpy's arange would go float)
        seeds = np.int64(first) + np.arange(design.seeds if spec.uses_key else 1, dtype=np.int64)
        block = pts.merge(pd.DataFrame({"seed": seeds}), how="cross")
        taken = spec.option_dict()
        for i, key in enumerate(options):
            block.insert(i, key, pd.Series([taken.get(key)] * len(block), dtype=object))
        block.insert(0, "controller", spec.name)
        frames.append(block)
    table = pd.concat(frames, ignore_index=True)
    for key in options:  # integer options (n_hidden) as nullable integers
        vals = table[key].dropna()
        if len(vals) and all(isinstance(v, int) for v in vals):
            table[key] = table[key].astype("Int64")
    table.insert(0, "rollout", np.arange(len(table)))
    return table


def sobol_warning(design: SweepDesign) -> str | None:
    """Our words for SciPy's balance warning, or ``None``."""
    n = design.n_points
    if design.kind == "sobol" and n is not None and n & (n - 1):
        return f"Sobol: n_points = {n} is not a power of 2; balance is lost"
    return None


_TOP_KEYS = {
    "design",
    "controllers",
    "options",
    "plugins",
    "n_points",
    "seeds",
    "scenario",
    "T",
    "dt",
    "design_seed",
    "axes",
    "set",
    "gains",
    "first_seed",
    "dtype",
    "surrogates",
    "allow_implausible",
    *SETTING_KEYS,
}
_AXIS_KEYS = set(TABLE_KEYS)


def flatten_tables(table: dict, is_leaf, where: str, prefix: str = "") -> dict:
    """``{"gains": {"k1": x}}`` -> ``{"gains.k1": x}`` (TOML's ``[axes.gains.k1]``)."""
    out = {}
    for key, value in table.items():
        name = f"{prefix}{key}"
        if is_leaf(value):
            inner = {name: value}
        elif isinstance(value, dict) and value:
            inner = flatten_tables(value, is_leaf, where, name + ".")
        else:
            what = "a number" if where == "set" else "a table with low/high/num or values"
            raise BadInput(f"{where} {name}: must be {what}")
        for n in inner:  # ["gains.k1"] and [gains.k1] are two TOML keys, one name
            if n in out:
                raise BadInput(
                    f'{where} {n} is given twice (a quoted key "{n}" and nested tables '
                    "name the same parameter): give it once"
                )
        out.update(inner)
    return out


def _gains_files(raw, base: Path | None) -> dict:
    """``gains = "FILE"`` or ``["A.json", "B.json"]``: paths relative to the design file."""
    files = raw if isinstance(raw, list) else [raw]
    out = {}
    for f in files:
        if not isinstance(f, str):
            raise BadInput(f"gains = {raw!r}: must be a gains file name or a list of them")
        path = Path(f) if base is None or Path(f).is_absolute() else base / f
        controller, values = read_gains(path)
        if controller in out:
            raise BadInput(f"gains = {raw!r}: two files for {controller}")
        out[controller] = values
    return out


def design_from_dict(raw: dict, base: Path | None = None) -> SweepDesign:
    """A design from a parsed TOML/JSON mapping (see ``examples/mass_sweep.toml``);
    ``base`` is the folder relative gains-file paths start from."""
    if set(raw) - _TOP_KEYS:  # the other TOML files of examples/: say which command reads them
        if {"inputs", "limit"} & set(raw):
            hint = "this is a reliability model: ipcjax reliability FILE"
        elif all(isinstance(v, dict) and v and set(v) <= _AXIS_KEYS for v in raw.values()):
            hint = "this is a box of parameter ranges: ipcjax worst-case --box FILE"
        else:
            hint = "a controller's options go in an [options] table: NAME = [values]"
        check_keys(raw, _TOP_KEYS, hint=hint)
    if "plugins" in raw:  # first: the kind, controllers and options below may be theirs
        plugins.load_all(raw["plugins"], beside=base)
    kind = check_kind(raw.get("design", "grid"))  # next: which other keys apply depends on it
    for key in SAMPLED_KEYS:
        if key in raw and kind not in SAMPLERS:
            raise BadInput(
                f"{key} = {raw[key]!r}: design = {kind!r} does not use it (only "
                f"{', '.join(SAMPLERS)} designs take {key}); remove it or change the design"
            )
    axes_raw = raw.get("axes", {})  # none: one point, the scenario with its fixed values
    if not isinstance(axes_raw, dict):
        raise BadInput("axes: must be [axes.NAME] tables")
    flat = flatten_tables(
        axes_raw, lambda v: isinstance(v, dict) and bool(set(v) & _AXIS_KEYS), "axis"
    )
    axes = [from_table(name, spec, "axis", cls=Axis) for name, spec in flat.items()]
    fixed = raw.get("set", {})
    if not isinstance(fixed, dict):
        raise BadInput(f"set = {fixed!r}: must be a table of NAME = VALUE")
    fixed = flatten_tables(fixed, lambda v: not isinstance(v, dict), "set")
    for name, value in fixed.items():
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise BadInput(f"set {name} = {value!r}: must be a number")
        decl = space.info(name)
        if not decl.range.contains(value):
            raise BadInput(f"set {name} = {value:g}: must be {decl.allowed}")
    kw = {k: v for k, v in raw.items() if k not in ("axes", "design", "set", "gains", "plugins")}
    if "gains" in raw:
        kw["gains"] = _gains_files(raw["gains"], base)
    if "controllers" in kw:
        if not isinstance(kw["controllers"], list):
            raise BadInput(f"controllers = {kw['controllers']!r}: must be a list")
        kw["controllers"] = tuple(kw["controllers"])
    if "options" in kw and not isinstance(kw["options"], dict):
        raise BadInput(f"options = {kw['options']!r}: must be a table, [options] NAME = [values]")
    for key in ("T", "dt"):
        if key in kw:
            if isinstance(kw[key], bool) or not isinstance(kw[key], int | float):
                raise BadInput(f"{key} = {kw[key]!r}: must be a number (s)")
            kw[key] = float(kw[key])
    return SweepDesign(axes=tuple(axes), kind=kind, values=fixed, **kw)


def load_design(path: str | Path) -> SweepDesign:
    """Read and check a TOML design file."""
    path = Path(path)
    raw = read_toml(path, f"config {str(path)!r}")
    if not raw:  # every key has a default, but an empty file is a mistake, not a design
        raise BadInput(
            f"config {str(path)!r}: empty; a design names its controllers or axes "
            "(examples/mass_sweep.toml is one)"
        )
    return design_from_dict(raw, path.parent)
