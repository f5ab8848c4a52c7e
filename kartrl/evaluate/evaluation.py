"""``kartrl eval``: a checkpoint's driving over N episodes at a chosen ε, kept in its run.

The races are the race protocol's (:func:`kartrl.evaluate.protocol.race`: start jitter from
``seed + i``); the summary adds spreads and rates (:func:`~kartrl.evaluate.protocol.
evaluation_row`) and, when the checkpoint lives in a run folder, is appended to that run's
``run.h5/evaluations`` table.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from kartrl.evaluate.agents import DRQNAgent
from kartrl.evaluate.protocol import RaceSummary, evaluation_row, race
from kartrl.runs import RunStore

__all__ = ["Evaluation", "evaluate", "run_folder_of"]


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
        return evaluation_row(
            self.races.races, step=self.step, epsilon=self.epsilon, seed=self.seed
        )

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
    on_step=None,
) -> Evaluation:
    """Race the checkpoint ``episodes`` times at ``epsilon`` (default greedy, as in the paper).

    Args:
        checkpoint: a checkpoint file or a run folder (its latest checkpoint).
        track: where to drive (default: the track it was trained on).
        store: append the result to the run's ``evaluations`` table when there is a run.
        on_race: called with ``(i, RaceRecord)`` after each race.
        on_step: called with ``(i, info)`` after every step of race ``i``.
    """
    if not 0.0 <= epsilon <= 1.0:
        raise ValueError(f"epsilon must be between 0 and 1, got {epsilon}")
    agent = DRQNAgent.load(checkpoint, epsilon=epsilon, seed=seed)
    ckpt = agent.checkpoint
    track = track or agent.config.env.track
    summary = race(agent, track, episodes=episodes, seed=seed, on_race=on_race, on_step=on_step)
    folder = run_folder_of(Path(ckpt.path))
    result = Evaluation(str(ckpt.path), ckpt.step, track, epsilon, seed, summary,
                        str(folder) if folder and store else None)  # fmt: skip
    if folder is not None and store:
        RunStore.open(folder).append_evaluation(result.row())
    return result
