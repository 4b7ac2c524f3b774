"""A whole tuning run: optimize on the training design, evaluate every method's gains on
the held-out designs through the sweep engine, write the report.

Output folder::

    gains_<method>.json     the gains each method found (and the start's), as gains files
    history.csv             every iteration: method, loss, gradient norm, rollouts, seconds
    loss_curve.png/.pdf     training objective against rollouts spent, every method
    heldout/<method>/<design>/   the sweep folders of the held-out evaluation
    heldout_rollouts.csv    every held-out rollout, with its method and design
    heldout_summary.csv     per method and design: failures, RMS, settling, energy, chattering
    heldout.png/.pdf        held-out angle RMS per method, failures counted
    report.md               all of it in words and tables
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable
from pathlib import Path

import jax.numpy as jnp
import matplotlib.ticker as mticker
import numpy as np
import pandas as pd

from ipcjax.counts import check_count
from ipcjax.figures import save_figure
from ipcjax.gainsfile import write_gains
from ipcjax.interrupt import raise_pending
from ipcjax.report import number_text
from ipcjax.sweep.engine import run_sweep
from ipcjax.sweep.stats import censored_median
from ipcjax.tuning.config import TuneConfig
from ipcjax.tuning.objective import Objective, training_set
from ipcjax.tuning.optimize import SearchResult, cma_es, gradient_descent, random_search
from ipcjax.tuning.parametrize import make_parametrization

__all__ = ["run_tuning", "TuningResult", "METHOD_FILES"]

METHOD_FILES = {
    "start": "gains_start.json",
    "gradient (Adam)": "gains_tuned.json",
    "random search": "gains_random.json",
    "CMA-ES": "gains_cmaes.json",
}


@dataclasses.dataclass(frozen=True)
class TuningResult:
    config: TuneConfig
    free: tuple  # the free gains
    train_rollouts: int  # rollouts per evaluation of the objective
    searches: dict  # method -> SearchResult
    gains: dict  # method -> {name: value}
    heldout: pd.DataFrame  # every held-out rollout
    summary: pd.DataFrame  # per method and held-out design
    out: Path


def run_tuning(
    cfg: TuneConfig, out: str | Path, log: Callable[[str], None] = print
) -> TuningResult:
    """Run ``cfg`` and write everything into ``out`` (see the module docstring)."""
    out = Path(out)
    start_label = "start" if cfg.start else "Table 2"
    par = make_parametrization(cfg.controller, cfg.free, cfg.start, cfg.bounds)
    train = training_set(cfg.train, cfg.spec)
    # the gradient's rollouts, and the baselines' equal budget, from the counts alone
    check_count(
        "budget",
        (cfg.steps + 1) * int(train.keys.shape[0]),
        f"(steps + 1) x training rollouts = {cfg.steps + 1:,} x {int(train.keys.shape[0]):,}",
    )
    obj = Objective(train, par, cfg.weights, cfg.objective, cfg.cvar_level)
    theta0 = par.theta()
    out.mkdir(parents=True, exist_ok=True)  # only once everything above has been checked
    log(
        f"tuning {cfg.controller}: {len(par.free)} free gains, {obj.rollouts} training "
        f"rollouts of {cfg.train.T:g} s, objective {cfg.objective}"
        + (f" (CVaR {cfg.cvar_level:g})" if cfg.objective == "cvar" else "")
        + f", starting cost {obj.scale:.4g} (reported as 1)"
    )

    def progress(method):
        def show(step):
            raise_pending()  # a Ctrl-C/SIGTERM that JAX's dispatch swallowed stops here
            note = "  SKIPPED: non-finite loss or gradient" if step.skipped else ""
            grad = "" if np.isnan(step.grad_norm) else f"  |grad| {step.grad_norm:9.3g}"
            log(
                f"  {method:>15s} {step.iteration:4d}  loss {step.loss:9.4g}{grad}  "
                f"rollouts {step.rollouts:6d}  {step.seconds:6.1f} s{note}"
            )

        return show

    searches = {
        "gradient (Adam)": gradient_descent(
            obj,
            theta0,
            steps=cfg.steps,
            learning_rate=cfg.learning_rate,
            clip=cfg.clip,
            rollouts_per_eval=obj.rollouts,
            on_step=progress("gradient"),
        )
    }
    budget = searches["gradient (Adam)"].rollouts
    if cfg.baselines:
        kw = {"budget": budget, "rollouts_per_eval": obj.rollouts, "seed": cfg.search_seed}
        searches["random search"] = random_search(obj, theta0, **kw, on_step=progress("random"))
        searches["CMA-ES"] = cma_es(obj, theta0, **kw, on_step=progress("CMA-ES"))
    gains = {start_label: {n: float(v) for n, v in par.start.items()}}
    for method, r in searches.items():
        gains[method] = {n: float(v) for n, v in par.values(jnp.asarray(r.theta)).items()}
    for method, values in gains.items():
        file = METHOD_FILES["start" if method == start_label else method]
        provenance = {"method": method, "config": _describe(cfg)}
        if method in searches:
            r = searches[method]
            provenance.update(train_loss=r.loss, rollouts=r.rollouts, seconds=round(r.seconds, 2))
        write_gains(out / file, cfg.controller, values, provenance)
    _history(searches).to_csv(out / "history.csv", index=False)
    _loss_figure(searches, cfg, obj.rollouts, out)

    log(f"held-out evaluation: {len(gains)} gain sets x {len(cfg.heldout)} designs")
    frames = []
    for method, values in gains.items():
        for name, design in cfg.heldout.items():
            d = dataclasses.replace(design, gains={cfg.controller: values})
            folder = out / "heldout" / _slug(method) / name
            # a tuning run's folder is its own: a rerun replaces its held-out sweeps
            df = run_sweep(d, folder, quiet=True, overwrite=True)
            raise_pending()
            frames.append(df.assign(method=method, design=name, horizon=design.T))
    heldout = pd.concat(frames, ignore_index=True)
    heldout.to_csv(out / "heldout_rollouts.csv", index=False)
    summary = summarize_heldout(heldout)
    summary.to_csv(out / "heldout_summary.csv", index=False)
    _heldout_figure(heldout, cfg, out)
    result = TuningResult(cfg, par.free, obj.rollouts, searches, gains, heldout, summary, out)
    (out / "report.md").write_text(report_markdown(result))
    return result


def summarize_heldout(df: pd.DataFrame) -> pd.DataFrame:
    """Per method and design: failures, and quantiles over the rollouts that did not fail."""
    rows = []
    for (method, design), g in df.groupby(["method", "design"], sort=False):
        ok = g[~g.failed]
        row = {
            "method": method,
            "design": design,
            "rollouts": len(g),
            "failed": int(g.failed.sum()),
            "horizon": float(g.horizon.iloc[0]) if "horizon" in g else np.nan,
        }
        row["failure_rate"] = row["failed"] / row["rollouts"]
        for m in ("rms_theta", "rms_x"):
            v = ok[m].to_numpy(float)
            row[f"{m}_median"] = float(np.median(v)) if v.size else np.nan
            row[f"{m}_p95"] = float(np.percentile(v, 95)) if v.size else np.nan
        st = np.where(g.failed, np.nan, g.settling_time_theta.to_numpy(float))
        row["settling_time_theta_median"] = censored_median(st)
        for m in ("control_energy", "chattering"):
            v = ok[m].to_numpy(float)
            row[f"{m}_median"] = float(np.median(v)) if v.size else np.nan
        rows.append(row)
    return pd.DataFrame(rows)


def settling_text(median: float, horizon: float, digits: int = 3) -> str:
    """A censored settling median as table text: ``"> 10"`` where half or more of the
    rollouts never settled within the ``horizon`` (s), or failed."""
    if np.isnan(median):
        return f"> {horizon:g}" if np.isfinite(horizon) else "not settled"
    return f"{median:.{digits}g}"


def report_markdown(r: TuningResult) -> str:
    cfg = r.config
    lines = [
        f"# Tuning {cfg.controller}",
        "",
        f"Free gains: {', '.join(r.free)}. Objective: "
        f"{cfg.objective}"
        + (f" (CVaR at {cfg.cvar_level:g})" if cfg.objective == "cvar" else "")
        + f" of the per-rollout cost over {r.train_rollouts} training rollouts of "
        f"{cfg.train.T:g} s (design '{cfg.train.kind}', design seed {cfg.train.design_seed}), "
        f"weights {dataclasses.asdict(cfg.weights)}; 1 = the cost of the starting gains.",
        "",
        "## Training",
        "",
        "| method | best training objective | rollouts | wall time (s) | skipped updates |",
        "|---|---|---|---|---|",
    ]
    for method, s in r.searches.items():
        lines.append(
            f"| {method} | {number_text(s.loss)} | {s.rollouts} | {s.seconds:.1f} | {s.skipped} |"
        )
    lines += [
        "",
        "Equal budgets in rollouts: a gradient step on the training batch counts as its "
        "rollouts; its backward pass costs more wall time, shown beside it.",
        "",
        f"## Held out (other seeds, masses and disturbances; {_horizons(cfg)})",
        "",
        "| design | method | failed | angle RMS median / p95 (rad) | position RMS median / "
        "p95 (m) | settling median (s) | energy median (N^2 s) | chattering median (N) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for _, s in r.summary.iterrows():
        lines.append(
            f"| {s.design} | {s.method} | {s.failed}/{s.rollouts} | "
            f"{number_text(s.rms_theta_median)} / {number_text(s.rms_theta_p95)} | "
            f"{number_text(s.rms_x_median)} / {number_text(s.rms_x_p95)} | "
            f"{settling_text(s.settling_time_theta_median, s.horizon, 4)} | "
            f"{number_text(s.control_energy_median)} | "
            f"{number_text(s.chattering_median)} |"
        )
    lines += [
        "",
        "## Gains",
        "",
        "| gain | " + " | ".join(r.gains) + " |",
        "|---" * (len(r.gains) + 1) + "|",
    ]
    names = list(next(iter(r.gains.values())))
    for n in names:
        cells = " | ".join(number_text(g[n], 5) for g in r.gains.values())
        lines.append(f"| {n} | {cells} |")
    first = cfg.heldout[next(iter(cfg.heldout))].first_seed
    lines += [
        "",
        "Each gains file reproduces its rows: e.g. `ipcjax simulate --controller "
        f"{cfg.controller} --gains {r.out / METHOD_FILES['gradient (Adam)']} --scenario nominal "
        f"--seed {first} --json` gives the `nominal` row of `heldout_rollouts.csv` for "
        "seed "
        f"{first}.",
    ]
    return "\n".join(lines) + "\n"


def _horizons(cfg) -> str:
    """The held-out designs' horizons in words: ``"10 s"``, or ``"0.5-10 s"``."""
    T = sorted({float(d.T) for d in cfg.heldout.values()})
    return f"{T[0]:g} s" if len(T) == 1 else f"{T[0]:g}-{T[-1]:g} s"


