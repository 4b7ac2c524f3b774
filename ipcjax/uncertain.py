"""One uncertain parameter: a named number of the parameter space and what it may be.

An :class:`Uncertain` is a name (``mass_scale``, ``gains.k1``, ``plant.L`` ...; see
:mod:`ipcjax.space`) and one of

- ``values``: a finite set (a sweep axis of listed values);
- a range ``[low, high]``, linear or logarithmic (``log=True``: declared, never guessed
  from the name), with ``num`` points for a grid;
- a distribution ``dist``: ``"uniform"`` or ``"loguniform"`` on ``[low, high]``,
  ``"normal"`` (``mu``, ``sigma``), ``"lognormal"`` (``log(value) ~ Normal(mu, sigma)``),
  ``"truncnormal"`` (``mu``, ``sigma``, cut to ``[low, high]``).

Each maps to the unit cube (:meth:`Uncertain.from_unit` / :meth:`Uncertain.to_unit`: a
range uniformly, in its value or its log; a distribution by its CDF, so a uniform sample
of the cube is a sample of the distribution) and to standard-normal space
(:meth:`Uncertain.from_normal` / :meth:`Uncertain.to_normal`, the coordinates of
reliability methods). Sweep axes, sensitivity inputs, worst-case boxes and boundaries all
use this one type; TOML has one table per name (:func:`from_table`)::

    [mass_scale]          # a range, uniform in log(value)
    low = 0.25
    high = 4.0
    log = true

    [shock_amplitude]     # a distribution
    dist = "normal"
    mu = 0.0
    sigma = 2.0
"""

from __future__ import annotations

import dataclasses
import math
from typing import ClassVar

import jax
import jax.numpy as jnp
import jax.scipy.special as jsp
import numpy as np
from scipy import special, stats

from ipcjax import space
from ipcjax._toml import check_keys
from ipcjax.errors import BadInput

__all__ = ["Uncertain", "DISTRIBUTIONS", "TABLE_KEYS", "from_table", "is_number"]

DISTRIBUTIONS = ("uniform", "loguniform", "normal", "lognormal", "truncnormal")
TABLE_KEYS = ("low", "high", "num", "values", "log", "dist", "mu", "sigma")
# which keys each distribution takes (besides dist itself)
_DIST_KEYS = {
    "uniform": {"low", "high"},
    "loguniform": {"low", "high"},
    "normal": {"mu", "sigma"},
    "lognormal": {"mu", "sigma"},
    "truncnormal": {"mu", "sigma", "low", "high"},
}


def is_number(v) -> bool:
    """A real number of TOML or numpy (a bool is not one)."""
    return isinstance(v, int | float | np.floating | np.integer) and not isinstance(v, bool)


