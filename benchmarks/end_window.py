"""Would ranking each checkpoint with its neighbours' evaluations pick a better run's model?

The loop ranks every checkpoint on its own ``run.eval_episodes`` (E) races and keeps the first:
on a track where many checkpoints finish all E, the one with the highest mean reward on those
seeds, the top of many noisy figures. Checkpoints 100k env steps apart are close in weights, so
one in a stretch of good evaluations is likelier good than one between bad ones. This script
replays, on finished runs, a rank over a window of ``--width`` (W, odd) checkpoints, from the
races the loop ran already (it races nothing to pick):

* each checkpoint's score is the finish rate of its own loop evaluation and its neighbours' up
  to (W-1)/2 on each side (those that exist), their races pooled;
* the pick is the checkpoint with the highest score, then the highest own finish rate and mean
  reward, the earlier of equals;
* the mean of the last ``--last`` checkpoints replaces it, as in the loop, only where its own E
  races from ``run.eval_seed`` rank above the pick's own (raced here: E races).

The input is :mod:`eval_length`'s ``--json`` files, as for :mod:`end_rerace`; each pick is
scored from seeds 0-9, from the report or the replayed picks where they raced it, raced here
otherwise.

    python benchmarks/end_window.py benchmarks/results/eval-length-20.json --root /work/runs \\
        --json end-window.json
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from kartrl.machine import use_threads
from kartrl.runs import RunStore

sys.path.insert(0, str(Path(__file__).parent))
from end_guard import mean_evaluation  # noqa: E402
from end_rerace import (  # noqa: E402
    loop_figures,
    replay_arguments,
    saved,
    summary,
    to_replay,
    with_pick,
)
from eval_length import MEAN, key, show  # noqa: E402
from recipe_report import race_checkpoint  # noqa: E402

WINDOW = "window"
"""The window pick's name among the ways of picking."""


def window_pick(checkpoints: dict[str, dict], mean: dict, width: int) -> str:
    """The window rank's pick from evaluation figures (``checkpoints``: file name to figures,
    oldest first; ``mean``: the mean's own figures), or :data:`MEAN`."""
    names, half = list(checkpoints), width // 2

    def score(i: int) -> tuple:
        near = [checkpoints[n] for n in names[max(0, i - half) : i + half + 1]]
        rate = sum(f["finished"] for f in near) / sum(f["races"] for f in near)
        return (rate, key(checkpoints[names[i]]), -i)

    pick = names[max(range(len(names)), key=score)]
    return MEAN if key(mean) > key(checkpoints[pick]) else pick


def main() -> None:
    parser = replay_arguments(__doc__.splitlines()[0])
    parser.add_argument("--width", type=int, default=3, help="checkpoints in a window (odd)")
    args = parser.parse_args()
    if args.width < 1 or args.width % 2 == 0:
        parser.error(f"--width {args.width}: an odd number of checkpoints, 1 or more")
    use_threads(args.threads)
    runs = saved(args.json)
    for folder, run, known in to_replay(args.replays, args.root, args.match,
                                        {r["run"] for r in runs}):  # fmt: skip
        store = RunStore.open(folder)
        loop = loop_figures(store)
        mean = mean_evaluation(folder, args.last)
        name = window_pick(loop, mean, args.width)
        if name not in known:  # the mean is always in its report
            known[name] = race_checkpoint(store.checkpoint_dir / name, run["track"], args.races)
        picks = with_pick(run, WINDOW, {"model": name, **known[name]})
        runs.append({"report": run["report"], "run": run["run"], "track": run["track"],
                     "mean": mean, "picks": picks})  # fmt: skip
        print(f"{run['run']}: " + "; ".join(
            f"{n} -> {p['model']} {p['finished']}/{args.races}" for n, p in picks.items()),
            flush=True)  # fmt: skip
        if args.json:
            args.json.write_text(json.dumps(runs, indent=1) + "\n")
    show(summary(runs, args.races, WINDOW), len(runs), args.races, "picked by")


if __name__ == "__main__":
    main()
