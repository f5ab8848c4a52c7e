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

from kartrl.baselines import ExpertDriver
from kartrl.config import Config
from kartrl.envs.actions import action_set
from kartrl.envs.factory import make_env_factory
from kartrl.envs.kart import make_env
from kartrl.errors import KartrlError
from kartrl.evaluate.protocol import run_episode
from kartrl.runs import resolve_checkpoint
from kartrl.shipped import MODELS_DIRS
from kartrl.train.policy import RecurrentPolicy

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
    """The env a checkpoint was trained in (same preprocessing), without start jitter where the
    env has it, so every drive from a seed starts on the centre line and is reproducible."""
    return make_env_factory(cfg, start_jitter=False)()


def nearest_action(controller: np.ndarray, vectors: np.ndarray) -> int:
    """The discrete action whose controller vector is nearest (stick scaled to [-1, 1])."""
    scale = np.array([80.0, 80.0, 1.0, 1.0, 1.0], np.float32)
    diff = (vectors - np.asarray(controller, np.float32)) / scale
    return int(np.argmin((diff * diff).sum(axis=1)))


@dataclass
class Drive:
    """Observations of a drive: ``frames`` ``(T, H, W)`` uint8, the ``actions`` taken, and
    ``starts``, the index of each race's first frame (a new race starts when one ends)."""

    frames: np.ndarray
    actions: np.ndarray
    track: str
    driver: str
    starts: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(1, np.int64))

    def inputs(self, picks: np.ndarray, stack: int = 1) -> np.ndarray:
        """What the network saw at the steps ``picks``: the frames ``(N, H, W)``, or with
        ``stack = k > 1`` each frame with the ``k - 1`` before it, oldest first,
        ``(N, k, H, W)``; before a race's first frame zeros, as the network starts a race
        (:meth:`kartrl.model.DRQN.initial_state`)."""
        picks = np.asarray(picks, np.int64)
        if stack == 1:
            return self.frames[picks]
        steps = picks[:, None] + np.arange(1 - stack, 1)  # (N, k): each pick and the k-1 before
        race_start = self.starts[np.searchsorted(self.starts, picks, side="right") - 1]
        out = self.frames[np.maximum(steps, 0)]
        out[steps < race_start[:, None]] = 0
        return out


class ExpertOnActions:
    """The expert (pure pursuit on the true pose, half stick), its controller rounded to the
    nearest of the discrete ``actions``: a driver of the race protocol, on a small screen it
    does not read, ``frame_skip`` frames per decision."""

    name = "expert"

    def __init__(self, actions: str = "paper", frame_skip: int = 4):
        self.actions = actions
        self.vectors = action_set(actions)[1]
        self.frame_skip = frame_skip
        self.expert: ExpertDriver | None = None

    def make_env(self, track: str, render_mode: str | None):
        return make_env(track, obs_size=(32, 32), frame_skip=self.frame_skip,
                        action_set=self.actions, start_jitter=True,
                        render_mode=render_mode)  # fmt: skip

    def reset(self, env) -> None:
        sim = env.unwrapped
        self.expert = ExpertDriver(sim.track, sim.params, max_stick=0.5)
        self.expert.reset()

    def act(self, obs, info) -> int:
        return nearest_action(self.expert.act(info["pose"]), self.vectors)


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
    if driver == "policy":
        agent = RecurrentPolicy(model, epsilon=0.0)
    else:
        agent = ExpertOnActions(cfg.env.action_set)
    frames, actions, starts = [], [], []

    def keep(obs, action, reward, info) -> None:
        frames.append(np.asarray(obs, np.uint8))
        actions.append(action)

    env = make_drive_env(cfg)
    try:
        race = 0
        while len(frames) < steps:
            starts.append(len(frames))
            run_episode(agent, env, seed + race, on_step=keep, max_steps=steps - len(frames))
            race += 1
    finally:
        env.close()
    return Drive(np.stack(frames), np.asarray(actions), cfg.env.track, driver,
                 np.asarray(starts, np.int64))  # fmt: skip


def spread(count: int, n: int) -> np.ndarray:
    """``n`` indices into ``range(count)`` at the centres of ``n`` equal stretches."""
    if n < 1:
        raise ValueError(f"the number of frames must be at least 1, got {n}")
    n = min(n, count)
    return ((np.arange(n) + 0.5) * count / n).astype(int)
