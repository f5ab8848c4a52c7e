"""``kartrl runs``: list, inspect and export run folders."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from kartrl.cli.common import AsJson, console, fmt_time, user_errors

runs_app = typer.Typer(help="List, inspect and export run folders.", no_args_is_help=True)


@runs_app.command("list")
def runs_list(
    folder: Annotated[
        str, typer.Argument(metavar="FOLDER", help="Folder holding run folders.")
    ] = "runs",
    as_json: AsJson = False,
):
    """One line per run: steps, episodes, best reward, finish rate, last checkpoint."""
    with user_errors():
        from kartrl.runs import RunError  # lazy: CLI start-up
        from kartrl.runs.summary import find_runs, summarize_run  # lazy: CLI start-up

        rows, skipped = [], []
        for path in find_runs(folder):
            try:
                rows.append(summarize_run(path))
            except RunError as exc:  # a damaged run: say so, go on
                skipped.append(str(exc))
    if as_json:
        for row in rows:
            row.pop("config")
        sys.stdout.write(json.dumps(rows, indent=2) + "\n")
        return
    table = Table(title=f"runs in {folder}")
    for col in ("Run", "Kind", "Track", "Preset", "Steps", "Episodes", "Best reward",
                "Finished", "Checkpoint"):  # fmt: skip
        left = col in ("Run", "Kind", "Track", "Preset")
        table.add_column(col, justify="left" if left else "right")
    for r in rows:
        rate = r["finish_rate_recent"]
        table.add_row(
            Path(r["run"]).name, r["kind"], r["track"], r["preset"],
            f"{r['steps']:,}/{r['total_steps']:,}", f"{r['episodes']:,}",
            fmt_time(r["best_reward"]), "—" if rate is None else f"{100 * rate:.0f} %",
            r["latest_checkpoint"] or "—",
        )  # fmt: skip
    console.print(table)
    for note in skipped:
        console.print(f"[dim]skipped: {note}[/]", highlight=False)


@runs_app.command("show")
def runs_show(
    run: Annotated[str, typer.Argument(metavar="RUN", help="A run folder.")],
    as_json: AsJson = False,
):
    """Everything about one run: progress, results, checkpoints and the full config."""
    with user_errors():
        from kartrl.runs.summary import summarize_run  # lazy: CLI start-up

        info = summarize_run(run)
    if as_json:
        sys.stdout.write(json.dumps(info, indent=2) + "\n")
        return
    table = Table(show_header=False, title=f"run {run}")
    table.add_column(style="bold")
    table.add_column()
    for key, value in info.items():
        if key == "config":
            continue
        if isinstance(value, list):
            value = ", ".join(value) if value else "—"
        table.add_row(key.replace("_", " "), "—" if value is None else str(value))
    console.print(table)
    console.print_json(json.dumps(info["config"]))


@runs_app.command("export")
def runs_export(
    run: Annotated[str, typer.Argument(metavar="RUN", help="A run folder.")],
    out: Annotated[
        str, typer.Option(metavar="FILE", help="Model file to write, e.g. models/drqn-farm.h5.")
    ],
    checkpoint: Annotated[
        str | None,
        typer.Option(
            metavar="CHECKPOINT",
            show_default="the run's latest",
            help="Which checkpoint file (RUN/checkpoints/best for the best evaluated one).",
        ),
    ] = None,
    races: Annotated[
        int,
        typer.Option(
            min=0, metavar="N", help="Race it this many times and keep the result in the log."
        ),
    ] = 10,
    force: Annotated[
        bool, typer.Option(metavar="", help="Overwrite files that exist (a shipped model too).")
    ] = False,
):
    """Ship a run's model: checkpoint, run tables and a JSON log (with a race result)."""
    with user_errors():
        from kartrl.evaluate.evaluation import evaluate  # lazy: CLI start-up
        from kartrl.runs.summary import export_model, export_paths  # lazy: CLI start-up

        taken = [str(p) for p in export_paths(out).values() if p.exists()]
        if taken and not force:
            raise ValueError(f"{', '.join(taken)} exist: pass --force to overwrite")
        evaluation = None
        if races:
            source = checkpoint or run
            evaluation = evaluate(source, episodes=races, store=False).to_dict()
        paths = export_model(run, out, checkpoint=checkpoint, evaluation=evaluation)
    for kind, path in paths.items():
        console.print(f"{kind:>5}: {path}")
    if evaluation:
        done, total = evaluation["episodes"] - evaluation["dnf"], evaluation["episodes"]
        mean = fmt_time(evaluation["race_time_mean"])
        console.print(f"races: {done}/{total} finished, mean time {mean} s")
