"""The env recipe of a config: one factory that training, evaluation, races and pictures share
(after CleanRL's ``make_env`` thunk), so their preprocessing can never differ."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym

from kartrl.config import Config
from kartrl.envs.adapters import make_agent_env, parse_env_kwargs
from kartrl.envs.registry import env_kind

__all__ = ["EnvFactory", "make_env_factory"]

EnvFactory = Callable[..., gym.Env]
"""Returns a new env; keyword arguments add to the env kwargs (``factory(stall_seconds=3)``)."""


def make_env_factory(
    cfg: Config, render_mode: str | None = None, *, start_jitter: bool | None = None
) -> EnvFactory:
    """A factory for the env of the config's env section, any kind (see
    :func:`kartrl.envs.adapters.make_agent_env`), seeded with ``run.seed``.

    Args:
        cfg: the config; its ``env`` section says what to build.
        render_mode: ``"rgb_array"`` to record full-size colour frames.
        start_jitter: where the env kind has varied starts, ``True`` or ``False`` overrides
            ``env.start_jitter`` (races always jitter, pictures never); other kinds ignore it.

    Keyword arguments given to the factory add to the env kwargs (the training env's
    ``stall_seconds``); they win over ``env.kwargs``.
    """
    kind = env_kind(cfg.env.kind)
    kwargs: dict[str, Any] = parse_env_kwargs(cfg.env.kwargs)  # fail at once on bad text
    if kind.start_jitter:
        kwargs = {"start_jitter": cfg.env.start_jitter, **kwargs}
        if start_jitter is not None:
            kwargs["start_jitter"] = start_jitter

    def factory(**extra: Any) -> gym.Env:
        env = make_agent_env(
            cfg.env.kind,
            track=cfg.env.track,
            obs_size=cfg.obs_shape,
            grayscale=True,
            frame_skip=cfg.env.frame_skip,
            action_set=cfg.env.action_set,
            seed=cfg.run.seed,
            render_mode=render_mode,
            env_kwargs={**kwargs, **extra},
        )
        if cfg.env.max_episode_steps is not None:
            env = gym.wrappers.TimeLimit(env, cfg.env.max_episode_steps)
        return env

    return factory
