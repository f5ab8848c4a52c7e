"""The actor: steps one env epsilon-greedily with a recurrent state, and feeds the replay.

The actor sees the learner only through a policy network it reads (in one process the learner's
online network itself; in a separate process a copy refreshed with ``load_state_dict``). It runs
that network in eval mode (batch-norm running statistics, see :mod:`kartrl.model`), carries the
LSTM state from step to step, and resets it to zero at each episode start. The state advances on
every frame, also when the action is random, so it always summarises the frames actually seen.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from kartrl.envs.state import get_env_state, set_env_state
from kartrl.model import DRQN
from kartrl.replay.buffer import SequenceReplay
from kartrl.train.policy import epsilon_greedy

__all__ = ["Actor", "StepResult", "as_frame"]


def as_frame(obs: Any, shape: tuple[int, int]) -> np.ndarray:
    """Check that ``obs`` is an ``(H, W)`` (or ``(H, W, 1)``) uint8 frame of ``shape``."""
    frame = np.asarray(obs)
    if frame.ndim == 3 and frame.shape[-1] == 1:
        frame = frame[..., 0]
    if frame.shape != tuple(shape) or frame.dtype != np.uint8:
        raise ValueError(
            f"observation {frame.dtype}{frame.shape} does not match the network input "
            f"uint8{tuple(shape)}: wrap the env to produce grey frames of that size"
        )
    return frame


@dataclass
class StepResult:
    """One env step: the reward, and the finished episode's row when it ended."""

    reward: float
    done: bool
    episode: dict[str, Any] | None = None
    info: dict[str, Any] = field(default_factory=dict)


