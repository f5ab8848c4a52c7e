"""Which model and which frames the pictures are made of.

:func:`find_checkpoint` resolves ``--checkpoint`` (a file, a run folder, or nothing: the shipped
farm model). :func:`drive` rolls the training env of a checkpoint on a chosen track, driven by
the greedy policy (ε = 0) or by the expert, and keeps every observation the network saw;
:func:`spread` picks N of them spread evenly over the drive.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from kartrl.config import Config
from kartrl.errors import KartrlError
from kartrl.shipped import MODELS_DIRS

__all__ = ["DEFAULT_CHECKPOINTS", "DRIVERS", "Drive", "drive", "find_checkpoint", "spread"]

DEFAULT_CHECKPOINTS: tuple[Path, ...] = tuple(d / "drqn-farm.h5" for d in MODELS_DIRS)
"""Where the shipped farm model is looked for when no checkpoint is given (cwd, then repo)."""

DRIVERS = ("policy", "expert")


def find_checkpoint(checkpoint: str | Path | None) -> Path:
    """The checkpoint file for ``--checkpoint``: a file, a run folder (its latest), or ``None``
    for the shipped farm model.

    Raises:
        KartrlError: nothing found.
    """
    from kartrl.runs import resolve_checkpoint

    if checkpoint is not None:
        return resolve_checkpoint(checkpoint)
    for candidate in DEFAULT_CHECKPOINTS:
        if candidate.is_file():
            return candidate
    raise KartrlError(
        "no checkpoint given and the shipped farm model models/drqn-farm.h5 is not there: "
        "pass --checkpoint FILE or RUN_FOLDER"
    )


def with_track(cfg: Config, track: str | None) -> Config:
    """A copy of ``cfg`` that drives ``track`` (``None``: the track it was trained on)."""
    if track is None or track == cfg.env.track:
        return cfg
    return dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, track=track))


def make_drive_env(cfg: Config):
    """The env a checkpoint was trained in (same preprocessing), without start jitter, so
    every drive from a seed starts on the centre line and is reproducible."""
    from kartrl.train.loop import make_env_factory

    return make_env_factory(cfg, start_jitter=False)()


def nearest_action(controller: np.ndarray, vectors: np.ndarray) -> int:
    """The discrete action whose controller vector is nearest (stick scaled to [-1, 1])."""
    scale = np.array([80.0, 80.0, 1.0, 1.0, 1.0], np.float32)
    diff = (vectors - np.asarray(controller, np.float32)) / scale
    return int(np.argmin((diff * diff).sum(axis=1)))


@dataclass
class Drive:
    """Observations of a drive: ``frames`` ``(T, H, W)`` uint8 and the ``actions`` taken."""

    frames: np.ndarray
    actions: np.ndarray
    track: str
    driver: str


def drive(model, cfg: Config, steps: int = 300, driver: str = "policy", seed: int = 0) -> Drive:
    """Drive ``steps`` agent steps in ``cfg``'s env (a new race whenever one ends).

    Args:
        model: the DRQN (used by the ``policy`` driver, greedy).
        cfg: the checkpoint's config, with the track to drive (see :func:`with_track`).
        steps: agent steps to record.
        driver: ``policy`` (the model at ε = 0) or ``expert`` (pure pursuit on the true pose,
            rounded to the nearest discrete action).
        seed: seed of the first race; race i uses ``seed + i``.
    """
    if driver not in DRIVERS:
        raise ValueError(f"unknown driver {driver!r}: choose one of {', '.join(DRIVERS)}")
    if steps < 1:
        raise ValueError(f"steps must be at least 1, got {steps}")
    from kartrl.envs.actions import action_set
    from kartrl.train.policy import RecurrentPolicy

    env = make_drive_env(cfg)
    policy = RecurrentPolicy(model, epsilon=0.0)
    _, vectors = action_set(cfg.env.action_set)
    frames, actions = [], []
    try:
        obs, info = env.reset(seed=seed)
        race = 0
        expert = _expert(env) if driver == "expert" else None
        policy.reset()
        while len(frames) < steps:
            frames.append(np.asarray(obs, np.uint8))
            if expert is None:
                action = policy.act(obs)
            else:
                action = nearest_action(expert.act(info["pose"]), vectors)
            actions.append(action)
            obs, _, terminated, truncated, info = env.step(action)
            if terminated or truncated:
                race += 1
                obs, info = env.reset(seed=seed + race)
                policy.reset()
                expert = _expert(env) if driver == "expert" else None
    finally:
        env.close()
    return Drive(np.stack(frames), np.asarray(actions), cfg.env.track, driver)


def _expert(env):
    from kartrl.baselines import ExpertDriver

    sim = env.unwrapped
    expert = ExpertDriver(sim.track, sim.params, max_stick=0.5)
    expert.reset()
    return expert


def spread(count: int, n: int) -> np.ndarray:
    """``n`` indices into ``range(count)`` at the centres of ``n`` equal stretches."""
    if n < 1:
        raise ValueError(f"the number of frames must be at least 1, got {n}")
    n = min(n, count)
    return ((np.arange(n) + 0.5) * count / n).astype(int)
