"""The expert driver: pure pursuit on the centre line, with speed chosen from the bends ahead.

It reads the kart's true pose from ``info["pose"]``, which the learning agents never see, and
stands in for the paper's human player in race tables.
"""

from __future__ import annotations

import math

import numpy as np

from kartrl.envs.sim.physics import STICK_MAX, KartParams, max_curvature
from kartrl.envs.sim.track import SAMPLE_SPACING, Track


class ExpertDriver:
    """Drives the built-in simulator's continuous action space from the true pose.

    Args:
        track: the track being raced (``env.unwrapped.track``).
        params: the kart's handling (``env.unwrapped.params``), for the speed limits.
        lookahead: pure-pursuit look-ahead ``a + b·speed`` metres, as ``(a, b)``.
        grip_margin: fraction of the kart's grip the expert uses in bends (0.95).
        max_stick: fraction of the stick's range the expert plans its bend speeds for (0.5 when
            its steering will be rounded to the paper's half-stick left/right).
        brake_margin: fraction of the kart's braking the expert plans with (0.8).
    """

    def __init__(
        self,
        track: Track,
        params: KartParams | None = None,
        lookahead: tuple[float, float] = (4.0, 0.4),
        grip_margin: float = 0.95,
        max_stick: float = 1.0,
        brake_margin: float = 0.8,
    ):
        self.track = track
        self.params = params or KartParams()
        self.lookahead = lookahead
        self.grip_margin = grip_margin
        self.brake_margin = brake_margin
        curvature = np.maximum(np.abs(track.curvature), 1e-4)
        radius = np.maximum(max_stick / curvature - self.params.r_min, 0.5)
        # the fastest speed the kart can hold through each centre-line sample
        self._corner_speed = np.minimum(
            np.sqrt(self.params.grip * grip_margin * radius), self.params.top_speed
        )
        self._index: int | None = None

    def reset(self) -> None:
        """Forget the position along the track (call at the start of each race)."""
        self._index = None

    def act(self, pose) -> np.ndarray:
        """The controller ``[stick x, stick y, A, B, R]`` for ``pose = (x, y, heading, speed)``."""
        x, y, heading, speed = (float(v) for v in pose)
        track, n = self.track, len(self.track.centre)
        self._index = track.nearest_index(x, y, around=self._index)
        ahead = self.lookahead[0] + self.lookahead[1] * max(speed, 0.0)
        tx, ty = track.centre[(self._index + int(ahead / SAMPLE_SPACING)) % n]
        alpha = math.atan2(ty - y, tx - x) - heading
        alpha = (alpha + math.pi) % (2 * math.pi) - math.pi
        curvature = 2.0 * math.sin(alpha) / ahead  # > 0: the target is to the left
        stick = -curvature / max_curvature(abs(speed), self.params)
        stick = max(-1.0, min(1.0, stick)) * STICK_MAX

        # the speed now from which every bend ahead can still be made by braking
        brake = self.params.brake * self.brake_margin
        horizon = speed * speed / (2 * brake) + 10.0
        count = int(horizon / SAMPLE_SPACING) + 1
        idx = (self._index + np.arange(count)) % n
        dist = np.arange(count) * SAMPLE_SPACING
        target = float(np.min(np.sqrt(self._corner_speed[idx] ** 2 + 2 * brake * dist)))
        gas = speed < target
        brake_now = speed > target + 1.0
        if abs(alpha) > math.pi / 2 and speed < 2.0:  # facing the wrong way: back up, turn
            return np.array([-stick, 0.0, 0.0, 1.0, 0.0], np.float32)
        return np.array([stick, 0.0, float(gas), float(brake_now), 0.0], np.float32)
