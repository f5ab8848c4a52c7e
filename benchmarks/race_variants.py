"""Why does a final checkpoint fail? Race it two other ways than ``kartrl race`` does.

``--window W`` races each checkpoint twice from seeds 0-9: as ``kartrl race`` does (the LSTM
state carried over the whole race), and with Q computed from the zero state over the last W
frames only, which is all a network trained on zero-state sequences of W frames (``replay.seq_len``
8, ``replay.initial_state=zero``) has ever seen. A checkpoint that fails the first way and
drives the second fails because of the state it carries through a long race, not its policy.

``--average`` races one network: the mean of the given checkpoints' weights (stochastic weight
averaging over checkpoints, Izmailov et al. 2018), e.g. a run's last four.

    python benchmarks/race_variants.py RUN/checkpoints/step_01600000.h5 --window 8
    python benchmarks/race_variants.py RUN/checkpoints/step_01{3,4,5,6}00000.h5 --average

It prints one line per race series: races finished, mean race time, mean landmarks reached.
"""

from __future__ import annotations

import argparse
from collections import deque
from pathlib import Path

import numpy as np
import torch

from kartrl.evaluate.agents import DRQNAgent
from kartrl.evaluate.protocol import race
from kartrl.machine import use_threads
from kartrl.runs import load_checkpoint, mean_weights
from kartrl.train.policy import epsilon_greedy


class WindowAgent(DRQNAgent):
    """A greedy DRQN whose Q at each step comes from the zero state over the last frames."""

    def __init__(self, *args, window: int = 8, **kwargs):
        super().__init__(*args, **kwargs)
        self.frames: deque = deque(maxlen=window)

    def reset(self, env=None) -> None:
        self.frames.clear()

    def act(self, obs, info=None) -> int:
        self.frames.append(np.asarray(obs))
        with torch.no_grad():
            q, _ = self.model(torch.as_tensor(np.stack(self.frames))[None].to(self.device))
        self.last_q = q[0, -1].cpu().numpy()
        return epsilon_greedy(self.last_q, self.epsilon, self.rng)


def averaged_agent(paths: list[Path]) -> DRQNAgent:
    """The agent of the mean weights of ``paths`` (:func:`kartrl.runs.mean_weights`), with the
    last one's config."""
    ckpts = [load_checkpoint(p) for p in paths]
    model = ckpts[-1].model
    model.load_state_dict(mean_weights(ckpts))
    return DRQNAgent(model, ckpts[-1].config)


def line(label: str, agent: DRQNAgent, races: int) -> str:
    summary = race(agent, agent.config.env.track, episodes=races, seed=0)
    mean = "—" if summary.mean_time is None else f"{summary.mean_time:.2f} s"
    landmarks = np.mean([r.landmarks for r in summary.races])
    finished = len(summary.finished_times)
    return f"{label}: {finished}/{races} finished, {mean}, landmarks {landmarks:.1f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoints", nargs="+", type=Path)
    parser.add_argument("--races", type=int, default=10)
    parser.add_argument("--window", type=int, default=0, help="frames of the zero-state window")
    parser.add_argument("--average", action="store_true", help="race the mean of the weights")
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    if bool(args.window) == args.average:
        parser.error("give one of --window W and --average")
    use_threads(args.threads)
    if args.average:
        names = ", ".join(p.name for p in args.checkpoints)
        print(line(f"mean of {names}", averaged_agent(args.checkpoints), args.races), flush=True)
        return
    for path in args.checkpoints:
        carried = DRQNAgent.load(path)
        window = WindowAgent(carried.model, carried.config, window=args.window)
        print(line(f"{path}, state carried", carried, args.races), flush=True)
        print(line(f"{path}, {args.window}-frame window", window, args.races), flush=True)


if __name__ == "__main__":
    main()
