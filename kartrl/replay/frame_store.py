"""Circular store of frames and what followed each frame, every frame kept once as uint8.

Slot layout: slot ``i`` holds an observation ``o_t`` and the step taken from it: the action
``a_t``, the reward ``r_t``, and whether that step ``terminated`` or was ``truncated``. When an
episode ends, its final observation is added as one more slot with ``action = -1`` (no step taken
from it): it is what a truncated step bootstraps from, so a time limit is not mistaken for a
terminal.

Streams: the store is split into ``streams`` rings of ``capacity // streams`` slots each, one per
env that feeds it (the envs of a vectorized actor, the actors of a distributed run). Each
stream's frames are written in order into its own ring, so a sequence never crosses from one env
to another; slot numbers are global (stream ``k`` owns slots ``k * ring .. (k + 1) * ring - 1``).

Each slot also records ``step_id``, how many slots its stream had written before it, and an
``episode_id`` (counted per stream). A slot ``j`` is the true successor of ``s`` by ``k`` steps
exactly when both are in the same stream, ``step_id[j] == step_id[s] + k`` and both are in the
same episode; this rules out overwritten frames after the ring wraps and frames of another
episode, without any modulo bookkeeping. :meth:`FrameStore.abandon` drops a stream's episode in
progress (an actor that died mid-episode) by clearing those ids.

With ``hidden_size > 0`` the store also keeps the actor's LSTM state ``(h, c)`` *entering* each
frame, as float16 (R2D2's stored state; 4 bytes per unit per frame, e.g. 7.2 kB beside a 76.8 kB
frame at the paper's size).
"""

from __future__ import annotations

import numpy as np

__all__ = ["FrameStore"]


