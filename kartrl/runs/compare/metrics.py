"""What is measured per run, from its ``run.h5`` (see :mod:`kartrl.runs.compare`)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from kartrl.runs.store import RunStore
from kartrl.train.validation import is_loop_row

__all__ = ["CENSORED", "METRICS", "SEED_KEY", "RunMetrics", "run_metrics"]

SEED_KEY = "run.seed"
"""The config key of a run's seed: the one key in which the runs of an arm may differ."""

METRICS = (
    "steps_to_first_finish",
    "episodes_to_first_finish",
    "auc",
    "landmark_auc",
    "final_finish_rate",
    "final_race_time",
)
"""The per-run metrics, in the order of the table and the rows."""
CENSORED = ("steps_to_first_finish", "episodes_to_first_finish")
"""The metrics a run that never finished a race gives a censored value (its budget) for."""


@dataclass
class RunMetrics:
    """What :func:`run_metrics` reads from one run folder.

    Attributes:
        path: the run folder.
        config: the run's config (``Config.to_dict()``).
        arm: the arm's name from a sweep's ``sweep.json`` (``None``: not in a sweep).
        seed: the run's seed (``run.seed``).
        total_steps: its budget (``run.total_steps``).
        steps: env steps it covered (newest checkpoint, last episode or evaluation).
        checkpoint_step: step of its newest checkpoint (0: none).
        episodes: training episodes recorded.
        first_finish_step: env step of the first finished training race (``None``: none).
        first_finish_episode: 1-based episode of it (``None``: none).
        eval_steps: steps of the loop's evaluations, ascending.
        eval_finish_rate: their finish rates.
        eval_race_time: their mean race times (NaN where none finished).
        eval_landmarks: their mean landmarks reached per race (NaN where not recorded).
        auc: area under the finish-rate curve over the budget, in [0, 1] (``None``: no
            evaluations).
        landmark_auc: area under the landmarks curve over the budget, in landmarks: the mean
            landmarks a greedy race reached over the run, progress that shows before any race
            is finished (``None``: no evaluations, or none recorded landmarks).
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
    eval_landmarks: np.ndarray
    auc: float | None
    landmark_auc: float | None

    @property
    def reached(self) -> bool:
        """Whether a training race was finished."""
        return self.first_finish_step is not None

    @property
    def complete(self) -> bool:
        """Whether the newest checkpoint reached the budget."""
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
            "landmark_auc": self.landmark_auc,
            "final_step": int(self.eval_steps[-1]) if len(self.eval_steps) else None,
            "final_finish_rate": self.final_finish_rate,
            "final_race_time": self.final_race_time,
        }


_EVAL_COLUMNS = ("finish_rate", "race_time_mean", "landmarks_mean")


def _loop_evaluations(table: Mapping[str, np.ndarray], episodes: int, seed: int):
    """Steps, then finish rates, race times and mean landmarks (NaN where a file has no such
    column) of the loop's own evaluation rows, by step (the last row of a step wins)."""
    by_step: dict[int, tuple[float, ...]] = {}
    for i in range(len(table.get("step", ()))):
        row = {k: v[i] for k, v in table.items()}
        if is_loop_row(row, episodes, seed):
            by_step[int(row["step"])] = tuple(float(row.get(c, math.nan)) for c in _EVAL_COLUMNS)
    steps = np.array(sorted(by_step), np.int64)
    columns = [np.array([by_step[s][j] for s in steps], np.float64)
               for j in range(len(_EVAL_COLUMNS))]  # fmt: skip
    return (steps, *columns)


def _auc(steps: np.ndarray, values: np.ndarray, budget: int) -> float | None:
    """Trapezoid area under ``values`` against ``steps`` from (0, 0), over ``budget``
    (``None``: no step in the budget, or a value there is NaN)."""
    keep = (steps > 0) & (steps <= budget)
    if not keep.any() or budget <= 0 or np.isnan(values[keep]).any():
        return None
    x = np.concatenate([[0], steps[keep]]).astype(np.float64)
    y = np.concatenate([[0.0], values[keep]])
    return max(float(np.sum((x[1:] - x[:-1]) * (y[1:] + y[:-1]) / 2)) / budget, 0.0)


def run_metrics(path: str | Path, arm: str | None = None, budget: int | None = None) -> RunMetrics:
    """Read one run folder's metrics (see :mod:`kartrl.runs.compare`); ``arm`` names its arm.

    ``budget`` cuts the run at that many env steps, as if it had been its ``run.total_steps``
    (a longer run compared with shorter ones at their budget): the episodes and evaluations
    after it are left out and the config read says ``run.total_steps`` = the budget, so runs
    that differ only in their length fall into one arm. A run shorter than ``budget`` keeps its
    own.

    Raises:
        RunError: not a readable kartrl run folder.
    """
    store = RunStore.open(path)
    cfg = store.config
    episodes = store.read_table("episodes")
    evaluations = store.read_table("evaluations")
    total = cfg.run.total_steps if budget is None else min(cfg.run.total_steps, int(budget))
    config = cfg.to_dict()
    if total != cfg.run.total_steps:
        keep = episodes["step"] <= total
        episodes = {k: v[keep] for k, v in episodes.items()}
        config["run"]["total_steps"] = total
    ckpt_step = store.progress()
    steps, rate, time, marks = _loop_evaluations(evaluations, cfg.run.eval_episodes,
                                                 cfg.run.eval_seed)  # fmt: skip
    within = steps <= total
    steps, rate, time, marks = steps[within], rate[within], time[within], marks[within]
    covered = max(ckpt_step, int(episodes["step"].max(initial=0)), int(steps.max(initial=0)))
    finished = np.flatnonzero(episodes["finished"].astype(bool))
    first = int(finished[0]) if finished.size else None
    return RunMetrics(
        path=Path(path),
        config=config,
        arm=arm,
        seed=cfg.run.seed,
        total_steps=total,
        steps=min(covered, total),
        checkpoint_step=ckpt_step,
        episodes=len(episodes["step"]),
        first_finish_step=int(episodes["step"][first]) if first is not None else None,
        first_finish_episode=first + 1 if first is not None else None,
        eval_steps=steps,
        eval_finish_rate=rate,
        eval_race_time=time,
        eval_landmarks=marks,
        auc=_auc(steps, rate, total),
        landmark_auc=_auc(steps, marks, total),
    )
