"""The first-person screen: a "Mode 7" ground plane, a sky that turns, the kart and the HUD.

The ground is a flat textured plane seen by a pinhole camera just behind and above the kart.
Every screen row below the horizon maps to the ground through one homography, so the whole
ground is a single ``cv2.warpPerspective`` of the map texture (with a 4× smaller copy of the
texture for the far rows, so the distance does not shimmer). The sky is a 360° panorama slid
sideways with the heading, so turning shows. The kart sprite and the HUD (lap, race time) are
drawn on top.

A renderer is built for one screen size and colour mode. Rendering straight at a small size
(what the network eats) gives the same picture as rendering 480×640 RGB and resizing: all
geometry is in fractions of the screen, and grey frames are drawn from grey-scaled textures.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from kartrl.envs.sim.texture import ground_texture, kart_sprite, sky_panorama, to_grey
from kartrl.envs.sim.track import MAP_RESOLUTION, Track

HFOV_DEG = 70.0  # horizontal field of view
HORIZON = 0.36  # horizon row as a fraction of the screen height
CAMERA_HEIGHT = 2.4  # metres above the ground
CAMERA_BACK = 5.0  # metres behind the kart
FAR_SPLIT = (
    0.14  # rows this close (fraction of screen height) below the horizon use the far texture
)
FAR_LEVEL = 4  # the far texture is this many times smaller
HUD_COLOUR = (255, 230, 40)
HUD_GREY = int(round(0.299 * 255 + 0.587 * 230 + 0.114 * 40))


class Renderer:
    """Draws a track's first-person screen at one size, in RGB or grey.

    Args:
        track: the loaded track.
        height, width: screen size in pixels.
        grayscale: draw one grey channel (an ``(H, W)`` array) instead of RGB ``(H, W, 3)``.
        hud: draw the lap counter and race clock.
    """

    def __init__(self, track: Track, height: int, width: int, grayscale: bool, hud: bool = True):
        self.track = track
        self.height, self.width = height, width
        self.grayscale = grayscale
        self.hud = hud
        tex = ground_texture(track.key)
        if grayscale:
            tex = to_grey(tex)
        self.texture = tex
        self.texture_far = cv2.resize(
            tex,
            (tex.shape[1] // FAR_LEVEL, tex.shape[0] // FAR_LEVEL),
            interpolation=cv2.INTER_AREA,
        )
        self.focal = (width / 2) / math.tan(math.radians(HFOV_DEG) / 2)
        self.cx, self.cy = (width - 1) / 2, (height - 1) / 2
        horizon = HORIZON * height
        self.pitch = math.atan((self.cy - horizon) / self.focal)
        self.ground_row = int(math.floor(horizon)) + 1
        self.split_row = min(height, self.ground_row + max(1, int(round(FAR_SPLIT * height))))
        pano_width = int(round(width * 360.0 / HFOV_DEG))
        sky = sky_panorama(track.key, self.ground_row, pano_width)
        if grayscale:
            sky = to_grey(sky)
        self.pano_width = pano_width
        self.sky = np.concatenate([sky, sky[:, :width]], axis=1)  # so any window is contiguous
        off = np.array(track.theme.get("offroad", [80, 150, 60]), np.uint8)[None, None]
        wall = np.array(track.theme.get("wall", [90, 70, 50]), np.uint8)[None, None]
        border = (wall if track.has_walls else off).astype(np.uint8)
        if grayscale:
            border = to_grey(np.ascontiguousarray(border))
        self.border = tuple(int(v) for v in np.ravel(border)) + (0,) * (4 - np.size(border))
        self.sprites = {s: kart_sprite(height, width, s) for s in (-1, 0, 1)}
        if grayscale:
            self.sprites = {s: (to_grey(img), m) for s, (img, m) in self.sprites.items()}
        sprite_h, sprite_w = self.sprites[0][1].shape
        self.sprite_y = int(round(height * 0.97)) - sprite_h
        self.sprite_x = (width - sprite_w) // 2
        self.font_scale = height / 480 * 0.9
        self.font_thick = max(1, int(round(height / 480 * 2)))
        shape = (height, width) if grayscale else (height, width, 3)
        self.frame = np.empty(shape, np.uint8)

    def _ground_homography(self, x: float, y: float, heading: float, row0: int, scale: float):
        """3×3 matrix from (column, row - row0) screen pixels to map-texture pixels."""
        f, sp, cp = self.focal, math.sin(self.pitch), math.cos(self.pitch)
        ch, sh = math.cos(heading), math.sin(heading)
        # camera position: behind the kart
        camx, camy = x - CAMERA_BACK * ch, y - CAMERA_BACK * sh
        dv = row0 - self.cy
        a = np.array([0.0, -sp, f * cp - dv * sp])  # forward component of the pixel's ray
        b = np.array([1.0, 0.0, -self.cx])  # rightward component
        c = np.array([0.0, cp, f * sp + dv * cp])  # downward component (the homogeneous w)
        h = CAMERA_HEIGHT
        world_x = camx * c + h * (a * ch + b * sh)  # right of heading is (sin, -cos)
        world_y = camy * c + h * (a * sh - b * ch)
        res = MAP_RESOLUTION * scale
        col = (world_x - self.track.origin[0] * c) / res
        row = (self.track.origin[1] * c - world_y) / res
        return np.stack([col, row, c])

    def render(
        self,
        x: float,
        y: float,
        heading: float,
        steer: float = 0.0,
        lap: int = 1,
        laps: int = 3,
        race_time: float = 0.0,
    ) -> np.ndarray:
        """The screen for a kart at (x, y) facing ``heading`` radians (0 = +x, counter-clockwise).

        Returns a view of the renderer's frame buffer: copy it to keep it past the next call.
        """
        frame = self.frame
        w = self.width
        # sky: the panorama slides right as the kart turns left
        offset = int(round((-heading / (2 * math.pi)) * self.pano_width)) % self.pano_width
        frame[: self.ground_row] = self.sky[:, offset : offset + w]
        # far ground from the small texture, near ground from the full one
        flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
        for r0, r1, tex, scale in (
            (self.ground_row, self.split_row, self.texture_far, FAR_LEVEL),
            (self.split_row, self.height, self.texture, 1),
        ):
            if r1 <= r0:
                continue
            m = self._ground_homography(x, y, heading, r0, scale)
            cv2.warpPerspective(
                tex,
                m,
                (w, r1 - r0),
                dst=frame[r0:r1],
                flags=flags,
                borderMode=cv2.BORDER_CONSTANT,
                borderValue=self.border,
            )
        side = 0 if abs(steer) < 0.25 else (1 if steer > 0 else -1)
        sprite, mask = self.sprites[side]
        sh, sw = mask.shape
        region = frame[self.sprite_y : self.sprite_y + sh, self.sprite_x : self.sprite_x + sw]
        np.copyto(region, sprite, where=mask if self.grayscale else mask[..., None])
        if self.hud:
            self._draw_hud(frame, lap, laps, race_time)
        return frame

    def _draw_hud(self, frame: np.ndarray, lap: int, laps: int, race_time: float) -> None:
        minutes, seconds = divmod(race_time, 60.0)
        texts = ((f"LAP {lap}/{laps}", 0.03), (f"{int(minutes)}'{seconds:05.2f}\"", 0.70))
        font, s, t = cv2.FONT_HERSHEY_SIMPLEX, self.font_scale, self.font_thick
        base = int(round(self.height * 0.075))
        for text, fx in texts:
            org = (int(round(self.width * fx)), base)
            cv2.putText(frame, text, org, font, s, 0, t + 2 if t > 1 else 2, cv2.LINE_AA)
            colour = HUD_GREY if self.grayscale else HUD_COLOUR
            cv2.putText(frame, text, org, font, s, colour, t, cv2.LINE_AA)
