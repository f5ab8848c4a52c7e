"""The actor: steps N envs epsilon-greedily with one batched forward of the recurrent network,
and feeds the replay, each env into its own stream.

The envs are a Gymnasium :class:`~gymnasium.vector.SyncVectorEnv` with ``SAME_STEP`` autoreset:
an env whose episode ends is reset in the same step, its last frame arriving in ``final_obs``,
so the actor stores that frame, starts the env's next episode with a zero LSTM state and never
waits for an episode boundary. The sub-envs stay in this process (``SyncVectorEnv``, not
``AsyncVectorEnv``): acting in parallel is the job of the actor processes of
:mod:`kartrl.train.distributed`, and an in-process env can be frozen for an exact resume.

The actor sees the learner only through a policy network it reads (in one process the learner's
online network itself; in an actor process a copy refreshed with ``load_state_dict``), run in
eval mode (batch-norm running statistics, see :mod:`kartrl.model`). Each env has its own LSTM
state, reset to zero at its episode start, and its own exploration generator; the state advances
on every frame, also when the action is random, so it always summarises the frames seen. With
``hold_longest > 1`` a random action is held for several decisions (εz-greedy,
:class:`~kartrl.train.policy.HeldExploration`); a hold ends with its episode.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium.vector import AutoresetMode, SyncVectorEnv

from kartrl.envs.state import get_env_state, set_env_state
from kartrl.model import DRQN
from kartrl.train.policy import HeldExploration, epsilon_greedy

__all__ = ["Actor", "StepResult", "as_frame", "make_vector_env"]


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


def make_vector_env(factory: Callable[[], gym.Env], n: int) -> SyncVectorEnv:
    """``n`` envs from ``factory`` as one ``SyncVectorEnv`` with ``SAME_STEP`` autoreset."""
    return SyncVectorEnv([factory] * n, copy=False, autoreset_mode=AutoresetMode.SAME_STEP)


def _env_info(infos: dict, i: int) -> dict:
    """Env ``i``'s own info out of a vector env's batched ``infos``."""
    out = {}
    for key, value in infos.items():
        if key.startswith("_") or not infos.get(f"_{key}", np.ones(i + 1, bool))[i]:
            continue
        out[key] = _env_info(value, i) if isinstance(value, dict) else value[i]
    return out


@dataclass
class StepResult:
    """One step of the N envs: their rewards, and the rows of the episodes that ended."""

    rewards: np.ndarray
    episodes: list[dict[str, Any]] = field(default_factory=list)

    @property
    def done(self) -> bool:
        return bool(self.episodes)


class Actor:
    """Epsilon-greedy recurrent actor for N envs.

    Args:
        envs: a :func:`make_vector_env` of N envs (or one ``gym.Env``, made a vector of one)
            with ``(H, W)`` uint8 observations and a ``Discrete`` action space.
        policy: the Q network to act with.
        replay: where transitions go (``add`` / ``add_last`` with ``stream=``, as
            :class:`~kartrl.replay.SequenceReplay` and the distributed actors' chunk recorder
            take them), or ``None``: act only.
        rngs: one exploration generator per env (or one shared by all).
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
        streams: the replay stream of each env (default ``0 .. N-1``).
        actor_id: written into episode rows (``actor``), with the env's index (``env``).
        hold_longest: hold each random action for up to this many decisions (``1``: plain
            epsilon-greedy; ``explore.hold_longest``).
        hold_exponent: the exponent of the hold lengths' distribution (``explore.hold_exponent``).
    """

    def __init__(
        self,
        envs: SyncVectorEnv | gym.Env,
        policy: DRQN,
        replay,
        rngs: np.random.Generator | Sequence[np.random.Generator],
        obs_shape: tuple[int, int],
        stall_is_terminal: bool = False,
        finish_is_terminal: bool = True,
        reward_clip: float = 0.0,
        streams: Sequence[int] | None = None,
        actor_id: int = 0,
        hold_longest: int = 1,
        hold_exponent: float = 2.0,
    ):
        if not isinstance(envs, gym.vector.VectorEnv):
            envs = make_vector_env(lambda env=envs: env, 1)
        if not isinstance(envs.single_action_space, gym.spaces.Discrete):
            raise ValueError(f"need a Discrete action space, got {envs.single_action_space}")
        self.envs = envs
        self.n = envs.num_envs
        self.policy = policy
        self.replay = replay
        self.rngs = list(rngs) if isinstance(rngs, Sequence) else [rngs] * self.n
        self.obs_shape = tuple(obs_shape)
        self.stall_is_terminal = bool(stall_is_terminal)
        self.finish_is_terminal = bool(finish_is_terminal)
        self.reward_clip = float(reward_clip)
        self.streams = list(streams) if streams is not None else list(range(self.n))
        self.actor_id = int(actor_id)
        self.n_actions = int(envs.single_action_space.n)
        self.hold = None  # plain epsilon-greedy: the random stream of runs without holds
        if hold_longest > 1:
            self.hold = HeldExploration(self.n, hold_exponent, hold_longest)
        self.obs: np.ndarray | None = None
        self.state = None
        self.episode_start = np.ones(self.n, bool)
        self._ep_reward = np.zeros(self.n)
        self._ep_length = np.zeros(self.n, np.int64)

    @property
    def device(self) -> torch.device:
        return next(self.policy.parameters()).device

    def reset(self, seeds: int | Sequence[int] | None = None) -> None:
        """Start a new episode in every env (env ``i`` from ``seeds[i]``, or ``seeds + i``)."""
        if isinstance(seeds, int):
            seeds = [seeds + i for i in range(self.n)]
        obs, _ = self.envs.reset(seed=None if seeds is None else list(seeds))
        self.obs = self._frames(obs)
        self.state = self.policy.initial_state(self.n, self.device)
        self.episode_start[:] = True
        self._ep_reward[:] = 0.0
        self._ep_length[:] = 0
        if self.hold is not None:
            self.hold.drop()

    def _frames(self, obs) -> np.ndarray:
        return np.stack([as_frame(o, self.obs_shape) for o in obs])

    def _hidden(self, i: int) -> np.ndarray | None:
        if self.replay is None or not self.replay.stores_state:
            return None
        h, c = self.state[:2]
        return torch.stack([h[0, i], c[0, i]]).cpu().numpy()

    def step(self, epsilon: float | Sequence[float], step: int = 0) -> StepResult:
        """Act once in every env, store the transitions, and start new episodes where they end.

        Args:
            epsilon: exploration rate for this step, one for all envs or one per env.
            step: the global env-step counter (recorded in the episode rows).
        """
        if self.obs is None:
            self.reset()
        eps = np.broadcast_to(np.asarray(epsilon, np.float64), (self.n,))
        hidden = [self._hidden(i) for i in range(self.n)]
        if self.policy.training:
            self.policy.eval()
        q, self.state = self.policy.step(torch.from_numpy(self.obs).to(self.device), self.state)
        actions = np.array([self._choose(i, q[i], float(eps[i])) for i in range(self.n)])
        obs, rewards, terminated, truncated, infos = self.envs.step(actions)
        result = StepResult(np.asarray(rewards, np.float64))
        for i in range(self.n):
            done = bool(terminated[i] or truncated[i])
            info = _env_info(infos["final_info"], i) if done else {}
            if self.replay is not None:
                self._store(i, actions[i], float(rewards[i]), bool(terminated[i]),
                            bool(truncated[i]), info, hidden[i])  # fmt: skip
            self._ep_reward[i] += float(rewards[i])
            self._ep_length[i] += 1
            self.episode_start[i] = False
            if done:
                if self.replay is not None:
                    last = as_frame(infos["final_obs"][i], self.obs_shape)
                    self.replay.add_last(last, self._hidden(i), stream=self.streams[i])
                result.episodes.append(self._episode_row(i, info, float(eps[i]), step))
                self._new_episode(i)
        self.obs = self._frames(obs)
        return result

    def _choose(self, i: int, q: torch.Tensor, epsilon: float) -> int:
        if self.hold is None:
            return epsilon_greedy(q, epsilon, self.rngs[i])
        return self.hold.choose(i, q, epsilon, self.rngs[i])

    def _store(self, i, action, reward, terminated, truncated, info, hidden) -> None:
        stuck = self.stall_is_terminal and truncated and bool(info.get("stalled", False))
        cut = truncated and not stuck
        end = terminated or stuck
        if end and not self.finish_is_terminal and bool(info.get("finished", False)):
            end, cut = False, True
        if self.reward_clip > 0:
            reward = min(max(reward, -self.reward_clip), self.reward_clip)
        self.replay.add(self.obs[i], int(action), reward, end, cut, bool(self.episode_start[i]),
                        hidden, stream=self.streams[i])  # fmt: skip

    def _new_episode(self, i: int) -> None:
        for part in self.state:  # the LSTM's (h, c), and a frame stack's past frames
            part[:, i] = 0
        self.episode_start[i] = True
        self._ep_reward[i] = 0.0
        self._ep_length[i] = 0
        if self.hold is not None:
            self.hold.drop(i)

    def state_dict(self) -> dict[str, Any]:
        """What an exact resume needs: each env's state (when the env can be frozen, see
        :mod:`kartrl.envs.state`), its current frame and LSTM state, its episode's running
        reward and length, each exploration generator and each env's held action. Arrays stay
        numpy; the rest is JSON-able. Envs that cannot be frozen start a new episode on resume."""
        if self.obs is None:
            return {"in_episode": [False] * self.n, "env": [None] * self.n}
        envs = [get_env_state(env) for env in self.envs.envs]
        parts = {name: part.detach().cpu().numpy()
                 for name, part in zip(("h", "c", "past"), self.state, strict=False)}  # fmt: skip
        return {
            "in_episode": [state is not None for state in envs],
            "env": envs,
            "obs": self.obs.copy(),
            **parts,
            "episode_start": self.episode_start.tolist(),
            "ep_reward": self._ep_reward.tolist(),
            "ep_length": self._ep_length.tolist(),
            "rngs": [rng.bit_generator.state for rng in self.rngs],
            **(self.hold.state_dict() if self.hold is not None else {}),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Continue where :meth:`state_dict` was taken. Also reads the one-env state of
        checkpoints from before vectorized actors (schema 2), whose episode could be between
        two races."""
        if not isinstance(state.get("in_episode", False), list):
            state = _one_env_state(state, self.n)
        self.reset()
        for rng, saved in zip(self.rngs, state.get("rngs", []), strict=False):
            rng.bit_generator.state = saved
        if self.hold is not None:
            self.hold.load_state_dict(state)
        for i, (env, inside) in enumerate(zip(self.envs.envs, state["in_episode"], strict=True)):
            if state["env"][i] is not None:
                set_env_state(env, state["env"][i])
            if not inside:  # between episodes, or an env that cannot be frozen: start anew
                if self.hold is not None:
                    self.hold.drop(i)
                obs, _ = env.reset()
                self.obs[i] = as_frame(obs, self.obs_shape)
                continue
            self.obs[i] = as_frame(state["obs"][i], self.obs_shape)
            for name, part in zip(("h", "c", "past"), self.state, strict=False):
                part[:, i] = torch.as_tensor(state[name][:, i])
            self.episode_start[i] = bool(state["episode_start"][i])
            self._ep_reward[i] = float(state["ep_reward"][i])
            self._ep_length[i] = int(state["ep_length"][i])

    def _episode_row(self, i: int, info: dict[str, Any], epsilon: float, step: int) -> dict:
        return {
            "step": int(step),
            "reward": float(self._ep_reward[i]),
            "length": int(self._ep_length[i]),
            "landmarks": int(info.get("landmark", -1)),
            "laps": int(info.get("laps_completed", -1)),
            "finished": bool(info.get("finished", False)),
            "race_time": float(info.get("race_time", float("nan"))),
            "epsilon": float(epsilon),
            "wall_time": time.time(),
            "actor": self.actor_id,
            "env": i,
        }


def _one_env_state(state: dict[str, Any], n: int) -> dict[str, Any]:
    """The acting state of a schema-2 checkpoint (one env) in the vectorized layout."""
    if n != 1:
        raise ValueError(f"a one-env acting state cannot continue {n} envs")
    inside = bool(state.get("in_episode"))
    out = {"in_episode": [inside], "env": [state.get("env")]}
    if inside:
        out.update(obs=state["obs"][None], h=state["h"], c=state["c"],
                   episode_start=[state["episode_start"]], ep_reward=[state["ep_reward"]],
                   ep_length=[state["ep_length"]])  # fmt: skip
    return out
