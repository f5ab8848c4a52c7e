"""Per-arm statistics over seeds, with 95 % bootstrap confidence intervals (``kartrl runs
compare``).

Arms
----
An *arm* is the set of runs whose configs differ only in the seed (:data:`SEED_KEY`). Runs of a
sweep (:mod:`kartrl.sweep`) take their arm's name from the sweep's ``sweep.json``
(``head=plain``); other arms are named by the config fields in which they differ from the other
arms (``model.head=plain,train.lr=0.001``), or by track and preset when there is one arm.

What is measured per run (from its ``run.h5``)
---------------------------------------------
``steps_to_first_finish``
    Env steps at the end of the first *training* episode that finished the race (the
    ``episodes`` table's ``finished`` and ``step``). ``episodes_to_first_finish`` counts that
    episode (1-based).
``auc``
    Area under the greedy-evaluation curve: the finish rate of the loop's own evaluations
    (``train.eval_episodes`` greedy races at every checkpoint, selected as
    :func:`kartrl.train.validation.best_row` selects them; ``kartrl eval`` rows in the same table
    are left out) against env steps, integrated with the trapezoid rule from a finish rate of 0
    at step 0 (the untrained network is taken to finish no race) to the last evaluation, and
    divided by the run's budget ``train.total_steps``. It lies in [0, 1]: 1 is every race
    finished from the first step on. A run whose evaluations stop before its budget (it is not
    complete) is integrated only as far as they go.
``final_finish_rate`` and ``final_race_time``
    Those of the loop's evaluation at the run's last evaluated step. The race time is the mean
    over that evaluation's finished races; with none finished it has no value (``None``), never 0.

A run that never finished a training race
-----------------------------------------
It is *censored*, never counted as zero: its steps (and episodes) to the first finish are only
known to be more than what it trained, so the value used is its budget: the env steps it
covered (``train.total_steps`` for a complete run) and the episodes it ran. The per-arm mean and
interval over such values are lower bounds, shown with ``≥`` in the table and counted in
``*_censored`` in the rows, and every arm reports ``reached`` (runs that finished a race) out of
``n``. The race time of an arm is the mean over the runs whose final evaluation finished a race
(``final_race_time_n`` of them), and has no value when there are none.

Intervals
---------
The mean of each metric over an arm's runs, with a percentile bootstrap confidence interval
(:func:`scipy.stats.bootstrap`, 10 000 resamples, a fixed generator seed so the numbers repeat).
With a handful of seeds the percentile interval is narrow and lies within the observed values:
read it as "what these seeds show", not as a guarantee. One run gives a mean and no interval
(``None``); equal values give the interval ``[v, v]``.
"""

from __future__ import annotations

import copy
import csv
import io
import json
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from rich.table import Table

from kartrl.runs.errors import RunError
from kartrl.runs.store import RunStore

__all__ = [
    "SEED_KEY",
    "TOTAL_STEPS_KEY",
    "ArmStats",
    "Comparison",
    "Curve",
    "Estimate",
    "RunMetrics",
    "bootstrap_ci",
    "compare_runs",
    "config_value",
    "estimate",
    "find_compare_runs",
    "group_arms",
    "run_metrics",
]

SEED_KEY = "train.seed"
"""The config key of a run's seed: the one key in which the runs of an arm may differ."""
TOTAL_STEPS_KEY = "train.total_steps"
"""The config key of a run's budget in env steps."""
EVAL_EPISODES_KEY = "train.eval_episodes"
EVAL_SEED_KEY = "train.eval_seed"

CONFIDENCE = 0.95
N_RESAMPLES = 10_000

METRICS = (
    "steps_to_first_finish",
    "episodes_to_first_finish",
    "auc",
    "final_finish_rate",
    "final_race_time",
)
"""The per-run metrics, in the order of the table and the rows."""
CENSORED = ("steps_to_first_finish", "episodes_to_first_finish")
"""The metrics a run that never finished a race gives a censored value (its budget) for."""