def _describe(cfg: TuneConfig) -> dict:
    return {
        "controller": cfg.controller,
        "free": list(cfg.free) if cfg.free else "all",
        "objective": cfg.objective,
        "cvar_level": cfg.cvar_level,
        "steps": cfg.steps,
        "learning_rate": cfg.learning_rate,
        "weights": dataclasses.asdict(cfg.weights),
        "train": json.loads(cfg.train.fingerprint()),
    }


def _history(searches: dict[str, SearchResult]) -> pd.DataFrame:
    rows = []
    for method, s in searches.items():
        for st in s.history:
            row = {k: v for k, v in dataclasses.asdict(st).items() if k != "theta"}
            rows.append({"method": method, **row})
    return pd.DataFrame(rows)


def _slug(method: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in method).strip("_").lower()


# Below this ratio of the largest to the smallest objective a log axis labels one tick or
# none: the curve is drawn as the change from the start, in %, on a linear axis instead.
NARROW_RATIO = 2.5


def _positional(values) -> list[str]:
    """Tick labels in positional notation with as few significant digits as write every
    value exactly (to a millionth of the ticks' spacing): 10, 2, 0.05, -12.5 (never 1e+01,
    never -12 for -12.5)."""
    values = [float(v) for v in values]
    finite = sorted({v for v in values if np.isfinite(v)})
    gaps = np.diff(finite)
    scale = float(gaps.min()) if gaps.size else max(abs(finite[0]) if finite else 1.0, 1e-300)
    for digits in range(1, 17):
        rounded = [float(f"{v:.{digits}g}") for v in values]
        if all(abs(r - v) <= 1e-6 * scale for r, v in zip(rounded, values, strict=True)):
            break
    return [np.format_float_positional(r, trim="-") for r in rounded]


