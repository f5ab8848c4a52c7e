"""gym 0.7.4's TimeLimit: done=True at the limit, nothing in info to say why."""

import time

from gym.core import Wrapper


class TimeLimit(Wrapper):
    def __init__(self, env, max_episode_seconds=None, max_episode_steps=None):
        super().__init__(env)
        self._max_episode_seconds = max_episode_seconds
        self._max_episode_steps = max_episode_steps
        self._elapsed_steps = 0
        self._episode_started_at = None

    def _past_limit(self):
        if self._max_episode_steps is not None and self._max_episode_steps <= self._elapsed_steps:
            return True
        if self._max_episode_seconds is not None:
            return self._max_episode_seconds <= time.time() - self._episode_started_at
        return False

    def _step(self, action):
        assert self._episode_started_at is not None, "Cannot call env.step() before reset()"
        observation, reward, done, info = self.env.step(action)
        self._elapsed_steps += 1
        if self._past_limit():
            done = True
        return observation, reward, done, info

    def _reset(self):
        self._episode_started_at = time.time()
        self._elapsed_steps = 0
        return self.env.reset()