# --- config access: the only two places that know where a key lives ---------------------------
def _locate(config: Mapping[str, Any], key: str) -> tuple[str, str] | None:
    """``(section, field)`` of ``key`` in a ``Config.to_dict()``. A ``train.X`` key that is not in
    ``train`` is looked for as ``X`` in the other sections (``train.X`` stays an alias when fields
    move out of ``train``, e.g. ``train.seed`` to ``run.seed``)."""
    section, _, name = key.partition(".")
    if isinstance(config.get(section), Mapping) and name in config[section]:
        return section, name
    if section == "train":
        for other, fields in config.items():
            if isinstance(fields, Mapping) and name in fields:
                return other, name
    return None


def config_value(config: Mapping[str, Any], key: str) -> Any:
    """The value of the dotted ``key`` (``"train.seed"``) in a ``Config.to_dict()``; a bare key
    (``"preset"``) is a top-level entry. Raises :class:`KeyError` when it is not there."""
    if "." not in key:
        return config[key]
    where = _locate(config, key)
    if where is None:
        raise KeyError(key)
    return config[where[0]][where[1]]


def _without(config: Mapping[str, Any], key: str) -> dict[str, Any]:
    """A deep copy of a ``Config.to_dict()`` without ``key``."""
    out = copy.deepcopy(dict(config))
    where = _locate(out, key)
    if where is not None:
        del out[where[0]][where[1]]
    return out


# --- statistics ---------------------------------------------------------------------------------
def bootstrap_ci(
    values: Sequence[float],
    confidence: float = CONFIDENCE,
    n_resamples: int = N_RESAMPLES,
    seed: int = 0,
) -> tuple[float, float] | None:
    """Percentile bootstrap confidence interval of the mean of ``values``.

    :func:`scipy.stats.bootstrap` with ``method="percentile"`` and a generator seeded with
    ``seed``. Fewer than two values: ``None`` (no interval); all values equal: ``(v, v)``.
    """
    x = np.asarray(values, np.float64)
    if x.size < 2:
        return None
    if np.all(x == x[0]):
        return float(x[0]), float(x[0])
    from scipy.stats import bootstrap

    result = bootstrap(
        (x,),
        np.mean,
        confidence_level=confidence,
        n_resamples=n_resamples,
        method="percentile",
        rng=np.random.default_rng(seed),
    )
    low, high = result.confidence_interval
    return float(low), float(high)


@dataclass(frozen=True)
class Estimate:
    """The mean of one metric over an arm's runs and its bootstrap interval.

    Attributes:
        mean: mean over the ``n`` values (``None`` when ``n`` is 0).
        low: lower end of the confidence interval (``None`` when ``n`` < 2).
        high: upper end of the confidence interval (``None`` when ``n`` < 2).
        n: values the mean is over.
        censored: how many of them are censored lower bounds (a run that never finished a
            race); when above 0 the mean and interval are lower bounds too.
    """

    mean: float | None
    low: float | None
    high: float | None
    n: int
    censored: int = 0


def estimate(
    values: Sequence[float],
    censored: int = 0,
    confidence: float = CONFIDENCE,
    n_resamples: int = N_RESAMPLES,
    seed: int = 0,
) -> Estimate:
    """:class:`Estimate` of ``values`` (``censored`` of which are lower bounds)."""
    x = [float(v) for v in values]
    if not x:
        return Estimate(None, None, None, 0, censored)
    ci = bootstrap_ci(x, confidence, n_resamples, seed)
    low, high = ci if ci is not None else (None, None)
    return Estimate(float(np.mean(x)), low, high, len(x), censored)


