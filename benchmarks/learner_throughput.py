"""Learner throughput per preset on the current device: updates/s and frames/s.

Each update is one minibatch of ``batch_size`` sequences of ``seq_len`` frames, sampled from a
replay filled with random frames, so frames/s = updates/s * batch_size * seq_len (every frame
goes through the conv stack and the LSTM of both the online and the target network, and back
through the online one).

Usage::

    python benchmarks/learner_throughput.py                    # all presets
    python benchmarks/learner_throughput.py --presets cpu --seconds 10 --device cuda
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from kartrl.config import build_config
from kartrl.machine import describe_threads
from kartrl.replay import SequenceReplay
from kartrl.train.learner import Learner


def measure(preset: str, seconds: float, device: str, min_updates: int = 3) -> dict[str, float]:
    cfg = build_config(preset, [f"run.device={device}"])
    learner = Learner(cfg, n_actions=5)
    replay = SequenceReplay(cfg.replay, cfg.obs_shape, learner.online.hidden)
    rng = np.random.default_rng(0)
    frames = min(cfg.replay.capacity, 50 * cfg.replay.seq_len + 10)
    for t in range(frames):
        frame = rng.integers(0, 256, cfg.obs_shape, dtype=np.uint8)
        replay.add(frame, int(rng.integers(5)), float(rng.normal()), False, False, t == 0)
    batch_size = cfg.learner.batch_size
    learner.update(replay.sample(batch_size, rng))  # warm-up (allocations, lazy init)
    if learner.device.type == "cuda":
        torch.cuda.synchronize()
    n, sample_time, start = 0, 0.0, time.perf_counter()
    while n < min_updates or time.perf_counter() - start < seconds:
        t0 = time.perf_counter()
        batch = replay.sample(batch_size, rng)
        sample_time += time.perf_counter() - t0
        learner.update(batch)
        n += 1
    if learner.device.type == "cuda":
        torch.cuda.synchronize()
    elapsed = time.perf_counter() - start
    ups = n / elapsed
    return {
        "updates_per_s": ups,
        "frames_per_s": ups * batch_size * cfg.replay.seq_len,
        "sample_ms": 1000 * sample_time / n,
        "update_ms": 1000 * (elapsed - sample_time) / n,
        "batch": batch_size,
        "seq_len": cfg.replay.seq_len,
        "obs": cfg.obs_shape,
        "params": sum(p.numel() for p in learner.online.parameters()),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--presets", nargs="+", default=["tiny", "cpu", "paper"])
    parser.add_argument("--seconds", type=float, default=5.0, help="time per preset")
    parser.add_argument("--device", default="auto", choices=["auto", "cpu", "cuda"])
    parser.add_argument("--threads", type=int, default=0, help="torch threads (0: default)")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    device = args.device
    if device == "auto":
        device = "cuda" if torch.cuda.is_available() else "cpu"
    name = torch.cuda.get_device_name() if device == "cuda" else f"cpu x{torch.get_num_threads()}"
    print(f"learner throughput on {name} (torch {torch.__version__})")
    print(describe_threads())
    header = f"{'preset':<7} {'input':>8} {'params':>9} {'batch':>9} {'updates/s':>10} "
    print(header + f"{'frames/s':>10} {'sample ms':>10} {'update ms':>10}")
    for preset in args.presets:
        r = measure(preset, args.seconds, device)
        shape = "x".join(map(str, r["obs"]))
        print(
            f"{preset:<7} {shape:>8} {r['params']:>9,} {r['batch']:>4}x{r['seq_len']:<4} "
            f"{r['updates_per_s']:>10.2f} {r['frames_per_s']:>10.0f} "
            f"{r['sample_ms']:>10.2f} {r['update_ms']:>10.1f}"
        )


if __name__ == "__main__":
    main()
