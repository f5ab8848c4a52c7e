"""Would re-racing the loop's top checkpoints on held-out seeds pick a better run's model?

The loop ranks every checkpoint on the same ``run.eval_episodes`` (E) races from seeds
``run.eval_seed + i`` (1000+) and keeps the first: on a track where many checkpoints finish
all E, the one with the highest mean reward on those seeds. The highest of 40 noisy figures is
biased up, so the pick finishes fewer races elsewhere than its own evaluation said. This script
replays, on finished runs, a held-out re-race at the end of a run:

* the shortlist: the ``--candidates`` (K) checkpoints that rank first on the loop's own rows
  (races finished, then mean reward; the earlier of equals first) and the mean of the last
  ``--last`` checkpoints, placed by its own E races from ``run.eval_seed`` (after the
  checkpoints it ties with, as the loop keeps a checkpoint over an equal mean);
* each raced ``--rerace`` (M) times greedily from seeds ``--seed`` on (2000+: seeds neither
  the loop's evaluation nor the reports' seeds 0-9 use);
* the pick: the one that ranks first on those M races, the earlier in the shortlist among
  equals.

The input is :mod:`eval_length`'s ``--json`` files: each run's folder (under ``--root``), its
report (``benchmarks/results/<report>.json`` beside the file) and the picks with E and with more
evaluation races, each scored from seeds 0-9. The re-race pick is scored the same way: from the
report or those picks where they raced it, raced here otherwise.

    python benchmarks/end_rerace.py benchmarks/results/eval-length-20.json --root /work/runs \\
        --json end-rerace.json

It prints each run's shortlist with its figures and, per way of picking (the run's own E races,
each replayed length, the re-race), the runs whose pick holds (9+ of 10), the races they finish
and the median race time of the picks that hold. With ``--json``, runs already in that file are
kept and not raced again, so a stopped replay goes on where it stopped.
"""

from __future__ import annotations

import argparse
import fnmatch
import json
import sys
import tempfile
from pathlib import Path

from kartrl.envs.factory import make_env_factory
from kartrl.machine import use_threads
from kartrl.runs import RunStore, load_checkpoint
from kartrl.runs.summary import tail_average
from kartrl.train.validation import greedy_evaluation

sys.path.insert(0, str(Path(__file__).parent))
from end_guard import figures, loop_rows  # noqa: E402
from eval_length import MEAN, key, known_results, show  # noqa: E402
from eval_length import summary as by_length  # noqa: E402
from recipe_report import race_checkpoint  # noqa: E402

RERACE = "re-race"
"""The re-race pick's name among the ways of picking."""


def shortlist(checkpoints: dict[str, dict], mean: dict, k: int) -> list[str]:
    """The ``k`` checkpoints that rank first on their evaluation figures (``checkpoints``: file
    name to figures, oldest first; the earlier of equals first) and :data:`MEAN`, in rank order,
    the mean after the checkpoints it ties with."""
    names = sorted(checkpoints, key=lambda n: key(checkpoints[n]), reverse=True)[:k]  # stable
    at = next((i for i, n in enumerate(names) if key(mean) > key(checkpoints[n])), len(names))
    return [*names[:at], MEAN, *names[at:]]


def first(order: list[str], raced: dict[str, dict]) -> str:
    """The name in ``order`` whose figures in ``raced`` rank first, the earlier among equals."""
    return max(order, key=lambda n: (key(raced[n]), -order.index(n)))


def loop_figures(store: RunStore) -> dict[str, dict]:
    """The loop's own evaluation figures of a run's checkpoints, by file name, oldest first."""
    return {store.checkpoint_path(int(r["step"])).name: figures(r) for r in loop_rows(store)}


def with_pick(run: dict, name: str, pick: dict) -> dict:
    """The replayed picks of an :mod:`eval_length` run and ``pick`` under ``name``, each as its
    model and its results from seeds 0-9."""
    picks = {n: {"model": p["model"], **scored(p)} for n, p in run["picks"].items()}
    return {**picks, name: {"model": pick["model"], **scored(pick)}}


def replay(folder: Path, run: dict, known: dict, k: int, m: int, seed: int, last: int,
           races: int) -> dict:  # fmt: skip
    """One run: its shortlist with each candidate's loop figures and its ``m`` held-out races,
    the pick, and the pick raced from seeds 0-9 (``known``: file name, or :data:`MEAN`, to
    results from seeds 0-9 already raced)."""
    store = RunStore.open(folder)
    cfg = store.config
    loop = loop_figures(store)
    env = make_env_factory(cfg)()
    try:
        with tempfile.TemporaryDirectory(prefix="kartrl-rerace-") as tmp:
            mean_path, _ = tail_average(folder, last, Path(tmp) / "mean.h5")
            mean = load_checkpoint(mean_path).model
            own = figures(greedy_evaluation(mean, env, cfg.run.eval_episodes, cfg.run.eval_seed, 0))
            order = shortlist(loop, own, k)
            held = {}
            for name in order:
                model = mean if name == MEAN else load_checkpoint(store.checkpoint_dir / name).model
                held[name] = figures(greedy_evaluation(model, env, m, seed, 0))
    finally:
        env.close()
    name = first(order, held)
    if name not in known:  # the mean is always in its report
        known[name] = race_checkpoint(store.checkpoint_dir / name, run["track"], races)
    return {
        "shortlist": [{"model": n, "evaluation": own if n == MEAN else loop[n],
                       "held_out": held[n]} for n in order],
        "pick": {"model": name, "held_out": held[name], **known[name]},
    }  # fmt: skip