# --- per run ------------------------------------------------------------------------------------
@dataclass
class RunMetrics:
    """What :func:`run_metrics` reads from one run folder (see the module docstring).

    Attributes:
        path: the run folder.
        config: the run's config (``Config.to_dict()``).
        arm: the arm's name from a sweep's ``sweep.json`` (``None``: not in a sweep).
        seed: the run's seed (:data:`SEED_KEY`).
        total_steps: its budget (``train.total_steps``).
        steps: env steps it covered (latest checkpoint, last episode or evaluation).
        checkpoint_step: step of its latest checkpoint (0: none).
        episodes: training episodes recorded.
        first_finish_step: env step of the first finished training race (``None``: none).
        first_finish_episode: 1-based episode of it (``None``: none).
        eval_steps: steps of the loop's evaluations, ascending.
        eval_finish_rate: their finish rates.
        eval_race_time: their mean race times (NaN where none finished).
        auc: area under the finish-rate curve over the budget, in [0, 1] (``None``: no
            evaluations).
    """

    path: Path
    config: dict[str, Any]
    arm: str | None
    seed: int
    total_steps: int
    steps: int
    checkpoint_step: int
    episodes: int
    first_finish_step: int | None
    first_finish_episode: int | None
    eval_steps: np.ndarray
    eval_finish_rate: np.ndarray
    eval_race_time: np.ndarray
    auc: float | None

    @property
    def reached(self) -> bool:
        """Whether a training race was finished."""
        return self.first_finish_step is not None

    @property
    def complete(self) -> bool:
        """Whether the latest checkpoint reached the budget."""
        return self.checkpoint_step >= self.total_steps

    @property
    def steps_to_first_finish(self) -> int:
        """Env steps to the first finish, or the run's budget (``steps``) when it never finished:
        a lower bound (see :attr:`reached`)."""
        return self.first_finish_step if self.first_finish_step is not None else self.steps

    @property
    def episodes_to_first_finish(self) -> int:
        """Episodes to the first finish, or the episodes run when it never finished (a lower
        bound)."""
        return self.first_finish_episode if self.first_finish_episode is not None else self.episodes

    @property
    def final_finish_rate(self) -> float | None:
        """Finish rate of the last evaluation (``None``: no evaluations)."""
        return float(self.eval_finish_rate[-1]) if len(self.eval_steps) else None

    @property
    def final_race_time(self) -> float | None:
        """Mean race time of the last evaluation (``None``: none, or no race finished)."""
        if not len(self.eval_steps) or math.isnan(self.eval_race_time[-1]):
            return None
        return float(self.eval_race_time[-1])

    def row(self) -> dict[str, Any]:
        """A JSON-able summary row."""
        return {
            "run": str(self.path),
            "arm": self.arm,
            "seed": self.seed,
            "total_steps": self.total_steps,
            "steps": self.steps,
            "complete": self.complete,
            "episodes": self.episodes,
            "reached": self.reached,
            "steps_to_first_finish": self.steps_to_first_finish,
            "episodes_to_first_finish": self.episodes_to_first_finish,
            "auc": self.auc,
            "final_step": int(self.eval_steps[-1]) if len(self.eval_steps) else None,
            "final_finish_rate": self.final_finish_rate,
            "final_race_time": self.final_race_time,
        }


def _loop_evaluations(table: Mapping[str, np.ndarray], episodes: int, seed: int):
    """Steps, finish rates and race times of the loop's own evaluation rows, by step (the last
    row of a step wins)."""
    from kartrl.train.validation import is_loop_row

    by_step: dict[int, tuple[float, float]] = {}
    for i in range(len(table.get("step", ()))):
        row = {k: v[i] for k, v in table.items()}
        if is_loop_row(row, episodes, seed):
            by_step[int(row["step"])] = (float(row["finish_rate"]), float(row["race_time_mean"]))
    steps = np.array(sorted(by_step), np.int64)
    rate = np.array([by_step[s][0] for s in steps], np.float64)
    time = np.array([by_step[s][1] for s in steps], np.float64)
    return steps, rate, time


