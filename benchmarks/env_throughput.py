"""Frames per second of the built-in simulator on one core, beside Gymnasium's CarRacing-v3.

Measures the raw env (``frame_skip=1``: every frame drawn) at 480×640 RGB and at 240×320 grey
with random controller actions, then CarRacing-v3 (discrete) in the same run when ``box2d`` is
installed, and prints the ratio.

    python benchmarks/env_throughput.py [--steps 3000] [--track farm]
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import cv2  # noqa: E402
import gymnasium as gym  # noqa: E402

import kartrl  # noqa: E402, F401  (registers kartrl/Kart-v0)
from kartrl.machine import describe_threads  # noqa: E402


def frames_per_second(env: gym.Env, steps: int, seed: int = 0) -> float:
    env.reset(seed=seed)
    env.action_space.seed(seed)
    actions = [env.action_space.sample() for _ in range(steps)]
    start = time.perf_counter()
    for a in actions:
        _, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--track", default="farm")
    args = parser.parse_args()
    cv2.setNumThreads(1)  # one core

    rows = []
    for label, kwargs in (
        ("kartrl 480x640 RGB", dict(obs_size=(480, 640), grayscale=False)),
        ("kartrl 240x320 grey", dict(obs_size=(240, 320), grayscale=True)),
    ):
        env = gym.make("kartrl/Kart-v0", track=args.track, **kwargs)
        rows.append((label, frames_per_second(env, args.steps)))
        env.close()
    try:
        car = gym.make("CarRacing-v3", continuous=False)
    except gym.error.DependencyNotInstalled:
        car = None
    if car is not None:
        rows.append(
            ("CarRacing-v3 discrete 96x96 RGB", frames_per_second(car, min(args.steps, 1000)))
        )
        car.close()

    print(f"track: {args.track}, steps per measurement: {args.steps}, one core")
    print(f"{describe_threads()}, OpenCV {cv2.getNumThreads()}")
    for label, fps in rows:
        print(f"{label:34s} {fps:9.0f} frames/s")
    if car is not None:
        grey = rows[1][1]
        print(f"ratio kartrl 240x320 grey / CarRacing-v3: {grey / rows[2][1]:.1f}x")
    else:
        print("CarRacing-v3 not measured: pip install 'kartrl[carracing]'")


if __name__ == "__main__":
    main()
