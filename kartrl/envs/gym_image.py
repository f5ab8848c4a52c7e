"""Any registered Gymnasium env with image observations and discrete actions (``gym:<id>``).

The id is what :func:`gymnasium.make` takes, including the ``module:EnvName-vN`` form, whose
module is imported first (it registers the env on import). The observation must be an image:
``(H, W)`` or ``(H, W, C)`` uint8 with C = 1, 3 or 4, or a ``Dict`` with exactly one such
entry, which is picked. The action space must be ``Discrete`` (starting at 0). Anything else is
a :class:`~kartrl.errors.KartrlError` that names the problem.

Envs that only give pixels through ``render()`` (classic control, most MuJoCo tasks) can be used
with ``pixels_from_render=True``: the env is made with ``render_mode="rgb_array"`` and
Gymnasium's :class:`~gymnasium.wrappers.AddRenderObservation` replaces the observation by the
rendered frame. This is an option, never automatic: the agent then sees the rendering, not the
env's observation.
"""

from __future__ import annotations

import difflib
import importlib

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from kartrl.envs.race_info import RaceInfo
from kartrl.envs.wrappers import FrameSkip
from kartrl.errors import KartrlError, first_line


def is_image_space(space: gym.Space) -> bool:
    """A uint8 ``Box`` shaped ``(H, W)`` or ``(H, W, C)`` with C in {1, 3, 4}, H, W ≥ 8."""
    if not isinstance(space, spaces.Box) or space.dtype != np.uint8:
        return False
    shape = space.shape
    if len(shape) == 2:
        return min(shape) >= 8
    return len(shape) == 3 and min(shape[:2]) >= 8 and shape[2] in (1, 3, 4)


class PickImage(gym.ObservationWrapper, gym.utils.RecordConstructorArgs):
    """Keep one entry of a ``Dict`` observation: the image ``key``."""

    def __init__(self, env: gym.Env, key: str):
        gym.utils.RecordConstructorArgs.__init__(self, key=key)
        gym.ObservationWrapper.__init__(self, env)
        self.key = key
        self.observation_space = env.observation_space[key]

    def observation(self, obs):
        return obs[self.key]


class DropAlpha(gym.ObservationWrapper, gym.utils.RecordConstructorArgs):
    """RGBA ``(H, W, 4)`` to RGB ``(H, W, 3)``, so grey-scaling sees the colours."""

    def __init__(self, env: gym.Env):
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.ObservationWrapper.__init__(self, env)
        h, w, _ = env.observation_space.shape
        self.observation_space = spaces.Box(0, 255, (h, w, 3), np.uint8)

    def observation(self, obs):
        return np.asarray(obs)[..., :3]


def resolve_gym_id(env_id: str) -> str:
    """Import the module of a ``module:EnvName-vN`` id and check that the id is registered.

    Returns:
        the id without its module part, as found in :data:`gymnasium.registry`.

    Raises:
        KartrlError: the module cannot be imported, or the id is not registered.
    """
    env_id = env_id.strip()
    if not env_id:
        raise KartrlError("gym:<id> needs an env id, e.g. gym:CarRacing-v3")
    module, _, name = env_id.rpartition(":")
    if module:
        try:
            importlib.import_module(module)
        except ImportError as exc:
            raise KartrlError(
                f"gym:{env_id}: cannot import module {module!r} ({first_line(exc)}); "
                "install the package that provides it"
            ) from None
    if name not in gym.registry:
        close = difflib.get_close_matches(name, list(gym.registry), n=3)
        hint = f"; did you mean {', '.join(close)}?" if close else ""
        where = f" (module {module!r} was imported)" if module else ""
        raise KartrlError(f"gym:{env_id}: no Gymnasium env {name!r} is registered{where}{hint}")
    return name


