"""One interface to every env kartrl can drive: :func:`make_agent_env`.

The env kinds are the table of :mod:`kartrl.envs.registry`. Whatever the kind, the agent gets
the same thing: ``Box(0, 255, (H, W), uint8)`` grey frames
(:class:`~kartrl.envs.wrappers.GrayResize` of the env's screen; the simulator draws straight at
``(H, W)``, which looks the same), ``Discrete(n)`` actions, the Gymnasium 5-tuple step, and an
``info`` with the race protocol's keys ``finished``, ``dnf``, ``race_time``, ``landmark``,
``progress`` and ``laps_completed`` (:mod:`kartrl.envs.race_info` for the env kinds that lack
them).

:func:`parse_env_kwargs` reads the CLI's ``--env-kwargs`` text into the ``env_kwargs`` dict.
"""

from __future__ import annotations

import json
import operator
import re
from typing import Any

import cv2
import gymnasium as gym
import numpy as np
from gymnasium import spaces

from kartrl.envs.registry import ENV_KINDS, parse_env
from kartrl.envs.wrappers import GrayResize
from kartrl.errors import KartrlError, first_line

DEFAULT_TRACK = "farm"
DEFAULT_ACTION_SET = "paper"

__all__ = ["ENV_KINDS", "make_agent_env", "parse_env_kwargs"]


def make_agent_env(
    env: str = "kart",
    *,
    track: str = DEFAULT_TRACK,
    obs_size: tuple[int, int] = (240, 320),
    grayscale: bool = True,
    frame_skip: int | None = 4,
    action_set: str | None = DEFAULT_ACTION_SET,
    seed: int | None = None,
    render_mode: str | None = None,
    env_kwargs: dict[str, Any] | None = None,
) -> gym.Env:
    """The env an agent trains, evaluates and races in, for any env kind.

    Args:
        env: an env kind of :data:`~kartrl.envs.registry.ENV_KINDS`: ``kart``, ``mk64``,
            ``carracing`` or ``gym:<id>`` (``<id>`` as :func:`gymnasium.make` takes it,
            ``module:EnvName-vN`` included).
        track: for kinds with tracks: ``kart``: ``farm``, ``raceway``, ``mountain`` or a track
            JSON file; ``mk64``: the same names (Moo Moo Farm, Luigi Raceway, Choco Mountain),
            any course or env id. The other kinds have none: for them a track other than the
            default is an error rather than silently ignored.
        obs_size: ``(height, width)`` of the observation.
        grayscale: grey ``(H, W)`` frames (the DRQN's input); ``False`` gives ``(H, W, 3)`` RGB.
        frame_skip: game frames each action is held for, one observation kept. ``kart``: game
            frames; ``mk64``: emulator controller polls (gym-mupen64plus' ``FRAME_SKIP``, 5 in
            its config); ``carracing`` and ``gym:<id>``: env steps. ``None``: the env's own
            (1 for ``kart``, ``carracing`` and ``gym:<id>``, the config's for ``mk64``).
        action_set: ``paper``, ``mk64`` or ``fine`` for the controller envs (``kart``,
            ``mk64``); the other kinds keep their own ``Discrete`` actions, and a set other
            than the default is then an error.
        seed: seeds the first ``reset`` and the action space (``mk64``: only the action space;
            the emulator cannot be seeded and each reset replays its menus).
        render_mode: ``"rgb_array"`` to record the env's full-size colour frames.
        env_kwargs: any other argument of the env kind's builder (``kart``:
            :class:`~kartrl.envs.sim.kart_env.KartEnv`; ``mk64``:
            :class:`~kartrl.envs.mk64.Mk64Env`; ``carracing``: ``CarRacing``; ``gym:<id>``:
            :func:`gymnasium.make` plus ``pixels_from_render`` and ``image_key`` of
            :func:`~kartrl.envs.gym_image.make_gym_image`).

    Returns:
        a Gymnasium env with ``Box(0, 255, (H, W), uint8)`` observations and ``Discrete(n)``
        actions.

    Raises:
        KartrlError: an unknown env kind, track or action set, a bad argument, a missing
            dependency (one line, with what to install or read).
    """
    kind, env_id = parse_env(env)
    size = _check_obs_size(obs_size)
    if frame_skip is not None:
        given = frame_skip
        try:
            frame_skip = operator.index(frame_skip)
        except TypeError:
            frame_skip = 0
        if frame_skip < 1:
            raise KartrlError(f"frame_skip must be a whole number of at least 1, got {given!r}")
    label = kind.label(track, env_id)
    if not kind.tracks and track != DEFAULT_TRACK:
        raise KartrlError(f"{label} has no track to choose: --track applies to kart and mk64")
    if not kind.action_sets and action_set not in (None, DEFAULT_ACTION_SET):
        raise KartrlError(
            f"{label} keeps its own discrete actions: action set {action_set!r} applies "
            "to kart and mk64 only"
        )

    args: dict[str, Any] = {"frame_skip": frame_skip, "render_mode": render_mode,
                            **(env_kwargs or {})}  # fmt: skip
    if kind.tracks:
        args["track"] = track
    if kind.action_sets:
        args["action_set"] = action_set
    if kind.draws_at_size:
        args.update(obs_size=size, grayscale=grayscale)
    build = kind.builder()
    try:
        base = build(env_id, **args) if kind.takes_id else build(**args)
    except KartrlError:
        raise
    except (TypeError, ValueError) as exc:  # e.g. an env_kwargs key the env does not take
        raise KartrlError(f"{kind.name} env: {first_line(exc)}") from None
    if kind.draws_at_size:
        agent_env = base
    else:
        agent_env = GrayResize(base, size) if grayscale else _ColorResize(base, size)
    if seed is not None:
        if kind.seedable:
            agent_env.reset(seed=seed)
        agent_env.action_space.seed(seed)
    return agent_env


