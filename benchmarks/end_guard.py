"""A guard for ``run.end_average``: should the run's model fall back when the mean's races fail?

With ``run.end_average = K`` the loop ends by racing the mean of the last K checkpoints' weights
on its evaluation seeds (1000+, ``run.eval_episodes`` races) and names it the run's model.
A mean of checkpoints that each drive can itself drive nowhere (``docs/training.md``, "Farm:
γ 0.97": every one of four finishes 10/10, their mean 0/10). This script asks which rule,
judged only on the evaluation seeds the loop sees, picks the better model, and scores each
rule's pick on seeds 0-9 (the figures a ``recipe_report.py --average K`` report raced, read from
its JSON, so nothing is raced twice):

* ``mean``: the mean, always (``run.end_average`` before this study);
* ``mean|final``: the mean, or the final checkpoint when the mean finishes fewer evaluation
  races than the final's own evaluation did;
* ``mean|best``: the mean, or the best evaluated checkpoint when the mean finishes fewer
  evaluation races than it (what :meth:`kartrl.train.keeper.RunKeeper.end` did after this
  study, until the nine-run test of the next rule written in ``docs/training.md``);
* ``best of all``: whichever ranks first on the evaluation seeds (races finished, then mean
  reward), the mean counted as one more checkpoint (what it does since that test).

The reports are those of ``--races 10`` (a model holds at 9 of 10). For each report run whose
folder is still under ``--root`` it races the mean once with the loop's own evaluation, from the
run's ``run.eval_seed``, ``run.eval_episodes`` times; the final's and the best's evaluations are
the loop's own rows of the run's ``evaluations`` table.

    python benchmarks/end_guard.py benchmarks/results/*-recipe.json --root /work/runs

For each rule it counts the runs whose pick holds, the races they finish, the runs whose pick
holds within 5 % of its run's best (the report's ``best``, by race time on seeds 0-9: the
issue's second bar) and the runs where it falls back. ``--saved FILE`` reads the runs of an
earlier ``--json FILE`` instead of racing (their folders may be gone), and counts the same
against the reports given:

    python benchmarks/end_guard.py benchmarks/results/*-recipe.json \
        --saved benchmarks/results/end-guard.json

``--from REPORT`` also counts the runs from the first run of that report on (in the order of
``--saved``, or of the reports given): the runs after a rule was adopted, say.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

from kartrl.envs.factory import make_env_factory
from kartrl.evaluate.protocol import races_finished
from kartrl.machine import use_threads
from kartrl.runs import RunStore, load_checkpoint
from kartrl.runs.summary import tail_average
from kartrl.train.validation import greedy_evaluation, is_loop_row, rank

sys.path.insert(0, str(Path(__file__).parent))
from recipe_report import holds, within  # noqa: E402

RULES = ("mean", "mean|final", "mean|best", "best of all")


def loop_rows(store: RunStore) -> list[dict]:
    """The loop's own evaluation rows of a run, oldest first."""
    r = store.config.run
    table = store.read_table("evaluations")
    rows = [{k: v[i] for k, v in table.items()} for i in range(len(table["step"]))]
    return [row for row in rows if is_loop_row(row, r.eval_episodes, r.eval_seed)]


def figures(row: dict) -> dict:
    """An evaluation row's races finished (of ``races``) and mean reward."""
    races = int(row["episodes"])
    return {"finished": races_finished(row), "races": races,
            "reward": float(row["reward_mean"])}  # fmt: skip


def mean_evaluation(folder: Path, last: int) -> dict:
    """The mean of the run's last ``last`` checkpoints raced by the loop's own evaluation
    (:func:`kartrl.train.validation.greedy_evaluation` on the run's env, ``run.eval_episodes``
    races from ``run.eval_seed``): its :func:`figures`."""
    store = RunStore.open(folder)
    cfg = store.config
    env = make_env_factory(cfg)()
    try:
        with tempfile.TemporaryDirectory(prefix="kartrl-guard-") as tmp:
            mean, _ = tail_average(folder, last, Path(tmp) / "mean.h5")
            model = load_checkpoint(mean).model
        row = greedy_evaluation(model, env, cfg.run.eval_episodes, cfg.run.eval_seed, 0)
    finally:
        env.close()
    return figures(row)


def choose(mean: dict, final: dict, best: dict) -> dict[str, str]:
    """Each rule's pick (``tail_average``, ``final`` or ``best``) from the evaluation figures
    (``finished`` and ``reward`` of the mean, the final and the best evaluated checkpoint)."""
    best_all = "tail_average" if (mean["finished"], mean["reward"]) > (
        best["finished"], best["reward"]) else "best"  # fmt: skip
    return {
        "mean": "tail_average",
        "mean|final": "final" if mean["finished"] < final["finished"] else "tail_average",
        "mean|best": "best" if mean["finished"] < best["finished"] else "tail_average",
        "best of all": best_all,
    }


