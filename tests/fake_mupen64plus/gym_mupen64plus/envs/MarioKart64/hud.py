"""Synthetic MK64 frames: the HUD progress line where the game draws it (tests only).

The line runs clockwise around the rectangle (64, 36)-(584, 444) from its top-left corner,
2x2-pixel blocks every 2 pixels, without the bottom-right corner block: 927 blocks a lap. On
lap L the blocks passed are drawn in L's colour (blue, yellow, red); the rest show lap L-1's
colour (nothing on lap 1).
"""

import numpy as np

WIDTH, HEIGHT = 640, 480
LAP_COLOURS = {1: (0, 0, 255), 2: (255, 255, 0), 3: (255, 0, 0)}
BACKGROUND = (96, 144, 64)
FINISH_PIXEL = (203, 51)
FINISH_COLOUR = (214, 148, 214)  # glide64mk2


def line_blocks(x0=64, y0=36, x1=584, y1=444):
    """Top-left (x, y) of every block of the line, in race order."""
    blocks = [(x, y0) for x in range(x0, x1, 2)]
    blocks += [(x1, y) for y in range(y0, y1, 2)]
    blocks += [(x, y1) for x in range(x1 - 2, x0, -2)]
    blocks += [(x0, y) for y in range(y1, y0, -2)]
    return blocks


BLOCKS = line_blocks()
PER_LAP = len(BLOCKS)
_BACKGROUND = np.full((HEIGHT, WIDTH, 3), BACKGROUND, np.uint8)
_X = np.array([[x, x + 1, x, x + 1] for x, _ in BLOCKS])  # the 4 pixels of each block
_Y = np.array([[y, y, y + 1, y + 1] for _, y in BLOCKS])


def draw_frame(position, laps=3, finished=False, rng=None):
    """A 480x640x3 uint8 frame for a kart ``position`` checkpoints into the race."""
    frame = _BACKGROUND.copy()
    if rng is not None:  # some scenery that is never exactly a lap colour
        frame[150:330, 120:520] = rng.integers(20, 200, (180, 400, 3), dtype=np.uint8)
    lap = min(laps, position // PER_LAP + 1)
    done = position - (lap - 1) * PER_LAP
    frame[_Y[:done], _X[:done]] = LAP_COLOURS[lap]
    if lap > 1:
        frame[_Y[done:], _X[done:]] = LAP_COLOURS[lap - 1]
    if finished:
        x, y = FINISH_PIXEL
        frame[y, x] = FINISH_COLOUR
    return frame