def scored(pick: dict) -> dict:
    """A pick's results from seeds 0-9 alone."""
    return {"finished": pick["finished"], "mean_race_time": pick["mean_race_time"]}


def to_replay(paths: list[Path], root: Path, match: str, seen: set[str]):
    """Each run of the :mod:`eval_length` files ``paths`` whose folder is under ``root``, whose
    name matches ``match`` and is not in ``seen``: ``(folder, run, known)``, ``known`` its
    results from seeds 0-9 already raced (its report's and the replayed picks'), by file name."""
    for path in paths:
        for run in json.loads(path.read_text()):
            folder = root / run["run"]
            if run["run"] in seen or not fnmatch.fnmatch(run["run"], match):
                continue
            if not (folder / "checkpoints").is_dir():
                print(f"{run['run']}: no folder under {root}, left out", flush=True)
                continue
            report = json.loads((path.parent / f"{run['report']}.json").read_text())
            known = known_results(next(r for r in report if r["run"] == run["run"]))
            for p in run["picks"].values():
                known.setdefault(p["model"], scored(p))
            yield folder, run, known


def study(paths: list[Path], root: Path, done: list[dict], args: argparse.Namespace) -> list[dict]:
    """Every run of :func:`to_replay`, replayed (those in ``done`` kept as they are)."""
    out = list(done)
    for folder, run, known in to_replay(paths, root, args.match, {r["run"] for r in done}):
        again = replay(folder, run, known, args.candidates, args.rerace, args.seed,
                       args.last, args.races)  # fmt: skip
        picks = with_pick(run, RERACE, again["pick"])
        out.append({"report": run["report"], "run": run["run"], "track": run["track"],
                    "shortlist": again["shortlist"], "picks": picks})  # fmt: skip
        print(f"{run['run']}: " + ", ".join(
            f"{c['model']} {c['evaluation']['finished']}/{c['evaluation']['races']} -> "
            f"{c['held_out']['finished']}/{c['held_out']['races']}"
            for c in again["shortlist"]) + "; " + "; ".join(
            f"{n} -> {p['model']} {p['finished']}/{args.races}" for n, p in picks.items()),
            flush=True)  # fmt: skip
        if args.json:
            args.json.write_text(json.dumps(out, indent=1) + "\n")
    return out


def summary(runs: list[dict], races: int, extra: str = RERACE) -> list[tuple]:
    """Per way of picking (the loop's own lengths, then ``extra``): runs, picks that hold
    (9+ in 10), races they finish, the median race time of those that hold."""
    rows = by_length([{"picks": {n: p for n, p in r["picks"].items() if n != extra}}
                      for r in runs], races)  # fmt: skip
    again = by_length([{"picks": {"0": r["picks"][extra]}} for r in runs], races)
    return [(str(n), *rest) for n, *rest in rows] + [(extra, *again[0][1:])]


def replay_arguments(description: str) -> argparse.ArgumentParser:
    """The options of a script that replays an end pick on the runs of :mod:`eval_length` files."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("replays", nargs="+", type=Path, help="eval_length.py --json files")
    parser.add_argument("--root", type=Path, default=Path("."), help="where the run folders are")
    parser.add_argument("--last", type=int, default=4, help="checkpoints in the mean")
    parser.add_argument("--races", type=int, default=10, help="races from seeds 0-9")
    parser.add_argument("--match", default="*", help="only the runs whose name matches")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--json", type=Path, default=None, help="every figure; kept and resumed")
    return parser


def saved(path: Path | None) -> list[dict]:
    """The runs of an earlier ``--json`` file, to keep and go on from (none without one)."""
    return json.loads(path.read_text()) if path and path.exists() else []


def main() -> None:
    parser = replay_arguments(__doc__.splitlines()[0])
    parser.add_argument("--candidates", type=int, default=3, help="checkpoints shortlisted (K)")
    parser.add_argument("--rerace", type=int, default=20, help="held-out races of each (M)")
    parser.add_argument("--seed", type=int, default=2000, help="the held-out races' first seed")
    args = parser.parse_args()
    use_threads(args.threads)
    done = saved(args.json)
    runs = study(args.replays, args.root, done, args)
    show(summary(runs, args.races), len(runs), args.races, "picked by")


if __name__ == "__main__":
    main()
