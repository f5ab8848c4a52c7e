"""``kartrl sweep``: arms of config overrides (listed, or a grid) x seeds as resumable
``kartrl train`` runs."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.table import Table
from rich.text import Text

from kartrl.cli.common import SweepPreset, Track, console, fail, parse_tracks, say, user_errors
from kartrl.progress import Progress


class _Lines(Progress):
    """One printed line per message: a run started, resumed, finished or failed."""

    def message(self, text: str) -> None:
        say(f"{time.strftime('%H:%M:%S')} {text}")


def sweep(
    folder: Annotated[
        str,
        typer.Argument(
            metavar="DIR",
            help="Sweep folder: runs in DIR/<arm>/seed-<seed>, the plan in DIR/sweep.json, "
            "logs in DIR/logs.",
        ),
    ],
    track: Track = None,
    preset: SweepPreset = None,
    grid: Annotated[
        list[str] | None,
        typer.Option(
            "--grid",
            metavar="KEY=V1,V2",
            help="Values of one config field, one arm each: --grid model.head=paper,plain "
            "(repeat: every combination is an arm).",
        ),
    ] = None,
    arms: Annotated[
        list[str] | None,
        typer.Option(
            "--arm",
            metavar="KEY=V[,KEY=V]",
            help="One arm of its own: --arm base (the control) --arm model.batch_norm=true "
            "--arm n_step=1 (repeat; crossed with any --grid).",
        ),
    ] = None,
    seeds: Annotated[
        str | None,
        typer.Option(metavar="S1,S2", show_default="0", help="Seeds of every arm: 0,1,2."),
    ] = None,
    overrides: Annotated[
        list[str] | None,
        typer.Option(
            "--set",
            metavar="KEY=VALUE",
            help="Override a config field in every run: --set run.total_steps=200000 (repeat).",
        ),
    ] = None,
    parallel: Annotated[
        int,
        typer.Option(metavar="K", help="Runs at a time, each a process with OMP_NUM_THREADS=1."),
    ] = 1,
    spec: Annotated[
        str | None,
        typer.Option(
            metavar="FILE.toml",
            help="Read track, preset, seeds, set, the grid table and [[arm]] tables from a TOML "
            "file; options given as well replace (or, for --grid, --arm and --set, add to) the "
            "file's.",
        ),
    ] = None,
):
    """Train every arm x seed, K at a time; run it again to resume. Ctrl-C: the runs save."""
    if parallel < 1:
        raise fail(f"--parallel {parallel}: run at least one at a time")
    given = spec is not None or any(v for v in (track, preset, grid, arms, seeds, overrides))
    with user_errors():
        from kartrl.sweep import (  # lazy: CLI start-up
            build_spec,
            plan_sweep,
            read_plan,
            run_sweep,
            spec_of_plan,
        )

        if track is not None:
            parse_tracks(track)
        recorded = read_plan(folder) if Path(folder).is_dir() else None
        if not given and recorded is not None:  # `kartrl sweep DIR`: go on with its plan
            plan = plan_sweep(spec_of_plan(recorded))
        else:
            plan = plan_sweep(build_spec(spec, track, preset, grid, seeds, overrides, arms))
        result = run_sweep(plan, folder, parallel=parallel, progress=_Lines())
    console.print(_table(result))
    counts = result.counts()
    done = counts.pop("complete")
    summary = ", ".join(f"{n} {action}" for action, n in counts.items())
    console.print(f"{len(result.runs)} runs: {summary}; {done} complete", highlight=False)
    if result.stopped or not result.complete:
        at_a_time = f" --parallel {parallel}" if parallel > 1 else ""  # not in the plan
        say(f"go on: kartrl sweep {folder}{at_a_time} (the plan's options may be left out)")
    if done:
        say(f"compare the arms: kartrl runs compare {folder}")
    if result.failed:
        raise typer.Exit(code=1)


def _table(result: Any) -> Table:
    table = Table(title=f"sweep {result.folder}")
    for col in ("Run", "Action", "Steps", "Log"):
        table.add_column(col, justify="right" if col == "Steps" else "left")
    for r in result.runs:
        steps = f"{r.steps:,}/{r.total_steps:,}"
        log = str(r.log) if r.log is not None else "—"
        action = r.action if not r.note else f"{r.action}: {r.note}"
        table.add_row(Text(r.name), Text(action), steps, Text(log))
    return table
