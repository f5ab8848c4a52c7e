"""gym 0.7.4's Env: public methods call the underscore methods subclasses implement."""


class Env:
    metadata = {"render.modes": []}
    spec = None
    action_space = None
    observation_space = None

    def step(self, action):
        return self._step(action)

    def reset(self):
        return self._reset()

    def render(self, mode="human", close=False):
        return self._render(mode=mode, close=close)

    def close(self):
        return self._close()

    def _render(self, mode="human", close=False):
        return None

    def _close(self):
        return None

    @property
    def unwrapped(self):
        return self


class Wrapper(Env):
    def __init__(self, env):
        self.env = env
        self.metadata = env.metadata
        self.action_space = env.action_space
        self.observation_space = env.observation_space
        self.spec = env.spec

    def _step(self, action):
        return self.env.step(action)

    def _reset(self):
        return self.env.reset()

    def _render(self, mode="human", close=False):
        return self.env.render(mode, close)

    def _close(self):
        return self.env.close()

    @property
    def unwrapped(self):
        return self.env.unwrapped
