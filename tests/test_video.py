"""Race videos: H.264 MP4 that plays back, WebP and GIF loops, a file per track and agent."""

import json
import subprocess

import numpy as np
import pytest
from typer.testing import CliRunner

from kartrl.cli import app

iff = pytest.importorskip("imageio_ffmpeg")
Image = pytest.importorskip("PIL.Image")

runner = CliRunner()
FPS = 30.0  # the scripted drivers step every game frame: 30 frames of video a second
HOLD = int(np.ceil(1.5 * FPS))  # the last frame, held 1.5 s with the result


def play(path) -> tuple[dict, list[np.ndarray]]:
    """The metadata and every frame of a video, decoded by ffmpeg."""
    frames = iff.read_frames(str(path))
    meta = next(frames)
    w, h = meta["size"]
    return meta, [np.frombuffer(f, np.uint8).reshape(h, w, 3) for f in frames]


def race(*args: str):
    result = runner.invoke(app, ["race", "--agent", "straight", "--episodes", "1", *args])
    assert result.exit_code == 0, result.output
    return result


def test_a_recorded_race_is_h264_and_plays_back(tmp_path):
    video = tmp_path / "race.mp4"
    result = race("--video", str(video), "--json")
    steps = json.loads(result.output)[0]["races"][0]["steps"]
    meta, frames = play(video)
    assert meta["codec"].startswith("h264") and meta["pix_fmt"].startswith("yuv420p")
    probe = subprocess.run([iff.get_ffmpeg_exe(), "-hide_banner", "-i", str(video)],
                           capture_output=True, text=True)  # fmt: skip
    assert "Video: h264 (High)" in probe.stderr and "yuv420p" in probe.stderr
    assert len(frames) == steps + 1 + HOLD  # the start, every step, the held result
    assert frames[0].shape == (480, 640, 3) and meta["fps"] == FPS
    # the HUD (yellow lap counter and clock) is in the picture, and the frames move
    top = frames[50][:60].reshape(-1, 3).astype(int)
    assert ((top[:, 0] > 200) & (top[:, 1] > 180) & (top[:, 2] < 120)).sum() > 200
    assert np.abs(frames[50].astype(int) - frames[5]).mean() > 5
    # the held last frame carries the result across it: white text on the picture
    held, before = frames[-HOLD:], frames[-HOLD - 1]
    assert max(np.abs(f.astype(int) - held[0]).mean() for f in held) < 1.0  # one picture, held
    white = (held[0][200:280].min(axis=2) > 235).sum() - (before[200:280].min(axis=2) > 235).sum()
    assert white > 500  # "DNF" across the middle


@pytest.mark.parametrize("suffix", [".webp", ".gif"])
def test_webp_and_gif_loops_are_small_clips(tmp_path, suffix):
    video = tmp_path / f"clip{suffix}"
    race("--video", str(video), "--video-width", "160", "--video-clip", "2:4")
    with Image.open(video) as img:
        assert img.size == (160, 120) and img.is_animated
        assert img.n_frames == int(2 * FPS)  # 2 s of a race that ends later: no result frame
        assert img.info.get("loop") == 0
    assert video.stat().st_size < {".webp": 100_000, ".gif": 500_000}[suffix]


def test_a_video_folder_gets_a_file_per_track_and_agent(tmp_path):
    folder = tmp_path / "videos"
    result = race("--track", "farm,mountain", "--video", str(folder), "--video-width", "320")
    files = sorted(p.name for p in folder.iterdir())
    assert files == ["farm-straight.mp4", "mountain-straight.mp4"]
    assert "farm-straight.mp4" in result.output
    for name in files:
        meta, frames = play(folder / name)
        assert meta["codec"].startswith("h264") and frames[0].shape == (240, 320, 3)


def test_compare_records_every_cell():
    from kartrl.cli.videos import video_files

    files = video_files("out", None, "0:5", ["farm", "raceway"], ["drqn", "supervised", "expert"])
    assert {str(s.path) for s in files.values()} == {
        f"out/{t}-{a}.mp4" for t in ("farm", "raceway") for a in ("drqn", "supervised", "expert")
    }
    assert {s.clip for s in files.values()} == {(0.0, 5.0)}


def test_bad_video_options_are_one_line(tmp_path, monkeypatch):
    import kartrl.evaluate.video as video

    cases = [
        (["--video", str(tmp_path / "race.avi")], "a video ends in .mp4"),
        (["--video", str(tmp_path / "r.mp4"), "--video-clip", "5:2"], "START < END"),
        (["--video-width", "320"], "give --video too"),
    ]
    for args, words in cases:
        result = runner.invoke(app, ["race", "--agent", "straight", *args])
        assert result.exit_code == 2 and words in result.output, result.output
        assert len(result.output.strip().splitlines()) == 1
    monkeypatch.setattr(video, "video_installed", lambda: False)
    result = runner.invoke(app, ["race", "--video", str(tmp_path / "r.mp4")])
    assert result.exit_code == 2 and "pip install 'kartrl[video]'" in result.output
