"""Where do a run's training races end? Beside each landmark, how fast the expert drives there.

For each run on the built-in simulator: of the training races after ``--after`` env steps that
did not finish, how many ended at each landmark of the lap (the ``episodes`` table's
``landmarks`` modulo the track's landmarks per lap). Under it, the expert's slowest speed
between each landmark and the next on its first lap, so the bends it brakes for stand out.
A run whose failures pile up where the expert brakes loses its races at those bends.

    python benchmarks/crash_sites.py runs/gamma-raceway/*/seed-* --after 800000

It prints, per run, the training races finished and not finished, the five landmarks where
most of the unfinished ones ended with their share, then the per-landmark counts beside the
expert's speeds.
"""

from __future__ import annotations

import argparse

import numpy as np

from kartrl.baselines.expert import ExpertDriver
from kartrl.envs.adapters import parse_env_kwargs
from kartrl.envs.sim.kart_env import KartEnv
from kartrl.runs import RunError, RunStore


def ends_by_landmark(episodes: dict[str, np.ndarray], per_lap: int, after: int) -> np.ndarray:
    """Counts of unfinished races from step ``after`` on by the landmark of the lap they
    reached last (index ``k``: the race ended between landmark ``k`` and ``k + 1``)."""
    keep = (episodes["step"] >= after) & (episodes["finished"] == 0)
    return np.bincount(episodes["landmarks"][keep].astype(int) % per_lap, minlength=per_lap)


def expert_speeds(track: str, landmarks_per_lap: int | None = None) -> np.ndarray:
    """The expert's slowest speed (m/s) between each landmark and the next, on lap 1."""
    env = KartEnv(track=track, landmarks_per_lap=landmarks_per_lap)
    _, info = env.reset(seed=0)
    driver = ExpertDriver(env.track, env.params)
    driver.reset()
    per_lap = env.landmarks_per_lap
    slowest = np.full(per_lap, np.inf)
    while info["landmark"] < per_lap:
        _, _, terminated, truncated, info = env.step(driver.act(info["pose"]))
        if info["landmark"] < per_lap:
            k = info["landmark"]
            slowest[k] = min(slowest[k], float(info["pose"][3]))
        if terminated or truncated:
            raise RuntimeError(f"the expert did not finish lap 1 of {track}")
    return slowest


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", help="run folders (built-in simulator)")
    parser.add_argument("--after", type=int, default=0, help="count races from this env step on")
    args = parser.parse_args()

    speeds: dict[tuple, np.ndarray] = {}
    for run in args.runs:
        try:
            store = RunStore.open(run)
        except RunError as err:
            raise SystemExit(f"crash_sites.py: {err}") from None
        cfg = store.config
        if cfg.env.kind != "kart":
            raise SystemExit(f"{run}: env {cfg.env.kind!r} has no landmarks; the simulator only")
        key = (cfg.env.track, parse_env_kwargs(cfg.env.kwargs).get("landmarks_per_lap"))
        if key not in speeds:
            speeds[key] = expert_speeds(*key)
        slowest = speeds[key]
        episodes = store.read_table("episodes")
        ends = ends_by_landmark(episodes, len(slowest), args.after)
        total = int(ends.sum())
        finished = int(np.sum((episodes["step"] >= args.after) & (episodes["finished"] == 1)))
        print(f"{run} ({cfg.env.track}): from step {args.after:,}, {finished} training races "
              f"finished and {total} did not")  # fmt: skip
        if total == 0:
            continue
        top = np.argsort(-ends, kind="stable")[:5]
        print("  most: " + ", ".join(f"landmark {k} {ends[k] / total:.0%}" for k in top))
        print("  landmark  races  expert m/s")
        for k, (n, v) in enumerate(zip(ends, slowest, strict=True)):
            print(f"  {k:8d}  {n:5d}  {v:10.1f}")


if __name__ == "__main__":
    main()
