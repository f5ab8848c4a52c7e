"""Tiny Gymnasium envs with pixel observations, for the ``gym:<id>`` adapter tests.

Importing this module registers them, so ``gym:pixel_envs:PixelRace-v0`` (Gymnasium's
``module:EnvName-vN`` form) finds them as ``gymnasium.make`` would.
"""

import gymnasium as gym
import numpy as np
from gymnasium import spaces

H, W = 32, 40


class PixelRace(gym.Env):
    """A white square on a grey strip: action 0 waits, 1 moves right, 2 moves left.

    Terminated when the square reaches the right edge; the start row comes from the seed.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(self, render_mode=None):
        self.render_mode = render_mode
        self.observation_space = spaces.Box(0, 255, (H, W, 3), np.uint8)
        self.action_space = spaces.Discrete(3)
        self._x, self._y = 0, 0

    def _obs(self):
        frame = np.full((H, W, 3), 90, np.uint8)
        frame[self._y : self._y + 4, self._x : self._x + 4] = 255
        return frame

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._x, self._y = 0, int(self.np_random.integers(0, H - 4))
        return self._obs(), {}

    def step(self, action):
        self._x = int(np.clip(self._x + (0, 2, -2)[int(action)], 0, W - 4))
        terminated = self._x >= W - 4
        return self._obs(), 1.0 if int(action) == 1 else -0.1, terminated, False, {}

    def render(self):
        return self._obs() if self.render_mode == "rgb_array" else None


class DictPixels(PixelRace):
    """The image and a speed: a ``Dict`` observation with one image entry."""

    def __init__(self, render_mode=None, images=1):
        super().__init__(render_mode)
        entries = {
            f"camera{i}" if images > 1 else "camera": self.observation_space for i in range(images)
        }
        entries["speed"] = spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.observation_space = spaces.Dict(entries)

    def _obs(self):
        frame = super()._obs()
        obs = {k: frame for k in self.observation_space.spaces if k.startswith("camera")}
        obs["speed"] = np.zeros(1, np.float32)
        return obs


class RGBAPixels(PixelRace):
    """Four channels (RGBA)."""

    def __init__(self, render_mode=None):
        super().__init__(render_mode)
        self.observation_space = spaces.Box(0, 255, (H, W, 4), np.uint8)

    def _obs(self):
        frame = super()._obs()
        return np.concatenate([frame, np.full((H, W, 1), 255, np.uint8)], axis=2)


class ContinuousPixels(PixelRace):
    """Pixels, but a continuous action."""

    def __init__(self, render_mode=None):
        super().__init__(render_mode)
        self.action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)

    def step(self, action):
        return super().step(1 if float(np.asarray(action).reshape(-1)[0]) > 0 else 0)


def _register(name, entry, **kwargs):
    if name not in gym.registry:
        gym.register(name, entry_point=entry, max_episode_steps=50, kwargs=kwargs)


_register("kartrl_test/PixelRace-v0", PixelRace)
_register("kartrl_test/DictPixels-v0", DictPixels)
_register("kartrl_test/TwoCameras-v0", DictPixels, images=2)
_register("kartrl_test/RGBAPixels-v0", RGBAPixels)
_register("kartrl_test/ContinuousPixels-v0", ContinuousPixels)
