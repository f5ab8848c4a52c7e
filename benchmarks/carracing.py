"""Train the DRQN on Gymnasium's CarRacing-v3 (discrete) for a stated budget, then evaluate it.

A check of the learner on a pixel driving task that kartrl did not write and that has
published scores. Gymnasium counts CarRacing as solved at an average return of 900 over 100
consecutive episodes (``reward_threshold`` of ``CarRacing-v3``). The env comes from
``make_agent_env("carracing")``: CarRacing's own 5 actions and episode end rules,
``FrameSkip`` and ``GrayResize`` to the preset's input size, as for every env kind.

    python benchmarks/carracing.py                       # cpu preset, 100 000 agent steps
    python benchmarks/carracing.py --steps 20000 --minutes 30
    python benchmarks/carracing.py --checkpoint runs/x/checkpoints/best   # evaluation only
    python benchmarks/carracing.py --preset tiny --steps 300 --episodes 2   # a smoke run

Budget: ``--steps`` agent steps (each is ``env.frame_skip`` = 4 CarRacing frames), stopped
early by ``--minutes`` of wall-clock time. CarRacing alone runs at about 150 frames/s on one of
these cores, so 100 000 agent steps (400 000 frames) take a few hours on 2 cores. The
evaluation runs ``--episodes`` (100) greedy episodes on tracks the training never saw (seeds
``--eval-seed + i``) and reports CarRacing's own return (the sum of its rewards over the
frames), the share of laps completed and the road tiles visited.

The run is written to ``--run-dir`` like any ``kartrl train`` run. With the preset's
``train.eval_episodes`` (cpu: 5) every checkpoint (``--checkpoint-every`` agent steps) is raced
greedily on seeds ``train.eval_seed + i`` (1000, 1001, ...), and the 100-episode evaluation is of
the best of those checkpoints (``checkpoints/best``), on other seeds; ``--final`` evaluates the
last checkpoint instead.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "2")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

from kartrl.config import build_config  # noqa: E402
from kartrl.envs.adapters import make_agent_env  # noqa: E402
from kartrl.progress import Progress  # noqa: E402

SOLVED = 900.0  # CarRacing-v3's reward_threshold


class PrintProgress(Progress):
    """One line every ``every`` episodes."""

    def __init__(self, every: int = 10):
        self.every = every
        self.rewards: list[float] = []

    def episode(self, row: dict[str, Any]) -> None:
        self.rewards.append(float(row["reward"]))
        if len(self.rewards) % self.every == 0:
            recent = self.rewards[-self.every :]
            print(
                f"step {row['step']:>8}  episode {len(self.rewards):>5}  "
                f"return {np.mean(recent):8.1f} (last {self.every})  eps {row['epsilon']:.2f}",
                flush=True,
            )


def carracing_factory(cfg, seed: int | None = None):
    """A zero-argument env factory for CarRacing at the config's input size and frame skip
    (and ``env.max_episode_steps`` agent steps, when the config sets it, on top of
    CarRacing's own 1000-frame limit)."""

    def factory():
        env = make_agent_env(
            "carracing", obs_size=cfg.obs_shape, frame_skip=cfg.env.frame_skip, seed=seed
        )
        if cfg.env.max_episode_steps is not None:
            env = gym.wrappers.TimeLimit(env, cfg.env.max_episode_steps)
        return env

    return factory


def evaluate(policy, env, episodes: int = 100, seed: int = 10_000) -> dict[str, Any]:
    """Greedy episodes with the recurrent ``policy``; CarRacing's return and laps completed.

    Args:
        policy: a :class:`kartrl.train.RecurrentPolicy` (``reset()``, ``act(obs)``).
        env: the agent env (``make_agent_env("carracing", ...)``).
        episodes: how many episodes (Gymnasium's "solved" uses 100).
        seed: episode ``i`` plays the track of seed ``seed + i``.
    """
    returns, finished, tiles, lengths = [], [], [], []
    for i in range(episodes):
        obs, info = env.reset(seed=seed + i)
        policy.reset()
        total, steps, done = 0.0, 0, False
        while not done:
            obs, reward, terminated, truncated, info = env.step(policy.act(obs))
            total += float(reward)
            steps += 1
            done = terminated or truncated
        returns.append(total)
        finished.append(bool(info["finished"]))
        tiles.append(float(info["progress"]))
        lengths.append(steps)
    return {
        "episodes": episodes,
        "mean_return": float(np.mean(returns)),
        "std_return": float(np.std(returns)),
        "min_return": float(np.min(returns)),
        "max_return": float(np.max(returns)),
        "solved": bool(np.mean(returns) >= SOLVED),
        "laps_completed": float(np.mean(finished)),
        "mean_tiles_visited": float(np.mean(tiles)),
        "mean_length": float(np.mean(lengths)),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="cpu")
    parser.add_argument("--steps", type=int, default=100_000, help="agent steps to train")
    parser.add_argument("--minutes", type=float, default=None, help="wall-clock cap")
    parser.add_argument("--episodes", type=int, default=100, help="evaluation episodes")
    parser.add_argument("--eval-seed", type=int, default=10_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--checkpoint", default=None, help="evaluate this instead of training")
    parser.add_argument("--set", dest="overrides", action="append", default=[])
    parser.add_argument("--json", dest="json_path", default=None, help="write the results here")
    parser.add_argument("--run-dir", default=None, help="run folder (default: runs/carracing-…)")
    parser.add_argument("--checkpoint-every", type=int, default=10_000)
    parser.add_argument("--final", action="store_true", help="evaluate the last checkpoint")
    args = parser.parse_args()

    from kartrl.machine import threads_used
    from kartrl.runs import RunStore, load_checkpoint
    from kartrl.train import RecurrentPolicy, train

    overrides = [
        "env.kind=carracing",
        f"run.total_steps={args.steps}",
        f"run.seed={args.seed}",
        f"run.checkpoint_every={args.checkpoint_every}",
        *args.overrides,
    ]
    cfg = build_config(args.preset, overrides)
    result: dict[str, Any] = {"preset": args.preset, "env": "carracing"}
    if args.checkpoint:
        policy = RecurrentPolicy(load_checkpoint(args.checkpoint).model)
        result["checkpoint"] = args.checkpoint
    else:
        deadline = time.monotonic() + 60 * args.minutes if args.minutes else None
        started = time.monotonic()
        run_dir = args.run_dir or time.strftime(f"runs/carracing-{args.preset}-%Y%m%d-%H%M%S")
        run = RunStore.create(run_dir, cfg)
        trained = train(
            cfg,
            carracing_factory(cfg, seed=args.seed),
            progress=PrintProgress(),
            run=run,
            stop=(lambda: time.monotonic() > deadline) if deadline else None,
        )
        best = None if args.final else run.best_checkpoint()
        chosen = best or trained.checkpoint
        ckpt = load_checkpoint(chosen)
        policy = RecurrentPolicy(ckpt.model)
        result.update(
            run=str(run_dir),
            checkpoint=str(chosen),
            checkpoint_step=ckpt.step,
            selection=f"best of the {cfg.run.eval_episodes}-episode greedy evaluations"
            if best
            else "last checkpoint",
        )
        result.update(
            train_steps=trained.steps,
            train_episodes=trained.episodes,
            train_updates=trained.updates,
            train_minutes=round((time.monotonic() - started) / 60, 2),
            stopped_early=trained.stopped,
        )
    env = make_agent_env("carracing", obs_size=policy.obs_shape, frame_skip=cfg.env.frame_skip)
    try:
        result.update(evaluate(policy, env, args.episodes, args.eval_seed))
    finally:
        env.close()
    result["threads"] = threads_used()
    print(json.dumps(result, indent=2))
    if args.json_path:
        with open(args.json_path, "w") as f:
            json.dump(result, f, indent=2)


if __name__ == "__main__":
    main()
