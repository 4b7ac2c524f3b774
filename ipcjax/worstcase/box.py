"""A box of named parameters to search: each one uniform between its bounds, in its value
or its logarithm.

A box file (TOML) has one table per name, with ``low``, ``high`` and optionally
``log = true``; dotted names may be quoted (``["gains.k1"]``) or nested
(``[gains.k1]``)::

    [mass_scale]
    low = 0.25
    high = 4.0
    log = true

    [shock_amplitude]
    low = 0.0
    high = 10.0
"""

from __future__ import annotations

import dataclasses
import itertools
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pandas as pd

from ipcjax import plugins, space
from ipcjax._toml import read_toml
from ipcjax.errors import BadInput
from ipcjax.sensitivity.inputs import Input
from ipcjax.setting import SETTING_KEYS
from ipcjax.sweep.design import flatten_tables
from ipcjax.uncertain import Uncertain, from_table

__all__ = ["Box", "load_box", "box_from_dict", "PAPER_BOX"]


@dataclasses.dataclass(frozen=True)
class Box:
    """Named dimensions (:class:`~ipcjax.uncertain.Uncertain` ranges); the unit cube
    ``[0, 1]^d`` maps onto them. ``setting`` holds a box file's ``integrator``,
    ``substeps``, ``disturbance_channel`` and ``controller_knows_plant`` (the searched
    rollouts' structure; the command line's flags win over it)."""

    dims: tuple[Uncertain, ...]
    setting: dict = dataclasses.field(default_factory=dict, hash=False)

    def __post_init__(self):
        object.__setattr__(self, "dims", tuple(self.dims))
        unknown = sorted(set(self.setting) - set(SETTING_KEYS))
        if unknown:
            raise BadInput(f"box: {unknown[0]!r} is not a setting ({', '.join(SETTING_KEYS)})")
        if not self.dims:
            raise BadInput("box: name at least one parameter with low and high")
        for d in self.dims:
            if not (isinstance(d, Uncertain) and d.bounded and d.dist is None):
                raise BadInput(f"box: {d!r}: each dimension is a range, low and high")
        names = [d.name for d in self.dims]
        if len(set(names)) != len(names):
            raise BadInput(f"box: {names}: each name may appear once")
        for d in self.dims:
            decl = space.info(d.name)  # unknown names fail here, with a hint
            for end in ("low", "high"):
                v = getattr(d, end)
                if not (decl.range.contains(v) or v == decl.range.low):
                    raise BadInput(f"box {d.name}: {end} = {v:g}: must be {decl.allowed}")
                decl.check_plausible(v, f"box {d.name}: {end}")

    @property
    def names(self) -> list[str]:
        return [d.name for d in self.dims]

    def corners(self) -> pd.DataFrame:
        """The ``2^d`` corners (for ``d > 12``, the two ends of each dimension with the
        others at their low end): where a box's validity is decided, since every check
        (ranges, the initial state inside the failure limits) is one of bounds."""
        ends = [(d.low, d.high) for d in self.dims]
        if len(ends) <= 12:
            return pd.DataFrame(list(itertools.product(*ends)), columns=self.names)
        rows = [[lo for lo, _ in ends]]
        for k, (_, hi) in enumerate(ends):
            rows.append([hi if j == k else lo for j, (lo, _) in enumerate(ends)])
        return pd.DataFrame(rows, columns=self.names)

    def check(self, controller, base=None, label: str = "box corner") -> None:
        """Every name must be a parameter of ``controller`` (its gains differ); with a
        ``base`` design, every corner must make a valid rollout of it (checked before any
        work, not on a random sample inside)."""
        for n in self.names:
            space.info(n, controller)
        if base is not None:
            from ipcjax.sweep.population import check_points

            check_points(base, controller, self.corners(), label=label)

    def from_unit(self, u: np.ndarray) -> pd.DataFrame:
        """Values for points ``u`` (shape ``(n, d)``) of the unit cube."""
        u = np.atleast_2d(u)
        return pd.DataFrame({d.name: d.from_unit(u[:, k]) for k, d in enumerate(self.dims)})

    def to_unit(self, values: pd.DataFrame) -> np.ndarray:
        return np.stack([d.to_unit(values[d.name].to_numpy(float)) for d in self.dims], axis=1)

    def from_theta(self, theta):
        """Values (traced-safe) for unconstrained ``theta`` (shape ``(d,)``): a sigmoid onto
        each range, so every point is inside the box."""
        out = {}
        for k, d in enumerate(self.dims):
            lo, hi = d.z_range
            z = lo + (hi - lo) / (1.0 + jnp.exp(-theta[k]))
            out[d.name] = jnp.exp(z) if d.log else z
        return out

    @staticmethod
    def to_theta(u: np.ndarray) -> np.ndarray:
        """``theta`` of unit-cube points (kept off the faces, where theta is infinite)."""
        u = np.clip(u, 1e-3, 1 - 1e-3)
        return np.log(u / (1 - u))


def box_from_dict(raw: dict, where: str = "box") -> Box:
    """A box from parsed TOML: one ``{low, high[, log]}`` table per name."""
    if not isinstance(raw, dict) or not raw:
        raise BadInput(f"{where}: empty; give one [NAME] table with low and high per parameter")

    def is_leaf(v):  # a parameter's table, or a value where a table belongs
        return not isinstance(v, dict) or bool({"low", "high"} & set(v))

    dims = []
    for name, spec in flatten_tables(raw, is_leaf, where).items():
        if not isinstance(spec, dict):
            raise BadInput(f"{where} {name} = {spec!r}: must be a table with low and high")
        if not {"low", "high"} <= set(spec):
            missing = sorted({"low", "high"} - set(spec))[0]
            raise BadInput(f"{where} {name}: needs {missing} (a table with low and high)")
        dims.append(from_table(name, spec, where, keys=("low", "high", "log"), cls=Input))
    try:
        return Box(tuple(dims))
    except ValueError as exc:
        raise BadInput(f"{where}: {exc}" if not str(exc).startswith(where) else str(exc)) from None


def load_box(path: str | Path) -> Box:
    """Read and check a box file."""
    path = Path(path)
    where = f"box {str(path)!r}"
    raw = read_toml(path, where)
    if "plugins" in raw:  # a box names parameters, a plugin's gains among them
        plugins.load_all(raw.pop("plugins"), beside=path.parent)
    setting = {k: raw.pop(k) for k in SETTING_KEYS if k in raw}
    return dataclasses.replace(box_from_dict(raw, where), setting=setting)


# The paper's uncertainty set, widened as users ask: masses x0.25-x4 (the paper: up to
# 300 %), a shock of up to 10 N (the paper: 7 N) at any time, a sinusoid of up to 2 N (the
# paper: 1 N) and 0.5-6 rad/s, an initial angle within 0.1 rad (the paper: -0.05).
PAPER_BOX = Box(
    (
        Input("mass_scale", 0.25, 4.0, log=True),
        Input("shock_amplitude", 0.0, 10.0),
        Input("shock_onset", 1.0, 8.0),
        Input("shock_duration", 0.2, 1.5),
        Input("periodic_amplitude", 0.0, 2.0),
        Input("periodic_frequency", 0.5, 6.0, log=True),
        Input("theta0", -0.1, 0.1),
    )
)
