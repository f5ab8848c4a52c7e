"""Painting a track's ground texture, sky panorama and kart sprite.

Everything here is made once per track (and per screen size for the sky and sprite) and cached;
the per-frame renderer only samples these images. The ``theme`` of a track file chooses the
colours and decorations:

==================  ==========================================================
``road``            RGB of the road surface
``offroad``         RGB of the off-road (grass, sand); ``offroad_alt`` for mowing stripes
``wall``            RGB of cliff walls and the map's fence
``sky_top``         RGB at the top of the sky; ``sky_bottom`` at the horizon
``hills``           RGB of the hills on the horizon
``road_tracks``     darker wheel tracks along a dirt road
``stripes``         mowing stripes on the off-road
``trees``           number of trees (dark blobs) scattered on the off-road
``kerbs``           red/white kerbs along the road edges
``centre_dashes``   white dashes along the centre line
``edge_lines``      white lines along the road edges
==================  ==========================================================
"""

from __future__ import annotations

import zlib
from functools import cache

import cv2
import numpy as np

from kartrl.envs.sim.track import (
    MAP_RESOLUTION,
    SAMPLE_SPACING,
    SURFACE_OFFROAD,
    SURFACE_ROAD,
    SURFACE_WALL,
    Track,
    load_track,
)

GREY_WEIGHTS = np.array([0.299, 0.587, 0.114])  # ITU-R BT.601, as cv2.COLOR_RGB2GRAY


def to_grey(rgb: np.ndarray) -> np.ndarray:
    """Grey-scale an RGB uint8 image exactly as the preprocessing wrapper does."""
    return cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2GRAY)


def _rng(track: Track, salt: str) -> np.random.Generator:
    return np.random.default_rng(zlib.crc32(f"{track.name}/{salt}".encode()))


def _smooth_noise(rng, shape, scale_cells: float) -> np.ndarray:
    """Noise in [-1, 1] with features about ``scale_cells`` cells across."""
    small = rng.uniform(
        -1, 1, (max(2, int(shape[0] / scale_cells)), max(2, int(shape[1] / scale_cells)))
    )
    return cv2.resize(small.astype(np.float32), (shape[1], shape[0]), interpolation=cv2.INTER_CUBIC)


def _to_pixels(track: Track, pts: np.ndarray) -> np.ndarray:
    """World points (N, 2) to fixed-point (shift 4) map pixel coordinates for cv2 drawing."""
    px = np.column_stack(
        [
            (pts[:, 0] - track.origin[0]) / MAP_RESOLUTION,
            (track.origin[1] - pts[:, 1]) / MAP_RESOLUTION,
        ]
    )
    return np.round(px * 16).astype(np.int32)


def _offset_line(track: Track, offset: float) -> np.ndarray:
    """The centre line shifted ``offset`` metres to the left of the driving direction."""
    normal = np.column_stack([-track.tangent[:, 1], track.tangent[:, 0]])
    return track.centre + offset * normal


def _dashes(track: Track, line: np.ndarray, on: float, off: float):
    """Pieces of a closed line: ``on`` metres drawn, ``off`` metres skipped."""
    period = int(round((on + off) / SAMPLE_SPACING))
    length = max(2, int(round(on / SAMPLE_SPACING)))
    return [line[i : i + length] for i in range(0, len(line) - length, period)]


