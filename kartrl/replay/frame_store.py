"""Circular store of frames and what followed each frame, every frame kept once as uint8.

Slot layout: slot ``i`` holds an observation ``o_t`` and the step taken from it: the action
``a_t``, the reward ``r_t``, and whether that step ``terminated`` or was ``truncated``. When an
episode ends, its final observation is added as one more slot with ``action = -1`` (no step taken
from it): it is what a truncated step bootstraps from, so a time limit is not mistaken for a
terminal.

Each slot also records the global write number ``step_id`` (how many slots were written before it)
and an ``episode_id``. A slot ``j`` is the true successor of ``s`` by ``k`` steps exactly when
``step_id[j] == step_id[s] + k`` and both are in the same episode; this rules out overwritten
frames after the buffer wraps and frames of another episode, without any modulo bookkeeping.

With ``hidden_size > 0`` the store also keeps the actor's LSTM state ``(h, c)`` *entering* each
frame, as float16 (R2D2's stored state; 4 bytes per unit per frame, e.g. 7.2 kB beside a 76.8 kB
frame at the paper's size).
"""

from __future__ import annotations

import numpy as np

__all__ = ["FrameStore"]


class FrameStore:
    """Fixed-capacity ring of frames (counted in frames) with per-step data.

    Args:
        capacity: number of slots (frames).
        obs_shape: ``(H, W)`` of a frame.
        hidden_size: LSTM size to store the actor state for; ``0`` stores none.
    """

    def __init__(self, capacity: int, obs_shape: tuple[int, int], hidden_size: int = 0):
        self.capacity = int(capacity)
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
        self.writes = 0  # slots written so far; the next slot is writes % capacity
        self.episodes = 0  # episodes started so far
        self._open = False  # an episode is in progress (a step may follow)

    def __len__(self) -> int:
        return min(self.writes, self.capacity)

    @property
    def cursor(self) -> int:
        """The slot the next write goes to (the oldest frame once the buffer is full)."""
        return self.writes % self.capacity

    def add(
        self,
        obs: np.ndarray,
        action: int,
        reward: float,
        terminated: bool,
        truncated: bool,
        episode_start: bool,
        hidden: np.ndarray | None = None,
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
        """
        if episode_start:
            self.episodes += 1
        elif not self._open:
            raise ValueError("the first step after an episode end must have episode_start=True")
        slot = self._write(obs, hidden)
        self.action[slot] = int(action)
        self.reward[slot] = float(reward)
        self.terminated[slot] = bool(terminated)
        self.truncated[slot] = bool(truncated)
        self.episode_start[slot] = bool(episode_start)
        self._open = not (terminated or truncated)
        return slot

    def add_last(self, obs: np.ndarray, hidden: np.ndarray | None = None) -> int:
        """Store the final frame of an episode that just ended (no step is taken from it)."""
        if self._open or self.writes == 0:
            raise ValueError("add_last must follow a step with terminated or truncated set")
        slot = self._write(obs, hidden)
        self.action[slot] = -1
        self.reward[slot] = 0.0
        self.terminated[slot] = False
        self.truncated[slot] = False
        self.episode_start[slot] = False
        return slot

    def _write(self, obs: np.ndarray, hidden: np.ndarray | None) -> int:
        obs = np.asarray(obs)
        if obs.shape != self.obs_shape:
            raise ValueError(f"frame of shape {obs.shape}, store expects {self.obs_shape}")
        slot = self.cursor
        self.obs[slot] = obs
        self.episode_id[slot] = self.episodes - 1
        self.step_id[slot] = self.writes
        if self.hidden_size:
            self.hidden[slot] = 0 if hidden is None else np.asarray(hidden).reshape(2, -1)
        self.writes += 1
        return slot

    def windows(self, starts: np.ndarray, length: int) -> tuple[np.ndarray, np.ndarray]:
        """Slots of ``length``-step windows from ``starts`` and which are true successors.

        Returns:
            ``(slots, present)``, both ``(n, length)``: ``present[i, k]`` is true where slot
            ``slots[i, k]`` holds the frame ``k`` steps after ``starts[i]`` in the same episode.
        """
        starts = np.asarray(starts, dtype=np.int64)
        offsets = np.arange(length, dtype=np.int64)
        slots = (starts[:, None] + offsets) % self.capacity
        first = self.step_id[starts][:, None]
        present = (
            (first >= 0)
            & (self.step_id[slots] == first + offsets)
            & (self.episode_id[slots] == self.episode_id[starts][:, None])
        )
        return slots, present

    def state_dict(self) -> dict[str, np.ndarray | int | bool]:
        """All contents as numpy arrays and scalars (no pickle)."""
        return {
            "obs": self.obs.copy(),
            "action": self.action.copy(),
            "reward": self.reward.copy(),
            "terminated": self.terminated.copy(),
            "truncated": self.truncated.copy(),
            "episode_start": self.episode_start.copy(),
            "episode_id": self.episode_id.copy(),
            "step_id": self.step_id.copy(),
            "hidden": self.hidden.copy(),
            "writes": int(self.writes),
            "episodes": int(self.episodes),
            "open": bool(self._open),
        }

    def load_state_dict(self, state: dict) -> None:
        """Restore from :meth:`state_dict`; shapes must match this store."""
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
        self.writes = int(state["writes"])
        self.episodes = int(state["episodes"])
        self._open = bool(state["open"])
