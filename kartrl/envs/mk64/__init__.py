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

The package re-exports the public names of its modules:

* :mod:`~kartrl.envs.mk64.courses`: course names and env ids (:func:`mk64_course`,
  :func:`mk64_env_id`);
* :mod:`~kartrl.envs.mk64.hud`: the race position read off the HUD progress line
  (:func:`read_hud_progress`, :class:`HudProgress`);
* :mod:`~kartrl.envs.mk64.setup_checks`: finding gym-mupen64plus and checking the emulator
  setup (:func:`mupen64plus_config`, :func:`check_mk64_setup`);
* :mod:`~kartrl.envs.mk64.env`: the env itself (:class:`Mk64Env`, :func:`make_mk64`).
"""

from kartrl.envs.mk64.courses import COURSES, TRACK_COURSES, mk64_course, mk64_env_id
from kartrl.envs.mk64.env import DEFAULT_STEP_LIMIT, POLL_HZ, STICK_MAX, Mk64Env, make_mk64
from kartrl.envs.mk64.hud import (
    CHECKPOINTS,
    HUD_BOX,
    HUD_LAP_COLOURS,
    N_CHECKPOINTS,
    SCREEN_H,
    SCREEN_W,
    HudProgress,
    checkpoint_values,
    hud_checkpoints,
    read_hud_progress,
)
from kartrl.envs.mk64.setup_checks import DOCS, check_mk64_setup, mupen64plus_config

__all__ = [
    "CHECKPOINTS",
    "COURSES",
    "DEFAULT_STEP_LIMIT",
    "DOCS",
    "HUD_BOX",
    "HUD_LAP_COLOURS",
    "N_CHECKPOINTS",
    "POLL_HZ",
    "SCREEN_H",
    "SCREEN_W",
    "STICK_MAX",
    "TRACK_COURSES",
    "HudProgress",
    "Mk64Env",
    "check_mk64_setup",
    "checkpoint_values",
    "hud_checkpoints",
    "make_mk64",
    "mk64_course",
    "mk64_env_id",
    "mupen64plus_config",
    "read_hud_progress",
]
