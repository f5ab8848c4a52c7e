"""Arms: the runs whose configs differ only in the seed, their names, estimates and curves."""

from __future__ import annotations

import copy
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from kartrl.config import Config, short_keys, value_text
from kartrl.runs.compare.metrics import CENSORED, METRICS, SEED_KEY, RunMetrics
from kartrl.runs.compare.stats import CONFIDENCE, N_RESAMPLES, Estimate, estimate

__all__ = ["ArmStats", "Curve", "group_arms"]


_CURVES = {"finish_rate": "eval_finish_rate", "race_time": "eval_race_time",
           "landmarks": "eval_landmarks"}  # fmt: skip
"""Curve name -> the :class:`RunMetrics` array it is drawn from."""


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

    def estimate(
        self, confidence: float = CONFIDENCE, n_resamples: int = N_RESAMPLES, seed: int = 0
    ) -> None:
        """Fill :attr:`estimates`: each metric over the runs that have a value for it, a run
        that never finished a race counting its budget (censored) for :data:`CENSORED`."""
        for metric in METRICS:
            values = [getattr(r, metric) for r in self.runs]
            censored = sum(not r.reached for r in self.runs) if metric in CENSORED else 0
            values = [v for v in values if v is not None]
            self.estimates[metric] = estimate(values, censored, confidence, n_resamples, seed)

    def row(self) -> dict[str, Any]:
        """A flat JSON-able row: ``arm``, ``n``, ``seeds``, ``reached``, ``total_steps``,
        ``complete`` (runs whose newest checkpoint reached the budget), then for each metric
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
        """Mean and bootstrap interval across seeds of ``finish_rate``, ``race_time`` or
        ``landmarks`` at each step where a run of the arm was evaluated (runs without a value
        there are left out)."""
        if what not in _CURVES:
            raise ValueError(f"unknown curve {what!r}: one of {', '.join(_CURVES)}")
        steps = np.array(sorted({int(s) for r in self.runs for s in r.eval_steps}), np.int64)
        mean, low, high, n = (np.full(len(steps), np.nan) for _ in range(4))
        for i, step in enumerate(steps):
            values = []
            for r in self.runs:
                hit = np.flatnonzero(r.eval_steps == step)
                if hit.size:
                    v = getattr(r, _CURVES[what])[hit[0]]
                    if not math.isnan(v):
                        values.append(float(v))
            e = estimate(values, confidence=confidence, n_resamples=n_resamples)
            n[i] = e.n
            if e.mean is not None:
                mean[i] = e.mean
            if e.low is not None:
                low[i], high[i] = e.low, e.high
        return Curve(steps, mean, low, high, n.astype(np.int64))


def _without_seed(config: Mapping[str, Any]) -> dict[str, Any]:
    """A deep copy of a ``Config.to_dict()`` without :data:`SEED_KEY`."""
    section, name = Config.resolve_key(SEED_KEY)
    out = copy.deepcopy(dict(config))
    out.get(section, {}).pop(name, None)
    return out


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
    """Names from the config fields (less the seed) in which the groups differ, in the
    config's order (sections, then fields), each by its bare field name where that is unique
    among them, as a sweep names its arms (``head=plain,lr=0.001``)."""
    flat = [_flatten(_without_seed(g[0].config)) for g in groups]
    keys = list(dict.fromkeys(k for f in flat for k in f))
    differ = [k for k in keys if len({f.get(k) for f in flat}) > 1]
    short = short_keys(differ)
    names = []
    for f, g in zip(flat, groups, strict=True):
        if differ:
            names.append(",".join(f"{s}={value_text(json.loads(f[k])) if k in f else '-'}"
                                  for s, k in zip(short, differ, strict=True)))  # fmt: skip
        else:
            cfg = g[0].config
            names.append(f"{cfg['env']['track']}·{cfg.get('preset', '?')}")
    return names


def group_arms(runs: list[RunMetrics]) -> list[ArmStats]:
    """Group runs into arms (configs equal but for :data:`SEED_KEY`), in order of first
    appearance, each sorted by seed; names from the sweep where all its runs have one, else from
    the differing config fields. Clashing names get the sweep folder (or ``#i``) added."""
    groups: dict[str, list[RunMetrics]] = {}
    for r in runs:
        key = json.dumps(_without_seed(r.config), sort_keys=True)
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
