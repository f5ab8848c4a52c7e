"""The typed minibatch of sequences the learner consumes (SB3-style samples of tensors)."""

from __future__ import annotations

from dataclasses import dataclass, fields

import torch

__all__ = ["SequenceBatch"]


@dataclass
class SequenceBatch:
    """``N`` sequences of ``L`` steps; step ``k`` of a sequence is ``(o_k, a_k, r_k, ...)``.

    Attributes:
        obs: ``(N, L, H, W)`` uint8 frames; frames past the end of an episode are zeros.
        actions: ``(N, L)`` int64 actions (0 where no step was taken).
        rewards: ``(N, L)`` float32 rewards.
        terminated: ``(N, L)`` float32, 1 where the step ended the episode (no bootstrap).
        loss_mask: ``(N, L)`` float32, 1 on steps that get a TD loss: never the burn-in steps
            ``0 .. B-1``, never the last step ``L-1`` (it only gives the target of ``L-2``),
            never a step after the episode ended or not yet followed by its next frame.
        weights: ``(N,)`` float32 importance-sampling weights (ones unless ``td`` priority).
        starts: ``(N,)`` int64 start slots in the frame store (for priority updates).
        start_ids: ``(N,)`` int64 global write numbers of the start slots (detects overwrites).
        initial_state: stored LSTM state ``(h, c)``, each ``(1, N, hidden)``; ``None`` means the
            zero state.
        burn_in: number of burn-in steps ``B``.
    """

    obs: torch.Tensor
    actions: torch.Tensor
    rewards: torch.Tensor
    terminated: torch.Tensor
    loss_mask: torch.Tensor
    weights: torch.Tensor
    starts: torch.Tensor
    start_ids: torch.Tensor
    initial_state: tuple[torch.Tensor, torch.Tensor] | None
    burn_in: int

    def to(self, device: torch.device | str) -> SequenceBatch:
        """A copy with every tensor on ``device``."""
        moved = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, torch.Tensor):
                value = value.to(device, non_blocking=True)
            elif isinstance(value, tuple):
                value = tuple(v.to(device, non_blocking=True) for v in value)
            moved[f.name] = value
        return SequenceBatch(**moved)

    @property
    def batch_size(self) -> int:
        return int(self.obs.shape[0])

    @property
    def seq_len(self) -> int:
        return int(self.obs.shape[1])