def _auc(steps: np.ndarray, rate: np.ndarray, budget: int) -> float | None:
    """Trapezoid area under ``rate`` against ``steps`` from (0, 0), over ``budget``."""
    keep = (steps > 0) & (steps <= budget)
    if not keep.any() or budget <= 0:
        return None
    x = np.concatenate([[0], steps[keep]]).astype(np.float64)
    y = np.concatenate([[0.0], rate[keep]])
    area = float(np.sum((x[1:] - x[:-1]) * (y[1:] + y[:-1]) / 2))
    return min(max(area / budget, 0.0), 1.0)


def run_metrics(path: str | Path, arm: str | None = None) -> RunMetrics:
    """Read one run folder's metrics (see the module docstring); ``arm`` names its arm.

    Raises:
        RunError: not a readable kartrl run folder.
    """
    store = RunStore.open(path)
    cfg = store.config.to_dict()
    episodes = store.read_table("episodes")
    evaluations = store.read_table("evaluations")
    total = int(config_value(cfg, TOTAL_STEPS_KEY))
    latest = store.latest_checkpoint()
    ckpt_step = int(latest.stem.split("_")[1]) if latest is not None else 0
    steps, rate, time = _loop_evaluations(
        evaluations,
        int(config_value(cfg, EVAL_EPISODES_KEY)),
        int(config_value(cfg, EVAL_SEED_KEY)),
    )
    covered = max(ckpt_step, int(episodes["step"].max(initial=0)), int(steps.max(initial=0)))
    finished = np.flatnonzero(episodes["finished"].astype(bool))
    first = int(finished[0]) if finished.size else None
    return RunMetrics(
        path=Path(path),
        config=cfg,
        arm=arm,
        seed=int(config_value(cfg, SEED_KEY)),
        total_steps=total,
        steps=min(covered, total),
        checkpoint_step=ckpt_step,
        episodes=len(episodes["step"]),
        first_finish_step=int(episodes["step"][first]) if first is not None else None,
        first_finish_episode=first + 1 if first is not None else None,
        eval_steps=steps,
        eval_finish_rate=rate,
        eval_race_time=time,
        auc=_auc(steps, rate, total),
    )


# --- finding runs and their arms ----------------------------------------------------------------
def _sweep_arms(folder: Path) -> dict[Path, str]:
    """Run folder -> arm name for the runs a ``sweep.json`` in ``folder`` lists."""
    from kartrl.sweep import read_plan

    plan = read_plan(folder)
    if plan is None:
        return {}
    return {(folder / run["name"]).resolve(): run["arm"] for run in plan["runs"]}


def find_compare_runs(paths: Iterable[str | Path]) -> tuple[list[tuple[Path, str | None]], list]:
    """Run folders to compare, with their sweep arm names, and notes on what was left out.

    Each path may be a run folder, a sweep folder (its ``sweep.json`` lists the runs, in plan
    order; runs not started yet are noted) or any folder (the run folders below it, sorted). A
    run inside a sweep folder takes its arm's name from that sweep's ``sweep.json``.
    """
    from kartrl.sweep import read_plan

    found: dict[Path, tuple[Path, str | None]] = {}
    notes: list[str] = []
    for given in map(Path, paths):
        if not given.exists():
            raise RunError(f"{given} does not exist")
        plan = read_plan(given) if given.is_dir() else None
        if plan is not None:
            candidates = []
            for run in plan["runs"]:
                path = given / run["name"]
                if (path / RunStore.FILE).is_file():
                    candidates.append(path)
                else:
                    notes.append(f"{path}: not started yet")
        elif (given / RunStore.FILE).is_file():
            candidates = [given]
        else:
            candidates = sorted(p.parent for p in given.rglob(RunStore.FILE))
            if not candidates:
                notes.append(f"{given}: no run folders in it")
        for path in candidates:
            key = path.resolve()
            if key in found:
                continue
            arm = None
            for parent in key.parents[:3]:
                arm = _sweep_arms(parent).get(key)
                if arm is not None:
                    break
            found[key] = (path, arm)
    return list(found.values()), notes