def study(reports: list[Path], root: Path, last: int) -> list[dict]:
    """One dict per run found: its name, the evaluation figures and each rule's pick with the
    pick's seeds-0-9 figures from the report."""
    out, seen = [], set()
    for path in reports:
        rows = json.loads(path.read_text())
        for row in rows if isinstance(rows, list) else []:
            if not isinstance(row, dict) or not row.get("tail_average"):
                continue
            folder = root / row["run"]
            if row["run"] in seen or not (folder / "checkpoints").is_dir():
                continue
            seen.add(row["run"])
            evals = loop_rows(RunStore.open(folder))
            final, best = figures(evals[-1]), figures(max(evals, key=rank))  # best_row's choice
            mean = mean_evaluation(folder, last)
            picks = choose(mean, final, best)
            out.append({
                "report": path.stem, "run": row["run"], "track": row["track"],
                "evaluation": {"mean": mean, "final": final, "best": best},
                "picks": {rule: {"model": m, "finished": row[m]["finished"],
                                 "mean_race_time": row[m]["mean_race_time"]}
                          for rule, m in picks.items()},
            })  # fmt: skip
            print(f"{row['run']}: mean {mean['finished']}/{mean['races']} (reward "
                  f"{mean['reward']:.1f}), final "
                  f"{final['finished']}, best {best['finished']} on the evaluation seeds; "
                  + ", ".join(f"{k} -> {v['model']} {v['finished']}/10"
                              for k, v in out[-1]["picks"].items()), flush=True)  # fmt: skip
    return out


def summary(runs: list[dict], reports: list[Path]) -> list[tuple]:
    """Per rule: the runs whose pick holds, their races finished, the runs whose pick holds
    within 5 % of the run's best (its report's ``best``), and the runs where it falls back."""
    best = {}
    for path in reports:
        rows = json.loads(path.read_text())
        for row in rows if isinstance(rows, list) else []:
            if isinstance(row, dict) and row.get("best"):
                best[(path.stem, row["run"])] = row["best"]
    out = []
    for rule in RULES:
        picks = [(run["picks"][rule], best.get((run["report"], run["run"]))) for run in runs]
        out.append((rule, sum(holds(p, 10) for p, _ in picks), sum(p["finished"] for p, _ in picks),
                    sum(within(p, b, 10) for p, b in picks),
                    sum(p["model"] != "tail_average" for p, _ in picks)))  # fmt: skip
    return out


def run_arguments(description: str) -> argparse.ArgumentParser:
    """The options of a script that reads recipe reports and races in their run folders."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("reports", nargs="+", type=Path, help="recipe_report.py JSON files")
    parser.add_argument("--root", type=Path, default=Path("."), help="where the run folders are")
    parser.add_argument("--last", type=int, default=4, help="checkpoints in the mean (K)")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--json", type=Path, default=None, help="write every figure here")
    return parser


def main() -> None:
    parser = run_arguments(__doc__.splitlines()[0])
    parser.add_argument("--saved", type=Path, default=None, help="an earlier --json: no racing")
    parser.add_argument("--from", dest="start", default=None, metavar="REPORT",
                        help="also count the runs from this report's first run on (its stem, "
                        "e.g. seq-raceway-b-recipe)")  # fmt: skip
    args = parser.parse_args()
    use_threads(args.threads)
    if args.saved:
        runs = json.loads(args.saved.read_text())
    else:
        runs = study(args.reports, args.root, args.last)
    groups = [("", runs)]
    if args.start is not None:
        stem = Path(args.start).name.removesuffix(".json")
        first = next((i for i, run in enumerate(runs) if run["report"] == stem), None)
        if first is None:
            parser.error(f"--from {args.start}: no run of that report among the {len(runs)}")
        groups.append((f" from {stem}", runs[first:]))
    for label, some in groups:
        print(f"\n{len(some)} runs{label} | rule | holds (9+ of 10, seeds 0-9) | races finished "
              "| holds within 5 % of the run's best | fell back")  # fmt: skip
        for rule, held, finished, near, back in summary(some, args.reports):
            print(f"{rule:>12} | {held} | {finished}/{10 * len(some)} | {near} | {back}")
    if args.json and not args.saved:
        args.json.write_text(json.dumps(runs, indent=1))


if __name__ == "__main__":
    main()
