"""What a tuning run is: the controller, the free gains, the objective, the optimizer's
budget, the training design and the held-out designs (Python or TOML).

Defaults (:func:`default_config`):

- training: a Latin hypercube of 16 points over mass scale x0.5-x3, a 0-10 N shock
  starting at 1-2 s for 0.5 s, a 0-1.5 N sinusoid of 0.5-3 rad/s, 2 seeds per point,
  horizon **T = 4 s**. Four seconds hold the whole transient from ``theta0`` (the Table 2
  controllers settle in 3-4 s) and the response to one shock, which is where the cost
  is, at less than half the cost per gradient step of 10 s (``jax.checkpoint`` keeps the
  memory to the scan carry, so 10 s fits too).
- held out: the paper's four scenarios at 10 s (other seeds: 1000 onwards), and a
  different robustness set -- 48 Latin-hypercube points (another design seed) over mass
  x0.5-x3.5, a 0-12 N shock at 2-7 s, a 0-2 N sinusoid of 0.5-5 rad/s, at 10 s.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from ipcjax import plugins
from ipcjax._toml import check_keys, read_toml
from ipcjax.control.registry import entry
from ipcjax.counts import check_count
from ipcjax.errors import BadInput
from ipcjax.gainsfile import gain_name, read_gains
from ipcjax.model.scenarios import SCENARIOS
from ipcjax.setting import SETTING_KEYS
from ipcjax.sweep.design import Axis, SweepDesign, design_from_dict, flatten_tables
from ipcjax.tuning.objective import OBJECTIVES, Weights
from ipcjax.tuning.parametrize import Bound
from ipcjax.uncertain import from_table, is_number

__all__ = ["TuneConfig", "default_config", "load_config", "PAPER_SCENARIOS"]

PAPER_SCENARIOS = tuple(SCENARIOS)
HELDOUT_SEED = 1000


@dataclasses.dataclass(frozen=True)
class TuneConfig:
    """A tuning run.

    Attributes:
        controller: the controller to tune (``switching`` must be ``sat``: a gradient
            through ``sign`` is zero almost everywhere).
        train: the training design (its controllers are replaced by ``controller``).
        heldout: named held-out designs, evaluated through the sweep engine.
        free: the free gains (dotted names); ``None``: every gain of the controller.
        bounds: optional ``{name: Bound}`` (:class:`~ipcjax.uncertain.Uncertain` ranges,
            linear or log) or ``{name: (low, high)}``.
        start: starting gains (``{name: value}``, e.g. from a gains file); else Table 2.
        weights: the per-rollout cost.
        objective: ``"mean"`` or ``"cvar"`` over the training rollouts.
        cvar_level: the CVaR level ``alpha``.
        steps, learning_rate, clip: Adam's iteration budget, step size, gradient clip.
        baselines: also run random search and CMA-ES at the same rollout budget.
        search_seed: seed of the gradient-free searches.
    """

    controller: str
    train: SweepDesign
    heldout: dict
    free: tuple[str, ...] | None = None
    bounds: dict = dataclasses.field(default_factory=dict)
    start: dict = dataclasses.field(default_factory=dict)
    weights: Weights = Weights()
    objective: str = "mean"
    cvar_level: float = 0.9
    steps: int = 40
    learning_rate: float = 0.05
    clip: float = 1.0
    baselines: bool = True
    search_seed: int = 0

    def __post_init__(self):
        e = entry(self.controller)
        if len(self.train.structures()) != 1:
            raise BadInput(
                "train: a tuning run tunes one controller structure: give one value per "
                "option ([options] NAME = [value])"
            )
        # held-out designs run the tuned structure unless they name options of their own
        heldout = {
            k: d if d.options else dataclasses.replace(d, options=self.train.options)
            for k, d in dict(self.heldout).items()
        }
        object.__setattr__(self, "heldout", heldout)
        if "switching" in e.options and self.train.options.get("switching", ("sat",)) != ("sat",):
            raise BadInput("switching: tuning needs sat(S/phi); sign(S) has no useful gradient")
        if self.objective not in OBJECTIVES:
            raise BadInput(
                f"objective = {self.objective!r}: must be one of {', '.join(OBJECTIVES)}"
            )
        if not 0 < self.cvar_level < 1:
            raise BadInput(f"cvar_level = {self.cvar_level!r}: must be in (0, 1)")
        object.__setattr__(self, "steps", check_count("steps", self.steps))
        if not isinstance(self.baselines, bool):
            raise BadInput(f"baselines = {self.baselines!r}: must be true or false")
        seed = self.search_seed
        if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**31:
            raise BadInput(f"search_seed = {seed!r}: must be a whole number in 0 ... 2^31 - 1")
        for name, v, ok, allowed in (
            ("learning_rate", self.learning_rate, _positive(self.learning_rate), "> 0, finite"),
            ("clip", self.clip, _positive(self.clip), "> 0, finite"),
        ):
            if isinstance(v, bool) or not ok:
                raise BadInput(f"{name} = {v!r}: must be {allowed}")
        if not self.heldout:
            raise BadInput("heldout: at least one held-out design is needed")

    @property
    def spec(self):
        """The tuned controller structure: the controller with the training design's
        options (``[options]`` in the file, or the command line's option flags)."""
        return self.train.structures()[0]


def _positive(v) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and 0 < v < float("inf")


# The disturbed axes of the default training and robustness designs, in this order, each
# (low, high): mass scale (log), shock amplitude (N) and onset (s) of a 0.5 s shock,
# sinusoid amplitude (N) and frequency (rad/s).
_DISTURBED = ("mass_scale", "shock_amplitude", "shock_onset", "periodic_amplitude",
              "periodic_frequency")  # fmt: skip
_TRAIN_RANGES = ((0.5, 3.0), (0.0, 10.0), (1.0, 2.0), (0.0, 1.5), (0.5, 3.0))
_ROBUST_RANGES = ((0.5, 3.5), (0.0, 12.0), (2.0, 7.0), (0.0, 2.0), (0.5, 5.0))


def _disturbed_design(controller: str, ranges, **design) -> SweepDesign:
    """A Latin hypercube over :data:`_DISTURBED` within ``ranges``, 2 seeds per point: the
    shape of the default training and robustness designs (module docstring)."""
    axes = tuple(
        Axis(name, low, high, log=name == "mass_scale")
        for name, (low, high) in zip(_DISTURBED, ranges, strict=True)
    )
    return SweepDesign(
        axes=axes,
        controllers=(controller,),
        kind="lhs",
        seeds=2,
        values={"shock_duration": 0.5},
        **design,
    )


def _train_design(controller: str) -> SweepDesign:
    return _disturbed_design(controller, _TRAIN_RANGES, n_points=16, T=4.0, design_seed=1)


def paper_scenario_design(controller: str, scenario: str, seeds: int = 16) -> SweepDesign:
    """One of the paper's four scenarios at 10 s, over held-out seeds."""
    return SweepDesign(
        controllers=(controller,),
        seeds=seeds,
        scenario=scenario,
        T=10.0,
        first_seed=HELDOUT_SEED,
    )


def _robust_design(controller: str) -> SweepDesign:
    return _disturbed_design(
        controller, _ROBUST_RANGES, n_points=48, T=10.0, design_seed=7, first_seed=HELDOUT_SEED
    )


def default_heldout(controller: str, seeds: int = 16) -> dict:
    out = {s: paper_scenario_design(controller, s, seeds) for s in PAPER_SCENARIOS}
    out["robust"] = _robust_design(controller)
    return out


def default_config(controller: str, **overrides) -> TuneConfig:
    """The default tuning run of ``controller`` (see the module docstring)."""
    entry(controller)
    kw = {"train": _train_design(controller), "heldout": default_heldout(controller)}
    kw.update(overrides)
    return TuneConfig(controller=controller, **kw)


def with_setting(cfg: TuneConfig, setting: dict, where: str = "") -> TuneConfig:
    """``cfg`` with the setting keys (``integrator``, ``substeps``, ``disturbance_channel``,
    ``controller_knows_plant``) in its training design and every held-out design: the
    gains are tuned and judged on the same rollouts."""
    if not setting:
        return cfg
    return dataclasses.replace(
        cfg,
        train=dataclasses.replace(cfg.train, **setting),
        heldout={k: dataclasses.replace(d, **setting) for k, d in cfg.heldout.items()},
    )


_KEYS = {
    *SETTING_KEYS,
    "controller",
    "free",
    "bounds",
    "start",
    "weights",
    "objective",
    "cvar_level",
    "steps",
    "learning_rate",
    "clip",
    "baselines",
    "search_seed",
    "train",
    "heldout",
    "plugins",
}


def load_config(path: str | Path, controller: str | None = None) -> TuneConfig:
    """A :class:`TuneConfig` from TOML; what it leaves out keeps the defaults.

    ``[train]`` and each ``[heldout.NAME]`` are sweep designs (the keys of
    ``ipcjax sweep`` files); ``start = "FILE.json"`` is a gains file; ``[bounds]`` maps a
    gain to ``[low, high]``; ``[weights]`` sets the cost's weights. ``integrator``,
    ``substeps``, ``disturbance_channel`` and ``controller_knows_plant`` at the top apply to
    the training and every held-out design (:func:`with_setting`).
    """
    path = Path(path)
    raw = read_toml(path, f"config {str(path)!r}")
    check_keys(raw, _KEYS, f"config {str(path)!r}")
    if "plugins" in raw:  # first: the controller may be theirs
        plugins.load_all(raw["plugins"], beside=path.parent)
    name = controller or raw.get("controller")
    if not isinstance(name, str):
        raise BadInput(f'config {str(path)!r}: name the controller (controller = "...")')
    if controller and raw.get("controller") not in (None, controller):
        raise BadInput(f"config {str(path)!r} is for {raw['controller']}, not {controller}")
    kw = {}
    if "train" in raw:
        kw["train"] = _design(raw["train"], name, path, "train")
    if "heldout" in raw:
        if not isinstance(raw["heldout"], dict) or not raw["heldout"]:
            raise BadInput("heldout: must hold at least one [heldout.NAME] design")
        kw["heldout"] = {
            k: _design(v, name, path, f"heldout.{k}") for k, v in raw["heldout"].items()
        }
    if "free" in raw:
        if not isinstance(raw["free"], list):
            raise BadInput(f"free = {raw['free']!r}: must be a list of gain names")
        kw["free"] = tuple(gain_name(f) for f in raw["free"])
    if "bounds" in raw:
        kw["bounds"] = _bounds(raw["bounds"])
    if "start" in raw:
        base = path.parent
        kw["start"] = read_gains(base / raw["start"], controller=name)[1]
    if "weights" in raw:
        kw["weights"] = _weights(raw["weights"])
    setting = {k: raw[k] for k in SETTING_KEYS if k in raw}
    for where, table in [("train", raw.get("train"))] + [
        (f"heldout.{k}", v) for k, v in (raw.get("heldout") or {}).items()
    ]:
        both = sorted(set(setting) & set(table if isinstance(table, dict) else ()))
        if both:
            raise BadInput(
                f"config {str(path)!r}: {both[0]} is set at the top (for every design) and "
                f"in [{where}]: set it once"
            )
    for key in (
        "objective",
        "cvar_level",
        "steps",
        "learning_rate",
        "clip",
        "baselines",
        "search_seed",
    ):
        if key in raw:
            kw[key] = raw[key]
    return with_setting(default_config(name, **kw), setting)


def _weights(raw) -> Weights:
    """``[weights]``: a number per named weight, and ``[weights.metrics]`` (metric = weight);
    a key that is none of them is named, with the allowed ones."""
    allowed = [f.name for f in dataclasses.fields(Weights)]
    if not isinstance(raw, dict):
        raise BadInput(f"weights = {raw!r}: must be a table of {', '.join(allowed)}")
    for key in raw:
        if key not in allowed:
            raise BadInput(f"weights: unknown weight {key!r}: allowed are {', '.join(allowed)}")
    if "metrics" in raw and not isinstance(raw["metrics"], dict):
        raise BadInput(
            f"weights.metrics = {raw['metrics']!r}: must be a table [weights.metrics] of "
            "METRIC = weight"
        )
    return Weights(**raw)


def _design(raw, controller, path, where) -> SweepDesign:
    if not isinstance(raw, dict):
        raise BadInput(f"{where}: must be a table (a sweep design)")
    raw = {"controllers": [controller], **raw}
    try:
        return design_from_dict(raw, path.parent)
    except ValueError as exc:
        raise BadInput(f"{where}: {exc}") from None


def _bounds(raw) -> dict:
    """``[bounds]``: ``NAME = [low, high]``, or a table per name as every uncertain
    parameter has (``[bounds."gains.k1"]`` with ``low``, ``high`` and ``log = true``)."""
    if not isinstance(raw, dict):
        raise BadInput("bounds: must be a table of NAME = [low, high] or [bounds.NAME] tables")

    def is_leaf(v):
        return not isinstance(v, dict) or bool(set(v) & {"low", "high", "log"})

    out = {}
    for k, v in flatten_tables(raw, is_leaf, "bounds").items():
        name = gain_name(k)
        if isinstance(v, dict):
            out[name] = from_table(name, v, "bounds", keys=("low", "high", "log"), cls=Bound)
        elif isinstance(v, list) and len(v) == 2 and all(is_number(x) for x in v):
            out[name] = Bound.of(name, v)
        else:
            raise BadInput(f"bounds {k} = {v!r}: must be [low, high] or a table low, high, log")
    return out