# --- arms ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Curve:
    """An arm's greedy-evaluation curve across seeds, at each evaluated step.

    ``mean``, ``low`` and ``high`` are over the runs with a value at that step (``n`` of them);
    ``low``/``high`` are NaN where ``n`` < 2, ``mean`` is NaN where ``n`` is 0 (a race time
    where no run finished a race).
    """

    steps: np.ndarray
    mean: np.ndarray
    low: np.ndarray
    high: np.ndarray
    n: np.ndarray


@dataclass
class ArmStats:
    """One arm: its runs (sorted by seed) and an :class:`Estimate` per metric.

    Attributes:
        name: the arm's name.
        runs: its runs' metrics.
        estimates: metric name (:data:`METRICS`) -> estimate over the runs.
    """

    name: str
    runs: list[RunMetrics]
    estimates: dict[str, Estimate] = field(default_factory=dict)

    @property
    def n(self) -> int:
        return len(self.runs)

    @property
    def reached(self) -> int:
        """Runs that finished a training race."""
        return sum(r.reached for r in self.runs)

    @property
    def seeds(self) -> list[int]:
        return [r.seed for r in self.runs]

    def row(self) -> dict[str, Any]:
        """A flat JSON-able row: ``arm``, ``n``, ``seeds``, ``reached``, ``total_steps``,
        ``complete`` (runs whose latest checkpoint reached the budget), then for each metric
        ``<metric>_mean``, ``_low``, ``_high`` (the interval; ``None`` with fewer than two
        values), ``_n`` (values) and, for the metrics of :data:`CENSORED`, ``_censored``."""
        budgets = sorted({r.total_steps for r in self.runs})
        out: dict[str, Any] = {
            "arm": self.name,
            "n": self.n,
            "seeds": self.seeds,
            "reached": self.reached,
            "total_steps": budgets[0] if len(budgets) == 1 else budgets,
            "complete": sum(r.complete for r in self.runs),
        }
        for metric in METRICS:
            e = self.estimates[metric]
            out.update({f"{metric}_mean": e.mean, f"{metric}_low": e.low,
                        f"{metric}_high": e.high, f"{metric}_n": e.n})  # fmt: skip
            if metric in CENSORED:
                out[f"{metric}_censored"] = e.censored
        return out

    def curve(
        self, what: str = "finish_rate", confidence: float = CONFIDENCE, n_resamples: int = 2_000
    ) -> Curve:
        """Mean and bootstrap interval across seeds of ``finish_rate`` or ``race_time`` at each
        step where a run of the arm was evaluated (runs without a value there are left out)."""
        if what not in ("finish_rate", "race_time"):
            raise ValueError(f"unknown curve {what!r}: finish_rate or race_time")
        steps = np.array(sorted({int(s) for r in self.runs for s in r.eval_steps}), np.int64)
        mean, low, high, n = (np.full(len(steps), np.nan) for _ in range(4))
        for i, step in enumerate(steps):
            values = []
            for r in self.runs:
                hit = np.flatnonzero(r.eval_steps == step)
                if hit.size:
                    v = (r.eval_finish_rate if what == "finish_rate" else r.eval_race_time)[hit[0]]
                    if not math.isnan(v):
                        values.append(float(v))
            e = estimate(values, confidence=confidence, n_resamples=n_resamples)
            n[i] = e.n
            if e.mean is not None:
                mean[i] = e.mean
            if e.low is not None:
                low[i], high[i] = e.low, e.high
        return Curve(steps, mean, low, high, n.astype(np.int64))


def _metric_values(runs: list[RunMetrics], metric: str) -> tuple[list[float], int]:
    """The values of ``metric`` over ``runs`` that have one, and how many are censored."""
    if metric in CENSORED:
        return [getattr(r, metric) for r in runs], sum(not r.reached for r in runs)
    values = [getattr(r, metric) for r in runs]
    return [v for v in values if v is not None], 0


