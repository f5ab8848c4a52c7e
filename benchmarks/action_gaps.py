"""How far apart are a DRQN's Q values for its actions, stretch by stretch of the lap?

A greedy policy turns on the gap between its best action's Q value and the others'. Where those
gaps are small against how much the values move from one frame to the next, a small change of
the network flips the choice: one reading of why a model that finishes can crash a checkpoint
later, and why a bend it takes badly stays bad (a brake worth trying is a few hundredths of a
point below the greedy choice, and nothing makes it stand out). This races a DRQN from the given
seeds, cuts each lap into ``--stretches`` equal lengths of centre line (as ``time_lost.py``
does) and prints per stretch the decisions in it, the mean of the best Q value, the mean gap
from the best to the runner-up and from the best to each action, and the mean change of the
best Q value from one decision to the next.

    python benchmarks/action_gaps.py --track raceway --seeds 0-2
    python benchmarks/action_gaps.py --track raceway --checkpoint RUN/checkpoints/best --json g.json
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from kartrl.evaluate.agents import make_race_agent

sys.path.insert(0, str(Path(__file__).parent))
from line_search import parse_seeds  # noqa: E402
from time_lost import Trace, action_names, race_arguments, stretch_of, trace  # noqa: E402


def gaps(traces: list[Trace], stretches: int) -> dict:
    """Per stretch, over every decision of ``traces``: how many, the mean best Q value, the mean
    gap from the best to the runner-up and to each action, and the mean absolute change of the
    best Q value from the decision before (within a race)."""
    if not traces or any(t.q.size == 0 for t in traces):
        raise SystemExit("the driver has no Q values to compare (a DRQN has)")
    where = np.concatenate([stretch_of(t, stretches) for t in traces])
    q = np.concatenate([t.q for t in traces])
    best = q.max(axis=1)
    runner_up = np.sort(q, axis=1)[:, -2]
    moves = np.concatenate([np.abs(np.diff(t.q.max(axis=1), prepend=t.q[0].max())) for t in traces])
    count = np.bincount(where, minlength=stretches)
    if (count == 0).any():
        raise SystemExit(f"stretches {np.flatnonzero(count == 0).tolist()} have no decisions")

    def mean(x: np.ndarray) -> list[float]:
        return (np.bincount(where, weights=x, minlength=stretches) / count).round(4).tolist()

    return {
        "decisions": count.tolist(),
        "best": mean(best),
        "runner_up_gap": mean(best - runner_up),
        "gap": [mean(best - q[:, a]) for a in range(q.shape[1])],
        "best_move": mean(moves),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    race_arguments(parser)  # --agent: a DRQN one (the others have no Q values)
    parser.add_argument("--json", type=Path, help="write the figures here")
    args = parser.parse_args()

    agent = make_race_agent(args.agent, args.track, args.checkpoint)
    seeds = parse_seeds(args.seeds)
    traces = [trace(agent, args.track, s) for s in seeds]
    result = gaps(traces, args.stretches)
    names = action_names(agent) or [f"a{i}" for i in range(len(result["gap"]))]
    print(f"{args.track}, seeds {args.seeds}: {agent.name}'s Q values, best minus each action")
    print("stretch  decisions  best Q  runner-up  " + "  ".join(f"{n:>9}" for n in names)
          + "  best Q moves")  # fmt: skip
    for k in range(args.stretches):
        cols = "  ".join(f"{result['gap'][a][k]:9.3f}" for a in range(len(names)))
        first = f"{k:7d}  {result['decisions'][k]:9d}  {result['best'][k]:6.2f}"
        print(f"{first}  {result['runner_up_gap'][k]:9.3f}  {cols}  {result['best_move'][k]:12.3f}")
    weights = np.array(result["decisions"]) / sum(result["decisions"])
    print(
        f"lap: runner-up gap {np.dot(weights, result['runner_up_gap']):.3f}, "
        f"best Q moves {np.dot(weights, result['best_move']):.3f} a decision"
    )
    if args.json:
        out = {"track": args.track, "agent": agent.name, "checkpoint": args.checkpoint,
               "seeds": seeds, "stretches": args.stretches, "actions": names,
               **result}  # fmt: skip
        args.json.write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