@cache
def ground_texture(track_key: str) -> np.ndarray:
    """The whole map of a track (name or file) painted as RGB uint8, one pixel per map cell."""
    track = load_track(track_key)
    theme = track.theme
    rows, cols = track.map_shape
    rng = _rng(track, "ground")
    img = np.zeros((rows, cols, 3), np.float32)
    surface = track.surface
    patches = _smooth_noise(rng, (rows, cols), 25)[..., None]  # ~5 m patches
    speckle = rng.normal(0, 1, (rows, cols)).astype(np.float32)[..., None]

    off = np.array(theme.get("offroad", [80, 150, 60]), np.float32)
    off_img = off * (1 + 0.10 * patches) + 6 * speckle
    if theme.get("stripes"):
        yy, xx = np.mgrid[0:rows, 0:cols]
        band = ((xx + yy) * MAP_RESOLUTION / 6.0).astype(np.int32) % 2 == 1  # 6 m diagonal
        alt = np.array(theme.get("offroad_alt", off * 0.88), np.float32)
        off_img[band] += alt - off
    img[:] = off_img

    road = np.array(theme.get("road", [120, 120, 120]), np.float32)
    road_img = road * (1 + 0.07 * patches) + 9 * speckle
    mask = surface == SURFACE_ROAD
    img[mask] = road_img[mask]

    wall = np.array(theme.get("wall", [90, 70, 50]), np.float32)
    rock = _smooth_noise(rng, (rows, cols), 8)[..., None]
    wall_img = wall * (1 + 0.25 * rock) + 10 * speckle
    mask = surface == SURFACE_WALL
    img[mask] = wall_img[mask]

    canvas = np.clip(img, 0, 255).astype(np.uint8)
    cell = 1.0 / MAP_RESOLUTION  # cells per metre

    def thick(metres: float) -> int:
        return max(1, int(round(metres * cell)))

    for _ in range(int(theme.get("trees", 0))):  # trees stand well off the road
        for _attempt in range(20):
            r, c = rng.integers(0, rows), rng.integers(0, cols)
            if surface[r, c] == SURFACE_OFFROAD and track.distance[r, c] > track.road_width:
                shade = rng.uniform(0.35, 0.55)
                colour = tuple(int(v) for v in off * shade)
                cv2.circle(canvas, (int(c), int(r)), thick(rng.uniform(1.5, 3.0)), colour, -1)
                break
    w2 = track.road_width / 2
    if theme.get("road_tracks"):
        colour = tuple(int(v) for v in road * 0.8)
        for side in (-1, 1):
            line = _to_pixels(track, _offset_line(track, side * w2 * 0.45))
            cv2.polylines(canvas, [line], True, colour, thick(0.7), cv2.LINE_AA, shift=4)
    if theme.get("edge_lines"):
        for side in (-1, 1):
            line = _to_pixels(track, _offset_line(track, side * (w2 - 0.6)))
            cv2.polylines(canvas, [line], True, (235, 235, 235), thick(0.3), cv2.LINE_AA, shift=4)
    if theme.get("centre_dashes"):
        for piece in _dashes(track, track.centre, 3.0, 4.0):
            cv2.polylines(
                canvas,
                [_to_pixels(track, piece)],
                False,
                (235, 235, 235),
                thick(0.3),
                cv2.LINE_AA,
                shift=4,
            )
    if theme.get("kerbs"):
        for side in (-1, 1):
            line = _offset_line(track, side * (w2 + 0.5))
            for k, piece in enumerate(_dashes(track, line, 2.0, 0.0)):
                colour = (210, 40, 40) if k % 2 else (240, 240, 240)
                cv2.polylines(
                    canvas,
                    [_to_pixels(track, piece)],
                    False,
                    colour,
                    thick(1.0),
                    cv2.LINE_8,
                    shift=4,
                )
    # chequered start/finish line across the road at sample 0
    t = track.tangent[0]
    n = np.array([-t[1], t[0]])
    squares = 8
    size = track.road_width / squares
    for i in range(squares):
        for j in range(2):
            centre = track.centre[0] + n * (-w2 + (i + 0.5) * size) + t * ((j - 0.5) * size)
            corners = np.array(
                [
                    centre + (a * t + b * n) * size / 2
                    for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1))
                ]
            )
            colour = (245, 245, 245) if (i + j) % 2 else (20, 20, 20)
            cv2.fillPoly(canvas, [_to_pixels(track, corners)], colour, cv2.LINE_AA, shift=4)
    canvas.setflags(write=False)
    return canvas