def _flatten(config: Mapping[str, Any]) -> dict[str, str]:
    out = {}
    for key, value in config.items():
        if isinstance(value, Mapping):
            for name, v in value.items():
                out[f"{key}.{name}"] = json.dumps(v)
        else:
            out[key] = json.dumps(value)
    return out


def _auto_names(groups: list[list[RunMetrics]]) -> list[str]:
    """Names from the config fields (less the seed) in which the groups differ."""
    flat = [_flatten(_without(g[0].config, SEED_KEY)) for g in groups]
    keys = sorted({k for f in flat for k in f})
    differ = [k for k in keys if len({f.get(k) for f in flat}) > 1]
    names = []
    for f, g in zip(flat, groups, strict=True):
        if differ:
            names.append(",".join(f"{k}={json.loads(f[k]) if k in f else '-'}" for k in differ))
        else:
            cfg = g[0].config
            names.append(f"{config_value(cfg, 'env.track')}·{cfg.get('preset', '?')}")
    return names


def group_arms(runs: list[RunMetrics]) -> list[ArmStats]:
    """Group runs into arms (configs equal but for :data:`SEED_KEY`), in order of first
    appearance, each sorted by seed; names from the sweep where all its runs have one, else from
    the differing config fields. Clashing names get the sweep folder (or ``#i``) added."""
    groups: dict[str, list[RunMetrics]] = {}
    for r in runs:
        key = json.dumps(_without(r.config, SEED_KEY), sort_keys=True)
        groups.setdefault(key, []).append(r)
    members = [sorted(g, key=lambda r: (r.seed, str(r.path))) for g in groups.values()]
    auto = _auto_names(members)
    names = []
    for g, fallback in zip(members, auto, strict=True):
        arms = {r.arm for r in g}
        names.append(arms.pop() if len(arms) == 1 and None not in arms else fallback)
    for i, (name, g) in enumerate(zip(names, members, strict=True)):
        if names.count(name) > 1:
            root = g[0].path.parent.parent.name if g[0].arm else ""
            names[i] = f"{root}/{name}" if root else f"{name}#{i + 1}"
    return [ArmStats(n, g) for n, g in zip(names, members, strict=True)]