class FrameStore:
    """Fixed-capacity rings of frames (counted in frames) with per-step data.

    Args:
        capacity: number of slots (frames) in all; each of the ``streams`` rings gets
            ``capacity // streams``.
        obs_shape: ``(H, W)`` of a frame.
        hidden_size: LSTM size to store the actor state for; ``0`` stores none.
        streams: how many envs write to it, each into its own ring.
    """

    def __init__(
        self, capacity: int, obs_shape: tuple[int, int], hidden_size: int = 0, streams: int = 1
    ):
        if streams < 1 or capacity // streams < 2:
            raise ValueError(f"{streams} streams do not fit a capacity of {capacity} frames")
        self.streams = int(streams)
        self.ring = int(capacity) // self.streams
        self.capacity = self.ring * self.streams
        self.obs_shape = tuple(int(x) for x in obs_shape)
        self.hidden_size = int(hidden_size)
        n = self.capacity
        self.obs = np.zeros((n, *self.obs_shape), dtype=np.uint8)
        self.action = np.full(n, -1, dtype=np.int64)
        self.reward = np.zeros(n, dtype=np.float32)
        self.terminated = np.zeros(n, dtype=bool)
        self.truncated = np.zeros(n, dtype=bool)
        self.episode_start = np.zeros(n, dtype=bool)
        self.episode_id = np.full(n, -1, dtype=np.int64)
        self.step_id = np.full(n, -1, dtype=np.int64)
        self.hidden = np.zeros((n, 2, self.hidden_size), dtype=np.float16)
        self.writes = np.zeros(self.streams, dtype=np.int64)  # slots written, per stream
        self.episodes = np.zeros(self.streams, dtype=np.int64)  # episodes started, per stream
        self._open = np.zeros(self.streams, dtype=bool)  # an episode is in progress

    def __len__(self) -> int:
        return int(np.minimum(self.writes, self.ring).sum())

    def slot(self, stream: int, write: int) -> int:
        """The global slot of ``stream``'s ``write``-th frame."""
        return stream * self.ring + write % self.ring

    def add(
        self,
        obs: np.ndarray,
        action: int,
        reward: float,
        terminated: bool,
        truncated: bool,
        episode_start: bool,
        hidden: np.ndarray | None = None,
        stream: int = 0,
    ) -> int:
        """Store ``o_t`` with the step taken from it; returns the slot written.

        Args:
            obs: the ``(H, W)`` uint8 frame the action was chosen from.
            action: the action taken.
            reward: reward of that step.
            terminated: the step ended the episode (no bootstrap).
            truncated: the episode was cut after this step (bootstrap from the final frame).
            episode_start: ``obs`` is the first frame of an episode.
            hidden: actor LSTM state entering ``obs``, shape ``(2, hidden_size)``.
            stream: the env this frame comes from.
        """
        if episode_start:
            self.episodes[stream] += 1
        elif not self._open[stream]:
            raise ValueError("the first step after an episode end must have episode_start=True")
        slot = self._write(obs, hidden, stream)
        self.action[slot] = int(action)
        self.reward[slot] = float(reward)
        self.terminated[slot] = bool(terminated)
        self.truncated[slot] = bool(truncated)
        self.episode_start[slot] = bool(episode_start)
        self._open[stream] = not (terminated or truncated)
        return slot

    def add_last(self, obs: np.ndarray, hidden: np.ndarray | None = None, stream: int = 0) -> int:
        """Store the final frame of an episode that just ended (no step is taken from it)."""
        if self._open[stream] or self.writes[stream] == 0:
            raise ValueError("add_last must follow a step with terminated or truncated set")
        slot = self._write(obs, hidden, stream)
        self.action[slot] = -1
        self.reward[slot] = 0.0
        self.terminated[slot] = False
        self.truncated[slot] = False
        self.episode_start[slot] = False
        return slot

    def _write(self, obs: np.ndarray, hidden: np.ndarray | None, stream: int) -> int:
        obs = np.asarray(obs)
        if obs.shape != self.obs_shape:
            raise ValueError(f"frame of shape {obs.shape}, store expects {self.obs_shape}")
        slot = self.slot(stream, int(self.writes[stream]))
        self.obs[slot] = obs
        self.episode_id[slot] = self.episodes[stream] - 1
        self.step_id[slot] = self.writes[stream]
        if self.hidden_size:
            self.hidden[slot] = 0 if hidden is None else np.asarray(hidden).reshape(2, -1)
        self.writes[stream] += 1
        return slot

    def abandon(self, stream: int) -> np.ndarray:
        """Drop ``stream``'s episode in progress (its actor died): its slots become unreadable
        and the stream waits for a new episode. Returns the slots dropped."""
        if not self._open[stream]:
            return np.zeros(0, dtype=np.int64)
        ring = slice(stream * self.ring, (stream + 1) * self.ring)
        current = self.episode_id[ring] == self.episodes[stream] - 1
        dropped = np.flatnonzero(current & (self.step_id[ring] >= 0)) + stream * self.ring
        self.step_id[dropped] = -1
        self.episode_id[dropped] = -1
        self._open[stream] = False
        return dropped

    def windows(self, starts: np.ndarray, length: int) -> tuple[np.ndarray, np.ndarray]:
        """Slots of ``length``-step windows from ``starts`` and which are true successors.

        Returns:
            ``(slots, present)``, both ``(n, length)``: ``present[i, k]`` is true where slot
            ``slots[i, k]`` holds the frame ``k`` steps after ``starts[i]`` in the same episode.
        """
        starts = np.asarray(starts, dtype=np.int64)
        offsets = np.arange(length, dtype=np.int64)
        base = (starts // self.ring * self.ring)[:, None]
        slots = base + (starts[:, None] - base + offsets) % self.ring
        first = self.step_id[starts][:, None]
        present = (
            (first >= 0)
            & (self.step_id[slots] == first + offsets)
            & (self.episode_id[slots] == self.episode_id[starts][:, None])
        )
        return slots, present

    def starts_reaching(self, slot: int, length: int) -> np.ndarray:
        """The ``length`` start slots (in ``slot``'s stream) whose windows contain ``slot``."""
        base = slot // self.ring * self.ring
        return base + (slot - base - np.arange(length)) % self.ring

    def state_dict(self) -> dict[str, np.ndarray | int | bool | list]:
        """All contents as numpy arrays and plain values (no pickle). One stream's counters
        are plain numbers, as before streams existed; several streams' are lists.

        The arrays are the store's own, not copies (as a torch ``state_dict`` holds the
        module's tensors): a snapshot written at once needs no second replay in memory, which
        at mountain's 300k frames is 0.7 GB. Copy them to keep a state past the next
        :meth:`add`."""

        def plain(a: np.ndarray):
            return a.tolist() if self.streams > 1 else a[0].item()

        return {
            "obs": self.obs,
            "action": self.action,
            "reward": self.reward,
            "terminated": self.terminated,
            "truncated": self.truncated,
            "episode_start": self.episode_start,
            "episode_id": self.episode_id,
            "step_id": self.step_id,
            "hidden": self.hidden,
            "writes": plain(self.writes),
            "episodes": plain(self.episodes),
            "open": plain(self._open),
        }

    def load_state_dict(self, state: dict) -> None:
        """Restore from :meth:`state_dict`; shapes and the stream count must match."""
        for name in (
            "obs", "action", "reward", "terminated", "truncated", "episode_start",
            "episode_id", "step_id", "hidden",
        ):  # fmt: skip
            current = getattr(self, name)
            value = np.asarray(state[name])
            if value.shape != current.shape:
                raise ValueError(
                    f"frame store {name}: shape {value.shape}, expected {current.shape}"
                )
            current[...] = value
        for name, attr in (("writes", "writes"), ("episodes", "episodes"), ("open", "_open")):
            value = np.atleast_1d(np.asarray(state[name]))
            if value.shape != (self.streams,):
                raise ValueError(
                    f"frame store {name}: {value.size} streams, expected {self.streams}"
                )
            getattr(self, attr)[...] = value
