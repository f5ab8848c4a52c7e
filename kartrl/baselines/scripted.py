"""Scripted reference drivers for the raw controller: they show what no skill looks like."""

from __future__ import annotations

import numpy as np

from kartrl.envs.sim.kart_env import ACTION_HIGH, ACTION_LOW


class StraightDriver:
    """Full gas, stick centred, forever."""

    def reset(self) -> None:
        pass

    def act(self, pose) -> np.ndarray:
        return np.array([0, 0, 1, 0, 0], np.float32)


class RandomDriver:
    """A uniformly random controller vector every step, from a seeded generator."""

    def __init__(self, seed: int = 0):
        self.rng = np.random.default_rng(seed)

    def reset(self) -> None:
        pass

    def act(self, pose) -> np.ndarray:
        return self.rng.uniform(ACTION_LOW, ACTION_HIGH).astype(np.float32)
