"""Gymnasium's ``CarRacing-v3`` in its discrete mode, with the race protocol's ``info`` keys.

A well-known pixel driving task that kartrl did not write, with published scores. The env is
Gymnasium's own, unchanged: its 5 discrete actions, its reward, its episode end rules. kartrl
only adds :class:`~kartrl.envs.wrappers.FrameSkip` and the race ``info`` keys; grey-scale and
resizing (:class:`~kartrl.envs.wrappers.GrayResize`) are added by
:func:`kartrl.envs.adapters.make_agent_env`, as for every env kind.
"""

from __future__ import annotations

import gymnasium as gym

from kartrl.envs.race_info import RaceInfo
from kartrl.envs.wrappers import FrameSkip
from kartrl.errors import KartrlError, first_line

CARRACING_ID = "CarRacing-v3"
CARRACING_FPS = 50  # CarRacing's physics and clock step 1/50 s per env step
CARRACING_ACTIONS = ("do_nothing", "steer_right", "steer_left", "gas", "brake")
INSTALL_HINT = "pip install 'kartrl[carracing]'"


class CarRacingRaceInfo(RaceInfo):
    """The race ``info`` keys for CarRacing.

    * ``finished``: the episode was terminated with the lap complete: all tiles visited, or
      the start line crossed with ``lap_complete_percent`` (95 %) of them visited; CarRacing
      reports this as ``info["lap_finished"] = True``. Leaving the playfield terminates with
      ``lap_finished = False``: a DNF.
    * ``dnf``: the episode ended without finishing (off the playfield, or truncated at its
      1000-step time limit).
    * ``race_time``: env steps × 1/50 s, CarRacing's own clock (``env.unwrapped.t``).
    * ``landmark``: road tiles visited; ``progress``: tiles visited / tiles on the track.
    """

    def __init__(self, env: gym.Env, frame_time: float = 1.0 / CARRACING_FPS):
        super().__init__(env, frame_time=frame_time)

    def is_finished(self, terminated: bool, truncated: bool, info: dict) -> bool:
        return bool(terminated and info.get("lap_finished", False))

    def race_progress(self) -> tuple[int, float]:
        car_racing = self.env.unwrapped
        visited = int(getattr(car_racing, "tile_visited_count", 0))
        tiles = len(getattr(car_racing, "track", None) or ())
        return visited, (visited / tiles if tiles else 0.0)


def make_carracing(
    *, frame_skip: int | None = 4, render_mode: str | None = None, **env_kwargs
) -> gym.Env:
    """``CarRacing-v3`` with ``continuous=False``, frame skip and race ``info``; raw 96×96 RGB.

    ## Action Space
    ``Discrete(5)``, CarRacing's own: 0 do nothing, 1 steer right, 2 steer left, 3 gas,
    4 brake (:data:`CARRACING_ACTIONS`).

    ## Observation Space
    ``Box(0, 255, (96, 96, 3), uint8)``: the top-down view with its bottom status bar.

    ## Rewards
    CarRacing's: -0.1 per env step, +1000/N per new road tile (N tiles), -100 for leaving the
    playfield; summed over the skipped steps.

    ## Episode End
    Preserved: terminated when the lap is complete or the car leaves the playfield, truncated
    by the registered ``TimeLimit`` at 1000 env steps (250 agent steps at ``frame_skip=4``).

    ## Arguments
    * ``frame_skip``: env steps each action is held for (``None`` or 1: no skipping).
    * ``render_mode``: ``None``, ``"rgb_array"`` (600×400 frames from ``render()``) or
      ``"human"``.
    * ``env_kwargs``: any other ``CarRacing`` argument (``lap_complete_percent``,
      ``domain_randomize``, ``max_episode_steps``…); ``continuous`` is always ``False``.

    Raises:
        KartrlError: Box2D or pygame missing (with the install command), or a bad argument.
    """
    if env_kwargs.pop("continuous", False):
        raise KartrlError(
            "carracing is the discrete CarRacing (5 actions): continuous=True is not supported"
        )
    try:
        env = gym.make(CARRACING_ID, continuous=False, render_mode=render_mode, **env_kwargs)
    except (gym.error.DependencyNotInstalled, ImportError) as exc:
        raise KartrlError(
            f"CarRacing needs Box2D and pygame ({first_line(exc)}): {INSTALL_HINT}"
        ) from None
    except (TypeError, ValueError, gym.error.Error) as exc:
        raise KartrlError(f"cannot make {CARRACING_ID}: {first_line(exc)}") from None
    env = CarRacingRaceInfo(env)
    if frame_skip is not None and int(frame_skip) > 1:
        env = FrameSkip(env, int(frame_skip))
    return env