class _Positional(mticker.Formatter):
    """:func:`_positional` as a matplotlib formatter."""

    def format_ticks(self, values):
        return _positional(values)

    def __call__(self, x, pos=None):
        return _positional([x])[0]


def _loss_figure(searches, cfg, per_eval, out: Path):
    """The training objective against the rollouts spent, every method: a log axis in
    plain numbers over a wide range; the change from the starting gains in % over a
    narrow one (a run that moves the objective by 0.1 % reads -0.1 %, not 9.99x10^-1)."""
    import matplotlib.pyplot as plt

    from ipcjax.figures.ticks import log_axis

    finite = [st.loss for s in searches.values() for st in s.history if np.isfinite(st.loss)]
    lo, hi = (min(finite), max(finite)) if finite else (1.0, 1.0)
    narrow = not (lo > 0 and hi / lo >= NARROW_RATIO)

    def shown(v):  # the objective as drawn
        v = np.asarray(v, float)
        return 100.0 * (v - 1.0) if narrow else v

    fig, ax = plt.subplots(figsize=(7, 4.2))
    for method, s in searches.items():
        x = [st.rollouts for st in s.history]
        y = [st.loss for st in s.history]
        best = np.minimum.accumulate(np.where(np.isfinite(y), y, np.inf))
        best = np.where(np.isfinite(best), best, np.nan)  # nothing finite yet: no line
        (line,) = ax.plot(x, shown(y), lw=0.8, alpha=0.45, marker="." if len(x) < 60 else None)
        value = f"{100 * (s.loss - 1):+.3g} %" if narrow else f"{s.loss:.3g}"
        ax.plot(x, shown(best), lw=1.8, color=line.get_color(), label=f"{method}: best {value}")
    if narrow:
        ax.axhline(0.0, color="0.5", lw=0.8, ls=":")  # the starting gains
        ax.yaxis.set_major_formatter(_Positional())
        ax.set_ylabel("training objective: change from the starting gains (%)")
    else:
        # a labelled decade above the data when it rises past the start, so values > 1 read
        top = 10 ** np.ceil(np.log10(hi * 1.05)) if hi > 1 else hi * 1.05
        log_axis(ax, lo / 1.05, top, which="y")
        ax.yaxis.set_major_formatter(_Positional())
        ax.set_ylim(lo / 1.05, top)
        ax.set_ylabel("training objective (1 = starting gains)")
    ax.set_xlabel(f"rollouts spent ({per_eval} per evaluation, T = {cfg.train.T:g} s each)")
    ax.set_title(
        f"Tuning {cfg.controller}: objective per evaluation (thin) and best so far (thick)",
        fontsize=10,
    )
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    for ext in ("png", "pdf"):
        save_figure(fig, out / f"loss_curve.{ext}")
    plt.close(fig)


