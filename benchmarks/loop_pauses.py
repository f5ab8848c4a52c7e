"""What the training loop's checkpoints cost: the pause at each one, from a run's own tables.

At every checkpoint the loop stops training, races its evaluation, then writes the replay
snapshot and the checkpoint. Neither is timed by the loop, but the ``episodes`` table holds
each training race's end (env step and wall time) and the ``evaluations`` table each
evaluation's step and wall time, taken when its races are done. So for each evaluation, with
``a`` the last training race to end before it and ``b`` the first after it:

- **races**: ``wall(eval) - wall(a)`` less the time the env steps from ``a`` to the
  checkpoint take at the run's local speed;
- **writing**: ``wall(b) - wall(eval)`` less the time the steps from the checkpoint to ``b``
  take;

the local speed being env steps over wall time across the ``--window`` training races before
``a``, none from before the previous evaluation (the same machine load as the pause). A run
resumed at a checkpoint shows the time it stood still as writing (minutes, where a snapshot
takes seconds); writing over ``--resume-gap`` seconds (default 120) is counted as a resume and
left out. Medians are the figures to quote: a pause that lands when other processes start or
stop moves the mean.

    python benchmarks/loop_pauses.py runs/capacity-mountain-c/*/seed-*

Prints per run: evaluations counted, the races' and the writing's median and mean seconds,
and their total minutes against the run's wall time (its first training race to its last,
stops included). The races take longer once the policy finishes them, so compare runs on
their late checkpoints (``--after STEP``) as well as on all.
"""

from __future__ import annotations

import argparse

import numpy as np

from kartrl.runs import RunError, RunStore


def pauses(
    episodes: dict[str, np.ndarray],
    evaluations: dict[str, np.ndarray],
    *,
    window: int = 20,
    resume_gap: float = 120.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Seconds of each checkpoint's races and of its writing, net of training (see the
    module docstring). The local speed comes from up to ``window`` training races before the
    pause, none that ended before the previous evaluation (whose pause they would span).
    Evaluations with fewer than two training races between them and the one before, or none
    after them, and those whose writing exceeds ``resume_gap``, are left out."""
    ew, es = episodes["wall_time"], episodes["step"]
    races, writing = [], []
    since = 0  # the first training race that ended after the previous evaluation
    for wall, step in zip(evaluations["wall_time"], evaluations["step"], strict=True):
        i = int(np.searchsorted(ew, wall))  # the first training race ending after it
        first, since = max(i - 1 - window, since), i
        if i - 1 <= first or i >= len(ew):
            continue
        speed = (es[i - 1] - es[first]) / (ew[i - 1] - ew[first])
        after = (ew[i] - wall) - (es[i] - step) / speed
        if after > resume_gap:
            continue
        races.append((wall - ew[i - 1]) - (step - es[i - 1]) / speed)
        writing.append(after)
    return np.array(races), np.array(writing)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", help="run folders")
    parser.add_argument("--after", type=int, default=0,
                        help="count the evaluations from this env step on")  # fmt: skip
    parser.add_argument("--window", type=int, default=20,
                        help="training races before a pause that give the local speed")  # fmt: skip
    parser.add_argument("--resume-gap", type=float, default=120.0,
                        help="seconds of writing above which a pause is a resume")  # fmt: skip
    args = parser.parse_args()
    for run in args.runs:
        try:
            store = RunStore.open(run)
            episodes = store.read_table("episodes")
            evaluations = store.read_table("evaluations")
        except RunError as err:
            raise SystemExit(f"loop_pauses.py: {err}") from None
        late = evaluations["step"] >= args.after
        evaluations = {key: column[late] for key, column in evaluations.items()}
        races, writing = pauses(episodes, evaluations, window=args.window,
                                resume_gap=args.resume_gap)  # fmt: skip
        if len(races) == 0:
            print(f"{run}: no evaluation with two training races before it and one after")
            continue
        wall = (episodes["wall_time"][-1] - episodes["wall_time"][0]) / 60
        print(f"{run}: {len(races)} of {len(evaluations['step'])} evaluations; races "
              f"{np.median(races):.1f} s (mean {races.mean():.1f}), writing "
              f"{np.median(writing):.1f} s (mean {writing.mean():.1f}); "
              f"{(races.sum() + writing.sum()) / 60:.1f} min of {wall:.0f} min")  # fmt: skip


if __name__ == "__main__":
    main()
