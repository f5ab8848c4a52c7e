"""What does an exploration rate alone cost on each track? The expert, made to explore.

The expert (pure pursuit on the true pose, planned for half stick, its controller rounded to the
paper's five actions or, with ``--actions fine``, to the nine steering positions of the fine set,
held for 4 frames as the DRQN's are) races with each decision replaced, with probability ε, by
one of the set's actions drawn uniformly: what an ε-greedy actor does
around a perfect greedy policy. A track where the expert stops finishing at the training ε is
one whose training races seldom reach their later laps, whatever the network has learnt.

    python benchmarks/explore_cost.py                        # 20 races, ε 0, 0.01, 0.03, 0.1
    python benchmarks/explore_cost.py --tracks mountain --eps 0.1,0.05 --races 50
    python benchmarks/explore_cost.py --tracks mountain --actions fine   # 9 steering positions

It prints, per track and ε: races finished from seeds 0 to N-1, their mean race time, the
mean landmarks reached, how many finished races touched a wall at all, and how many DNFs ended
with the kart against a wall (at least half of the decisions since its last new landmark): a
crash that the stall rule ends only 10 s later (``env.wall_seconds`` ends it sooner in
training).
"""

from __future__ import annotations

import argparse
from collections import defaultdict

import numpy as np

from kartrl.evaluate.protocol import race
from kartrl.visualize.frames import ExpertOnActions


class ExploringExpert(ExpertOnActions):
    """A race agent: the rounded expert, each decision random with probability ``epsilon``."""

    def __init__(self, epsilon: float, seed: int = 0, actions: str = "paper", frame_skip: int = 4):
        super().__init__(actions, frame_skip)
        self.name = f"expert at epsilon {epsilon:g}"
        self.epsilon = float(epsilon)
        self.rng = np.random.default_rng(seed)

    def act(self, obs, info) -> int:
        action = super().act(obs, info)
        if self.rng.random() < self.epsilon:
            action = int(self.rng.integers(len(self.vectors)))
        return action


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tracks", default="farm,raceway,mountain")
    parser.add_argument("--eps", default="0,0.01,0.03,0.1", help="rates, comma-separated")
    parser.add_argument("--races", type=int, default=20, help="races per setting, seeds 0 to N-1")
    parser.add_argument("--actions", default="paper", help="action set the expert is rounded to")
    parser.add_argument("--frame-skip", type=int, default=4, help="frames each decision is held")
    args = parser.parse_args()

    for track in args.tracks.split(","):
        for eps in (float(e) for e in args.eps.split(",")):
            walls = WallContact()
            summary = race(
                ExploringExpert(eps, actions=args.actions, frame_skip=args.frame_skip),
                track,
                episodes=args.races,
                seed=0,
                on_step=walls.step,
            )
            landmarks = np.mean([r.landmarks for r in summary.races])
            done = args.races - summary.dnf
            time = f"{summary.mean_time:7.2f} s" if summary.mean_time is not None else "      -"
            touched = sum(walls.touched[i] for i, r in enumerate(summary.races) if r.finished)
            held = sum(walls.held_at_end(i) for i, r in enumerate(summary.races) if not r.finished)
            print(
                f"{track:9s} ε {eps:<5g} finished {done:3d}/{args.races}  {time}"
                f"  landmarks {landmarks:6.1f}  finished touching a wall {touched:3d}"
                f"  DNFs held against a wall {held:3d}/{summary.dnf}"
            )


class WallContact:
    """Counts, race by race, the decisions spent against a wall (``info["wall_hit"]``)."""

    def __init__(self):
        self.touched: dict[int, bool] = defaultdict(bool)
        self._since: dict[int, list[bool]] = defaultdict(list)  # since the last new landmark
        self._landmark: dict[int, int] = defaultdict(int)

    def step(self, i: int, info: dict) -> None:
        if info["landmark"] != self._landmark[i]:
            self._landmark[i] = info["landmark"]
            self._since[i] = []
        self._since[i].append(bool(info["wall_hit"]))
        self.touched[i] |= bool(info["wall_hit"])

    def held_at_end(self, i: int) -> bool:
        since = self._since[i]
        return bool(since) and 2 * sum(since) >= len(since)


if __name__ == "__main__":
    main()
