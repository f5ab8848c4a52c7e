"""An acting policy for evaluation and racing: greedy (epsilon 0 by default), recurrent."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from kartrl.model import DRQN

__all__ = ["RecurrentPolicy", "load_policy"]


class RecurrentPolicy:
    """Wraps a :class:`DRQN` in eval mode and carries its LSTM state between calls.

    Call :meth:`reset` at every episode start and :meth:`act` once per observation.

    Args:
        model: the Q network (put into eval mode).
        epsilon: exploration rate (0: greedy, as in the paper's evaluation).
        seed: seed of the exploration generator.
    """

    def __init__(self, model: DRQN, epsilon: float = 0.0, seed: int | None = None):
        self.model = model.eval()
        self.epsilon = float(epsilon)
        self.rng = np.random.default_rng(seed)
        self.device = next(model.parameters()).device
        self.state = None
        self.last_q: np.ndarray | None = None

    @property
    def obs_shape(self) -> tuple[int, int]:
        return self.model.obs_shape

    @property
    def n_actions(self) -> int:
        return self.model.n_actions

    def reset(self) -> None:
        """Forget the past: zero recurrent state."""
        self.state = self.model.initial_state(1, self.device)

    def act(self, obs: np.ndarray) -> int:
        """The action for one ``(H, W)`` uint8 frame."""
        if self.state is None:
            self.reset()
        q, self.state = self.model.step(
            torch.as_tensor(np.asarray(obs)).to(self.device), self.state
        )
        self.last_q = q[0].cpu().numpy()
        if self.epsilon > 0 and self.rng.random() < self.epsilon:
            return int(self.rng.integers(self.n_actions))
        return int(self.last_q.argmax())


def load_policy(
    path: str | Path, epsilon: float = 0.0, device: str = "cpu", seed: int | None = None
) -> RecurrentPolicy:
    """A :class:`RecurrentPolicy` from a checkpoint file (or a run folder: its latest one)."""
    from kartrl.runs import load_checkpoint

    ckpt = load_checkpoint(path, device=device)
    return RecurrentPolicy(ckpt.model, epsilon=epsilon, seed=seed)
