"""``kartrl eval``: a checkpoint's driving over N episodes at a chosen ε, kept in its run.

The races are the race protocol's (:func:`kartrl.evaluate.race.race`: start jitter from
``seed + i``); the summary adds spreads and rates and, when the checkpoint lives in a run
folder, is appended to that run's ``run.h5/evaluations`` table.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from kartrl.evaluate.race import DRQNAgent, RaceSummary, race


@dataclass
class Evaluation:
    """Summary statistics of one evaluation; ``races`` keeps every race."""

    checkpoint: str
    step: int
    track: str
    epsilon: float
    seed: int
    races: RaceSummary
    run: str | None = None  # the run folder it was stored in

    def row(self) -> dict:
        """The ``evaluations`` table row (see :data:`kartrl.runs.EVAL_FIELDS`)."""
        r = self.races.races
        rewards = np.array([x.reward for x in r])
        times = np.array(self.races.finished_times)
        return {
            "step": self.step,
            "episodes": len(r),
            "epsilon": self.epsilon,
            "seed": self.seed,
            "reward_mean": float(rewards.mean()),
            "reward_std": float(rewards.std()),
            "landmarks_mean": float(np.mean([x.landmarks for x in r])),
            "laps_mean": float(np.mean([x.laps for x in r])),
            "finish_rate": float(np.mean([x.finished for x in r])),
            "dnf": self.races.dnf,
            "race_time_mean": float(times.mean()) if len(times) else math.nan,
            "race_time_std": float(times.std()) if len(times) else math.nan,
            "wall_time": time.time(),
        }

    def to_dict(self) -> dict:
        row = {k: (None if isinstance(v, float) and math.isnan(v) else v)
               for k, v in self.row().items()}  # fmt: skip
        row.pop("wall_time")
        return {"checkpoint": self.checkpoint, "run": self.run, "track": self.track, **row,
                "races": self.races.to_dict()["races"]}  # fmt: skip


def run_folder_of(checkpoint: Path) -> Path | None:
    """The run folder a checkpoint file belongs to (``<run>/checkpoints/step_*.h5``)."""
    folder = checkpoint.parent.parent
    return folder if checkpoint.parent.name == "checkpoints" and (folder / "run.h5").is_file() \
        else None  # fmt: skip


def evaluate(
    checkpoint: str,
    track: str | None = None,
    episodes: int = 10,
    epsilon: float = 0.0,
    seed: int = 0,
    store: bool = True,
    on_race=None,
) -> Evaluation:
    """Race the checkpoint ``episodes`` times at ``epsilon`` (default greedy, as in the paper).

    Args:
        checkpoint: a checkpoint file or a run folder (its latest checkpoint).
        track: where to drive (default: the track it was trained on).
        store: append the result to the run's ``evaluations`` table when there is a run.
        on_race: called with ``(i, RaceRecord)`` after each race.
    """
    if not 0.0 <= epsilon <= 1.0:
        raise ValueError(f"epsilon must be between 0 and 1, got {epsilon}")
    agent = DRQNAgent(checkpoint, epsilon=epsilon, seed=seed)
    ckpt = agent.checkpoint
    track = track or agent.config.env.track
    summary = race(agent, track, episodes=episodes, seed=seed, on_race=on_race)
    folder = run_folder_of(Path(ckpt.path))
    result = Evaluation(str(ckpt.path), ckpt.step, track, epsilon, seed, summary,
                        str(folder) if folder and store else None)  # fmt: skip
    if folder is not None and store:
        from kartrl.runs import RunStore

        RunStore.open(folder).append_evaluation(result.row())
    return result
