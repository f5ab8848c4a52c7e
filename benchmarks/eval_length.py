"""Would more evaluation races per checkpoint pick a better run's model? The loop's end rule
replayed on finished runs with ``--episodes N`` races per checkpoint instead of the run's own
(or several lengths at once: ``--episodes 10,20``).

The loop races every checkpoint greedily, ``run.eval_episodes`` (E) times from seeds
``run.eval_seed + i`` (1000+), and its end rule (:meth:`kartrl.train.keeper.RunKeeper.end`)
names the run's model from those races alone: the best evaluated checkpoint, or the mean of
the last K checkpoints where its races rank above that checkpoint's. Evaluations never touch
the training's random generators (:mod:`kartrl.train.validation`) and each race starts from
its own seed, so a run made with N evaluation races would have trained step for step as this
one, and its races 0 to E-1 of each checkpoint would be the ones in the run's ``evaluations``
table. This script races races E to N-1 of every checkpoint (seeds ``eval_seed + E`` on) and
N of the mean, picks the run's model by the loop's rank with E races and with N, and scores
both picks on seeds 0-9: from the run's ``recipe_report.py`` row where it raced that model,
raced here otherwise. A mountain run of 40 checkpoints is 200 more races at N = 10. With
several lengths, the races up to the longest are raced once and each length takes its first N.

    python benchmarks/eval_length.py benchmarks/results/default-raceway-g-recipe.json \\
        --root /work/runs --episodes 10 --json eval-length.json

It prints, per run, each pick and its races from seeds 0-9, and per evaluation length the
runs whose pick holds (9+ of 10), the races they finish and the picks' median race time.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
from collections.abc import Sequence
from itertools import pairwise
from pathlib import Path

from kartrl.envs.factory import make_env_factory
from kartrl.machine import use_threads
from kartrl.runs import RunStore, load_checkpoint
from kartrl.runs.summary import tail_average
from kartrl.train.validation import greedy_evaluation, rank

sys.path.insert(0, str(Path(__file__).parent))
from end_guard import figures, loop_rows, run_arguments  # noqa: E402
from recipe_report import holds, race_checkpoint  # noqa: E402

MEAN = "mean"
"""A pick's name for the mean of the run's last checkpoints."""


def join(a: dict, b: dict) -> dict:
    """Two :func:`end_guard.figures` of consecutive races as one: races finished, races, and
    the mean reward over all of them."""
    races = a["races"] + b["races"]
    reward = (a["races"] * a["reward"] + b["races"] * b["reward"]) / races
    return {"finished": a["finished"] + b["finished"], "races": races, "reward": reward}


def key(f: dict) -> tuple[float, float]:
    """The loop's rank of evaluation figures: races finished (as a rate), then mean reward."""
    return rank({"finish_rate": f["finished"] / f["races"], "reward_mean": f["reward"]})


def pick(checkpoints: dict[str, dict], mean: dict | None) -> str:
    """The loop's end rule on evaluation figures: the checkpoint that ranks first (races
    finished, then mean reward; the earlier of equals, as the loop keeps ``best``), or the
    mean where it ranks above it. ``checkpoints``: file name to figures, oldest first."""
    best = max(checkpoints, key=lambda name: key(checkpoints[name]))  # the first of equals
    return MEAN if mean is not None and key(mean) > key(checkpoints[best]) else best


def known_results(row: dict) -> dict[str, dict]:
    """A report row's checkpoints raced from seeds 0-9, by file name (the mean under
    :data:`MEAN`)."""
    known = {}
    last = (row.get("last") or {}).get("checkpoints") or []
    for result in [*last, row.get("first_full_checkpoint"), row.get("final"), row.get("best")]:
        if result and str(result.get("checkpoint", "")).startswith("step_"):
            known[result["checkpoint"]] = result
    if row.get("tail_average"):
        known[MEAN] = row["tail_average"]
    return known


