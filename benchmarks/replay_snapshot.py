"""Size and write/read time of a full replay snapshot (the paper's 10 000 frames of 240×320).

Fills the paper preset's replay with real simulator frames (an expert drive on farm, rounded to
the paper's actions), then times :func:`kartrl.runs.snapshot.save_snapshot` and
:func:`~kartrl.runs.snapshot.load_snapshot`.

    python benchmarks/replay_snapshot.py [--preset paper] [--out /tmp/kartrl-snapshot.h5]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from kartrl.baselines import ExpertDriver
from kartrl.config import build_config
from kartrl.envs.kart import make_env
from kartrl.machine import describe_threads
from kartrl.replay import SequenceReplay
from kartrl.runs.snapshot import load_snapshot, save_snapshot


def fill(replay: SequenceReplay, cfg, frames: int) -> None:
    env = make_env(cfg.env.track, obs_size=cfg.obs_shape, frame_skip=cfg.env.frame_skip,
                   action_set=None, start_jitter=True)  # fmt: skip
    rng = np.random.default_rng(0)
    obs, info = env.reset(seed=0)
    expert = ExpertDriver(env.unwrapped.track, env.unwrapped.params)
    start = True
    for _ in range(frames):
        a = expert.act(info["pose"])
        a[0] += rng.normal(0, 30)
        obs2, r, term, trunc, info = env.step(a)
        replay.add(obs, int(rng.integers(5)), float(r), term, trunc, start)
        start, obs = False, obs2
        if term or trunc:
            replay.add_last(obs)
            obs, info = env.reset()
            expert.reset()
            start = True


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="paper")
    parser.add_argument("--out", default="/tmp/kartrl-snapshot.h5")
    args = parser.parse_args()
    cfg = build_config(args.preset)
    hidden = cfg.model.lstm_hidden
    replay = SequenceReplay(cfg.replay, cfg.obs_shape, hidden)
    fill(replay, cfg, cfg.replay.capacity + 500)  # wrap the ring once
    state = replay.state_dict()
    raw = sum(v.nbytes for v in state.values() if isinstance(v, np.ndarray))
    t = time.perf_counter()
    path = save_snapshot(args.out, state, step=123)
    write = time.perf_counter() - t
    t = time.perf_counter()
    _, back = load_snapshot(path)
    read = time.perf_counter() - t
    assert np.array_equal(back["store/obs"], state["store/obs"])
    size = Path(path).stat().st_size
    h, w = cfg.obs_shape
    print(f"preset {args.preset}: {cfg.replay.capacity} frames of {h}x{w} grey")
    print(f"raw arrays {raw / 2**20:.1f} MiB -> snapshot {size / 2**20:.1f} MiB "
          f"({size / raw:.0%}), write {write:.2f} s, read {read:.2f} s")  # fmt: skip
    print(describe_threads())


if __name__ == "__main__":
    main()
