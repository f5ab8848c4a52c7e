"""Acting: the epsilon-greedy choice (one implementation for training and racing) and a
recurrent policy that carries its LSTM state between calls."""

from __future__ import annotations

import numpy as np
import torch

from kartrl.model import DRQN

__all__ = ["RecurrentPolicy", "epsilon_greedy"]


def epsilon_greedy(q: np.ndarray | torch.Tensor, epsilon: float, rng: np.random.Generator) -> int:
    """A uniformly random action with probability ``epsilon``, else ``argmax q``.

    One uniform draw is taken every call (and one more for a random action), so a run's random
    stream does not depend on the values of ``q``.
    """
    if rng.random() < epsilon:
        return int(rng.integers(len(q)))
    return int(q.argmax())


class RecurrentPolicy:
    """Wraps a :class:`DRQN` in eval mode and carries its LSTM state between calls.

    Call :meth:`reset` at every episode start and :meth:`act` once per observation. It is a
    driver of the race protocol (:func:`kartrl.evaluate.protocol.run_episode`) on any env with
    the network's observations.

    Args:
        model: the Q network (put into eval mode).
        epsilon: exploration rate (0: greedy, as in the paper's evaluation).
        seed: seed of the exploration generator.
    """

    name = "drqn"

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

    def reset(self, env=None) -> None:
        """Forget the past: zero recurrent state."""
        self.state = self.model.initial_state(1, self.device)

    def act(self, obs: np.ndarray, info: dict | None = None) -> int:
        """The action for one ``(H, W)`` uint8 frame (``info`` is not used)."""
        if self.state is None:
            self.reset()
        q, self.state = self.model.step(
            torch.as_tensor(np.asarray(obs)).to(self.device), self.state
        )
        self.last_q = q[0].cpu().numpy()
        return epsilon_greedy(self.last_q, self.epsilon, self.rng)
