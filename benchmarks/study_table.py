"""The study's tables again, from the figures saved under ``benchmarks/results/``.

``kartrl runs compare RUNS... --json > benchmarks/results/NAME.json`` keeps every arm's means
and intervals and every run's own figures; this script turns such files back into the Markdown
tables of ``docs/ablations.md`` (the same cells as ``kartrl runs compare --markdown``), without
the run folders:

    python benchmarks/study_table.py benchmarks/results/heads-farm.json
    python benchmarks/study_table.py benchmarks/results/heads-farm.json --runs
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from kartrl.runs.compare import markdown, markdown_table


def run_table(runs: list[dict]) -> str:
    """One Markdown row per run: its arm, seed and own figures (— where it has none; ``≥``
    before the budget of a run that never finished a race)."""

    def cell(value, spec="{}"):
        return "—" if value is None else spec.format(value)

    header = ("Arm", "Seed", "Steps to 1st finish", "Episodes to 1st finish", "Eval AUC",
              "Eval landmarks", "Final finish rate", "Final race time (s)")  # fmt: skip
    rows = []
    for r in runs:
        bound = "" if r["reached"] else "≥ "  # never finished: its budget, a lower bound
        rows.append((r["arm"], str(r["seed"]), f"{bound}{r['steps_to_first_finish']:,}",
                     f"{bound}{r['episodes_to_first_finish']:,}", cell(r["auc"], "{:.3f}"),
                     cell(r.get("landmark_auc"), "{:.1f}"),  # files from before: —
                     cell(r["final_finish_rate"], "{:.0%}"),
                     cell(r["final_race_time"], "{:.2f}")))  # fmt: skip
    return markdown(header, rows)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("files", nargs="+", type=Path, help="kartrl runs compare --json files")
    parser.add_argument("--runs", action="store_true", help="also one row per run")
    args = parser.parse_args()
    for path in args.files:
        saved = json.loads(path.read_text())
        print(f"{path.name}: mean over seeds [{100 * saved['confidence']:g} % interval]\n")
        print(markdown_table(saved["arms"]))
        if args.runs:
            print(run_table(saved["runs"]))


if __name__ == "__main__":
    main()
