"""The built-in simulator as an agent env: the ``kart`` entry of :mod:`kartrl.envs.registry`."""

from __future__ import annotations

import gymnasium as gym

from kartrl.envs.sim.kart_env import KartEnv
from kartrl.envs.wrappers import DiscreteActions
from kartrl.errors import KartrlError, first_line

__all__ = ["make_env", "make_kart_env"]


def make_env(
    track: str = "farm",
    *,
    obs_size: tuple[int, int] = (240, 320),
    grayscale: bool = True,
    frame_skip: int = 4,
    action_set: str | None = "paper",
    seed: int | None = None,
    render_mode: str | None = None,
    **env_kwargs,
) -> gym.Env:
    """The built-in simulator, preprocessed for an agent.

    Args:
        track: ``farm``, ``raceway``, ``mountain`` or a track JSON file.
        obs_size: ``(height, width)`` the screen is drawn at (the paper: 240×320).
        grayscale: grey observations of shape ``(H, W)``.
        frame_skip: game frames each action is held for (the paper's k = 3 is 4).
        action_set: a named discrete set (``paper``, ``mk64``, ``fine``) or ``None`` for the
            raw controller ``Box``.
        seed: seeds the first ``reset`` and the action space.
        render_mode: ``"rgb_array"`` to record full-size colour frames with ``render()``.
        **env_kwargs: any other :class:`~kartrl.envs.sim.kart_env.KartEnv` argument.
    """
    env: gym.Env = KartEnv(
        track=track,
        obs_size=obs_size,
        grayscale=grayscale,
        frame_skip=frame_skip,
        render_mode=render_mode,
        **env_kwargs,
    )
    if action_set is not None:
        env = DiscreteActions(env, action_set)
    if seed is not None:
        env.reset(seed=seed)
        env.action_space.seed(seed)
    return env


def make_kart_env(
    *,
    track: str,
    obs_size: tuple[int, int],
    grayscale: bool,
    frame_skip: int | None,
    action_set: str | None,
    render_mode: str | None,
    **env_kwargs,
) -> gym.Env:
    """:func:`make_env` with a bad argument as a one-line :class:`KartrlError`."""
    try:
        return make_env(
            track,
            obs_size=obs_size,
            grayscale=grayscale,
            frame_skip=1 if frame_skip is None else frame_skip,
            action_set=action_set,
            render_mode=render_mode,
            **env_kwargs,
        )
    except KartrlError:
        raise
    except (TypeError, ValueError) as exc:
        raise KartrlError(f"kart env: {first_line(exc)}") from None
