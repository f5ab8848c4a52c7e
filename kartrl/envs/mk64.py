"""Mario Kart 64 through gym-mupen64plus, the paper's own environment, on the Gymnasium API.

gym-mupen64plus (bzier) runs the Mupen64Plus emulator under Xvfb, drives the game's menus
with scripted button presses and speaks the old gym 0.7.4 API: ``reset()`` returns the
observation only, ``step(action)`` returns ``(obs, reward, done, {})``, the action is a plain
Python list ``[stick x, stick y, A, B, R]`` (or an ``int`` for its ``Discrete(12)`` envs), the
observation a 480×640×3 uint8 screenshot, and ``gym.make`` adds a 1250-step ``TimeLimit``.
:class:`Mk64Env` turns that into a Gymnasium env and computes the paper's landmark reward from
the HUD progress line. Setup (emulator, input plugin, Xvfb, ROM): ``docs/mk64.md``.

Nothing here imports gym-mupen64plus until an env is made; without it (or without the
emulator, the input plugin, Xvfb or the ROM) :func:`check_mk64_setup` fails at once with one
:class:`~kartrl.errors.KartrlError` line that names what is missing.
"""

from __future__ import annotations

import importlib
import importlib.util
import os
import re
import shutil
from pathlib import Path

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from kartrl.errors import KartrlError

DOCS = "docs/mk64.md"

# --- tracks ------------------------------------------------------------------------------
COURSES = (
    "Luigi-Raceway",
    "Moo-Moo-Farm",
    "Koopa-Troopa-Beach",
    "Kalimari-Desert",
    "Toads-Turnpike",
    "Frappe-Snowland",
    "Choco-Mountain",
    "Mario-Raceway",
    "Wario-Stadium",
    "Sherbet-Land",
    "Royal-Raceway",
    "Bowsers-Castle",
    "DKs-Jungle-Parkway",
    "Yoshi-Valley",
    "Banshee-Boardwalk",
    "Rainbow-Road",
)
"""The 16 courses, spelt as in gym-mupen64plus' env ids ``Mario-Kart-<Course>-v0``."""

TRACK_COURSES = {"farm": "Moo-Moo-Farm", "raceway": "Luigi-Raceway", "mountain": "Choco-Mountain"}
"""kartrl's track names (the built-in simulator's) and the MK64 courses they are modelled on."""

_ENV_ID = re.compile(r"^Mario-Kart-(Discrete-)?(?P<course>.+)-v\d+$")


def _key(name: str) -> str:
    return re.sub(r"[^a-z0-9]", "", name.lower())


def mk64_course(track: str) -> str:
    """The course for a track name: ``farm``/``raceway``/``mountain`` or any course, loosely
    spelt (``"Moo Moo Farm"``, ``moo-moo-farm``, ``MooMooFarm``).

    Raises:
        KartrlError: an unknown name (the message lists the choices).
    """
    if track in TRACK_COURSES:
        return TRACK_COURSES[track]
    by_key = {_key(c): c for c in COURSES}
    course = by_key.get(_key(track))
    if course is None:
        raise KartrlError(
            f"unknown Mario Kart 64 track {track!r}: choose {', '.join(TRACK_COURSES)}, "
            f"a course ({', '.join(COURSES)}) or an env id like Mario-Kart-Moo-Moo-Farm-v0"
        )
    return course


def mk64_env_id(track: str, discrete: bool = False) -> str:
    """The gym-mupen64plus env id for a track, e.g. ``farm`` → ``Mario-Kart-Moo-Moo-Farm-v0``.

    A full id (``Mario-Kart-…-v0`` or ``Mario-Kart-Discrete-…-v0``) is returned as given;
    ``discrete`` then has no effect. ``discrete=True`` names the ``Discrete(12)`` twin.
    """
    if _ENV_ID.match(track):
        return track
    course = mk64_course(track)
    return f"Mario-Kart-{'Discrete-' if discrete else ''}{course}-v0"


# --- the HUD progress line ---------------------------------------------------------------
SCREEN_H, SCREEN_W = 480, 640
HUD_BOX = (64, 36, 584, 444)
"""``(min x, min y, max x, max y)`` of the progress line's rectangle (gym-mupen64plus)."""

