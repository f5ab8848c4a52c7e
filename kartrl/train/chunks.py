"""Transitions in transit: an actor process records what it would have written to the replay,
and the learner writes it there, in the same order.

:class:`ChunkRecorder` has the replay's ``add`` / ``add_last`` interface, so the actor
(:class:`kartrl.train.actor.Actor`) writes to it as it would to a
:class:`~kartrl.replay.SequenceReplay`; :meth:`ChunkRecorder.take` packs what it got into a few
numpy arrays, which Ray's object store moves without pickling each frame, and
:meth:`kartrl.replay.SequenceReplay.add_chunk` writes them into the learner's replay. Each env
keeps its own stream, so a chunk's steps are in order per stream whatever the interleaving.
"""

from __future__ import annotations

import numpy as np

__all__ = ["ChunkRecorder"]


class ChunkRecorder:
    """Collects ``add`` / ``add_last`` calls until :meth:`take`.

    Args:
        obs_shape: ``(H, W)`` of the frames.
        hidden_size: the LSTM size when the replay stores the actor's state (``0``: it does not).
    """

    def __init__(self, obs_shape: tuple[int, int], hidden_size: int = 0):
        self.obs_shape = tuple(obs_shape)
        self.hidden_size = int(hidden_size)
        self._rows: list[tuple] = []

    @property
    def stores_state(self) -> bool:
        return self.hidden_size > 0

    def add(self, obs, action, reward, terminated, truncated, episode_start, hidden=None,
            stream=0) -> None:  # fmt: skip
        self._rows.append((obs, int(action), float(reward), bool(terminated), bool(truncated),
                           bool(episode_start), hidden, int(stream)))  # fmt: skip

    def add_last(self, obs, hidden=None, stream=0) -> None:
        self._rows.append((obs, -1, 0.0, False, False, False, hidden, int(stream)))

    def __len__(self) -> int:
        return len(self._rows)

    def take(self) -> dict[str, np.ndarray]:
        """The recorded calls as arrays (``action == -1`` marks a final frame), and forget them."""
        rows, self._rows = self._rows, []
        n = len(rows)
        chunk = {
            "obs": np.stack([r[0] for r in rows])
            if n
            else np.zeros((0, *self.obs_shape), np.uint8),
            "action": np.array([r[1] for r in rows], np.int64),
            "reward": np.array([r[2] for r in rows], np.float32),
            "terminated": np.array([r[3] for r in rows], bool),
            "truncated": np.array([r[4] for r in rows], bool),
            "episode_start": np.array([r[5] for r in rows], bool),
            "stream": np.array([r[7] for r in rows], np.int64),
        }
        if self.stores_state:
            chunk["hidden"] = np.stack([r[6] for r in rows]) if n else np.zeros((0, 2, 0))
        return chunk
