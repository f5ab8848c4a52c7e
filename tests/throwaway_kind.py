"""A throw-away env kind for ``tests/test_architecture.py``: one module with a builder, as
``docs/architecture.md`` says a new adapter is; the test adds its one registry line."""

import gymnasium as gym
import numpy as np

from kartrl.envs.race_info import RaceInfo


class Corridor(gym.Env):
    """Walk right along a corridor: 2 steps right finish it (``finished``), 30 steps time out."""

    metadata = {"render_fps": 10}

    def __init__(self, length: int = 6):
        self.observation_space = gym.spaces.Box(0, 255, (40, 40, 3), np.uint8)
        self.action_space = gym.spaces.Discrete(2)
        self.length, self.x, self.t = length, 0, 0

    def _obs(self):
        frame = np.zeros((40, 40, 3), np.uint8)
        frame[:, : 6 * self.x + 4] = 200
        return frame

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.x, self.t = 0, 0
        return self._obs(), {}

    def step(self, action):
        self.x, self.t = self.x + int(action), self.t + 1
        done = self.x >= self.length
        return self._obs(), float(action), done, self.t >= 30 and not done, {"finished": done}


def make_corridor(*, frame_skip=None, render_mode=None, **kwargs) -> gym.Env:
    return RaceInfo(Corridor(**kwargs), frame_time=0.1)
