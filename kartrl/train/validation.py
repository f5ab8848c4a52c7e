"""Greedy evaluation during training, and which checkpoint was best.

Q-learning's greedy policy can change a lot between checkpoints of one run (see
``docs/training.md``), so the last checkpoint is not always the one to keep. With
``run.eval_episodes > 0`` the loop races the online network greedily (epsilon 0) for that many
episodes at every checkpoint step, on a separate env from the same factory, with episode ``i``
reset with seed ``run.eval_seed + i`` (kept apart from ``kartrl eval``'s default seeds, so a
final check on those seeds is not the data the choice was made on). Each result is a row of the
run's ``evaluations`` table, and ``checkpoints/best`` names the checkpoint whose evaluation ranks
highest: most races finished, then the highest mean env reward (for the built-in simulator
faster races score more, as every frame costs reward).

Nothing here touches the training's random generators, so a run with evaluations trains exactly
as one without; on resume the pointer is recomputed from the evaluation rows that were kept.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from kartrl.evaluate.protocol import evaluation_row, run_episode
from kartrl.model import DRQN
from kartrl.train.policy import RecurrentPolicy

__all__ = ["best_evaluated", "best_row", "greedy_evaluation", "is_loop_row", "rank"]


def greedy_evaluation(model: DRQN, env: gym.Env, episodes: int, seed: int, step: int) -> dict:
    """Race ``model`` greedily for ``episodes`` episodes; an ``evaluations`` table row.

    Episode ``i`` starts with ``env.reset(seed=seed + i)``. ``finished`` and ``race_time`` come
    from ``info`` when the env reports them (the built-in simulator, CarRacing's lap); other envs
    count no finishes and rank by reward alone. The model is left in eval mode, as the actor
    keeps it.
    """
    policy = RecurrentPolicy(model)
    records = [run_episode(policy, env, seed + i) for i in range(episodes)]
    return evaluation_row(records, step=step, epsilon=0.0, seed=seed)


def rank(row: Mapping[str, Any]) -> tuple[float, float]:
    """Sort key of an evaluation row: finish rate first, then mean reward (higher is better)."""
    return (float(row["finish_rate"]), float(row["reward_mean"]))


def is_loop_row(row: Mapping[str, Any], episodes: int, seed: int) -> bool:
    """Whether an ``evaluations`` row is one of the loop's own greedy evaluations (epsilon 0,
    ``episodes`` races from ``seed``: the run's ``run.eval_episodes`` and ``run.eval_seed``)
    rather than a ``kartrl eval`` row stored in the same table."""
    return row["epsilon"] == 0 and row["episodes"] == episodes and row["seed"] == seed


def best_row(
    table: Mapping[str, np.ndarray], episodes: int, seed: int, up_to: int | None = None
) -> dict[str, Any] | None:
    """The best of the loop's own evaluation rows (greedy, ``episodes`` races from ``seed``,
    at steps ``<= up_to`` when given) in an ``evaluations`` table, or ``None``."""
    n = len(table.get("step", ()))
    best = None
    for i in range(n):
        row = {k: v[i] for k, v in table.items()}
        if not is_loop_row(row, episodes, seed) or (up_to is not None and row["step"] > up_to):
            continue
        if best is None or rank(row) > rank(best):
            best = row
    return best


def best_evaluated(store) -> Path | None:
    """A run's checkpoint whose loop evaluation ranks highest (``store``: a
    :class:`kartrl.runs.RunStore`): ``checkpoints/best``, or, where that names the run's end
    model (``run.end_average``, not one of its checkpoints), the best row's checkpoint."""
    best = store.best_checkpoint()
    if best is None or best in store.checkpoints():
        return best
    r = store.config.run
    row = best_row(store.read_table("evaluations"), r.eval_episodes, r.eval_seed)
    return store.checkpoint_path(int(row["step"])) if row is not None else None
