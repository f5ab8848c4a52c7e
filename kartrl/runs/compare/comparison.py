"""The comparison: every arm's estimates, as rows, JSON, CSV and a table."""

from __future__ import annotations

import csv
import io
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rich.table import Table

from kartrl.runs.compare.arms import ArmStats, group_arms
from kartrl.runs.compare.find import find_compare_runs
from kartrl.runs.compare.metrics import RunMetrics, run_metrics
from kartrl.runs.compare.stats import CONFIDENCE, N_RESAMPLES, Estimate
from kartrl.runs.errors import RunError

__all__ = ["COLUMNS", "Comparison", "compare_runs", "markdown", "markdown_table", "table_cells"]

COLUMNS = ("Arm", "Seeds", "Reached", "Steps to 1st finish", "Episodes to 1st finish",
           "Eval AUC", "Eval landmarks", "Final finish rate", "Final race time (s)")  # fmt: skip
"""The columns of the table (rich and Markdown alike)."""


@dataclass
class Comparison:
    """The arms compared, the runs in them, and notes (runs left out, incomplete runs).

    Attributes:
        arms: per-arm statistics, in the order the runs were given.
        notes: one line each.
        confidence: the intervals' confidence level.
    """

    arms: list[ArmStats]
    notes: list[str]
    confidence: float = CONFIDENCE

    @property
    def runs(self) -> list[RunMetrics]:
        return [r for a in self.arms for r in a.runs]

    def arm_rows(self) -> list[dict[str, Any]]:
        """One JSON-able dict per arm (:meth:`ArmStats.row`)."""
        return [a.row() for a in self.arms]

    def run_rows(self) -> list[dict[str, Any]]:
        """One JSON-able dict per run (:meth:`RunMetrics.row`), with its arm's name."""
        return [{**r.row(), "arm": a.name} for a in self.arms for r in a.runs]

    def to_dict(self) -> dict[str, Any]:
        """``{"confidence", "arms": arm_rows(), "runs": run_rows(), "notes"}``, JSON-able."""
        return {"confidence": self.confidence, "arms": self.arm_rows(),
                "runs": self.run_rows(), "notes": list(self.notes)}  # fmt: skip

    def to_csv(self) -> str:
        """The arm rows as CSV text: the columns of :meth:`ArmStats.row`, ``seeds`` joined by
        spaces, ``None`` as an empty cell."""
        rows = self.arm_rows()
        buf = io.StringIO()
        if not rows:
            return ""
        writer = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
        writer.writeheader()
        for row in rows:
            cells = {}
            for k, v in row.items():
                if isinstance(v, list):
                    v = " ".join(map(str, v))
                cells[k] = "" if v is None else v
            writer.writerow(cells)
        return buf.getvalue()

    def to_markdown(self) -> str:
        """The table as Markdown (:func:`markdown_table` of the arm rows)."""
        return markdown_table(self.arm_rows())

    def table(self) -> Table:
        """A rich table: per arm, the mean and [95 % interval] of each metric."""
        pct = f"{100 * self.confidence:g} %"
        table = Table(
            title="arms compared",
            caption=(
                f"mean over seeds [{pct} percentile bootstrap interval]. Reached: runs that "
                "finished a training race. Steps and episodes to the first finished training "
                "race: a run that never finished counts its budget, so a ≥ value is a lower "
                "bound. Eval AUC: area under the greedy finish rate against env steps, over the "
                "budget (0..1). Eval landmarks: the same area under the landmarks a greedy race "
                "reached, in landmarks: progress before any race is finished. Final: the last "
                "greedy evaluation; its race time is over the runs that finished a race there "
                "(how many in brackets), — when none did."
            ),
        )
        for col in COLUMNS:
            table.add_column(col, justify="left" if col == "Arm" else "right",
                             no_wrap=col == "Arm")  # fmt: skip
        for row in self.arm_rows():
            table.add_row(*table_cells(row))
        return table


