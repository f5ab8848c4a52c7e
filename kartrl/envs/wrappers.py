"""One-purpose wrappers. The same chain serves training, evaluation and racing."""

from __future__ import annotations

import cv2
import gymnasium as gym
import numpy as np
from gymnasium import spaces

from kartrl.envs.actions import action_set


class DiscreteActions(gym.ActionWrapper, gym.utils.RecordConstructorArgs):
    """Turn a named set of controller vectors into ``Discrete(n)`` (see :mod:`kartrl.envs.actions`).

    For envs whose action is a Mario Kart 64 controller vector ``[stick x, stick y, A, B, R]``.
    """

    def __init__(self, env: gym.Env, name: str = "paper"):
        gym.utils.RecordConstructorArgs.__init__(self, name=name)
        gym.ActionWrapper.__init__(self, env)
        self.action_names, self.vectors = action_set(name)
        self.action_set_name = name
        self.action_space = spaces.Discrete(len(self.vectors))

    def action(self, action):
        return self.vectors[int(action)]


class GrayResize(gym.ObservationWrapper, gym.utils.RecordConstructorArgs):
    """Grey-scale (BT.601, as ``cv2.COLOR_RGB2GRAY``) and resize image observations to ``(H, W)``.

    The built-in simulator draws straight at the network's size instead; this wrapper is for
    envs that only render at their own size (Mario Kart 64, CarRacing, any Gymnasium env).
    """

    def __init__(self, env: gym.Env, size: tuple[int, int]):
        gym.utils.RecordConstructorArgs.__init__(self, size=size)
        gym.ObservationWrapper.__init__(self, env)
        self.size = (int(size[0]), int(size[1]))
        self.observation_space = spaces.Box(0, 255, self.size, np.uint8)

    def observation(self, obs):
        obs = np.asarray(obs, np.uint8)
        if obs.ndim == 3 and obs.shape[2] == 3:
            obs = cv2.cvtColor(obs, cv2.COLOR_RGB2GRAY)
        elif obs.ndim == 3:
            obs = obs[..., 0]
        h, w = self.size
        if obs.shape != (h, w):
            obs = cv2.resize(obs, (w, h), interpolation=cv2.INTER_AREA)
        return obs


class FrameSkip(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Repeat each action for ``skip`` frames, sum the rewards and keep the last observation.

    The paper's frame skip k = 3 is ``skip = 4`` (one frame kept out of every k + 1). The
    built-in simulator skips internally without drawing the skipped frames.
    """

    def __init__(self, env: gym.Env, skip: int):
        gym.utils.RecordConstructorArgs.__init__(self, skip=skip)
        gym.Wrapper.__init__(self, env)
        if int(skip) < 1:
            raise ValueError(f"frame skip must be at least 1, got {skip}")
        self.skip = int(skip)

    def step(self, action):
        total = 0.0
        for _ in range(self.skip):
            obs, reward, terminated, truncated, info = self.env.step(action)
            total += float(reward)
            if terminated or truncated:
                break
        return obs, total, terminated, truncated, info