def replay(folder: Path, row: dict, episodes: int | Sequence[int], last: int, races: int) -> dict:
    """One run: the evaluation figures of every checkpoint and of the mean with the run's own
    E races and with each length of ``episodes`` (E itself, or above it), each length's pick and
    the pick raced from seeds 0-9. Races E to the longest length are raced once, length by
    length, and each length's figures are the races up to it."""
    store = RunStore.open(folder)
    cfg, track = store.config, row["track"]
    e, seed = cfg.run.eval_episodes, cfg.run.eval_seed
    lengths = sorted(({episodes} if isinstance(episodes, int) else set(episodes)) - {e})
    if not lengths or lengths[0] < e:
        raise ValueError(f"--episodes: the run raced {e} already; give a length above it")
    bounds = list(pairwise([e, *lengths]))  # each length's races beyond the one before
    env = make_env_factory(cfg)()

    def longer(model, first: dict) -> dict[int, dict]:
        out = {e: figures(first)}
        for start, end in bounds:
            more = greedy_evaluation(model, env, end - start, seed + start, 0)
            out[end] = join(out[start], figures(more))
        return out

    try:
        raced = {n: {} for n in (e, *lengths)}  # length -> checkpoint file -> figures
        for loop_row in loop_rows(store):
            path = store.checkpoint_path(int(loop_row["step"]))
            for n, f in longer(load_checkpoint(path).model, loop_row).items():
                raced[n][path.name] = f
        with tempfile.TemporaryDirectory(prefix="kartrl-eval-length-") as tmp:
            mean, _ = tail_average(folder, last, Path(tmp) / "mean.h5")
            model = load_checkpoint(mean).model
            means = longer(model, greedy_evaluation(model, env, e, seed, 0))
    finally:
        env.close()
    known, out = known_results(row), {"run": row["run"], "track": track, "picks": {}}
    for n, figs in raced.items():
        name = pick(figs, means[n])
        if name not in known:  # a checkpoint the report did not race
            known[name] = race_checkpoint(store.checkpoint_dir / name, track, races)
        out["picks"][str(n)] = {"model": name, "evaluation": means[n] if name == MEAN
                                else figs[name], **known[name]}  # fmt: skip
    return out


def summary(runs: list[dict], races: int) -> list[tuple]:
    """Per evaluation length: runs whose pick holds, races they finish, their median time."""
    out = []
    for n in sorted({int(k) for run in runs for k in run["picks"]}):
        picks = [run["picks"][str(n)] for run in runs if str(n) in run["picks"]]
        times = [p["mean_race_time"] for p in picks if holds(p, races)]
        out.append((n, sum(holds(p, races) for p in picks), sum(p["finished"] for p in picks),
                    len(picks), round(statistics.median(times), 2) if times else None))  # fmt: skip
    return out


def show(rows: list[tuple], runs: int, races: int, label: str) -> None:
    """Print :func:`summary`'s rows under a header naming what picked (``label``)."""
    print(f"\n{runs} runs | {label} | picks that hold | races finished | "
          "median race time of those that hold")  # fmt: skip
    for n, held, finished, count, median in rows:
        print(f"{n} | {held} | {finished}/{races * count} | {median}")


def episode_lengths(text: str) -> tuple[int, ...]:
    """``--episodes``: one evaluation length or several, comma-separated."""
    try:
        out = tuple(int(n) for n in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: whole numbers, comma-separated") from None
    if min(out) < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: lengths of at least 1")
    return out


def main() -> None:
    parser = run_arguments(__doc__.splitlines()[0])
    parser.add_argument(
        "--episodes",
        type=episode_lengths,
        default=(10,),
        help="evaluation races (N), or several lengths: 10,20",
    )
    parser.add_argument("--races", type=int, default=10, help="races from seeds 0-9")
    args = parser.parse_args()
    use_threads(args.threads)
    runs = []
    for report in args.reports:
        for row in json.loads(report.read_text()):
            if not row.get("tail_average"):
                print(f"{row['run']}: its report raced no mean (--average), left out")
                continue
            folder = args.root / row["run"]
            if not (folder / "checkpoints").is_dir():
                print(f"{row['run']}: no folder under {args.root}, left out", flush=True)
                continue
            runs.append(replay(folder, row, args.episodes, args.last, args.races))
            print(f"{row['run']}: " + "; ".join(
                f"{n} races -> {p['model']} {p['finished']}/{args.races} {p['mean_race_time']} s"
                for n, p in runs[-1]["picks"].items()), flush=True)  # fmt: skip
            if args.json:
                args.json.write_text(json.dumps(runs, indent=1) + "\n")
    show(summary(runs, args.races), len(runs), args.races, "evaluation races")


if __name__ == "__main__":
    main()
