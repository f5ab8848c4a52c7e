"""Training throughput: the single-process loop against vectorized acting against Ray actors.

Three ways to train the same preset from the same seed:

(a) ``single``  today's loop: one env in lock-step with the learner (the preset's replay ratio,
                one update every ``train_every`` env steps);
(b) ``vector``  one process, ``--envs N`` envs stepped together with one batched forward;
(c) ``ray``     ``--actors K`` actor processes on Ray with ``--envs N`` envs each, the learner in
                this process.

(b) and (c) hold ``--ratio`` frames sampled per frame inserted (``learner.replay_ratio``). Each
mode trains for ``--seconds`` after its first update (the warm-up and Ray's start are not
counted) and reports env steps/s generated, updates/s, the replay ratio it had, and the
machine's CPU use over that window (from ``/proc/stat``, 100 % = every core busy).

``--first-finish MINUTES`` instead trains each mode until its first finished training race (or
the time limit) and reports episodes, env steps and wall minutes to it.

Usage::

    python benchmarks/train_throughput.py                       # all three, 60 s each
    python benchmarks/train_throughput.py --modes ray --actors 2 --envs 4 --json
    python benchmarks/train_throughput.py --first-finish 45
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np
import torch

from kartrl.config import build_config
from kartrl.envs.factory import make_env_factory
from kartrl.progress import Progress
from kartrl.train import train
from kartrl.train.limiter import ReplayRatio

MODES = ("single", "vector", "ray")


def cpu_ticks() -> tuple[int, int] | None:
    """``(busy, total)`` jiffies of all cores, or ``None`` where ``/proc/stat`` is not."""
    try:
        with open("/proc/stat") as f:
            fields = [int(x) for x in f.readline().split()[1:]]
    except OSError:
        return None
    idle = fields[3] + fields[4]  # idle + iowait
    return sum(fields) - idle, sum(fields)


class Watch(Progress):
    """Records the loop's status rows; asks it to stop when the measurement is over."""

    def __init__(self, seconds: float, first_finish: bool):
        self.seconds, self.first_finish = seconds, first_finish
        self.statuses: list[dict] = []
        self.t0 = self.ticks0 = None
        self.started = time.monotonic()
        self.finish_row: dict | None = None
        self.episodes = 0

    def status(self, **fields) -> None:
        if self.t0 is None and fields["updates"] > 0:
            self.t0, self.ticks0 = time.monotonic(), cpu_ticks()
            self.step0, self.updates0 = fields["step"], fields["updates"]
        if self.t0 is not None:
            self.statuses.append({**fields, "t": time.monotonic()})

    def episode(self, row) -> None:
        self.episodes += 1
        if self.finish_row is None and row["finished"]:
            self.finish_row = {**row, "episodes": self.episodes,
                               "minutes": (time.monotonic() - self.started) / 60}  # fmt: skip

    def done(self) -> bool:
        if self.first_finish:
            return self.finish_row is not None or time.monotonic() - self.started > self.seconds
        return self.t0 is not None and time.monotonic() - self.t0 >= self.seconds

    def figures(self) -> dict:
        if len(self.statuses) < 2:
            return {}
        last = self.statuses[-1]
        dt = last["t"] - self.t0
        ticks = cpu_ticks()
        cpu = math.nan
        if ticks and self.ticks0:
            cpu = 100 * (ticks[0] - self.ticks0[0]) / max(1, ticks[1] - self.ticks0[1])
        return {
            "env_steps_per_s": (last["step"] - self.step0) / dt,
            "updates_per_s": (last["updates"] - self.updates0) / dt,
            "replay_ratio": last["replay_ratio"],
            "cpu_percent": cpu,
            "seconds": dt,
        }


def config_for(mode: str, args) -> list[str]:
    sets = [f"run.seed={args.seed}", "run.eval_episodes=0", "run.checkpoint_every=0",
            f"run.torch_threads={args.threads}", "run.total_steps=100000000"]  # fmt: skip
    if mode != "single":
        sets += [f"run.num_envs={args.envs}", f"learner.replay_ratio={args.ratio}"]
    if mode == "ray":
        sets += [f"run.actors={args.actors}"]
    return sets + list(args.set)


def measure(mode: str, args) -> dict:
    cfg = build_config(args.preset, config_for(mode, args))
    first = args.first_finish is not None
    watch = Watch(60 * args.first_finish if first else args.seconds, first)
    train(cfg, make_env_factory(cfg), progress=watch, stop=watch.done)
    out = {"mode": mode, "envs": cfg.run.num_envs * max(1, cfg.run.actors),
           "actors": cfg.run.actors, "ratio_asked": round(watch_ratio(cfg), 3)}  # fmt: skip
    out.update(watch.figures())
    if first:
        row = watch.finish_row
        out.update(first_finish_episode=row and row["episodes"], first_finish_step=row and
                   row["step"], first_finish_minutes=row and round(row["minutes"], 2))  # fmt: skip
    return out


def watch_ratio(cfg) -> float:
    return ReplayRatio(cfg).ratio


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--preset", default="cpu")
    parser.add_argument("--modes", default=",".join(MODES))
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--envs", type=int, default=8)
    parser.add_argument("--actors", type=int, default=1)
    parser.add_argument("--ratio", type=float, default=2.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1, help="the learner's torch threads")
    parser.add_argument("--set", action="append", default=[], help="more config overrides")
    parser.add_argument("--first-finish", type=float, default=None, metavar="MINUTES")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    rows = [measure(mode, args) for mode in args.modes.split(",")]
    base = rows[0].get("env_steps_per_s")
    for row in rows:
        row["speedup"] = round(row["env_steps_per_s"] / base, 2) if base and "env_steps_per_s" \
            in row else None  # fmt: skip
    if args.json:
        print(json.dumps(rows, indent=2))
        return
    print(
        f"preset {args.preset}, seed {args.seed}, learner threads {args.threads}, "
        f"{args.seconds:g} s a mode after the first update; torch {torch.__version__}"
    )
    head = ("mode", "envs", "actors", "ratio", "steps/s", "upd/s", "measured", "CPU %", "x (a)")
    print(" ".join(f"{h:>9}" for h in head))
    for r in rows:
        cells = (r["mode"], r["envs"], r["actors"], r["ratio_asked"],
                 f"{r.get('env_steps_per_s', np.nan):.0f}", f"{r.get('updates_per_s', np.nan):.1f}",
                 f"{r.get('replay_ratio', np.nan):.2f}", f"{r.get('cpu_percent', np.nan):.0f}",
                 r["speedup"])  # fmt: skip
        print(" ".join(f"{c!s:>9}" for c in cells))
        if args.first_finish is not None:
            print(
                f"          first finished race: episode {r['first_finish_episode']}, "
                f"step {r['first_finish_step']}, {r['first_finish_minutes']} min"
            )


if __name__ == "__main__":
    main()