HUD_LAP_COLOURS = {(0, 0, 255): 1, (255, 255, 0): 2, (255, 0, 0): 3}
"""The progress line's colour on each lap: blue, yellow, red."""


def hud_checkpoints(box: tuple[int, int, int, int] = HUD_BOX) -> np.ndarray:
    """Top-left ``(x, y)`` of the 2×2-pixel checkpoints along the progress line, in race order.

    Clockwise from the top-left corner in 2-pixel steps: the top edge, the right edge, the
    bottom edge (without the bottom-right corner, which the game does not draw) and the left
    edge, as gym-mupen64plus' ``_generate_checkpoints``: 260 + 204 + 259 + 204 = 927.
    """
    x0, y0, x1, y1 = box
    nx, ny = (x1 - x0) // 2, (y1 - y0) // 2
    top = [(x0 + 2 * i, y0) for i in range(nx)]
    right = [(x1, y0 + 2 * i) for i in range(ny)]
    bottom = [(x1 - 2 * i, y1) for i in range(1, nx)]
    left = [(x0, y1 - 2 * i) for i in range(ny)]
    return np.array(top + right + bottom + left, np.int64)


CHECKPOINTS = hud_checkpoints()
N_CHECKPOINTS = len(CHECKPOINTS)  # 927
_DX = np.array([0, 1, 0, 1])
_DY = np.array([0, 0, 1, 1])


def _pack(rgb) -> np.ndarray:
    rgb = np.asarray(rgb, np.int64)
    return (rgb[..., 0] << 16) | (rgb[..., 1] << 8) | rgb[..., 2]


_LAP_OF_CODE = {int(_pack(c)): lap for c, lap in HUD_LAP_COLOURS.items()}


def checkpoint_values(frame: np.ndarray) -> np.ndarray:
    """Per checkpoint, the lap whose colour all 4 of its pixels have exactly, else -1.

    Args:
        frame: a ``(480, 640, 3)`` RGB screenshot (read at ``frame[y, x]``).

    Returns:
        ``(927,)`` int array of 1, 2, 3 or -1.
    """
    frame = np.asarray(frame)
    if frame.ndim != 3 or frame.shape[0] < HUD_BOX[3] + 2 or frame.shape[1] < HUD_BOX[2] + 2:
        raise ValueError(f"need a 480x640x3 RGB screenshot, got shape {frame.shape}")
    xs = CHECKPOINTS[:, 0:1] + _DX  # (927, 4)
    ys = CHECKPOINTS[:, 1:2] + _DY
    codes = _pack(frame[ys, xs, :3])  # (927, 4)
    same = (codes == codes[:, :1]).all(axis=1)
    values = np.full(N_CHECKPOINTS, -1, np.int64)
    for code, lap in _LAP_OF_CODE.items():
        values[same & (codes[:, 0] == code)] = lap
    return values


def read_hud_progress(frame: np.ndarray, last_lap: int = 1) -> tuple[int, int]:
    """``(lap, checkpoint)`` from the progress line.

    The line on lap L is drawn in L's colour from checkpoint 0 to the kart's checkpoint c; the
    rest still shows lap L-1's colour (undrawn on lap 1). The reading is the ``(L, c)`` whose
    picture agrees with the most checkpoints (ties: the lower lap, then the lower c).

    * ``lap``: L, 1–3; ``last_lap`` when no checkpoint has a lap colour.
    * ``checkpoint``: c, 0–926, or -1 when nothing of lap L is drawn yet.

    On a clean frame this is gym-mupen64plus' reading (lap = the colour of checkpoint 0;
    checkpoint = the one before the first lowest value, 926 when all are equal), except at
    the instant a lap starts, read as (L-1, 926) instead of (L, -1): the same race position.
    gym-mupen64plus' reading jumps a whole lap ahead when the driver's icon covers checkpoint 0
    and stops short at any checkpoint something crosses; the best fit moves by at most the
    covered checkpoints, and stray lap-coloured pixels do not move it.
    """
    values = checkpoint_values(frame)
    if not (values > 0).any():
        return int(last_lap), -1
    best = (-1, int(last_lap), -1)
    for lap in HUD_LAP_COLOURS.values():
        ahead = lap - 1 if lap > 1 else -1
        drawn = np.concatenate([[0], np.cumsum(values == lap)])  # drawn[s]: agree in 0..s-1
        rest = np.concatenate([np.cumsum((values == ahead)[::-1])[::-1], [0]])  # in s..926
        score = drawn + rest
        split = int(np.argmax(score))
        if score[split] > best[0]:
            best = (int(score[split]), lap, split - 1)
    return best[1], best[2]


