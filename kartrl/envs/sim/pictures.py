"""Pictures of the tracks for the docs: the first-person screen and a top-down map.

python -m kartrl.envs.sim.pictures docs/images
"""

from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np

from kartrl.envs.sim.render import Renderer
from kartrl.envs.sim.texture import ground_texture
from kartrl.envs.sim.track import MAP_RESOLUTION, TRACK_NAMES, load_track


def first_person(track_name: str, at: float = 0.12, size=(480, 640), grayscale=False) -> np.ndarray:
    """The screen with the kart on the centre line ``at`` of the way round the lap."""
    track = load_track(track_name)
    i = int(at * len(track.centre))
    (x, y), (tx, ty) = track.centre[i], track.tangent[i]
    renderer = Renderer(track, size[0], size[1], grayscale)
    return renderer.render(x, y, float(np.arctan2(ty, tx)), 0.0, 1, 3, 12.34).copy()


def track_map(track_name: str, width: int = 640) -> np.ndarray:
    """Top-down RGB map: the painted ground, the centre line, landmarks and the start."""
    track = load_track(track_name)
    tex = ground_texture(track_name)
    scale = width / tex.shape[1]
    img = cv2.resize(tex, (width, int(round(tex.shape[0] * scale))), interpolation=cv2.INTER_AREA)

    def px(p):
        return (
            int((p[0] - track.origin[0]) / MAP_RESOLUTION * scale),
            int((track.origin[1] - p[1]) / MAP_RESOLUTION * scale),
        )

    pts = np.array([px(p) for p in track.centre], np.int32)
    cv2.polylines(img, [pts], True, (255, 255, 255), 1, cv2.LINE_AA)
    n = len(track.centre)
    for k in range(track.landmarks_per_lap):
        i = int(round((k + 1) * n / track.landmarks_per_lap)) % n
        cv2.circle(img, px(track.centre[i]), 5, (255, 220, 0), -1, cv2.LINE_AA)
    start, tangent = px(track.centre[0]), track.tangent[0]
    tip = (int(start[0] + 30 * tangent[0]), int(start[1] - 30 * tangent[1]))
    cv2.arrowedLine(img, start, tip, (255, 40, 40), 3, cv2.LINE_AA, tipLength=0.4)
    label = f"{track.title}: {track.length:.0f} m lap, road {track.road_width:g} m"
    cv2.putText(img, label, (10, 28), cv2.FONT_HERSHEY_SIMPLEX, 0.8, (0, 0, 0), 4, cv2.LINE_AA)
    cv2.putText(
        img, label, (10, 28), cv2.FONT_HERSHEY_SIMPLEX, 0.8, (255, 255, 255), 2, cv2.LINE_AA
    )
    return img


def main(out: str = "docs/images") -> None:
    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    for name in TRACK_NAMES:
        cv2.imwrite(str(folder / f"{name}_view.png"), first_person(name)[:, :, ::-1])
        grey = first_person(name, size=(240, 320), grayscale=True)
        cv2.imwrite(str(folder / f"{name}_view_240x320_grey.png"), grey)
        cv2.imwrite(str(folder / f"{name}_map.png"), track_map(name)[:, :, ::-1])
        print(folder / f"{name}_*.png")


if __name__ == "__main__":
    main(*sys.argv[1:])