@cache
def sky_panorama(track_key: str, height: int, width: int) -> np.ndarray:
    """A 360° sky strip (``height`` rows) to slide across the top of the screen.

    ``width`` is the panorama width in pixels (360° of view). Hills are a periodic profile, so
    the strip wraps without a seam. Returned RGB uint8 with ``height`` rows.
    """
    track = load_track(track_key)
    theme = track.theme
    rng = _rng(track, "sky")
    top = np.array(theme.get("sky_top", [70, 130, 220]), np.float32)
    bottom = np.array(theme.get("sky_bottom", [190, 215, 245]), np.float32)
    s = np.linspace(0, 1, height, dtype=np.float32)[:, None, None]
    sky = np.broadcast_to(top * (1 - s) + bottom * s, (height, width, 3)).copy()
    # clouds: soft white ellipses, scaled to the panorama height
    for _ in range(9):
        cx, cy = rng.uniform(0, width), rng.uniform(0.1, 0.55) * height
        ax, ay = rng.uniform(0.04, 0.09) * width, rng.uniform(0.05, 0.12) * height
        layer = np.zeros((height, width), np.float32)
        for dx in (-width, 0, width):
            cv2.ellipse(
                layer, (int(cx + dx), int(cy)), (int(ax) + 1, int(ay) + 1), 0, 0, 360, 1, -1
            )
        layer = cv2.GaussianBlur(layer, (0, 0), max(0.5, ay / 3))[..., None] * 0.8
        sky = sky * (1 - layer) + 250 * layer
    # hills: a periodic profile, darker further down
    angle = np.linspace(0, 2 * np.pi, width, endpoint=False)
    profile = np.zeros(width)
    for freq in (2, 3, 5, 7, 11, 17):
        profile += (
            rng.uniform(0.3, 1.0) / freq**0.6 * np.sin(freq * angle + rng.uniform(0, 2 * np.pi))
        )
    profile = (profile - profile.min()) / (np.ptp(profile) + 1e-9)
    ridge = height * (0.98 - 0.45 * profile)  # row of the hill top per column
    rows = np.arange(height)[:, None]
    hill = np.array(theme.get("hills", [90, 140, 80]), np.float32)
    inside = rows >= ridge[None, :]
    depth = np.clip((rows - ridge[None, :]) / (0.45 * height + 1e-9), 0, 1)[..., None]
    shaded = hill * (1.0 - 0.25 * depth)
    sky = np.where(inside[..., None], shaded, sky)
    out = np.clip(sky, 0, 255).astype(np.uint8)
    out.setflags(write=False)
    return out


@cache
def kart_sprite(height: int, width: int, steer: int) -> tuple[np.ndarray, np.ndarray]:
    """The player's kart seen from behind, for a screen of ``height`` × ``width``.

    ``steer`` is -1, 0 or 1 (turning left, straight, right): the kart leans into the turn.
    Returns (RGB uint8 image, boolean mask), drawn 4× larger and shrunk for smooth edges.
    """
    ss = 4
    w, h = max(8, int(width * 0.22)), max(6, int(height * 0.16))
    W, H = w * ss, h * ss
    img = np.zeros((H, W, 3), np.uint8)
    alpha = np.zeros((H, W), np.uint8)
    lean = steer * 0.06 * W

    def poly(points, colour):
        pts = np.array([[x * W + lean * (1 - y), y * H] for x, y in points], np.int32)
        cv2.fillPoly(img, [pts], colour, cv2.LINE_AA)
        cv2.fillPoly(alpha, [pts], 255, cv2.LINE_AA)

    def circle(x, y, r, colour):
        centre = (int(x * W + lean * (1 - y)), int(y * H))
        cv2.circle(img, centre, int(r * W), colour, -1, cv2.LINE_AA)
        cv2.circle(alpha, centre, int(r * W), 255, -1, cv2.LINE_AA)

    poly([(0.02, 0.62), (0.22, 0.62), (0.22, 1.0), (0.02, 1.0)], (25, 25, 25))  # rear wheels
    poly([(0.78, 0.62), (0.98, 0.62), (0.98, 1.0), (0.78, 1.0)], (25, 25, 25))
    poly([(0.12, 0.45), (0.88, 0.45), (0.95, 0.85), (0.05, 0.85)], (200, 30, 30))  # body
    poly([(0.30, 0.70), (0.70, 0.70), (0.72, 0.82), (0.28, 0.82)], (90, 90, 95))  # engine
    poly([(0.30, 0.20), (0.70, 0.20), (0.74, 0.50), (0.26, 0.50)], (40, 60, 190))  # driver
    circle(0.5, 0.18, 0.13, (230, 40, 40))  # helmet
    circle(0.5, 0.16, 0.07, (250, 250, 250))
    small = cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA)
    mask = cv2.resize(alpha, (w, h), interpolation=cv2.INTER_AREA) >= 128
    small.setflags(write=False)
    mask.setflags(write=False)
    return small, mask


# Surface codes re-exported for readers of this module's textures.
__all__ = [
    "SURFACE_OFFROAD",
    "SURFACE_ROAD",
    "SURFACE_WALL",
    "ground_texture",
    "kart_sprite",
    "sky_panorama",
    "to_grey",
]