def make_gym_image(
    env_id: str,
    *,
    frame_skip: int | None = 4,
    render_mode: str | None = None,
    pixels_from_render: bool = False,
    image_key: str | None = None,
    **env_kwargs,
) -> gym.Env:
    """A registered Gymnasium env with an image observation and ``Discrete`` actions.

    The env is made with :func:`gymnasium.make` (so its registered ``TimeLimit`` and episode
    end rules hold), a ``Dict`` observation is reduced to its image entry, RGBA loses its
    alpha, :class:`~kartrl.envs.race_info.RaceInfo` adds the race ``info`` keys and
    :class:`~kartrl.envs.wrappers.FrameSkip` repeats each action.

    Race ``info`` for a generic env: ``finished`` is ``False`` unless the env reports it (a
    generic env has no finish line), ``dnf`` is ``True`` once the episode ends without
    ``finished``, ``race_time`` is env steps × ``1 / render_fps`` seconds when the env
    declares ``metadata["render_fps"]`` and counts env steps otherwise, ``landmark`` is 0 and
    ``progress`` 0.0 unless reported.

    Args:
        env_id: a registered id, or ``module:EnvName-vN``.
        frame_skip: env steps each action is held for (``None`` or 1: none; envs that skip
            frames themselves, like ALE's v5 envs, want 1).
        render_mode: passed to :func:`gymnasium.make`.
        pixels_from_render: use ``render()`` frames as the observation (forces
            ``render_mode="rgb_array"``), for envs whose observation is not an image.
        image_key: the image entry of a ``Dict`` observation (default: the only image entry).
        **env_kwargs: passed to :func:`gymnasium.make`.

    Raises:
        KartrlError: unknown id, missing module or dependency, non-image observation,
            non-discrete actions.
    """
    name = resolve_gym_id(env_id)
    label = f"gym:{env_id}"
    if pixels_from_render:
        if render_mode not in (None, "rgb_array"):
            raise KartrlError(f"{label}: pixels_from_render needs render_mode 'rgb_array'")
        render_mode = "rgb_array"
    try:
        env = gym.make(name, render_mode=render_mode, **env_kwargs)
    except gym.error.DependencyNotInstalled as exc:
        raise KartrlError(f"{label}: a dependency is missing: {first_line(exc)}") from None
    except ImportError as exc:
        raise KartrlError(f"{label}: cannot import the env ({first_line(exc)})") from None
    except (TypeError, ValueError, gym.error.Error) as exc:
        raise KartrlError(f"{label}: cannot make the env: {first_line(exc)}") from None

    try:
        if pixels_from_render:
            env = _render_observation(env, label)
        env = _image_observation(env, label, image_key)
        _check_actions(env.action_space, label)
    except KartrlError:
        env.close()
        raise

    fps = (env.metadata or {}).get("render_fps")
    env = RaceInfo(env, frame_time=1.0 / float(fps) if fps else 1.0)
    if frame_skip is not None and int(frame_skip) > 1:
        env = FrameSkip(env, int(frame_skip))
    return env


def _image_observation(env: gym.Env, label: str, image_key: str | None) -> gym.Env:
    space = env.observation_space
    if isinstance(space, spaces.Dict):
        images = [k for k, s in space.spaces.items() if is_image_space(s)]
        if image_key is not None:
            if image_key not in images:
                raise KartrlError(
                    f"{label}: image_key {image_key!r} is not an image entry of the Dict "
                    f"observation (image entries: {', '.join(images) or 'none'})"
                )
            key = image_key
        elif len(images) == 1:
            key = images[0]
        else:
            found = ", ".join(images) if images else "none"
            raise KartrlError(
                f"{label}: the Dict observation needs exactly one image entry, found {found}; "
                "choose one with image_key=<name>"
            )
        env = PickImage(env, key)
        space = env.observation_space
    if not is_image_space(space):
        raise KartrlError(
            f"{label}: the observation is not an image (need uint8 (H, W) or (H, W, C) with "
            f"C = 1, 3 or 4, got {space}); for envs that render pixels try "
            "pixels_from_render=true"
        )
    if len(space.shape) == 3 and space.shape[2] == 4:
        env = DropAlpha(env)
    return env


def _check_actions(space: gym.Space, label: str) -> None:
    if not isinstance(space, spaces.Discrete):
        raise KartrlError(
            f"{label}: the DRQN needs Discrete actions, got {space} (discretise it with an "
            "action wrapper registered as its own env)"
        )
    if int(space.start) != 0:
        raise KartrlError(f"{label}: Discrete actions must start at 0, got start={space.start}")


def _render_observation(env: gym.Env, label: str) -> gym.Env:
    """The rendered RGB frame as the observation (Gymnasium's AddRenderObservation)."""
    try:
        return gym.wrappers.AddRenderObservation(env, render_only=True)
    except (TypeError, ValueError) as exc:
        raise KartrlError(f"{label}: render() gives no image: {first_line(exc)}") from None