def _estimate(row: dict[str, Any], metric: str) -> Estimate:
    """The metric's estimate in ``row``; no value where the row has none (a ``--json`` file
    saved before the metric existed)."""
    return Estimate(row.get(f"{metric}_mean"), row.get(f"{metric}_low"),
                    row.get(f"{metric}_high"), row.get(f"{metric}_n", 0),
                    row.get(f"{metric}_censored", 0))  # fmt: skip


def table_cells(row: dict[str, Any]) -> list[str]:
    """The table's cells (:data:`COLUMNS`) of one arm row (:meth:`ArmStats.row`, or the same
    row read back from ``kartrl runs compare --json``)."""
    race = _estimate(row, "final_race_time")
    race_cell = _fmt(race, "{:.2f}") + (f" ({race.n})" if race.n else "")
    return [
        str(row["arm"]),
        str(row["n"]),
        f"{row['reached']}/{row['n']}",
        _fmt(_estimate(row, "steps_to_first_finish"), "{:,.0f}"),
        _fmt(_estimate(row, "episodes_to_first_finish"), "{:,.1f}"),
        _fmt(_estimate(row, "auc"), "{:.3f}"),
        _fmt(_estimate(row, "landmark_auc"), "{:.1f}"),
        _fmt(_estimate(row, "final_finish_rate"), "{:.0%}"),
        race_cell,
    ]


def markdown(header: Iterable[str], rows: Iterable[Iterable[str]]) -> str:
    """A Markdown table: the first column left-aligned, the others (numbers) right-aligned."""
    header = list(header)
    lines = ["| " + " | ".join(header) + " |", "|---|" + "---:|" * (len(header) - 1)]
    lines += ["| " + " | ".join(cells) + " |" for cells in rows]
    return "\n".join(lines) + "\n"


def markdown_table(rows: Iterable[dict[str, Any]]) -> str:
    """A Markdown table of arm rows (as :meth:`Comparison.arm_rows` or ``--json`` gives them):
    the same cells as the rich table."""
    return markdown(COLUMNS, (table_cells(row) for row in rows))


def _fmt(e: Estimate, spec: str) -> str:
    """``mean [low, high]``; ``≥`` before a censored (lower-bound) estimate; — for no value."""
    if e.mean is None:
        return "—"
    bound = "≥ " if e.censored else ""
    text = bound + spec.format(e.mean)
    if e.low is not None:
        text += f" [{spec.format(e.low)}, {spec.format(e.high)}]"
    return text


def compare_runs(
    paths: Iterable[str | Path],
    confidence: float = CONFIDENCE,
    n_resamples: int = N_RESAMPLES,
    seed: int = 0,
    budget: int | None = None,
) -> Comparison:
    """Read the runs under ``paths`` (see :func:`find_compare_runs`), group them into arms and
    estimate each metric per arm (see :mod:`kartrl.runs.compare`).

    Runs that cannot be read, and runs with nothing recorded yet, are left out with a note;
    incomplete runs are compared too, with a note each. ``seed`` seeds the bootstrap;
    ``budget`` compares every run at that many env steps at most (see :func:`run_metrics`).

    Raises:
        RunError: a path does not exist, or no run could be read.
    """
    found, notes = find_compare_runs(paths)
    runs = []
    for path, arm in found:
        try:
            metrics = run_metrics(path, arm, budget)
        except RunError as exc:
            notes.append(f"skipped: {exc}")
            continue
        if metrics.steps == 0:  # nothing to count yet, not even a lower bound
            notes.append(f"skipped: {path} has no episodes, evaluations or checkpoints yet")
            continue
        runs.append(metrics)
    if not runs:
        raise RunError("no runs to compare" + (f" ({'; '.join(notes)})" if notes else ""))
    for r in runs:
        if not r.complete:
            notes.append(f"{r.path}: not complete ({r.checkpoint_step:,}/{r.total_steps:,} steps)")
        if not len(r.eval_steps):
            why = "not evaluated yet" if r.checkpoint_step == 0 else "run.eval_episodes=0?"
            notes.append(f"{r.path}: no greedy evaluations ({why}): no AUC")
    arms = group_arms(runs)
    for arm in arms:
        arm.estimate(confidence, n_resamples, seed)
    return Comparison(arms, notes, confidence)
