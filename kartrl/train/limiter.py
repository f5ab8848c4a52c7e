"""The replay ratio: frames sampled by the learner per frame inserted by the actors.

A number of the run, not an accident of machine speed (Reverb's samples-per-insert idea): on a
fast machine the actors do not race ahead of the learner, on a slow one the learner does not
replay each frame more often. Every update samples ``batch_size * seq_len`` frames. The
single-process loop makes exactly the updates the ratio asks for after each step of its envs;
with actor processes (:mod:`kartrl.train.distributed`) the learner waits for frames when it is
ahead, and actors are not given more work while it is behind.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from kartrl.config import Config

__all__ = ["ReplayRatio"]


class ReplayRatio:
    """The replay ratio a config asks for, and how far a run is from it.

    ``learner.replay_ratio`` frames sampled per frame inserted; ``0`` means the ratio that one
    update every ``learner.train_every`` env steps gives. No update happens before
    ``learner.learning_starts`` frames are in.
    """

    def __init__(self, cfg: Config):
        lr = cfg.learner
        self.frames_per_update = lr.batch_size * cfg.replay.seq_len
        self.ratio = lr.replay_ratio or self.frames_per_update / lr.train_every
        self.learning_starts = lr.learning_starts

    def target_updates(self, inserted: int) -> float:
        """Updates that ``inserted`` frames pay for."""
        return max(0, inserted - self.learning_starts) * self.ratio / self.frames_per_update

    def updates_due(self, inserted: int, updates: int) -> int:
        """How many updates to make now to bring the ratio up to the target."""
        return max(0, math.floor(self.target_updates(inserted)) - updates)

    def may_insert(self, inserted: int, updates: int, slack: int) -> bool:
        """Whether actors may add frames: the learner is no more than ``slack`` frames of
        updates behind (always true before learning starts)."""
        if inserted < self.learning_starts:
            return True
        behind = self.target_updates(inserted) - updates
        return behind * self.frames_per_update <= slack * self.ratio

    def measured(self, inserted: int, updates: int) -> float:
        """The ratio the run has had: frames sampled per frame inserted (NaN before any)."""
        if inserted <= 0:
            return math.nan
        return updates * self.frames_per_update / inserted
