"""Race videos that play in a browser: H.264 MP4, animated WebP or GIF.

Written through imageio-ffmpeg (the ``video`` extra, ``pip install 'kartrl[video]'``; its wheel
ships an ffmpeg binary, so nothing else is needed). The file's suffix picks the format:

``.mp4``   H.264 (libx264, yuv420p, ``+faststart``): plays in every browser and player
``.webp``  animated WebP (lossy, loops): small enough for a README
``.gif``   animated GIF with one palette for the whole clip (loops; larger than WebP)

The frames are the env's own render, HUD included (the simulator's shows the lap and the race
clock). A caption (agent and track) goes in the bottom-left corner, and :meth:`VideoWriter.end`
holds the last frame with the result (the race time, or DNF). ``width`` scales frames down;
``clip`` keeps only those seconds of the video.
"""

from __future__ import annotations

import importlib.util
import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from kartrl.errors import KartrlError

__all__ = [
    "FORMATS",
    "INSTALL_HINT",
    "VideoSpec",
    "VideoWriter",
    "check_video",
    "race_clock",
    "video_installed",
]

INSTALL_HINT = "pip install 'kartrl[video]'"

_GIF_PALETTE = ("split[a][b];[a]palettegen=max_colors=64:stats_mode=diff[p];"
                "[b][p]paletteuse=dither=none:diff_mode=rectangle")  # fmt: skip
FORMATS: dict[str, tuple[str, str, list[str]]] = {
    ".mp4": (
        "libx264",
        "yuv420p",
        ["-preset", "veryfast", "-crf", "23", "-movflags", "+faststart"],
    ),
    ".webp": ("libwebp_anim", "yuv420p", ["-loop", "0", "-q:v", "50", "-compression_level", "4"]),
    ".gif": ("gif", "pal8", ["-filter_complex", _GIF_PALETTE, "-loop", "0"]),
}
"""Suffix -> (ffmpeg codec, pixel format, output options)."""


def video_installed() -> bool:
    """Whether imageio-ffmpeg (the ``video`` extra) is there (looked up, not imported)."""
    return importlib.util.find_spec("imageio_ffmpeg") is not None


def check_video(path: str | Path) -> Path:
    """``path`` if kartrl can write a video there; :class:`KartrlError` for an unknown suffix or
    a missing ``video`` extra."""
    path = Path(path)
    if path.suffix.lower() not in FORMATS:
        raise KartrlError(f"cannot write {path}: a video ends in {', '.join(FORMATS)}")
    if not video_installed():
        raise KartrlError(f"videos need imageio-ffmpeg, which is not installed: {INSTALL_HINT}")
    return path


def race_clock(seconds: float) -> str:
    """Game seconds the way the HUD shows them: ``1'28.27"``."""
    minutes, rest = divmod(max(0.0, float(seconds)), 60.0)
    return f"{int(minutes)}'{rest:05.2f}\""


@dataclass(frozen=True)
class VideoSpec:
    """What to record: where, how wide (``None``: the render's size) and which seconds
    (``clip = (start, end)``; ``None``: the whole race)."""

    path: Path
    width: int | None = None
    clip: tuple[float, float] | None = None

    def to(self, path: str | Path) -> VideoSpec:
        """The same options, another file."""
        return VideoSpec(Path(path), self.width, self.clip)


def _text(frame: np.ndarray, text: str, org: tuple[int, int], scale: float) -> None:
    thick = max(1, round(2 * scale))
    font = cv2.FONT_HERSHEY_SIMPLEX
    cv2.putText(frame, text, org, font, scale, (0, 0, 0), thick + 2, cv2.LINE_AA)
    cv2.putText(frame, text, org, font, scale, (255, 255, 255), thick, cv2.LINE_AA)


class VideoWriter:
    """Collects RGB frames of one size into a video file. Use as a context manager.

    Args:
        path: the file (``.mp4``, ``.webp`` or ``.gif``).
        fps: frames per second of video (the env's steps per game second).
        width: scale frames to this width (the height follows; sizes are made even).
        clip: ``(start, end)`` seconds of video to keep.
        caption: text for the bottom-left corner (``None``: none).
    """

    def __init__(self, path: str | Path, fps: float, *, width: int | None = None,
                 clip: tuple[float, float] | None = None, caption: str | None = None):  # fmt: skip
        self.path = check_video(path)
        self.fps = float(fps)
        if width is not None and width < 16:
            raise KartrlError(f"a video is at least 16 pixels wide, not {width}")
        if clip is not None and not 0 <= clip[0] < clip[1]:
            raise KartrlError(f"a clip goes from START to a later END seconds, not {clip}")
        self.width, self.clip, self.caption = width, clip, caption
        self.frames = 0  # frames written to the file
        self._seen = 0  # frames given, kept or not
        self._last: np.ndarray | None = None
        self._writer = None

    def _prepare(self, rgb: np.ndarray) -> np.ndarray:
        frame = np.asarray(rgb)
        if frame.ndim == 2:  # a grey render
            frame = np.repeat(frame[..., None], 3, axis=2)
        frame = frame[..., :3].astype(np.uint8, copy=False)
        h, w = frame.shape[:2]
        width = self.width or w
        height = max(2, round(h * width / w / 2) * 2)
        width -= width % 2
        if (height, width) != (h, w):
            frame = cv2.resize(frame, (width, height), interpolation=cv2.INTER_AREA)
        else:
            frame = np.ascontiguousarray(frame).copy()  # never draw on the env's own array
        if self.caption:
            scale = max(0.45, width / 1000)
            _text(frame, self.caption, (max(4, width // 60), height - max(6, height // 30)), scale)
        return frame

    def _send(self, frame: np.ndarray) -> None:
        if self._writer is None:
            import imageio_ffmpeg  # lazy: optional dependency (the video extra)

            self.path.parent.mkdir(parents=True, exist_ok=True)
            codec, pix_fmt, options = FORMATS[self.path.suffix.lower()]
            h, w = frame.shape[:2]
            self._writer = imageio_ffmpeg.write_frames(
                str(self.path), (w, h), fps=self.fps, codec=codec, pix_fmt_out=pix_fmt,
                quality=None, macro_block_size=1, ffmpeg_log_level="error",
                output_params=list(options),
            )  # fmt: skip
            self._writer.send(None)  # start ffmpeg
        self._writer.send(frame)
        self.frames += 1

    def write(self, rgb: np.ndarray) -> None:
        """Add one frame (dropped when it falls outside ``clip``)."""
        t = self._seen / self.fps
        self._seen += 1
        if self.clip is not None and not self.clip[0] <= t < self.clip[1]:
            return
        self._last = self._prepare(rgb)
        self._send(self._last)

    def end(self, text: str, seconds: float = 1.5) -> None:
        """Hold the last frame for ``seconds`` with ``text`` across it (the race's result);
        nothing when the clip ended before the race did."""
        if self._last is None or (self.clip is not None and self._seen / self.fps > self.clip[1]):
            return
        frame = self._last.copy()
        h, w = frame.shape[:2]
        scale = w / 420
        thick = max(1, round(2 * scale))
        (tw, th), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, thick)
        _text(frame, text, ((w - tw) // 2, (h + th) // 2), scale)
        for _ in range(max(1, math.ceil(seconds * self.fps))):
            self._send(frame)

    def close(self) -> None:
        """Finish the file (ffmpeg writes its trailer)."""
        if self._writer is not None:
            self._writer.close()
            self._writer = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