def _heldout_figure(df, cfg, out: Path):
    import matplotlib.pyplot as plt

    designs = list(cfg.heldout)
    methods = list(dict.fromkeys(df.method))
    width = max(2.6 * len(designs) + 1, 6.0)  # one design: still room for the title
    fig, axes = plt.subplots(1, len(designs), figsize=(width, 4.2), sharey=True)
    axes = np.atleast_1d(axes)
    for ax, design in zip(axes, designs, strict=True):
        for i, method in enumerate(methods):
            g = df[(df.design == design) & (df.method == method)]
            ok = g[~g.failed].rms_theta.to_numpy(float)
            if ok.size:
                ax.boxplot(ok, positions=[i], widths=0.6, showfliers=True)
            ax.text(
                i,
                1.02,
                f"{int(g.failed.sum())}/{len(g)}\nfailed",
                ha="center",
                va="bottom",
                fontsize=6,
                transform=ax.get_xaxis_transform(),
            )
        ax.set_xticks(range(len(methods)), methods, rotation=40, ha="right", fontsize=7)
        ax.set_title(design, fontsize=9, pad=22)
        ax.grid(alpha=0.3, axis="y", which="both")
    ok = df.loc[~df.failed, "rms_theta"].to_numpy(float)
    ok = ok[np.isfinite(ok) & (ok > 0)]
    if ok.size:  # plain-number ticks over the data (shared y), never 9.999x10^-1
        from ipcjax.figures.ticks import log_axis

        lo, hi = ok.min() / 1.1, ok.max() * 1.1
        log_axis(axes[0], lo, hi, which="y")
        axes[0].yaxis.set_major_formatter(_Positional())
        axes[0].set_ylim(lo, hi)
    axes[0].set_ylabel("angle RMS (rad), rollouts that did not fail")
    fig.suptitle(
        f"{cfg.controller}: held-out angle RMS by gain set ({_horizons(cfg)} rollouts)",
        fontsize=10,
    )
    fig.tight_layout()
    for ext in ("png", "pdf"):
        save_figure(fig, out / f"heldout.{ext}")
    plt.close(fig)
