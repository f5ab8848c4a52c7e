"""Tracks as data: a closed centre line, a road width, an off-road band and optional walls.

A track file is JSON (see ``tracks/*.json``)::

    {
      "name": "farm",
      "title": "Farm",
      "description": "...",
      "control_points": [[x, y], ...],   # metres, a closed loop, driven in this order
      "road_width": 14.0,                # metres
      "offroad_width": null,             # metres of off-road beside the road before a wall;
                                         # null: no walls except the fence around the map
      "landmarks_per_lap": 40,
      "theme": {...}                     # colours and decorations, see kartrl.envs.sim.texture
    }

The centre line is a closed Catmull-Rom spline through the control points, resampled at a
fixed spacing. From it the track builds a raster of the map (``SURFACE_*`` codes per cell)
that the physics reads, and the textures are painted on the same raster.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path

import cv2
import numpy as np

from kartrl.envs import TRACKS
from kartrl.errors import KartrlError

TRACK_DIR = Path(__file__).with_name("tracks")
TRACK_NAMES = TRACKS  # the built-in tracks, one JSON file each in TRACK_DIR

SURFACE_ROAD = 0
SURFACE_OFFROAD = 1
SURFACE_WALL = 2

SAMPLE_SPACING = 0.5  # metres between centre-line samples
MAP_RESOLUTION = 0.2  # metres per map cell
MAP_MARGIN = 30.0  # metres of land around the track's bounding box


class TrackError(KartrlError, ValueError):
    """An unknown track name or a malformed track file."""


@dataclass(frozen=True, eq=False)
class Track:
    """A loaded track: centre-line samples and the map raster derived from them."""

    key: str  # what load_track() was given: a track name or a file path
    name: str
    title: str
    description: str
    control_points: np.ndarray
    road_width: float
    offroad_width: float | None
    landmarks_per_lap: int
    theme: dict
    centre: np.ndarray = field(repr=False)  # (N, 2) samples, SAMPLE_SPACING apart, closed
    tangent: np.ndarray = field(repr=False)  # (N, 2) unit tangents
    curvature: np.ndarray = field(repr=False)  # (N,) signed curvature, 1/m (left > 0)
    origin: np.ndarray = field(repr=False)  # world (x, y) of map cell (row 0, col 0)'s corner
    distance: np.ndarray = field(repr=False)  # (rows, cols) metres from the centre line
    surface: np.ndarray = field(repr=False)  # (rows, cols) uint8 SURFACE_* codes

    @property
    def length(self) -> float:
        """Length of one lap along the centre line, metres."""
        return len(self.centre) * SAMPLE_SPACING

    @property
    def map_shape(self) -> tuple[int, int]:
        return self.surface.shape

    @property
    def has_walls(self) -> bool:
        return self.offroad_width is not None

    def world_to_cell(self, x: float, y: float) -> tuple[int, int]:
        """Map cell (row, col) holding world point (x, y); rows grow southwards."""
        col = int((x - self.origin[0]) / MAP_RESOLUTION)
        row = int((self.origin[1] - y) / MAP_RESOLUTION)
        return row, col

    def surface_at(self, x: float, y: float) -> int:
        """Surface code at a world point; everything outside the map is a wall."""
        row, col = self.world_to_cell(x, y)
        rows, cols = self.surface.shape
        if 0 <= row < rows and 0 <= col < cols:
            return int(self.surface[row, col])
        return SURFACE_WALL

    def start_pose(self) -> tuple[float, float, float]:
        """(x, y, heading) at the start line, facing along the track."""
        tx, ty = self.tangent[0]
        return float(self.centre[0, 0]), float(self.centre[0, 1]), float(np.arctan2(ty, tx))

    def nearest_index(self, x: float, y: float, around: int | None = None, window: int = 40):
        """Index of the centre-line sample nearest to (x, y).

        With ``around``, only samples within ``window`` of that index are searched (what a
        moving kart needs: it cannot jump along the track); otherwise the whole line.
        """
        n = len(self.centre)
        if around is None:
            idx = np.arange(n)
        else:
            idx = np.arange(around - window, around + window + 1) % n
        d = self.centre[idx] - (x, y)
        return int(idx[np.argmin(np.einsum("ij,ij->i", d, d))])


def _catmull_rom_closed(points: np.ndarray, per_segment: int = 64) -> np.ndarray:
    """Dense samples of a closed centripetal Catmull-Rom spline through ``points``."""
    p = np.asarray(points, dtype=np.float64)
    n = len(p)
    out = []
    t = np.linspace(0.0, 1.0, per_segment, endpoint=False)[:, None]
    for i in range(n):
        p0, p1, p2, p3 = p[(i - 1) % n], p[i], p[(i + 1) % n], p[(i + 2) % n]
        # centripetal parameterisation avoids cusps and self-loops
        t0 = 0.0
        t1 = t0 + np.linalg.norm(p1 - p0) ** 0.5
        t2 = t1 + np.linalg.norm(p2 - p1) ** 0.5
        t3 = t2 + np.linalg.norm(p3 - p2) ** 0.5
        tt = t1 + t * (t2 - t1)
        a1 = (t1 - tt) / (t1 - t0) * p0 + (tt - t0) / (t1 - t0) * p1
        a2 = (t2 - tt) / (t2 - t1) * p1 + (tt - t1) / (t2 - t1) * p2
        a3 = (t3 - tt) / (t3 - t2) * p2 + (tt - t2) / (t3 - t2) * p3
        b1 = (t2 - tt) / (t2 - t0) * a1 + (tt - t0) / (t2 - t0) * a2
        b2 = (t3 - tt) / (t3 - t1) * a2 + (tt - t1) / (t3 - t1) * a3
        out.append((t2 - tt) / (t2 - t1) * b1 + (tt - t1) / (t2 - t1) * b2)
    return np.concatenate(out)


def _resample_closed(dense: np.ndarray, spacing: float) -> np.ndarray:
    closed = np.vstack([dense, dense[:1]])
    seg = np.linalg.norm(np.diff(closed, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    n = max(8, int(round(arc[-1] / spacing)))
    s = np.arange(n) * (arc[-1] / n)
    return np.column_stack([np.interp(s, arc, closed[:, 0]), np.interp(s, arc, closed[:, 1])])


def _tangent_and_curvature(centre: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    fwd = np.roll(centre, -1, axis=0) - np.roll(centre, 1, axis=0)
    tangent = fwd / np.linalg.norm(fwd, axis=1, keepdims=True)
    heading = np.unwrap(np.arctan2(tangent[:, 1], tangent[:, 0]))
    dh = np.roll(heading, -1) - np.roll(heading, 1)
    dh = (dh + np.pi) % (2 * np.pi) - np.pi
    curvature = dh / (2 * SAMPLE_SPACING)
    # smooth over ~5 m so the spline's tiny wiggles do not read as bends
    k = 11
    curvature = np.convolve(
        np.concatenate([curvature[-k:], curvature, curvature[:k]]), np.ones(k) / k, mode="same"
    )[k:-k]
    return tangent, curvature


def _rasterise(centre: np.ndarray, road_width: float, offroad_width: float | None):
    lo = centre.min(axis=0) - MAP_MARGIN
    hi = centre.max(axis=0) + MAP_MARGIN
    cols = int(np.ceil((hi[0] - lo[0]) / MAP_RESOLUTION))
    rows = int(np.ceil((hi[1] - lo[1]) / MAP_RESOLUTION))
    origin = np.array([lo[0], hi[1]])
    pix = np.column_stack(
        [(centre[:, 0] - origin[0]) / MAP_RESOLUTION, (origin[1] - centre[:, 1]) / MAP_RESOLUTION]
    )
    line = np.full((rows, cols), 255, np.uint8)
    cv2.polylines(line, [np.round(pix * 16).astype(np.int32)], True, 0, 1, cv2.LINE_8, shift=4)
    distance = cv2.distanceTransform(line, cv2.DIST_L2, cv2.DIST_MASK_PRECISE) * MAP_RESOLUTION
    surface = np.full((rows, cols), SURFACE_OFFROAD, np.uint8)
    surface[distance <= road_width / 2] = SURFACE_ROAD
    if offroad_width is not None:
        surface[distance > road_width / 2 + offroad_width] = SURFACE_WALL
    # a fence around the map edge keeps every kart inside the painted world
    fence = max(1, int(2.0 / MAP_RESOLUTION))
    surface[:fence, :] = surface[-fence:, :] = SURFACE_WALL
    surface[:, :fence] = surface[:, -fence:] = SURFACE_WALL
    return origin, distance.astype(np.float32), surface


def track_path(name: str) -> Path:
    """The file behind a track name, or a path given directly."""
    if name in TRACK_NAMES:
        return TRACK_DIR / f"{name}.json"
    path = Path(name)
    if path.suffix == ".json" and path.is_file():
        return path
    raise TrackError(
        f"unknown track {name!r}: choose one of {', '.join(TRACK_NAMES)} or a track .json file"
    )


@cache
def load_track(name: str) -> Track:
    """Load a track by name (``farm``, ``raceway``, ``mountain``) or by path to a JSON file.

    Tracks are cached per process: every env on the same track shares one raster.
    """
    path = track_path(name)
    try:
        spec = json.loads(path.read_text())
        points = np.asarray(spec["control_points"], dtype=np.float64)
        road_width = float(spec["road_width"])
        offroad = spec.get("offroad_width")
        offroad = None if offroad is None else float(offroad)
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise TrackError(f"malformed track file {path}: {exc}") from None
    if points.ndim != 2 or points.shape[1] != 2 or len(points) < 4:
        raise TrackError(f"malformed track file {path}: need at least 4 [x, y] control points")
    centre = _resample_closed(_catmull_rom_closed(points), SAMPLE_SPACING)
    tangent, curvature = _tangent_and_curvature(centre)
    origin, distance, surface = _rasterise(centre, road_width, offroad)
    return Track(
        key=name,
        name=str(spec.get("name", path.stem)),
        title=str(spec.get("title", path.stem.title())),
        description=str(spec.get("description", "")),
        control_points=points,
        road_width=road_width,
        offroad_width=offroad,
        landmarks_per_lap=int(spec.get("landmarks_per_lap", 40)),
        theme=dict(spec.get("theme", {})),
        centre=centre,
        tangent=tangent,
        curvature=curvature,
        origin=origin,
        distance=distance,
        surface=surface,
    )
