"""``SequenceReplay``: the frame store and the sequence sampler behind one small interface."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from kartrl.replay.batch import SequenceBatch
from kartrl.replay.frame_store import FrameStore
from kartrl.replay.priorities import make_priority
from kartrl.replay.sampler import SequenceSampler

if TYPE_CHECKING:
    from kartrl.config import ReplayConfig

__all__ = ["SequenceReplay", "replay_bytes"]


class SequenceReplay:
    """Sequence replay built from a :class:`~kartrl.config.ReplayConfig`.

    The actor calls :meth:`add` for every step and :meth:`add_last` with the final frame of an
    episode; the learner calls :meth:`sample` and then :meth:`update_priorities` (which changes
    priorities only for rules that learn from TD errors, like ``td``).
    :meth:`state_dict` returns a flat ``{"store/obs": array, ..., "sampler/leaves": array}`` dict
    of numpy arrays and scalars that maps one-to-one onto HDF5 datasets.

    Args:
        cfg: replay section of the config.
        obs_shape: ``(H, W)`` of the frames.
        hidden_size: the model's LSTM size (stored only when ``cfg.initial_state == "stored"``).
        streams: how many envs feed it; each writes its own stream (``stream=`` of :meth:`add`)
            and sequences never cross streams.
    """

    def __init__(
        self,
        cfg: ReplayConfig,
        obs_shape: tuple[int, int],
        hidden_size: int = 0,
        streams: int = 1,
    ):
        self.cfg = cfg
        stored = cfg.initial_state == "stored"
        self.store = FrameStore(cfg.capacity, obs_shape, hidden_size if stored else 0, streams)
        self.sampler = SequenceSampler(
            self.store,
            cfg.seq_len,
            cfg.burn_in,
            rule=make_priority(cfg),
            stored_state=stored,
        )

    @property
    def stores_state(self) -> bool:
        """Whether the actor should pass its LSTM state with each frame."""
        return self.store.hidden_size > 0

    def __len__(self) -> int:
        """Frames currently held."""
        return len(self.store)

    @property
    def num_sequences(self) -> int:
        """Sequence starts that can be sampled."""
        return self.sampler.num_valid

    @property
    def inserted(self) -> int:
        """Frames written since the replay was made, over all streams (the rate limiter's
        denominator)."""
        return int(self.store.writes.sum())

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
    ) -> None:
        """Store one step; see :meth:`FrameStore.add`."""
        slot = self.store.add(
            obs, action, reward, terminated, truncated, episode_start, hidden, stream
        )
        self.sampler.on_add(slot)

    def add_last(self, obs: np.ndarray, hidden: np.ndarray | None = None, stream: int = 0) -> None:
        """Store the final frame of the episode that just ended."""
        self.sampler.on_add(self.store.add_last(obs, hidden, stream))

    def add_chunk(self, chunk: dict[str, np.ndarray]) -> int:
        """Store a run of steps and final frames at once (an actor process's chunk, see
        :mod:`kartrl.train.chunks`: ``action == -1`` marks a final frame), each in its stream,
        and refresh the sampler once for all of them; returns the frames written. The replay
        ends up as if they were added one by one."""
        hidden = chunk.get("hidden")
        store, slots = self.store, []
        for j in range(len(chunk["action"])):
            h = None if hidden is None else hidden[j]
            stream = int(chunk["stream"][j])
            if chunk["action"][j] < 0:
                slots.append(store.add_last(chunk["obs"][j], h, stream))
            else:
                slots.append(store.add(chunk["obs"][j], int(chunk["action"][j]),
                                       float(chunk["reward"][j]), bool(chunk["terminated"][j]),
                                       bool(chunk["truncated"][j]),
                                       bool(chunk["episode_start"][j]), h, stream))  # fmt: skip
        self.sampler.on_slots(np.asarray(slots, np.int64))  # every start they reach, once
        return len(slots)

    def abandon(self, stream: int) -> int:
        """Drop ``stream``'s episode in progress (see :meth:`FrameStore.abandon`); returns how
        many frames were dropped. Everything else in the replay stays."""
        dropped = self.store.abandon(stream)
        self.sampler.on_slots(dropped)
        return len(dropped)

    def sample(self, batch_size: int, rng: np.random.Generator, beta: float = 1.0) -> SequenceBatch:
        """A minibatch of sequences; ``beta`` is the importance-sampling exponent (``td``)."""
        return self.sampler.sample(batch_size, rng, beta)

    def update_priorities(self, batch: SequenceBatch, abs_td: np.ndarray) -> None:
        """Feed back per-step ``|TD error|`` ``(N, L)`` of ``batch`` to the priority rule."""
        self.sampler.update_priorities(
            batch.starts.cpu().numpy(),
            batch.start_ids.cpu().numpy(),
            abs_td,
            batch.loss_mask.cpu().numpy(),
        )

    def state_dict(self) -> dict[str, np.ndarray | int | float | bool]:
        """Flat dict of arrays and scalars under ``store/`` and ``sampler/``."""
        out: dict = {f"store/{k}": v for k, v in self.store.state_dict().items()}
        out.update({f"sampler/{k}": v for k, v in self.sampler.state_dict().items()})
        return out

    def load_state_dict(self, state: dict) -> None:
        """Restore from :meth:`state_dict` (e.g. read back from HDF5)."""
        self.store.load_state_dict(
            {k[len("store/") :]: v for k, v in state.items() if k.startswith("store/")}
        )
        self.sampler.load_state_dict(
            {k[len("sampler/") :]: v for k, v in state.items() if k.startswith("sampler/")}
        )


def replay_bytes(cfg: ReplayConfig, obs_shape: tuple[int, int], hidden_size: int = 0) -> int:
    """The bytes a :class:`SequenceReplay` of ``cfg`` holds once full, without allocating it:
    every slot's frame and step data (:class:`FrameStore`, the LSTM state too when
    ``cfg.initial_state == "stored"``), its validity flag and the priority tree's nodes."""
    frames = cfg.capacity
    hidden = hidden_size if cfg.initial_state == "stored" else 0
    per_slot = int(np.prod(obs_shape))  # the frame, uint8
    per_slot += 8 + 4 + 3 + 8 + 8  # action int64, reward float32, 3 flags, episode and step ids
    per_slot += 2 * hidden * 2  # (h, c) as float16
    per_slot += 1  # the sampler's validity flag
    tree = 2 * (1 << max(0, (frames - 1).bit_length())) * 8  # the sum tree's float64 nodes
    return frames * per_slot + tree