@dataclasses.dataclass(frozen=True)
class Uncertain:
    """A named number and its values, range or distribution (module docstring).

    Attributes:
        name: a name of the parameter space.
        low, high: the range (or a distribution's support bounds).
        num: grid points along a range (designs of kind ``grid``).
        values: a finite set of values instead of a range.
        log: the range is logarithmic (grids geometric, samples uniform in ``log``).
        dist: a distribution, one of :data:`DISTRIBUTIONS` (``None``: the range or values).
        mu, sigma: the normal's (of ``log(value)`` for ``lognormal``) mean and deviation.
    """

    name: str
    low: float | None = None
    high: float | None = None
    num: int | None = None
    values: tuple[float, ...] | None = None
    log: bool = False
    dist: str | None = None
    mu: float | None = None
    sigma: float | None = None

    # what messages call it: a sweep axis, a sensitivity input ... (the same type)
    ROLE: ClassVar[str] = ""
    # whether low and high may sit on an open end of the name's allowed range (a tuning
    # bound: its map approaches the end and never reaches it)
    ENDS_ALLOWED: ClassVar[bool] = False

    @property
    def _where(self) -> str:
        return f"{self.ROLE} {self.name}".strip()

    def __post_init__(self):
        where = self._where
        try:
            decl = space.info(self.name)
        except ValueError as exc:
            why = str(exc).split(": ", 1)[-1]
            raise BadInput(f"{self.ROLE} {self.name!r}: {why}".strip()) from None
        if not isinstance(self.log, bool):
            raise BadInput(f"{where}: log = {self.log!r}: must be true or false")
        if self.dist is not None:
            self._check_distribution(decl)
        elif self.values is not None:
            vals = np.asarray(self.values, float)
            if vals.size == 0:
                raise BadInput(f"{where}: values = []: must not be empty")
            object.__setattr__(self, "values", tuple(float(v) for v in vals.ravel()))
            bad = [v for v in self.values if not decl.range.contains(v)]
            if bad:
                raise BadInput(f"{where}: value {bad[0]:g}: must be {decl.allowed}")
            for key in ("low", "high", "mu", "sigma"):
                if getattr(self, key) is not None:
                    raise BadInput(f"{where}: {key} with values = [...]: give one of them")
        else:
            if self.low is None or self.high is None:
                raise BadInput(f"{where}: needs values = [...], low and high, or dist")
            self._check_range(decl)
        if self.num is not None and not (
            isinstance(self.num, int) and not isinstance(self.num, bool) and self.num >= 1
        ):
            raise BadInput(f"{where}: num = {self.num!r}: must be an integer >= 1")

    def _check_range(self, decl) -> None:
        where = self._where
        for end in ("low", "high"):
            v = getattr(self, end)
            if not is_number(v):
                raise BadInput(f"{where}: {end} = {v!r}: must be a number")
            on_end = self.ENDS_ALLOWED and float(v) in (decl.range.low, decl.range.high)
            if not (decl.range.contains(float(v)) or on_end):
                raise BadInput(f"{where}: {end} = {float(v):g}: must be {decl.allowed}")
            object.__setattr__(self, end, float(v))
        if not self.high > self.low:
            raise BadInput(
                f"{where}: range [{self.low:g}, {self.high:g}] is empty or reversed: high "
                "must be > low"
            )
        if self.log and self.low <= 0:
            raise BadInput(f"{where}: log = true needs low > 0, got {self.low:g}")

    def _check_distribution(self, decl) -> None:
        where, d = self._where, self.dist
        if d not in DISTRIBUTIONS:
            raise BadInput(f"{where}: dist = {d!r}: must be one of {', '.join(DISTRIBUTIONS)}")
        given = {k for k in ("low", "high", "mu", "sigma") if getattr(self, k) is not None}
        need = _DIST_KEYS[d]
        if given != need or self.values is not None:
            extra = sorted(given - need) or (["values"] if self.values is not None else [])
            missing = sorted(need - given)
            what = f"needs {', '.join(missing)}" if missing else f"does not take {extra[0]}"
            raise BadInput(f"{where}: dist = {d!r} {what} (it takes {', '.join(sorted(need))})")
        if d in ("uniform", "loguniform"):
            object.__setattr__(self, "log", d == "loguniform")
            self._check_range(decl)
            return
        for key in ("mu", "sigma"):
            if not (is_number(getattr(self, key)) and math.isfinite(getattr(self, key))):
                raise BadInput(f"{where}: {key} = {getattr(self, key)!r}: must be a finite number")
            object.__setattr__(self, key, float(getattr(self, key)))
        if not self.sigma > 0:
            raise BadInput(f"{where}: sigma = {self.sigma:g}: must be > 0")
        if d == "lognormal":
            lo, hi = self.central(0.999)
            if not (0 < lo and hi < math.inf):
                raise BadInput(
                    f"{where}: dist = 'lognormal' with mu = {self.mu:g}, sigma = "
                    f"{self.sigma:g}: exp(mu +- 3.3 sigma) leaves the floating-point range"
                )
        if d == "truncnormal":
            self._check_range(decl)
            return
        # an unbounded support must lie inside the allowed range of the name
        low = 0.0 if d == "lognormal" else -math.inf
        r = decl.range
        if r.low > low or r.high < math.inf:
            hint = "lognormal or truncnormal" if r.low >= 0 else "truncnormal"
            raise BadInput(
                f"{where}: dist = {d!r} reaches values outside {decl.allowed}; use {hint}"
            )

    # -- what a design, a box and a reliability method ask of it ---------------------------

    @property
    def size(self) -> int | None:
        """Grid points (``None``: a range without ``num``)."""
        return len(self.values) if self.values is not None else self.num

    @property
    def bounded(self) -> bool:
        """A range or a bounded distribution (a box, a grid): finite ``low`` and ``high``."""
        return self.values is None and self.low is not None and self.high is not None

    @property
    def z_range(self) -> tuple[float, float]:
        """The range in its uniform coordinate ``z`` (the value, or its log)."""
        if not self.bounded:
            raise BadInput(f"{self._where}: needs low and high here")
        if self.log:
            return (math.log(self.low), math.log(self.high))
        return (self.low, self.high)

    def from_z(self, z):
        return np.exp(z) if self.log else z

    def to_z(self, v):
        return np.log(v) if self.log else v

    def grid(self) -> np.ndarray:
        """The grid: the values, ``num`` points of the range (geometric if ``log``), or
        ``num`` quantiles ``(i + 1/2) / num`` of a distribution."""
        if self.values is not None:
            return np.asarray(self.values)
        if self.num is None:
            raise BadInput(f"{self._where}: a grid needs num (or values)")
        if self.dist is not None and self.dist not in ("uniform", "loguniform"):
            return self.from_unit((np.arange(self.num) + 0.5) / self.num)
        spacing = np.geomspace if self.log else np.linspace
        return spacing(self.low, self.high, self.num)

    def central(self, share: float = 0.999) -> tuple[float, float]:
        """The quantiles ``(1 - share) / 2`` and ``(1 + share) / 2`` of a distribution,
        between which its central ``share`` lies (``inf`` or ``0`` where a log-normal's
        leave the floating-point range)."""
        if self.dist is None:
            raise BadInput(f"{self._where}: a range or a set of values has no quantiles")
        z = special.ndtri(0.5 + share / 2)
        with np.errstate(over="ignore", under="ignore"):
            lo, hi = (float(v) for v in self.from_normal(np.array([-z, z])))
        return lo, hi

    def from_unit(self, u) -> np.ndarray:
        """Values for points ``u`` of ``[0, 1)``: an index into the values, the range
        (uniform in ``z``), or the distribution's inverse CDF."""
        u = np.asarray(u, float)
        if self.values is not None:
            idx = np.minimum((u * len(self.values)).astype(int), len(self.values) - 1)
            return np.asarray(self.values)[idx]
        if self.dist in ("normal", "lognormal", "truncnormal"):
            return self._frozen().ppf(u)
        lo, hi = self.z_range
        return self.from_z(lo + u * (hi - lo))

    def to_unit(self, v) -> np.ndarray:
        """The unit-cube coordinate of values ``v`` (the inverse of :meth:`from_unit` on a
        range or distribution)."""
        v = np.asarray(v, float)
        if self.values is not None:
            raise BadInput(f"{self._where}: a set of values has no unit coordinate")
        if self.dist in ("normal", "lognormal", "truncnormal"):
            return self._frozen().cdf(v)
        lo, hi = self.z_range
        return (self.to_z(v) - lo) / (hi - lo)

    def from_normal(self, z) -> np.ndarray:
        """Values for standard-normal coordinates ``z`` (exact in the tails for the
        normal and lognormal, which need no CDF).

        A JAX array (a traced one too) gives a JAX array, differentiable in ``z``: the
        reliability methods' gradients and Hessians go through this map."""
        if isinstance(z, jax.Array):
            return self._from_normal_traced(z)
        z = np.asarray(z, float)
        if self.dist == "normal":
            return self.mu + self.sigma * z
        if self.dist == "lognormal":
            return np.exp(self.mu + self.sigma * z)
        return self.from_unit(special.ndtr(z))

    def _from_normal_traced(self, z):
        if self.values is not None:
            raise BadInput(f"{self._where}: a set of values has no standard-normal coordinate")
        if self.dist == "normal":
            return self.mu + self.sigma * z
        if self.dist == "lognormal":
            return jnp.exp(self.mu + self.sigma * z)
        if self.dist == "truncnormal":  # the inverse CDF of the cut normal, written out
            a, b = (self.low - self.mu) / self.sigma, (self.high - self.mu) / self.sigma
            pa, pb = special.ndtr(a), special.ndtr(b)
            return self.mu + self.sigma * jsp.ndtri(pa + jsp.ndtr(z) * (pb - pa))
        lo, hi = self.z_range
        zz = lo + jsp.ndtr(z) * (hi - lo)
        return jnp.exp(zz) if self.log else zz

    def to_normal(self, v) -> np.ndarray:
        """Standard-normal coordinates of values ``v``."""
        v = np.asarray(v, float)
        if self.dist == "normal":
            return (v - self.mu) / self.sigma
        if self.dist == "lognormal":
            return (np.log(v) - self.mu) / self.sigma
        return special.ndtri(self.to_unit(v))

    def _frozen(self):
        if self.dist == "normal":
            return stats.norm(self.mu, self.sigma)
        if self.dist == "lognormal":  # mu was checked to keep exp(mu) a float
            return stats.lognorm(s=self.sigma, scale=math.exp(self.mu))
        a, b = (self.low - self.mu) / self.sigma, (self.high - self.mu) / self.sigma
        return stats.truncnorm(a, b, loc=self.mu, scale=self.sigma)

    def as_dict(self) -> dict:
        """The fields that are set (a design's manifest, a study's record)."""
        d = dataclasses.asdict(self)
        for key in ("dist", "mu", "sigma"):  # absent, as before distributions existed
            if d[key] is None:
                del d[key]
        return d


def from_table(
    name: str, table: dict, where: str, keys=TABLE_KEYS, cls: type = Uncertain
) -> Uncertain:
    """An :class:`Uncertain` (or ``cls``, a role of it) from one TOML table (``keys``:
    those this file allows)."""
    if not isinstance(table, dict):
        raise BadInput(f"{where} {name} = {table!r}: must be a table")
    check_keys(table, keys, f"{where} {name}")
    kw = dict(table)
    if "values" in kw:
        if not isinstance(kw["values"], list):
            raise BadInput(f"{where} {name}: values = {kw['values']!r}: must be a list")
        kw["values"] = tuple(kw["values"])
    try:
        return cls(name=name, **kw)
    except ValueError as exc:
        text = str(exc)
        raise BadInput(text if text.startswith(where) else f"{where} {text}") from None
