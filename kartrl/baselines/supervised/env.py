"""The screens and controls of the supervised model: the built-in simulator grey at the model's
size, the raw controller, the gas always held."""

from __future__ import annotations

import numpy as np

from kartrl.baselines.steering import STICK_MAX
from kartrl.baselines.supervised.config import SupervisedConfig
from kartrl.envs.kart import make_env
from kartrl.errors import KartrlError

__all__ = ["drive_action", "make_supervised_env"]


def drive_action(stick: float) -> np.ndarray:
    """The controller vector the model drives with: ``[stick_x, 0, 1, 0, 0]`` (gas, no brake)."""
    return np.array([float(np.clip(stick, -STICK_MAX, STICK_MAX)), 0, 1, 0, 0], np.float32)


def make_supervised_env(
    cfg: SupervisedConfig,
    track: str | None = None,
    render_mode: str | None = None,
    laps: int = 3,
):
    """The built-in simulator as this model sees it: grey, ``cfg.obs_shape``, the raw controller,
    start jitter on (the race protocol's starts)."""
    try:
        return make_env(
            track or cfg.env.track,
            obs_size=cfg.obs_shape,
            grayscale=True,
            frame_skip=cfg.env.frame_skip,
            action_set=None,
            start_jitter=True,
            render_mode=render_mode,
            laps=laps,
        )
    except (FileNotFoundError, ValueError) as exc:
        name = track or cfg.env.track
        raise KartrlError(f"cannot make the env for track {name!r}: {exc}") from exc
