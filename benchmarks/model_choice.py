"""Which checkpoint of a run to race: its ``best``, its final one, or the mean of its last four.

Every ``benchmarks/recipe_report.py --average K`` report saved under ``benchmarks/results/``
raced, for each run, three models from seeds 0-9: the loop's ``best`` (chosen by its
evaluations on seeds 1000+), the final checkpoint, and the mean of the last K checkpoints'
weights (``kartrl runs export RUN --average K``). This script pools those runs, whatever their
recipe, and compares the three models run by run (each comparison is of one run's models),
without the run folders:

* per track and over all runs: how many runs' model holds (finishes at least 9 of its races,
  the issue's bar for a final) and how many races it finishes, with a percentile bootstrap
  interval (over runs, as ``kartrl runs compare``'s) of the share finished;
* paired, run by run: how often one model finishes more races than another, as many, or fewer,
  and the mean difference in races finished with its bootstrap interval; and over the runs
  where both hold, how much faster or slower one drives (the mean of its race-time differences).

A run that appears in two reports with the same figures (a rerun that repeated the runs bit for
bit: the same first finished training race, and the same races of each of its three models)
is counted once. Runs whose models finished no race are all counted: their figures, all
nought, cannot tell a rerun from another run that never drove. Recipes differ in track, budget
and settings, and the runs of one recipe are not independent draws of one distribution: read
the intervals as a guide.

    python benchmarks/model_choice.py benchmarks/results/*-recipe.json
    python benchmarks/model_choice.py benchmarks/results/*-recipe.json --json choice.json
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from kartrl.runs.compare.stats import bootstrap_ci

sys.path.insert(0, str(Path(__file__).parent))  # the reports' own rule for a model that holds
from recipe_report import holds  # noqa: E402

MODELS = ("best", "final", "tail_average")
NAMES = {"best": "best", "final": "final", "tail_average": "mean of last K"}
PAIRS = (("tail_average", "final"), ("best", "tail_average"), ("best", "final"))


def load_runs(paths: list[Path]) -> tuple[list[dict], list[str]]:
    """The runs of every report in ``paths`` that raced all three models: one dict per run
    (``report``, ``run``, ``track``, ``seed``, per model its races finished and, as
    ``MODEL_time``, their mean race time), and a line for each run left out as a repeat of one
    already counted. A file that is not a report's JSON: :class:`ValueError`."""
    runs, seen, repeats = [], {}, []
    for path in paths:
        try:
            rows = json.loads(path.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
            raise ValueError(f"{path}: not a recipe_report.py JSON file ({err})") from err
        if not isinstance(rows, list):
            continue
        for row in rows:
            if not isinstance(row, dict) or not row.get("tail_average"):
                continue
            raced = [row[m] for m in MODELS]
            figures = tuple((r["step"], r["finished"], r["mean_race_time"]) for r in raced)
            key = (row["track"], row["seed"], row["steps"], row.get("first_finish_step"), figures)
            name = f"{path.stem}: {row['run']}"
            if key in seen and any(r["finished"] for r in raced):
                repeats.append(f"{name} repeats {seen[key]}")
                continue
            seen[key] = name
            runs.append({"report": path.stem, "run": row["run"], "track": row["track"],
                         "seed": row["seed"]} | {m: row[m]["finished"] for m in MODELS}
                        | {f"{m}_time": row[m]["mean_race_time"] for m in MODELS})  # fmt: skip
    return runs, repeats


def summarise(runs: list[dict], races: int) -> dict:
    """Per model: runs, runs that hold, races finished and the share with its interval; per
    pair: wins, ties, losses and the mean difference in races finished with its interval, and
    over the runs where both models hold, the mean difference of their race times (s)."""
    models = {}
    for m in MODELS:
        finished = np.array([r[m] for r in runs], dtype=float)
        ci = bootstrap_ci(finished / races)  # None for one run
        models[m] = {"runs": len(runs),
                     "hold": sum(holds({"finished": r[m]}, races) for r in runs),
                     "finished": int(finished.sum()), "races": races * len(runs),
                     "share": round(float(finished.mean() / races), 3),
                     "share_ci": ci and [round(ci[0], 3), round(ci[1], 3)]}  # fmt: skip
    pairs = {}
    for a, b in PAIRS:
        diff = np.array([r[a] - r[b] for r in runs], dtype=float)
        ci = bootstrap_ci(diff)
        both = [r[f"{a}_time"] - r[f"{b}_time"] for r in runs
                if holds({"finished": min(r[a], r[b])}, races)]  # fmt: skip
        pairs[f"{a} - {b}"] = {
            "more": int((diff > 0).sum()),
            "same": int((diff == 0).sum()),
            "fewer": int((diff < 0).sum()),
            "mean": round(float(diff.mean()), 2),
            "ci": ci and [round(ci[0], 2), round(ci[1], 2)],
            "both_hold": len(both),
            "time_diff": round(float(np.mean(both)), 2) if both else None,
        }
    return {"models": models, "pairs": pairs}


def _interval(ci: list[float] | None, spec: str) -> str:
    return "" if ci is None else f" [{ci[0]:{spec}}, {ci[1]:{spec}}]"


def _seconds(diff: float | None) -> str:
    return "—" if diff is None else f"{diff:+.2f} s"


def markdown(groups: dict[str, dict]) -> str:
    """Two Markdown tables: the models by group, then the pairs by group."""
    lines = ["| runs | model | holds (9 in 10 or more) | races finished | share [95 % CI] |",
             "|---|---|---|---|---|"]  # fmt: skip
    for group, s in groups.items():
        for m, f in s["models"].items():
            lines.append(f"| {group} ({f['runs']}) | {NAMES[m]} | {f['hold']} | "
                         f"{f['finished']}/{f['races']} | {f['share']:.2f}"
                         f"{_interval(f['share_ci'], '.2f')} |")  # fmt: skip
    lines += ["", "| runs | pair | more / same / fewer races | mean difference [95 % CI] "
              "| both hold: runs, race time difference |", "|---|---|---|---|---|"]  # fmt: skip
    for group, s in groups.items():
        for pair, p in s["pairs"].items():
            a, b = pair.split(" - ")
            lines.append(f"| {group} | {NAMES[a]} against {NAMES[b]} | "
                         f"{p['more']} / {p['same']} / {p['fewer']} | "
                         f"{p['mean']:+.2f}{_interval(p['ci'], '+.2f')} | "
                         f"{p['both_hold']}, {_seconds(p['time_diff'])} |")  # fmt: skip
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("reports", nargs="+", type=Path, help="recipe_report.py JSON files")
    parser.add_argument("--races", type=int, default=10, help="races each model ran (10)")
    parser.add_argument("--json", type=Path, help="write every figure to this file")
    args = parser.parse_args(argv)
    try:
        runs, repeats = load_runs(args.reports)
    except ValueError as err:
        parser.error(str(err))
    if not runs:
        parser.error("no run in these reports raced the mean of its last checkpoints (--average)")
    if max(max(r[m] for m in MODELS) for r in runs) > args.races:
        parser.error(f"a model finished more than --races {args.races} races")
    groups = {"all": summarise(runs, args.races)}
    for track in sorted({r["track"] for r in runs}):
        groups[track] = summarise([r for r in runs if r["track"] == track], args.races)
    for line in repeats:
        print(f"counted once: {line}")
    print(markdown(groups))
    result = {"races": args.races, "groups": groups, "runs": runs, "repeats": repeats}
    if args.json:
        args.json.write_text(json.dumps(result, indent=1) + "\n")
    return result


if __name__ == "__main__":
    main()
