"""Fill the race protocol's ``info`` keys for envs that know nothing of races.

:func:`kartrl.evaluate.race.run_race` reads ``finished``, ``dnf``, ``race_time`` and
``landmark`` from the last ``info`` of an episode; the training actor logs ``landmark``,
``laps_completed``, ``finished`` and ``race_time`` per episode; ``progress`` tells how far a
DNF got. The built-in simulator and the Mario Kart 64 adapter report all of them;
:class:`RaceInfo` adds them to any other env, keeping every key the env does report.
"""

from __future__ import annotations

import gymnasium as gym

RACE_KEYS = ("finished", "dnf", "race_time", "landmark", "progress", "laps_completed")


class RaceInfo(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Add the race keys (:data:`RACE_KEYS`) to ``info``.

    Keys the env reports itself are kept as they are. The defaults are:

    * ``finished``: :meth:`is_finished` (``False`` here: a generic env has no finish line);
    * ``dnf``: the episode ended (terminated or truncated) without ``finished``;
    * ``race_time``: env steps since ``reset`` × ``frame_time`` seconds;
    * ``landmark``, ``progress``: :meth:`race_progress` (``0`` and ``0.0`` here);
    * ``laps_completed``: 1 once finished, else 0 (such a race is one lap).

    Subclasses override :meth:`is_finished` and :meth:`race_progress` for envs that do have a
    notion of a race (see :class:`kartrl.envs.carracing.CarRacingRaceInfo`). Put this wrapper
    directly on the env, inside any frame skip, so that it counts every env step.

    Args:
        env: the env to wrap.
        frame_time: seconds of game time per env step (``1 / render_fps`` where declared).
    """

    def __init__(self, env: gym.Env, frame_time: float = 1.0):
        gym.utils.RecordConstructorArgs.__init__(self, frame_time=frame_time)
        gym.Wrapper.__init__(self, env)
        if not frame_time > 0:
            raise ValueError(f"frame_time must be positive, got {frame_time}")
        self.frame_time = float(frame_time)
        self._steps = 0

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        self._steps = 0
        return obs, self._fill(info, False, False)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._steps += 1
        return obs, reward, terminated, truncated, self._fill(info, terminated, truncated)

    # --- hooks ---------------------------------------------------------------------------
    def is_finished(self, terminated: bool, truncated: bool, info: dict) -> bool:
        """Whether this step ended the race by finishing it."""
        return False

    def race_progress(self) -> tuple[int, float]:
        """``(landmarks reached, fraction of the race done)`` now."""
        return 0, 0.0

    # --- internals -----------------------------------------------------------------------
    def _fill(self, info: dict, terminated: bool, truncated: bool) -> dict:
        info = dict(info)
        if "finished" not in info:
            info["finished"] = bool(self.is_finished(terminated, truncated, info))
        info.setdefault("dnf", bool(terminated or truncated) and not info["finished"])
        info.setdefault("race_time", self._steps * self.frame_time)
        info.setdefault("laps_completed", int(info["finished"]))
        if "landmark" not in info or "progress" not in info:
            landmark, progress = self.race_progress()
            info.setdefault("landmark", int(landmark))
            info.setdefault("progress", float(progress))
        return info