class HudProgress:
    """Race position and landmarks from successive screenshots' progress line.

    The race position counts checkpoints: ``(lap - 1) × 927 + checkpoint + 1``, 0 at the start
    and ``laps × 927`` at the finish. The race is split into ``landmarks_per_lap × laps``
    landmarks, evenly spaced in checkpoints; a landmark is reached once, when the best position
    so far passes it (driving backwards un-draws the line and earns nothing back).

    A pixel reading can be wrong for a frame (a flash, something crossing the line). A jump
    forward of more than ``max_advance`` checkpoints in one step only counts when the next
    reading confirms it (lies within ``max_advance`` of it).
    """

    def __init__(self, laps: int = 3, landmarks_per_lap: int = 20, max_advance: int = 100):
        if int(laps) < 1 or int(landmarks_per_lap) < 1 or int(max_advance) < 1:
            raise ValueError("laps, landmarks_per_lap and max_advance must be at least 1")
        self.laps = int(laps)
        self.landmarks_total = int(landmarks_per_lap) * self.laps
        self.race_length = N_CHECKPOINTS * self.laps
        self.max_advance = int(max_advance)
        self.reset()

    def reset(self) -> None:
        self.lap = 1
        self.checkpoint = -1
        self.position = 0
        self.best = 0
        self.landmark = 0
        self._pending: int | None = None

    @property
    def laps_completed(self) -> int:
        """Whole laps of the progress line done (the finish itself is the env's to say)."""
        return min(self.laps - 1, self.position // N_CHECKPOINTS)

    @property
    def progress(self) -> float:
        """Fraction of the race done now, 0–1."""
        return min(1.0, self.position / self.race_length)

    def update(self, frame: np.ndarray) -> range:
        """Read a new screenshot; returns the indices of the landmarks it reached."""
        lap, checkpoint = read_hud_progress(frame, self.lap)
        if checkpoint == -1:
            return range(self.landmark, self.landmark)
        position = min(self.race_length, (min(lap, self.laps) - 1) * N_CHECKPOINTS + checkpoint + 1)
        if position - self.position > self.max_advance:
            pending, self._pending = self._pending, position
            if pending is None or abs(position - pending) > self.max_advance:
                return range(self.landmark, self.landmark)
        self._pending = None
        self.lap, self.checkpoint, self.position = lap, checkpoint, position
        self.best = max(self.best, position)
        reached = min(self.landmarks_total, self.best * self.landmarks_total // self.race_length)
        new = range(self.landmark, reached)
        self.landmark = max(self.landmark, reached)
        return new


# --- setup checks ------------------------------------------------------------------------
_CONFIG_DEFAULTS = {
    "MUPEN_CMD": "mupen64plus",
    "INPUT_DRIVER_PATH": "/usr/local/lib/mupen64plus/mupen64plus-input-bot.so",
    "USE_XVFB": True,
    "XVFB_CMD": "Xvfb",
    "VGLRUN_CMD": "vglrun",
    "ROM_NAME": "marioKart.n64",
}


def _read_flat_yaml(path: Path) -> dict:
    """``KEY: value`` lines of gym-mupen64plus' config files (PyYAML when it is installed)."""
    try:
        import yaml

        return dict(yaml.safe_load(path.read_text()) or {})
    except ImportError:
        pass
    out: dict = {}
    for line in path.read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if ":" not in line:
            continue
        key, value = (s.strip() for s in line.split(":", 1))
        value = value.strip("'\"")
        out[key] = {"true": True, "false": False}.get(value.lower(), value)
    return out


def mupen64plus_config(package_dir: Path) -> dict:
    """gym-mupen64plus' settings, from its ``envs/config.yml`` and ``mario_kart_config.yml``."""
    config = dict(_CONFIG_DEFAULTS)
    for part in ("envs/config.yml", "envs/MarioKart64/mario_kart_config.yml"):
        path = package_dir / part
        if path.is_file():
            config.update(_read_flat_yaml(path))
    if "ROM_PATH" in config and "ROM_NAME" not in config:  # older layout
        config["ROM_NAME"] = Path(str(config["ROM_PATH"])).name
    return config


def _missing(what: str) -> KartrlError:
    return KartrlError(f"Mario Kart 64 is not set up: {what}; see {DOCS}")


def check_mk64_setup():
    """Import the old ``gym`` and ``gym_mupen64plus`` and check what the emulator launch needs.

    Checked, in order: the ``gym`` package (gym-mupen64plus' 0.7.4 API), ``gym_mupen64plus``,
    then, unless ``EXTERNAL_EMULATOR`` is set (its docker-compose setup), the emulator command
    (``MUPEN_CMD``), the input-bot plugin (``INPUT_DRIVER_PATH``), the ROM
    (``gym_mupen64plus/ROMs/<ROM_NAME>``) and, with ``USE_XVFB``, ``Xvfb`` and ``vglrun``.

    Returns:
        the imported old ``gym`` module, to ``make`` envs with.

    Raises:
        KartrlError: one line naming everything missing, pointing to ``docs/mk64.md``.
    """
    if importlib.util.find_spec("gym_mupen64plus") is None:
        raise _missing(
            "gym-mupen64plus is not installed (install it from its repository, "
            "github.com/bzier/gym-mupen64plus)"
        )
    if importlib.util.find_spec("gym") is None:
        raise _missing("gym-mupen64plus needs the old 'gym' package (gym==0.7.4), not installed")
    try:
        gym_old = importlib.import_module("gym")
        package = importlib.import_module("gym_mupen64plus")
    except Exception as exc:  # an old package on a new Python fails in many ways
        first = (str(exc).strip() or type(exc).__name__).splitlines()[0]
        raise _missing(f"gym-mupen64plus does not import ({type(exc).__name__}: {first})") from None

    if os.environ.get("EXTERNAL_EMULATOR"):
        return gym_old
    package_dir = Path(package.__file__).resolve().parent
    config = mupen64plus_config(package_dir)
    problems = []
    if shutil.which(str(config["MUPEN_CMD"])) is None:
        problems.append(f"the emulator {config['MUPEN_CMD']!r} is not on PATH")
    plugin = Path(os.path.expanduser(str(config["INPUT_DRIVER_PATH"])))
    if not plugin.is_file():
        problems.append(f"the input plugin {plugin} is missing (mupen64plus-input-bot)")
    rom = package_dir / "ROMs" / str(config["ROM_NAME"])
    if not rom.is_file():
        problems.append(f"the ROM {rom} is missing")
    if config.get("USE_XVFB", True):
        for key in ("XVFB_CMD", "VGLRUN_CMD"):
            if shutil.which(str(config[key])) is None:
                problems.append(f"{config[key]!r} is not on PATH")
    if problems:
        raise _missing("; ".join(problems))
    return gym_old


# --- the env -----------------------------------------------------------------------------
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
    see :class:`HudProgress`); reaching the k-th of K pays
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
      Mountain), any course name or a full env id (see :func:`mk64_env_id`).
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
        track: see :func:`mk64_env_id`.
        action_set: ``paper``, ``mk64``, ``fine`` (:mod:`kartrl.envs.actions`) or ``None`` for the
            raw controller; with ``discrete=True`` it must be ``mk64`` or ``None`` (the env's
            own 12 actions are that set).
        frame_skip: emulator polls per step (``polls_per_step``); ``None``: gym-mupen64plus'.
        render_mode: ``None`` or ``"rgb_array"``.
        **env_kwargs: any other :class:`Mk64Env` argument.
    """
    from kartrl.envs.actions import ACTION_SETS
    from kartrl.envs.wrappers import DiscreteActions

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
