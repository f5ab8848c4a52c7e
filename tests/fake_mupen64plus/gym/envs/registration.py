"""gym 0.7.4 registration: tags['wrapper_config.TimeLimit.max_episode_steps'] → TimeLimit."""

import importlib

from gym import error

_registry = {}


class EnvSpec:
    def __init__(self, id, entry_point=None, tags=None, nondeterministic=False, kwargs=None):
        self.id = id
        self.entry_point = entry_point
        self.tags = tags or {}
        self.nondeterministic = nondeterministic
        self._kwargs = kwargs or {}
        self.max_episode_steps = self.tags.get("wrapper_config.TimeLimit.max_episode_steps")

    def make(self):
        module, _, name = self.entry_point.partition(":")
        env = getattr(importlib.import_module(module), name)(**self._kwargs)
        env.spec = self
        return env


def register(id, **kwargs):
    if id in _registry:
        raise error.Error(f"Cannot re-register id: {id}")
    _registry[id] = EnvSpec(id, **kwargs)


def spec(id):
    if id not in _registry:
        raise error.UnregisteredEnv(f"No registered env with id: {id}")
    return _registry[id]


def make(id):
    env_spec = spec(id)
    env = env_spec.make()
    if env_spec.max_episode_steps is not None:
        from gym.wrappers.time_limit import TimeLimit

        env = TimeLimit(env, max_episode_steps=env_spec.max_episode_steps)
    return env
