"""Sequence replay in small parts (after Dopamine's replay_memory).

* :mod:`~kartrl.replay.frame_store` — circular uint8 frame ring with per-step data;
* :mod:`~kartrl.replay.sum_tree` — proportional sampling structure;
* :mod:`~kartrl.replay.priorities` — the ``uniform`` / ``reward`` / ``td`` priority rules behind
  one :class:`PriorityRule` interface, and their :data:`PRIORITIES` registry;
* :mod:`~kartrl.replay.sampler` — valid sequence starts, burn-in and loss masks, batches;
* :mod:`~kartrl.replay.batch` — the typed :class:`SequenceBatch`;
* :mod:`~kartrl.replay.buffer` — :class:`SequenceReplay`, the facade the actor and learner use.

Every part has ``state_dict()`` / ``load_state_dict()`` over plain numpy arrays and scalars.
"""

from kartrl.replay.batch import SequenceBatch
from kartrl.replay.buffer import SequenceReplay
from kartrl.replay.frame_store import FrameStore
from kartrl.replay.priorities import PRIORITIES, PriorityRule
from kartrl.replay.sampler import SequenceSampler
from kartrl.replay.sum_tree import SumTree

__all__ = [
    "PRIORITIES",
    "FrameStore",
    "PriorityRule",
    "SequenceBatch",
    "SequenceReplay",
    "SequenceSampler",
    "SumTree",
]
