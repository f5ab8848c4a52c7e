"""Race progress read off the HUD progress line of gym-mupen64plus' 480×640 screenshots.

MK64's HUD view draws a line round the screen edge, in the lap's colour, that grows as the
kart goes round. :func:`hud_checkpoints` lays out its 927 2×2-pixel checkpoints,
:func:`checkpoint_values` reads each one's lap colour off a frame, :func:`read_hud_progress`
fits ``(lap, checkpoint)`` to them and :class:`HudProgress` follows that reading from frame to
frame to give the race position and the landmarks reached.
"""

from __future__ import annotations

import numpy as np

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
