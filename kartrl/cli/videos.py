"""``kartrl race --video``: which races are recorded, to which files."""

from __future__ import annotations

from pathlib import Path

from kartrl.errors import KartrlError

__all__ = ["parse_clip", "video_files"]


def parse_clip(text: str) -> tuple[float, float]:
    """``"20:30"`` -> ``(20.0, 30.0)``: seconds of video from START to END."""
    start, sep, end = text.partition(":")
    try:
        clip = (float(start), float(end))
    except ValueError:
        clip = None
    if not sep or clip is None or not 0 <= clip[0] < clip[1]:
        raise KartrlError(f"--video-clip takes START:END seconds with START < END, not {text!r}")
    return clip


def video_files(
    video: str | None,
    width: int | None,
    clip: str | None,
    tracks: list[str],
    agents: list[str],
) -> dict:
    """``{(track, agent): VideoSpec}`` of the races to record (their first race each).

    ``video`` ending in a video suffix (``.mp4``, ``.webp``, ``.gif``) is one file, of the first
    track and agent; any other path is a folder that gets ``TRACK-AGENT.mp4`` for every track
    and agent.
    """
    from kartrl.evaluate.video import FORMATS, VideoSpec, check_video  # lazy: CLI start-up

    if video is None:
        if width is not None or clip is not None:
            raise KartrlError("--video-width and --video-clip shape a video: give --video too")
        return {}
    path = Path(video)
    spec = VideoSpec(path, width, None if clip is None else parse_clip(clip))
    if path.suffix.lower() in FORMATS:
        check_video(path)
        return {(tracks[0], agents[0]): spec}
    if path.suffix and not path.is_dir():
        raise KartrlError(f"cannot write {path}: a video ends in {', '.join(FORMATS)} "
                          "(any other path is a folder of videos, without a suffix)")  # fmt: skip
    if path.exists() and not path.is_dir():
        raise KartrlError(f"{path} is a file, not a folder for videos")
    files = {(t, a): spec.to(path / f"{Path(t).stem}-{a}.mp4") for t in tracks for a in agents}
    for each in files.values():
        check_video(each.path)
    return files