def _check_obs_size(obs_size) -> tuple[int, int]:
    try:
        h, w = (int(v) for v in obs_size)
        ok = [h, w] == list(obs_size)
    except (TypeError, ValueError):
        ok = False
    if not ok or not (16 <= h <= 2048 and 16 <= w <= 2048):
        raise KartrlError(
            f"obs_size must be (height, width), each from 16 to 2048 pixels, got {obs_size!r}"
        )
    return h, w


class _ColorResize(gym.ObservationWrapper, gym.utils.RecordConstructorArgs):
    """Resize RGB image observations to ``(H, W, 3)`` (``grayscale=False``)."""

    def __init__(self, env: gym.Env, size: tuple[int, int]):
        gym.utils.RecordConstructorArgs.__init__(self, size=size)
        gym.ObservationWrapper.__init__(self, env)
        self.size = size
        self.observation_space = spaces.Box(0, 255, (*size, 3), np.uint8)

    def observation(self, obs):
        obs = np.asarray(obs, np.uint8)
        if obs.ndim == 2 or obs.shape[2] == 1:
            obs = np.repeat(obs.reshape(*obs.shape[:2], 1), 3, axis=2)
        h, w = self.size
        if obs.shape[:2] != (h, w):
            obs = cv2.resize(obs, (w, h), interpolation=cv2.INTER_AREA)
        return obs


# --- --env-kwargs ------------------------------------------------------------------------
_KEY = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


def parse_env_kwargs(text: str | None) -> dict[str, Any]:
    """Read a ``--env-kwargs`` string into keyword arguments for the env.

    Two forms:

    * a JSON object: ``'{"laps": 1, "start_jitter": true, "render_size": [240, 320]}'``;
    * ``key=value`` pairs separated by commas: ``laps=1,start_jitter=true,reward=env``. Values
      become ``bool`` (``true``/``false``, any case), ``None`` (``none``/``null``), ``int``,
      ``float`` or else ``str`` (quotes around it are removed). Lists and values with commas
      need the JSON form.

    An empty or blank string gives ``{}``.

    Raises:
        KartrlError: malformed JSON, JSON that is not an object, a pair without ``=``, a key
            that is not a Python identifier, or a key given twice.
    """
    if text is None or not text.strip():
        return {}
    text = text.strip()
    if text.startswith("{"):
        try:
            value = json.loads(text)
        except json.JSONDecodeError as exc:
            raise KartrlError(
                f"--env-kwargs: invalid JSON ({exc.msg} at column {exc.colno})"
            ) from None
        bad = [k for k in value if not _KEY.match(k)]
        if bad:
            raise KartrlError(f"--env-kwargs: {bad[0]!r} is not a valid argument name")
        return value
    if text.startswith("["):
        raise KartrlError("--env-kwargs: give a JSON object {...} or key=value,key=value pairs")
    out: dict[str, Any] = {}
    for pair in text.split(","):
        pair = pair.strip()
        if not pair:
            continue
        key, eq, raw = pair.partition("=")
        key = key.strip()
        if not eq:
            raise KartrlError(f"--env-kwargs: {pair!r} is not key=value")
        if not _KEY.match(key):
            raise KartrlError(f"--env-kwargs: {key!r} is not a valid argument name")
        if key in out:
            raise KartrlError(f"--env-kwargs: {key!r} is given twice")
        out[key] = _convert(raw.strip())
    return out


def _convert(raw: str) -> Any:
    lowered = raw.lower()
    if lowered in ("true", "false"):
        return lowered == "true"
    if lowered in ("none", "null"):
        return None
    for kind in (int, float):
        try:
            return kind(raw)
        except ValueError:
            pass
    if len(raw) >= 2 and raw[0] == raw[-1] and raw[0] in "'\"":
        return raw[1:-1]
    return raw