class Actor:
    """Epsilon-greedy recurrent actor for one Gymnasium env.

    Args:
        env: a Gymnasium env with ``(H, W)`` uint8 observations and a ``Discrete`` action space.
        policy: the Q network to act with.
        replay: where transitions go (``None``: act only).
        rng: random generator for exploration.
        obs_shape: expected ``(H, W)``.
        stall_is_terminal: store an episode cut off because the kart got stuck
            (``info["stalled"]``, the simulator's no-new-landmark DNF) as terminated, so the
            learner does not bootstrap past it: getting stuck ends the race, it is not a time
            limit. Time-limit truncations still bootstrap.
        finish_is_terminal: store a finished race (``info["finished"]``) as terminated. With
            ``False`` it is stored as truncated, and the learner bootstraps past the finish line
            as it does past every other lap's line.
        reward_clip: store rewards clipped to ``[-reward_clip, reward_clip]`` (``0``: as they
            come). The episode's reported reward is always the env's own.
    """

    def __init__(
        self,
        env: gym.Env,
        policy: DRQN,
        replay: SequenceReplay | None,
        rng: np.random.Generator,
        obs_shape: tuple[int, int],
        stall_is_terminal: bool = False,
        finish_is_terminal: bool = True,
        reward_clip: float = 0.0,
    ):
        if not isinstance(env.action_space, gym.spaces.Discrete):
            raise ValueError(f"need a Discrete action space, got {env.action_space}")
        self.env = env
        self.policy = policy
        self.replay = replay
        self.rng = rng
        self.obs_shape = tuple(obs_shape)
        self.stall_is_terminal = bool(stall_is_terminal)
        self.finish_is_terminal = bool(finish_is_terminal)
        self.reward_clip = float(reward_clip)
        self.n_actions = int(env.action_space.n)
        self.obs: np.ndarray | None = None
        self.state = None
        self.episode_start = True
        self._ep_reward = 0.0
        self._ep_length = 0

    @property
    def device(self) -> torch.device:
        return next(self.policy.parameters()).device

    def reset(self, seed: int | None = None) -> None:
        """Start a new episode: reset the env and zero the recurrent state."""
        obs, _ = self.env.reset(seed=seed)
        self.obs = as_frame(obs, self.obs_shape)
        self.state = self.policy.initial_state(1, self.device)
        self.episode_start = True
        self._ep_reward = 0.0
        self._ep_length = 0

    def _hidden_array(self) -> np.ndarray | None:
        if self.replay is None or not self.replay.stores_state:
            return None
        h, c = self.state
        return torch.stack([h[0, 0], c[0, 0]]).cpu().numpy()

    def step(self, epsilon: float, step: int = 0) -> StepResult:
        """Act once, store the transition, and reset the env when the episode ends.

        Args:
            epsilon: exploration rate for this step.
            step: the global env-step counter (recorded in the episode row).
        """
        if self.obs is None:
            self.reset()
        hidden = self._hidden_array()
        if self.policy.training:
            self.policy.eval()
        frame = torch.from_numpy(self.obs).to(self.device)
        q, self.state = self.policy.step(frame, self.state)
        action = epsilon_greedy(q[0], epsilon, self.rng)
        obs, reward, terminated, truncated, info = self.env.step(action)
        reward = float(reward)
        next_frame = as_frame(obs, self.obs_shape)
        if self.replay is not None:
            stuck = self.stall_is_terminal and truncated and bool(info.get("stalled", False))
            cut = truncated and not stuck
            end = terminated or stuck
            if end and not self.finish_is_terminal and bool(info.get("finished", False)):
                end, cut = False, True
            stored = reward
            if self.reward_clip > 0:
                stored = min(max(reward, -self.reward_clip), self.reward_clip)
            self.replay.add(self.obs, action, stored, end, cut, self.episode_start, hidden)
        self._ep_reward += reward
        self._ep_length += 1
        self.episode_start = False
        self.obs = next_frame
        if not (terminated or truncated):
            return StepResult(reward, False, None, info)
        if self.replay is not None:
            self.replay.add_last(next_frame, self._hidden_array())
        row = self._episode_row(info, epsilon, step)
        self.obs = None
        return StepResult(reward, True, row, info)

    def state_dict(self) -> dict[str, Any]:
        """What an exact resume needs: the env's state (when the env can be frozen, see
        :mod:`kartrl.envs.state`), also between episodes, where it holds the random state the
        next start is drawn from; and, inside an episode, the current frame, the LSTM state and
        the episode's running reward and length. Arrays stay numpy; the rest is JSON-able."""
        env_state = get_env_state(self.env)
        if env_state is None or self.obs is None:
            return {"in_episode": False, "env": env_state}
        h, c = self.state
        return {
            "in_episode": True,
            "env": env_state,
            "obs": self.obs.copy(),
            "h": h.detach().cpu().numpy(),
            "c": c.detach().cpu().numpy(),
            "episode_start": bool(self.episode_start),
            "ep_reward": float(self._ep_reward),
            "ep_length": int(self._ep_length),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Continue where :meth:`state_dict` was taken: inside the episode, or (between
        episodes, or for an env that cannot be frozen) with a new episode at the next step."""
        if state.get("env") is not None:
            set_env_state(self.env, state["env"])
        if not state.get("in_episode"):
            self.obs = None
            return
        self.obs = as_frame(state["obs"], self.obs_shape)
        self.state = (
            torch.as_tensor(state["h"]).to(self.device),
            torch.as_tensor(state["c"]).to(self.device),
        )
        self.episode_start = bool(state["episode_start"])
        self._ep_reward = float(state["ep_reward"])
        self._ep_length = int(state["ep_length"])

    def _episode_row(self, info: dict[str, Any], epsilon: float, step: int) -> dict[str, Any]:
        return {
            "step": int(step),
            "reward": self._ep_reward,
            "length": self._ep_length,
            "landmarks": int(info.get("landmark", -1)),
            "laps": int(info.get("laps_completed", -1)),
            "finished": bool(info.get("finished", False)),
            "race_time": float(info.get("race_time", float("nan"))),
            "epsilon": float(epsilon),
            "wall_time": time.time(),
        }
