"""``kartrl/Kart-v0``: kart racing from the driver's seat, after Mario Kart 64."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from kartrl.envs.sim.physics import DT, STICK_MAX, KartParams, KartState, step_kart
from kartrl.envs.sim.render import Renderer
from kartrl.envs.sim.track import SAMPLE_SPACING, SURFACE_OFFROAD, load_track

ACTION_LOW = np.array([-STICK_MAX, -STICK_MAX, 0, 0, 0], np.float32)
ACTION_HIGH = np.array([STICK_MAX, STICK_MAX, 1, 1, 1], np.float32)
START_BEHIND = 4.0  # metres between the kart and the start line at the start
TRACK_WINDOW = 40  # centre-line samples searched either side of the last position


def _check_size(obs_size) -> tuple[int, int]:
    try:
        h, w = (int(v) for v in obs_size)
        ok = tuple(obs_size) == (h, w)
    except (TypeError, ValueError):
        ok = False
    if not ok or not (16 <= h <= 2048 and 16 <= w <= 2048):
        raise ValueError(
            "obs_size must be (height, width) with each between 16 and 2048 pixels, "
            f"got {obs_size!r}"
        )
    return h, w


class KartEnv(gym.Env):
    """Drive a kart for three laps of a track, seeing only the screen.

    ## Description
    A kart racing game built for learning from pixels, after the Mario Kart 64 setting of
    Chen et al. (the emulator and game cannot be shipped). The screen is a first-person view
    from just behind the kart: a textured ground plane in perspective, a horizon and sky that
    turn with the kart, the kart itself and a HUD with the lap and the race clock. Three tracks
    come with it: ``farm`` (a wide dirt road through grass, gentle curves), ``raceway`` (asphalt
    with kerbs, a long straight and a hairpin) and ``mountain`` (narrow and winding, sand
    beside the road, cliff walls that stop the kart). Any other track is a JSON file
    (see :mod:`kartrl.envs.sim.track`).

    ## Action Space
    ``Box([-80, -80, 0, 0, 0], [80, 80, 1, 1, 1], float32)``, a Mario Kart 64 controller in
    gym-mupen64plus' order ``[stick x, stick y, A, B, R]``: stick x steers (negative left),
    A is the gas, B brakes and, once stopped, reverses, R hops (tighter steering, scrubs
    speed). Stick y is accepted but, as in the game, does not drive the kart. Buttons count
    as pressed above 0.5. :class:`kartrl.envs.wrappers.DiscreteActions` turns a named set of
    these vectors (the paper's 5 by default) into ``Discrete(n)``.

    ## Observation Space
    The screen as uint8: ``(480, 640, 3)`` RGB by default (the emulator's size), or rendered
    straight at ``obs_size=(H, W)``, ``(H, W)`` with ``grayscale=True``. Drawing small gives the
    same picture as drawing 480×640 and resizing. Nothing else: no hidden game state.

    ## Rewards
    Each lap has ``landmarks_per_lap`` landmarks evenly spaced along the centre line. Reaching
    the next one in order pays ``landmark_reward × (1 + 2k / (K - 1))`` for the k-th of the race's
    K landmarks, so landmarks pay more the closer they are to the finish (1× to 3×). Finishing
    pays ``finish_reward`` on top. Every game frame costs ``step_cost``. Driving backwards
    pays nothing, and a landmark is paid once. With ``progress_reward > 0`` every metre of
    progress along the centre line also pays that much, and every metre back costs it (the
    course-progress reward of Fuchs et al. 2021, beside or, with ``landmark_reward=0``, instead
    of the paper's landmarks). With ``offroad_cost > 0`` every game frame off the road costs
    that much more (Fuchs et al.'s off-course penalty).

    ## Starting State
    The kart stands still on the centre line ``4 m`` behind the start line, facing along the
    track. With ``start_jitter=True`` it starts up to 1.5 m to either side and up to 0.1 rad
    askew, drawn from the seeded ``np_random``.

    ## Episode End
    * Terminated when the kart crosses the finish line after ``laps`` laps
      (``info["finished"]``).
    * Truncated as a DNF (``info["dnf"]``) when no new landmark is reached for
      ``stall_seconds`` of game time (Stanford NeuralKart's rule: 300 frames) or when the race
      clock reaches ``time_limit`` seconds.
    * With ``wall_seconds > 0``, also truncated as a stuck DNF when the kart has been against a
      wall for ``wall_seconds`` of game time since its last new landmark: a kart that hits a
      wall head-on seldom gets off it, and this ends its race then, not 10 s later.

    ``info`` holds ``lap`` (the lap being driven), ``laps``, ``laps_completed``, ``landmark``
    (landmarks reached), ``landmarks_total``, ``progress`` (0–1 over the race), ``race_time``
    (game seconds), ``finished``, ``dnf``, ``stalled`` (the DNF came from the no-landmark rule),
    ``off_road``, ``wall_hit`` and ``pose`` =
    ``(x, y, heading, speed)``, the true pose, for analysis and the expert driver only.

    ## Arguments
    * ``track``: ``"farm"``, ``"raceway"``, ``"mountain"`` or a path to a track JSON file.
    * ``obs_size``: ``(height, width)`` of the observation, default ``(480, 640)``.
    * ``grayscale``: grey observations, default ``False``.
    * ``frame_skip``: game frames per ``step`` with the action held (one observation kept,
      rewards summed); default 1. Skipped frames are not drawn.
    * ``laps`` (3), ``landmarks_per_lap`` (the track's, 40), ``landmark_reward`` (1.0),
      ``finish_reward`` (100.0), ``step_cost`` (0.005), ``progress_reward`` (0.0, per metre),
      ``offroad_cost`` (0.0, per game frame off the road),
      ``stall_seconds`` (10.0), ``wall_seconds`` (0.0: off),
      ``time_limit`` (300.0 s), ``start_jitter`` (False), ``hud`` (True).
    * ``render_mode``: ``"rgb_array"`` makes ``render()`` return RGB at ``render_size``
      (default ``(480, 640)``) whatever the observation is.

    ```python
    import gymnasium, kartrl
    env = gymnasium.make("kartrl/Kart-v0", track="farm", obs_size=(240, 320), grayscale=True)
    ```
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(
        self,
        track: str = "farm",
        obs_size: tuple[int, int] = (480, 640),
        grayscale: bool = False,
        frame_skip: int = 1,
        laps: int = 3,
        landmarks_per_lap: int | None = None,
        landmark_reward: float = 1.0,
        finish_reward: float = 100.0,
        step_cost: float = 0.005,
        progress_reward: float = 0.0,
        offroad_cost: float = 0.0,
        stall_seconds: float = 10.0,
        wall_seconds: float = 0.0,
        time_limit: float = 300.0,
        start_jitter: bool = False,
        hud: bool = True,
        render_mode: str | None = None,
        render_size: tuple[int, int] = (480, 640),
        kart: KartParams | None = None,
    ):
        self.track = load_track(track)
        self.obs_size = _check_size(obs_size)
        self.render_size = _check_size(render_size)
        if int(frame_skip) < 1 or int(laps) < 1:
            raise ValueError(f"frame_skip and laps must be at least 1, got {frame_skip}, {laps}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.grayscale = bool(grayscale)
        self.frame_skip = int(frame_skip)
        self.laps = int(laps)
        self.landmarks_per_lap = int(landmarks_per_lap or self.track.landmarks_per_lap)
        self.landmark_reward = float(landmark_reward)
        self.finish_reward = float(finish_reward)
        self.step_cost = float(step_cost)
        self.progress_reward = float(progress_reward)
        if offroad_cost < 0:
            raise ValueError(f"offroad_cost must be >= 0 (0: off), got {offroad_cost}")
        self.offroad_cost = float(offroad_cost)
        self.stall_frames = int(round(stall_seconds / DT))
        if wall_seconds < 0:
            raise ValueError(f"wall_seconds must be >= 0 (0: off), got {wall_seconds}")
        self.wall_frames = int(round(wall_seconds / DT))  # 0: the rule is off
        self.time_limit_frames = int(round(time_limit / DT))
        self.start_jitter = bool(start_jitter)
        self.hud = bool(hud)
        self.render_mode = render_mode
        self.params = kart or KartParams()

        h, w = self.obs_size
        shape = (h, w) if self.grayscale else (h, w, 3)
        self.observation_space = spaces.Box(0, 255, shape, np.uint8)
        self.action_space = spaces.Box(ACTION_LOW, ACTION_HIGH, dtype=np.float32)
        self._renderer = Renderer(self.track, h, w, self.grayscale, hud=self.hud)
        self._screen: Renderer | None = None  # RGB renderer for render(), made on first use
        self.landmarks_total = self.landmarks_per_lap * self.laps
        spacing = self.track.length / self.landmarks_per_lap
        self._landmark_at = spacing * np.arange(1, self.landmarks_total + 1)
        k = np.arange(self.landmarks_total)
        self._landmark_pay = self.landmark_reward * (1 + 2 * k / max(1, self.landmarks_total - 1))
        self.kart = KartState(0.0, 0.0, 0.0)
        self._reset_race()

    def _reset_race(self) -> None:
        self._index = 0
        self._distance = 0.0  # metres along the race, start line = 0
        self._landmark = 0
        self._frames = 0
        self._since_landmark = 0
        self._wall_since_landmark = 0  # frames against a wall since the last new landmark
        self._finished = False
        self._dnf = False
        self._surface = 0

    # --- Gymnasium API -------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._reset_race()
        track = self.track
        back = int(round(START_BEHIND / SAMPLE_SPACING))
        i = len(track.centre) - back
        (x, y), (tx, ty) = track.centre[i], track.tangent[i]
        heading = math.atan2(ty, tx)
        if self.start_jitter:
            side = float(self.np_random.uniform(-1.5, 1.5))
            x, y = x - ty * side, y + tx * side
            heading += float(self.np_random.uniform(-0.1, 0.1))
        self.kart = KartState(float(x), float(y), float(heading))
        self._index = i
        self._distance = -back * SAMPLE_SPACING
        self._surface = track.surface_at(x, y)
        return self._observe(), self._info()

    def step(self, action):
        a = np.asarray(action, dtype=np.float32)
        if a.shape != (5,) or not np.all(np.isfinite(a)):
            raise ValueError(
                f"action must be 5 finite numbers [stick x, stick y, A, B, R], got shape {a.shape}"
            )
        if self._finished or self._dnf:
            raise RuntimeError("the race is over: call reset() before step()")
        reward = 0.0
        terminated = truncated = False
        for _ in range(self.frame_skip):
            self._surface = step_kart(self.kart, a, self.track, self.params)
            before = self._distance
            self._advance_progress()
            reward += self.progress_reward * (self._distance - before)
            self._frames += 1
            self._since_landmark += 1
            self._wall_since_landmark += self.kart.wall_hit
            reward -= self.step_cost
            if self._surface == SURFACE_OFFROAD:
                reward -= self.offroad_cost
            while (
                self._landmark < self.landmarks_total
                and self._distance >= self._landmark_at[self._landmark]
            ):
                reward += float(self._landmark_pay[self._landmark])
                self._landmark += 1
                self._since_landmark = self._wall_since_landmark = 0
            if self._landmark == self.landmarks_total:
                self._finished = terminated = True
                reward += self.finish_reward
                break
            if self._stuck() or self._frames >= self.time_limit_frames:
                self._dnf = truncated = True
                break
        return self._observe(), reward, terminated, truncated, self._info()

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        if self._screen is None:
            h, w = self.render_size
            self._screen = Renderer(self.track, h, w, grayscale=False, hud=self.hud)
        return self._draw(self._screen).copy()

    # --- saving and restoring a race in progress (for exact resume) -------------------------
    _RACE_FIELDS = ("_index", "_distance", "_landmark", "_frames", "_since_landmark",
                    "_finished", "_dnf", "_surface", "_wall_since_landmark")  # fmt: skip
    _NEWER_FIELDS = {"_wall_since_landmark": 0}  # added since states were first saved: defaults

    def get_state(self) -> dict:
        """The race in progress as plain JSON-able values (kart, progress, random state)."""
        k = self.kart
        return {
            "kart": [k.x, k.y, k.heading, k.speed, k.steer, bool(k.wall_hit)],
            "race": {name: getattr(self, name) for name in self._RACE_FIELDS},
            "np_random": self.np_random.bit_generator.state,
        }

    def set_state(self, state: dict) -> None:
        """Continue the race saved by :meth:`get_state` (same track and settings)."""
        x, y, heading, speed, steer, wall_hit = state["kart"]
        self.kart = KartState(float(x), float(y), float(heading), float(speed), float(steer),
                              bool(wall_hit))  # fmt: skip
        race = {**self._NEWER_FIELDS, **state["race"]}  # any other missing field is an error
        for name in self._RACE_FIELDS:
            setattr(self, name, type(getattr(self, name))(race[name]))
        self.np_random.bit_generator.state = state["np_random"]

    # --- internals -----------------------------------------------------------------------
    def _stuck(self) -> bool:
        """The stall rule: no new landmark for ``stall_seconds``, or (``wall_seconds > 0``)
        that long against a wall since the last one."""
        if self._since_landmark >= self.stall_frames:
            return True
        return self.wall_frames > 0 and self._wall_since_landmark >= self.wall_frames

    def _advance_progress(self) -> None:
        """Follow the kart along the centre line; progress never outruns the kart's travel."""
        track = self.track
        n = len(track.centre)
        k = self.kart
        new = track.nearest_index(k.x, k.y, around=self._index, window=TRACK_WINDOW)
        steps = (new - self._index + n // 2) % n - n // 2
        limit = abs(k.speed) * DT + 1.0  # shortcuts across the grass earn no progress
        self._distance += max(-limit, min(limit, steps * SAMPLE_SPACING))
        self._index = new

    def _lap(self) -> int:
        return int(min(self.laps, max(1, math.floor(self._distance / self.track.length) + 1)))

    def _draw(self, renderer: Renderer) -> np.ndarray:
        k = self.kart
        return renderer.render(
            k.x, k.y, k.heading, k.steer, self._lap(), self.laps, self._frames * DT
        )

    def _observe(self) -> np.ndarray:
        return self._draw(self._renderer).copy()

    def _info(self) -> dict:
        k = self.kart
        race = self.laps * self.track.length
        return {
            "lap": self._lap(),
            "laps": self.laps,
            "laps_completed": self.laps if self._finished else self._lap() - 1,
            "landmark": self._landmark,
            "landmarks_total": self.landmarks_total,
            "progress": float(min(1.0, max(0.0, self._distance / race))),
            "race_time": self._frames * DT,
            "finished": self._finished,
            "dnf": self._dnf,
            "stalled": self._dnf and self._stuck(),
            "off_road": self._surface == SURFACE_OFFROAD,
            "wall_hit": k.wall_hit,
            "pose": np.array([k.x, k.y, k.heading, k.speed]),
        }
