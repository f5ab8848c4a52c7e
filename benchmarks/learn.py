"""Does the DRQN learn to drive? Train from scratch, then race it with the paper's protocol.

Trains the default preset (``fast``, with its settings for the track; any preset with
``--preset``, any field with ``--set``) on one track with kartrl's own training loop, and
prints at the end: the episode and wall time of the first finished race, and the 10-race result
(mean race time over finished races, DNFs, start jitter from seeds 0-9) of the best checkpoint
by the training's own greedy evaluations (seeds 1000+, so the races here are not the data it
was picked on), of the final checkpoint and, in a run with ``run.end_average`` (raceway's and
mountain's default), of the mean of its last checkpoints (``end_average``); ``model`` names the
run's model, the one of these ``checkpoints/best`` points at.

    python benchmarks/learn.py --track farm [--steps 400000] [--set learner.n_step=3 ...]

With no options it is ``kartrl train --track farm``: 800k env steps, 11 to 24 minutes on one
core of the 2-core development machine, with one or two other runs beside it.
"""

from __future__ import annotations

import argparse
import json
import time

from kartrl.config import DEFAULT_PRESET, build_config
from kartrl.envs.factory import make_env_factory
from kartrl.evaluate.agents import DRQNAgent
from kartrl.evaluate.protocol import race
from kartrl.machine import threads_used
from kartrl.progress import Progress
from kartrl.runs import RunStore
from kartrl.train import train
from kartrl.train.keeper import END_MODEL
from kartrl.train.validation import best_evaluated


class FirstFinish(Progress):
    """Remembers when the first race was finished."""

    def __init__(self) -> None:
        self.started = time.monotonic()
        self.episodes = 0
        self.first: dict | None = None

    def episode(self, row: dict) -> None:
        self.episodes += 1
        if row["finished"] and self.first is None:
            self.first = {"episode": self.episodes, "step": int(row["step"]),
                          "wall_s": round(time.monotonic() - self.started, 1),
                          "race_time": round(float(row["race_time"]), 2)}  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--track", default="farm")
    parser.add_argument("--preset", default=DEFAULT_PRESET)
    parser.add_argument("--steps", type=int, default=None)
    parser.add_argument("--set", dest="overrides", action="append", default=[])
    parser.add_argument("--env-kwargs", default="")
    parser.add_argument("--run-dir", default=None)
    parser.add_argument("--races", type=int, default=10)
    args = parser.parse_args()
    sets = [f"env.track={args.track}", *args.overrides]
    if args.steps:
        sets.append(f"run.total_steps={args.steps}")
    if args.env_kwargs:
        sets.append(f"env.kwargs={args.env_kwargs}")
    cfg = build_config(args.preset, sets)
    run_dir = args.run_dir or f"runs/learn-{args.track}-{time.strftime('%Y%m%d-%H%M%S')}"
    progress = FirstFinish()
    result = train(cfg, make_env_factory(cfg), progress=progress, run=RunStore.create(run_dir, cfg))
    wall = time.monotonic() - progress.started
    store = RunStore.open(run_dir)
    chosen = {"final": result.checkpoint}
    best = best_evaluated(store)
    if best is not None:
        chosen["best"] = best
    means = sorted(store.checkpoint_dir.glob(END_MODEL.format("*")))  # run.end_average's
    if means:
        chosen["end_average"] = means[0]
    model = store.best_checkpoint()
    results = {}
    for name, path in chosen.items():
        summary = race(DRQNAgent.load(path), args.track, episodes=args.races)
        results[name] = {"checkpoint": path.name, "finished": len(summary.finished_times),
                         "mean_race_time": summary.mean_time, "dnf": summary.dnf}  # fmt: skip
    report = {
        "run": run_dir,
        "track": args.track,
        "preset": args.preset,
        "overrides": sets,
        "steps": result.steps,
        "episodes": result.episodes,
        "train_wall_s": round(wall, 1),
        "first_finished_race": progress.first,
        "races": args.races,
        "model": model.name if model is not None else None,
        **results,
        "threads": threads_used(),
    }
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
