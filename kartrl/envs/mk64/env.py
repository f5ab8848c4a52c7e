"""The Mario Kart 64 env: :class:`Mk64Env` (gym-mupen64plus on the Gymnasium API) and
:func:`make_mk64`, the env with one of kartrl's discrete action sets.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from kartrl.envs.actions import ACTION_SETS
from kartrl.envs.mk64.courses import mk64_env_id
from kartrl.envs.mk64.hud import SCREEN_H, SCREEN_W, HudProgress
from kartrl.envs.mk64.setup_checks import DOCS, check_mk64_setup
from kartrl.envs.wrappers import DiscreteActions
from kartrl.errors import KartrlError

STICK_MAX = 80
POLL_HZ = 30.0  # MK64 reads the pad once per game frame: 30 a second in a one-player race
DEFAULT_STEP_LIMIT = 1250  # gym-mupen64plus' TimeLimit


class Mk64Env(gym.Env):
    """Mario Kart 64 (gym-mupen64plus) on the Gymnasium API.

    ## Description
    The paper's environment: Mario Kart 64 in Time Trials (no opponents), Mario, three laps,
    seen through 640×480 screenshots of the emulator. gym-mupen64plus drives the menus; each
    ``reset`` after a race goes through "Course Change" back to the same course, mid-race
    through pause → "Retry". Episodes start in the start countdown.

    ## Action Space
    ``Box([-80, -80, 0, 0, 0], [80, 80, 1, 1, 1], float32)``, the controller
    ``[stick x, stick y, A, B, R]`` as for the built-in simulator, so the same
    :class:`~kartrl.envs.wrappers.DiscreteActions` sets apply. Each action is sent to
    gym-mupen64plus as a plain Python list of ``int`` (sticks rounded and clipped to ±80,
    buttons pressed above 0.5), as its ``action + [0] * 11`` padding requires. With
    ``discrete=True`` the env is gym-mupen64plus' ``Mario-Kart-Discrete-<Course>-v0`` and the
    action space its ``Discrete(12)`` (the table of kartrl's ``mk64`` action set), sent as an
    ``int``.

    ## Observation Space
    ``Box(0, 255, (480, 640, 3), uint8)``: the RGB screenshot, HUD and progress line included.

    ## Rewards
    ``reward="landmarks"`` (default), the paper's: the race is split into
    ``landmarks_per_lap × laps`` landmarks along the HUD progress line (927 checkpoints a lap,
    see :class:`~kartrl.envs.mk64.hud.HudProgress`); reaching the k-th of K pays
    ``landmark_reward × (1 + 2k / (K - 1))``, finishing pays ``finish_reward``, every step
    costs ``step_cost``. The same rule as the built-in simulator. ``reward="env"``:
    gym-mupen64plus' own reward (-0.1 a step, +100 a lap, ``5 × (1250 - steps) + 1000`` at the
    finish; its discrete envs add +0.5 checkpoint ticks and -1 for going backwards). The other
    is always in ``info`` (``env_reward``, ``landmark``).

    ## Starting State
    The start line in the countdown (about 18 no-op steps to the green light). Not seeded:
    the emulator is not deterministic (``seed`` only seeds ``np_random``).

    ## Episode End
    * Terminated (``info["finished"]``) when gym-mupen64plus detects the end of the race (a
      HUD pixel) and says ``done``.
    * Truncated (``info["dnf"]``) when its 1250-step ``TimeLimit`` says ``done`` (told apart
      by the env's own ``episode_over`` flag; a race that ends on the last step counts as
      finished), or at ``max_episode_steps`` steps.

    ``info`` holds gym-mupen64plus' own info (empty) and ``lap``, ``laps``, ``laps_completed``,
    ``checkpoint``, ``landmark``, ``landmarks_total``, ``progress``, ``race_time`` (an estimate:
    steps × polls per step / 30 Hz; the HUD clock is not read), ``finished``, ``dnf`` and
    ``env_reward``.

    ## Arguments
    * ``track``: ``farm`` (Moo Moo Farm), ``raceway`` (Luigi Raceway), ``mountain`` (Choco
      Mountain), any course name or a full env id (see
      :func:`~kartrl.envs.mk64.courses.mk64_env_id`).
    * ``discrete``: use the ``Discrete(12)`` env instead of the controller.
    * ``reward``: ``"landmarks"`` or ``"env"``.
    * ``polls_per_step``: emulator controller polls each action is held for (gym-mupen64plus'
      ``FRAME_SKIP``, 5 in its config); ``None`` keeps the config's.
    * ``max_episode_steps``: replaces the 1250-step limit.
    * ``laps`` (3), ``landmarks_per_lap`` (20), ``landmark_reward`` (1.0), ``finish_reward``
      (100.0), ``step_cost`` (0.025: the simulator's 0.005 a frame × 5), ``max_advance`` (100).
    * ``render_mode``: ``"rgb_array"``: ``render()`` returns the last screenshot.

    Raises:
        KartrlError: gym-mupen64plus, the emulator, the plugin, Xvfb or the ROM missing, an
            unknown track, or the env failing to start.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": POLL_HZ / 5}

    def __init__(
        self,
        track: str = "farm",
        *,
        discrete: bool = False,
        reward: str = "landmarks",
        polls_per_step: int | None = None,
        max_episode_steps: int | None = None,
        laps: int = 3,
        landmarks_per_lap: int = 20,
        landmark_reward: float = 1.0,
        finish_reward: float = 100.0,
        step_cost: float = 0.025,
        max_advance: int = 100,
        render_mode: str | None = None,
    ):
        if reward not in ("landmarks", "env"):
            raise KartrlError(f"mk64 reward must be 'landmarks' or 'env', got {reward!r}")
        if render_mode not in (None, "rgb_array"):
            raise KartrlError(f"mk64 render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.env_id = mk64_env_id(track, discrete)
        self.discrete = "-Discrete-" in self.env_id
        self.reward_mode = reward
        self.render_mode = render_mode
        self.hud = HudProgress(laps, landmarks_per_lap, max_advance)
        self.landmark_reward = float(landmark_reward)
        self.finish_reward = float(finish_reward)
        self.step_cost = float(step_cost)
        k = np.arange(self.hud.landmarks_total)
        self._landmark_pay = self.landmark_reward * (1 + 2 * k / max(1, len(k) - 1))

        gym_old = check_mk64_setup()
        try:
            self._env = gym_old.make(self.env_id)
        except Exception as exc:  # the emulator launch raises bare Exceptions and asserts
            first = (str(exc).strip() or type(exc).__name__).splitlines()[0]
            raise KartrlError(
                f"gym-mupen64plus could not start {self.env_id} ({type(exc).__name__}: {first}); "
                f"see {DOCS}"
            ) from None
        self._game = list(self._wrappers())[-1]  # old gym wrappers keep the env in .env
        self.max_episode_steps = int(
            max_episode_steps or self._time_limit_steps() or DEFAULT_STEP_LIMIT
        )
        if max_episode_steps is not None:
            self._set_time_limit(int(max_episode_steps))
        server = getattr(self._game, "controller_server", None)
        if polls_per_step is not None:
            if int(polls_per_step) < 1:
                raise KartrlError(f"polls_per_step must be at least 1, got {polls_per_step}")
            if server is None or not hasattr(server, "frame_skip"):
                raise KartrlError(
                    "this gym-mupen64plus has no controller_server.frame_skip to set; "
                    "leave frame_skip at the env's own (None)"
                )
            server.frame_skip = int(polls_per_step)
        self.polls_per_step = int(getattr(server, "frame_skip", 5) or 1)
        self.metadata = {**self.metadata, "render_fps": POLL_HZ / self.polls_per_step}

        self.observation_space = spaces.Box(0, 255, (SCREEN_H, SCREEN_W, 3), np.uint8)
        if self.discrete:
            self.action_space = spaces.Discrete(12)
        else:
            low = np.array([-STICK_MAX, -STICK_MAX, 0, 0, 0], np.float32)
            high = np.array([STICK_MAX, STICK_MAX, 1, 1, 1], np.float32)
            self.action_space = spaces.Box(low, high, dtype=np.float32)
        self._frame = np.zeros((SCREEN_H, SCREEN_W, 3), np.uint8)
        self._steps = 0
        self._finished = self._dnf = False

    # --- Gymnasium API -------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        obs = self._env.reset()
        self._frame = self._as_frame(obs)
        self._steps = 0
        self._finished = self._dnf = False
        self.hud.reset()
        self.hud.update(self._frame)
        return self._frame, self._info(0.0)

    def step(self, action):
        result = self._env.step(self.controls(action))
        if not (isinstance(result, tuple) and len(result) == 4):
            raise RuntimeError(
                "gym-mupen64plus' step must return (obs, reward, done, info) (gym 0.7.4 API)"
            )
        obs, env_reward, done, env_info = result
        self._steps += 1
        self._frame = self._as_frame(obs)
        reached = self.hud.update(self._frame)

        timed_out = bool((env_info or {}).get("TimeLimit.truncated", False))  # gym >= 0.13
        terminated = bool(done) and not timed_out and self._race_over()
        truncated = (bool(done) and not terminated) or (
            not terminated and self._steps >= self.max_episode_steps
        )
        self._finished, self._dnf = terminated, truncated
        if self.reward_mode == "env":
            reward = float(env_reward)
        else:
            reward = float(sum(self._landmark_pay[k] for k in reached)) - self.step_cost
            if terminated:
                reward += self.finish_reward
        info = {**(env_info or {}), **self._info(float(env_reward))}
        return self._frame, reward, terminated, truncated, info

    def render(self):
        if self.render_mode == "rgb_array":
            return self._frame.copy()
        return None

    def close(self):
        env, self._env = getattr(self, "_env", None), None
        if env is not None:
            env.close()

    # --- conversions ---------------------------------------------------------------------
    def controls(self, action) -> list[int] | int:
        """The action as gym-mupen64plus takes it: a Python list of 5 ints, or an int."""
        if self.discrete:
            a = int(action)
            if not 0 <= a < 12:
                raise ValueError(f"action must be in 0..11 for {self.env_id}, got {action}")
            return a
        a = np.asarray(action, np.float64).reshape(-1)
        if a.shape != (5,) or not np.all(np.isfinite(a)):
            raise ValueError(
                f"action must be 5 finite numbers [stick x, stick y, A, B, R], got {action!r}"
            )
        sticks = [int(round(min(STICK_MAX, max(-STICK_MAX, v)))) for v in a[:2]]
        return sticks + [int(v > 0.5) for v in a[2:]]

    @staticmethod
    def _as_frame(obs) -> np.ndarray:
        frame = np.ascontiguousarray(obs, dtype=np.uint8)
        if frame.shape != (SCREEN_H, SCREEN_W, 3):
            raise RuntimeError(
                f"gym-mupen64plus gave a frame of shape {frame.shape}, not 480x640x3"
            )
        return frame

    # --- internals -----------------------------------------------------------------------
    def _race_over(self) -> bool:
        """The race ended (not the time limit): gym-mupen64plus' own ``episode_over`` flag."""
        if hasattr(self._game, "episode_over"):
            return bool(self._game.episode_over)
        return self._steps < self.max_episode_steps

    def _wrappers(self):
        env = self._env
        while env is not None:
            yield env
            env = getattr(env, "env", None)

    def _time_limit_steps(self) -> int | None:
        for env in self._wrappers():
            steps = getattr(env, "_max_episode_steps", None)
            if steps:
                return int(steps)
        return None

    def _set_time_limit(self, steps: int) -> None:
        for env in self._wrappers():
            if getattr(env, "_max_episode_steps", None):
                env._max_episode_steps = steps

    def _info(self, env_reward: float) -> dict:
        return {
            "lap": self.hud.lap,
            "laps": self.hud.laps,
            "laps_completed": self.hud.laps if self._finished else self.hud.laps_completed,
            "checkpoint": self.hud.checkpoint,
            "landmark": self.hud.landmark,
            "landmarks_total": self.hud.landmarks_total,
            "progress": self.hud.progress,
            "race_time": self._steps * self.polls_per_step / POLL_HZ,
            "finished": self._finished,
            "dnf": self._dnf,
            "env_reward": env_reward,
        }


def make_mk64(
    track: str = "farm",
    *,
    action_set: str | None = "paper",
    frame_skip: int | None = None,
    render_mode: str | None = None,
    **env_kwargs,
) -> gym.Env:
    """:class:`Mk64Env` with a named discrete action set, raw 480×640×3 observations.

    Args:
        track: see :func:`~kartrl.envs.mk64.courses.mk64_env_id`.
        action_set: ``paper``, ``mk64``, ``fine`` (:mod:`kartrl.envs.actions`) or ``None`` for the
            raw controller; with ``discrete=True`` it must be ``mk64`` or ``None`` (the env's
            own 12 actions are that set).
        frame_skip: emulator polls per step (``polls_per_step``); ``None``: gym-mupen64plus'.
        render_mode: ``None`` or ``"rgb_array"``.
        **env_kwargs: any other :class:`Mk64Env` argument.
    """
    if action_set is not None and action_set not in ACTION_SETS:
        raise KartrlError(
            f"unknown action set {action_set!r}: choose one of {', '.join(ACTION_SETS)}"
        )
    discrete = bool(env_kwargs.get("discrete")) or "-Discrete-" in track
    if discrete and action_set not in (None, "mk64"):
        raise KartrlError(
            f"the Discrete gym-mupen64plus env has its own 12 actions (the 'mk64' set), "
            f"not {action_set!r}: use action_set mk64, or discrete=false"
        )
    env = Mk64Env(track, polls_per_step=frame_skip, render_mode=render_mode, **env_kwargs)
    if not env.discrete and action_set is not None:
        env = DiscreteActions(env, action_set)
    return env
