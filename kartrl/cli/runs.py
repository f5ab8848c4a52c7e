"""``kartrl runs``: list, inspect, export and compare run folders."""

from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path
from typing import Annotated

import typer
from rich.markup import escape
from rich.table import Table

from kartrl.cli.common import AsJson, Command, console, err_console, fail, fmt_time, user_errors
from kartrl.cli.watch import export_tensorboard_command

runs_app = typer.Typer(help="List, inspect, export and compare run folders.", no_args_is_help=True)


@runs_app.command("list", cls=Command)
def runs_list(
    folder: Annotated[
        str,
        typer.Argument(
            metavar="FOLDER", help="Folder holding run folders, at any depth (sweeps: ARM/seed-N)."
        ),
    ] = "runs",
    as_json: AsJson = False,
):
    """One line per run: steps, episodes, best reward, finish rate, last checkpoint."""
    with user_errors():
        from kartrl.runs import RunError  # lazy: CLI start-up
        from kartrl.runs.summary import find_runs, summarize_run  # lazy: CLI start-up

        rows, skipped = [], []
        for path in find_runs(folder, nested=True):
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
            _run_name(r["run"], folder), r["kind"], r["track"], r["preset"],
            f"{r['steps']:,}/{r['total_steps']:,}", f"{r['episodes']:,}",
            fmt_time(r["best_reward"]), "—" if rate is None else f"{100 * rate:.0f} %",
            r["latest_checkpoint"] or "—",
        )  # fmt: skip
    console.print(table)
    for note in skipped:
        console.print(f"[dim]skipped: {note}[/]", highlight=False)


def _run_name(run: str, folder: str) -> str:
    """A listed run's path below the listed folder (``ARM/seed-N`` in a sweep); its name when
    the folder is the run itself."""
    path = Path(run)
    return path.name if path == Path(folder) else path.relative_to(folder).as_posix()


@runs_app.command("show", cls=Command)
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
            value = ("\n" if key == "platforms" else ", ").join(value) if value else "—"
        table.add_row(key.replace("_", " "), "—" if value is None else str(value))
    console.print(table)
    console.print_json(json.dumps(info["config"]))


@runs_app.command("export", cls=Command)
def runs_export(
    run: Annotated[
        str, typer.Argument(metavar="RUN", help="A run folder (with --tensorboard: or a run.h5).")
    ],
    out: Annotated[
        str | None,
        typer.Option(
            metavar="FILE",
            help="Model file to write, e.g. models/drqn-farm.h5 (with --tensorboard: a folder, "
            "default RUN/tb).",
        ),
    ] = None,
    tensorboard: Annotated[
        bool,
        typer.Option(
            metavar="",
            help="Write the run's scalars as TensorBoard event files instead (RUN may be a "
            "run.h5 file, e.g. models/drqn-farm.run.h5).",
        ),
    ] = False,
    checkpoint: Annotated[
        str | None,
        typer.Option(
            metavar="CHECKPOINT",
            show_default="the run's latest",
            help="Which checkpoint file (RUN/checkpoints/best for the run's model: its best "
            "evaluated checkpoint, or with run.end_average the mean where it ranked first).",
        ),
    ] = None,
    average: Annotated[
        int,
        typer.Option(
            min=0,
            metavar="K",
            help="Ship the mean of the run's last K checkpoints' weights instead of one "
            "checkpoint (docs/training.md, tail averaging).",
        ),
    ] = 0,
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
    """Ship a run's model: checkpoint, run tables and a JSON log (with a race result); or,
    with --tensorboard, write its scalars as TensorBoard event files."""
    if tensorboard:
        return export_tensorboard_command(run, out, checkpoint, force)
    if out is None:
        raise fail("--out FILE is needed: the model file to write")
    if average and checkpoint:
        raise fail("give --checkpoint or --average, not both")
    with user_errors(), tempfile.TemporaryDirectory(prefix="kartrl-export-") as tmp:
        from kartrl.evaluate.evaluation import evaluate  # lazy: CLI start-up
        from kartrl.evaluate.protocol import races_finished  # lazy: CLI start-up

        # lazy: CLI start-up
        from kartrl.runs.summary import export_model, export_paths, tail_average

        taken = [str(p) for p in export_paths(out).values() if p.exists()]
        if taken and not force:
            raise ValueError(f"{', '.join(taken)} exist: pass --force to overwrite")
        averaged_from = None
        if average:
            mean = Path(tmp) / f"mean_of_last_{average}.h5"
            checkpoint, averaged_from = tail_average(run, average, mean)
        evaluation = None
        if races:
            source = checkpoint or run
            evaluation = evaluate(str(source), episodes=races, store=False).to_dict()
        paths = export_model(run, out, checkpoint=checkpoint, evaluation=evaluation,
                             averaged_from=averaged_from)  # fmt: skip
    for kind, path in paths.items():
        console.print(f"{kind:>5}: {path}")
    if evaluation:
        done, total = races_finished(evaluation), evaluation["episodes"]
        mean = fmt_time(evaluation["race_time_mean"])
        console.print(f"races: {done}/{total} finished, mean time {mean} s")


@runs_app.command("compare", cls=Command)
def runs_compare(
    paths: Annotated[
        list[str],
        typer.Argument(
            metavar="DIR...",
            help="Sweep folders (their sweep.json names the arms), run folders, or folders "
            "holding runs.",
        ),
    ],
    as_json: Annotated[
        bool, typer.Option("--json", metavar="", help="Print the arms and runs as JSON only.")
    ] = False,
    as_csv: Annotated[
        bool, typer.Option("--csv", metavar="", help="Print one CSV row per arm only.")
    ] = False,
    as_markdown: Annotated[
        bool,
        typer.Option("--markdown", metavar="", help="Print the table as Markdown only (docs)."),
    ] = False,
    plot: Annotated[
        str | None,
        typer.Option(
            metavar="FILE.png",
            help="Also draw each arm's greedy-evaluation curves across seeds, with bands.",
        ),
    ] = None,
    steps: Annotated[
        int | None,
        typer.Option(
            "--steps",
            metavar="N",
            help="Compare every run at N env steps at most, as if N were its budget "
            "(longer runs are cut; runs that differ only in length form one arm).",
        ),
    ] = None,
):
    """Per-arm means over seeds with 95 % bootstrap intervals: steps to the first finish, AUC."""
    if as_json + as_csv + as_markdown > 1:
        raise fail("--json, --csv and --markdown: choose one")
    if steps is not None and steps < 1:
        raise fail(f"--steps {steps}: compare at one env step at least")
    with user_errors():
        from kartrl.runs.compare import compare_runs  # lazy: CLI start-up
        from kartrl.visualize.compare import plot_comparison  # lazy: CLI start-up

        comparison = compare_runs(paths, budget=steps)
        drawn = plot_comparison(comparison, plot) if plot is not None else None
    side = err_console if as_json or as_csv or as_markdown else console  # stdout: only the data
    if as_json:  # the notes are in it
        sys.stdout.write(json.dumps(comparison.to_dict(), indent=2) + "\n")
    elif as_csv:
        sys.stdout.write(comparison.to_csv())
    elif as_markdown:
        sys.stdout.write(comparison.to_markdown())
    else:
        console.print(comparison.table())
    if not as_json:
        for note in comparison.notes:
            side.print(f"[dim]{escape(note)}[/]", highlight=False)
    if drawn is not None:
        side.print(f"curves: {drawn}", highlight=False, markup=False)
