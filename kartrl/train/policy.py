"""Acting: the epsilon-greedy choice (one implementation for training and racing), its
temporally extended form for training (εz-greedy, random actions held for several decisions)
and a recurrent policy that carries its LSTM state between calls."""

from __future__ import annotations

import numpy as np
import torch

from kartrl.model import DRQN

__all__ = ["HeldExploration", "RecurrentPolicy", "epsilon_greedy", "hold_lengths"]


def epsilon_greedy(q: np.ndarray | torch.Tensor, epsilon: float, rng: np.random.Generator) -> int:
    """A uniformly random action with probability ``epsilon``, else ``argmax q``.

    One uniform draw is taken every call (and one more for a random action), so a run's random
    stream does not depend on the values of ``q``.
    """
    if rng.random() < epsilon:
        return int(rng.integers(len(q)))
    return int(q.argmax())


def hold_lengths(exponent: float, longest: int) -> np.ndarray:
    """The probabilities of holding a random action for 1, 2, ..., ``longest`` decisions:
    ``n ** -exponent``, normalised (a zeta distribution cut at ``longest``; 0: uniform)."""
    n = np.arange(1, longest + 1, dtype=np.float64)
    p = n**-exponent
    return p / p.sum()


class HeldExploration:
    """εz-greedy (Dabney, Ostrovski and Barreto 2021, "Temporally-extended ε-greedy
    exploration") for ``n_envs`` envs: a random action is held for ``n`` decisions, ``n`` drawn
    from :func:`hold_lengths`, so the random part of the behaviour brakes or steers for a
    stretch of road, not for one frame between greedy ones.

    An env that holds no action chooses as :func:`epsilon_greedy` does (one uniform draw, and
    for a random action one more), and on a random action also draws its length; an env that
    holds one takes it again without a draw. :meth:`drop` ends an env's hold (at its episode's
    end). With ``longest == 1`` every hold is one decision: epsilon-greedy with one more draw.
    """

    def __init__(self, n_envs: int, exponent: float = 2.0, longest: int = 1):
        self.p = hold_lengths(exponent, longest)
        self.action = np.zeros(n_envs, np.int64)
        self.left = np.zeros(n_envs, np.int64)  # decisions still to take the held action

    def choose(self, i: int, q: np.ndarray | torch.Tensor, epsilon: float,
               rng: np.random.Generator) -> int:  # fmt: skip
        """Env ``i``'s action from its Q values ``q`` at exploration rate ``epsilon``."""
        if self.left[i] > 0:
            self.left[i] -= 1
            return int(self.action[i])
        if rng.random() < epsilon:
            self.action[i] = rng.integers(len(q))
            self.left[i] = rng.choice(len(self.p), p=self.p)  # this decision is the first
            return int(self.action[i])
        return int(q.argmax())

    def drop(self, i: int | slice = slice(None)) -> None:
        """End env ``i``'s hold (default: every env's): its next decision chooses afresh."""
        self.left[i] = 0

    def state_dict(self) -> dict[str, list[int]]:
        return {"hold_action": self.action.tolist(), "hold_left": self.left.tolist()}

    def load_state_dict(self, state: dict) -> None:
        """Continue the holds of :meth:`state_dict`; a state without them holds nothing."""
        self.action[:] = state.get("hold_action", 0)
        self.left[:] = state.get("hold_left", 0)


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