# --- the comparison -----------------------------------------------------------------------------
@dataclass
class Comparison:
    """The arms compared, the runs in them, and notes (runs left out, incomplete runs).

    Attributes:
        arms: per-arm statistics, in the order the runs were given.
        notes: one line each.
        confidence: the intervals' confidence level.
    """

    arms: list[ArmStats]
    notes: list[str]
    confidence: float = CONFIDENCE

    @property
    def runs(self) -> list[RunMetrics]:
        return [r for a in self.arms for r in a.runs]

    def arm_rows(self) -> list[dict[str, Any]]:
        """One JSON-able dict per arm (:meth:`ArmStats.row`)."""
        return [a.row() for a in self.arms]

    def run_rows(self) -> list[dict[str, Any]]:
        """One JSON-able dict per run (:meth:`RunMetrics.row`), with its arm's name."""
        return [{**r.row(), "arm": a.name} for a in self.arms for r in a.runs]

    def to_dict(self) -> dict[str, Any]:
        """``{"confidence", "arms": arm_rows(), "runs": run_rows(), "notes"}``, JSON-able."""
        return {"confidence": self.confidence, "arms": self.arm_rows(),
                "runs": self.run_rows(), "notes": list(self.notes)}  # fmt: skip

    def to_csv(self) -> str:
        """The arm rows as CSV text: the columns of :meth:`ArmStats.row`, ``seeds`` joined by
        spaces, ``None`` as an empty cell."""
        rows = self.arm_rows()
        buf = io.StringIO()
        if not rows:
            return ""
        writer = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
        writer.writeheader()
        for row in rows:
            cells = {}
            for k, v in row.items():
                if isinstance(v, list):
                    v = " ".join(map(str, v))
                cells[k] = "" if v is None else v
            writer.writerow(cells)
        return buf.getvalue()

    def table(self) -> Table:
        """A rich table: per arm, the mean and [95 % interval] of each metric."""
        pct = f"{100 * self.confidence:g} %"
        table = Table(
            title="arms compared",
            caption=(
                f"mean over seeds [{pct} percentile bootstrap interval]. Reached: runs that "
                "finished a training race. Steps and episodes to the first finished training "
                "race: a run that never finished counts its budget, so a ≥ value is a lower "
                "bound. Eval AUC: area under the greedy finish rate against env steps, over the "
                "budget (0..1). Final: the last greedy evaluation; its race time is over the runs "
                "that finished a race there (how many in brackets), — when none did."
            ),
        )
        for col in ("Arm", "Seeds", "Reached", "Steps to 1st finish", "Episodes to 1st finish",
                    "Eval AUC", "Final finish rate", "Final race time (s)"):  # fmt: skip
            table.add_column(col, justify="left" if col == "Arm" else "right",
                             no_wrap=col == "Arm")  # fmt: skip
        for arm in self.arms:
            e = arm.estimates
            race = _fmt(e["final_race_time"], "{:.2f}")
            if e["final_race_time"].n:
                race += f" ({e['final_race_time'].n})"
            table.add_row(
                arm.name,
                str(arm.n),
                f"{arm.reached}/{arm.n}",
                _fmt(e["steps_to_first_finish"], "{:,.0f}"),
                _fmt(e["episodes_to_first_finish"], "{:,.1f}"),
                _fmt(e["auc"], "{:.3f}"),
                _fmt(e["final_finish_rate"], "{:.0%}"),
                race,
            )
        return table


def _fmt(e: Estimate, spec: str) -> str:
    """``mean [low, high]``; ``≥`` before a censored (lower-bound) estimate; — for no value."""
    if e.mean is None:
        return "—"
    bound = "≥ " if e.censored else ""
    text = bound + spec.format(e.mean)
    if e.low is not None:
        text += f" [{spec.format(e.low)}, {spec.format(e.high)}]"
    return text


def compare_runs(
    paths: Iterable[str | Path],
    confidence: float = CONFIDENCE,
    n_resamples: int = N_RESAMPLES,
    seed: int = 0,
) -> Comparison:
    """Read the runs under ``paths`` (see :func:`find_compare_runs`), group them into arms and
    estimate each metric per arm (see the module docstring).

    Runs that cannot be read, and runs with nothing recorded yet, are left out with a note;
    incomplete runs are compared too, with a note each. ``seed`` seeds the bootstrap.

    Raises:
        RunError: a path does not exist, or no run could be read.
    """
    found, notes = find_compare_runs(paths)
    runs = []
    for path, arm in found:
        try:
            metrics = run_metrics(path, arm)
        except RunError as exc:
            notes.append(f"skipped: {exc}")
            continue
        if metrics.steps == 0:  # nothing to count yet, not even a lower bound
            notes.append(f"skipped: {path} has no episodes, evaluations or checkpoints yet")
            continue
        runs.append(metrics)
    if not runs:
        raise RunError("no runs to compare" + (f" ({'; '.join(notes)})" if notes else ""))
    for r in runs:
        if not r.complete:
            notes.append(f"{r.path}: not complete ({r.checkpoint_step:,}/{r.total_steps:,} steps)")
        if not len(r.eval_steps):
            notes.append(f"{r.path}: no greedy evaluations (train.eval_episodes=0?): no AUC")
    arms = group_arms(runs)
    for arm in arms:
        for metric in METRICS:
            values, censored = _metric_values(arm.runs, metric)
            arm.estimates[metric] = estimate(values, censored, confidence, n_resamples, seed)
    return Comparison(arms, notes, confidence)
