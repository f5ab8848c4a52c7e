"""``kartrl race`` and ``kartrl eval``: the race protocol on the command line."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from kartrl.cli.common import (
    AsJson,
    Threads,
    console,
    err_console,
    fmt_time,
    parse_tracks,
    say,
    user_errors,
)
from kartrl.cli.race_progress import RaceProgress
from kartrl.cli.videos import video_files
from kartrl.errors import KartrlError

RACE_AGENTS = ("drqn", "drqn-fine", "expert", "supervised", "straight", "random")
YOUNG = 100_000
"""A DRQN checkpoint with fewer env steps than this has not had the time to learn: the earliest
first finished race of the runs in docs/training.md came after 128k env steps."""
TABLE1_AGENTS = {
    "drqn": "DRQN (kartrl)",
    "drqn-fine": "DRQN, fine actions",
    "supervised": "Supervised",
    "expert": "Expert",
}


def race(
    track: Annotated[
        str, typer.Option(metavar="TRACK", help="farm, raceway, mountain, all, or a comma list.")
    ] = "farm",
    agent: Annotated[
        str,
        typer.Option(
            metavar="NAME",
            help="Who drives: drqn (your newest run on the track, else the shipped model), "
            "drqn-fine (a DRQN with the fine actions), expert, supervised (the shipped model "
            "unless --checkpoint), straight or random.",
        ),
    ] = "drqn",
    checkpoint: Annotated[
        str | None,
        typer.Option(
            metavar="CHECKPOINT",
            help="A drqn checkpoint file, run folder or latest-run, or a supervised model file.",
        ),
    ] = None,
    compare: Annotated[
        bool,
        typer.Option(
            metavar="",
            help="The paper's Table 1: drqn, supervised and expert side by side (shipped models), "
            "and drqn-fine where one is shipped.",
        ),
    ] = False,
    episodes: Annotated[
        int, typer.Option(min=1, metavar="N", help="Races per track (the paper: 10).")
    ] = 10,
    seed: Annotated[int, typer.Option(min=0, metavar="N", help="Race i starts from seed + i.")] = 0,
    video: Annotated[
        str | None,
        typer.Option(
            metavar="PATH",
            help="Record the first race: FILE.mp4 (H.264), .webp or .gif of the first track "
            "and agent, or a folder: TRACK-AGENT.mp4 for each (with --compare, every cell).",
        ),
    ] = None,
    video_width: Annotated[
        int | None,
        typer.Option(
            min=16, metavar="PX", show_default="the render's, 640", help="Scale the video down."
        ),
    ] = None,
    video_clip: Annotated[
        str | None,
        typer.Option(
            metavar="START:END",
            show_default="the whole race",
            help="Keep only these seconds of the video, e.g. 20:30 (a short README loop).",
        ),
    ] = None,
    as_json: AsJson = False,
    threads: Threads = None,
):
    """Race agents N times per track: mean race time over finished races and DNFs."""
    tracks = parse_tracks(track)
    with user_errors():
        if agent not in RACE_AGENTS:
            raise ValueError(f"unknown agent {agent!r}: choose one of {', '.join(RACE_AGENTS)}")
        if compare and checkpoint is not None:
            raise ValueError("--compare races the shipped models; drop --checkpoint "
                             "(or race one agent)")  # fmt: skip
        agents = list(TABLE1_AGENTS) if compare else [agent]
        videos = video_files(video, video_width, video_clip, tracks, agents)
        from kartrl.evaluate.agents import drqn_checkpoint, make_race_agent  # lazy: CLI start-up
        from kartrl.evaluate.protocol import race as run_races  # lazy: CLI start-up
        from kartrl.machine import use_threads  # lazy: CLI start-up

        use_threads(1 if threads is None else threads)
        summaries, missing, young = [], {}, {}
        with RaceProgress.for_output(console, err_console, as_json) as bars:
            for name in tracks:
                for who in agents:
                    source = checkpoint
                    if who == "drqn" and not compare:
                        source, how = drqn_checkpoint(name, checkpoint)
                        if checkpoint is None:
                            bars.note(f"[dim]drqn on {name}: {source} ({how})[/]")
                    try:
                        driver = make_race_agent(who, name, source)
                    except KartrlError as exc:
                        if not compare:
                            raise
                        missing[(name, who)] = str(exc)  # a Table 1 cell without a model
                        continue
                    series = bars.series(name, who, episodes)
                    summaries.append(run_races(driver, name, episodes=episodes, seed=seed,
                                               video=videos.get((name, who)),
                                               on_race=series.on_race,
                                               on_step=series.on_step))  # fmt: skip
                    ckpt = getattr(driver, "checkpoint", None)
                    if ckpt is not None and ckpt.step < YOUNG and summaries[-1].dnf:
                        young[ckpt.path] = ckpt.step
    if as_json:
        rows = [s.to_dict() for s in summaries]
        rows += [{"track": t, "agent": a, "error": e} for (t, a), e in missing.items()]
        sys.stdout.write(json.dumps(rows, indent=2) + "\n")
        return
    if compare:
        console.print(table1(summaries, tracks, episodes))
        for (t, a), e in missing.items():
            console.print(f"[dim]{t} · {a}: {e}[/]", highlight=False)
    else:
        console.print(race_table(summaries, episodes))
    for path, step in young.items():
        console.print(
            f"note: {path} has trained {step:,} env steps, too few to drive yet: the default "
            "preset's farm DRQNs first finished a race after 306k to 440k steps "
            "(docs/training.md)",
            highlight=False,
        )
    for (name, who), spec in videos.items():
        if any(s.track == name and s.agent == who for s in summaries):
            say(f"video of the first race of {who} on {name}: {spec.path}")


def race_table(summaries, episodes: int) -> Table:
    """One row per track and agent."""
    table = Table(title=f"{episodes} race(s) per track · mean race time over finished races")
    for col in ("Track", "Agent", "Mean time (s)", "Best (s)", "Finished", "DNF"):
        table.add_column(col, justify="left" if col in ("Track", "Agent") else "right")
    for s in summaries:
        times = s.finished_times
        table.add_row(s.track, s.agent, fmt_time(s.mean_time),
                      fmt_time(min(times) if times else None),
                      f"{len(times)}/{len(s.races)}", str(s.dnf))  # fmt: skip
    return table


def table1(summaries, tracks: list[str], episodes: int) -> Table:
    """Tracks as rows, agents as columns, like the paper's Table 1."""
    cells = {(s.track, s.agent): s for s in summaries}
    table = Table(title=f"Race time (s), mean over finished races of {episodes}; DNFs counted")
    table.add_column("Track")
    for who in TABLE1_AGENTS:
        table.add_column(TABLE1_AGENTS[who], justify="right")
    for t in tracks:
        row = [t]
        for who in TABLE1_AGENTS:
            s = cells.get((t, who))
            if s is None:
                row.append("no model")
                continue
            text = fmt_time(s.mean_time)
            row.append(text + (f", {s.dnf} DNF" if s.dnf else ""))
        table.add_row(*row)
    return table


def eval_command(
    checkpoint: Annotated[
        str | None,
        typer.Option(
            metavar="CHECKPOINT",
            show_default="the shipped model of the track",
            help="Checkpoint file, run folder (its latest checkpoint) or latest-run.",
        ),
    ] = None,
    track: Annotated[
        str | None,
        typer.Option(metavar="TRACK", show_default="the one it trained on", help="Track to drive."),
    ] = None,
    episodes: Annotated[int, typer.Option(min=1, metavar="N", help="Episodes to run.")] = 10,
    epsilon: Annotated[
        float,
        typer.Option(
            min=0.0, max=1.0, metavar="EPS", help="Exploration during evaluation (paper: 0)."
        ),
    ] = 0.0,
    seed: Annotated[
        int, typer.Option(min=0, metavar="N", help="Episode i starts from seed + i.")
    ] = 0,
    as_json: AsJson = False,
    threads: Threads = None,
):
    """Evaluate a DRQN checkpoint: reward, landmarks, laps, finish rate and race time."""
    if track is not None:
        parse_tracks(track)
    with user_errors():
        from kartrl.evaluate.agents import drqn_checkpoint  # lazy: CLI start-up
        from kartrl.evaluate.evaluation import evaluate  # lazy: CLI start-up
        from kartrl.machine import use_threads  # lazy: CLI start-up

        use_threads(1 if threads is None else threads)
        source, _ = drqn_checkpoint(track or "farm", checkpoint, newest_run_first=False)
        where = track or ("farm" if checkpoint is None else Path(source).name)
        with RaceProgress.for_output(console, err_console, as_json) as bars:
            series = bars.series(where, "drqn", episodes)
            result = evaluate(source, track=track, episodes=episodes, epsilon=epsilon, seed=seed,
                              on_race=series.on_race, on_step=series.on_step)  # fmt: skip
    if as_json:
        sys.stdout.write(json.dumps(result.to_dict(), indent=2) + "\n")
        return
    d = result.to_dict()
    table = Table(title=f"{Path(result.checkpoint).name} (step {result.step:,}) on {result.track}, "
                        f"{episodes} episodes at ε = {epsilon:g}")  # fmt: skip
    table.add_column("", style="bold")
    table.add_column("mean", justify="right")
    table.add_column("spread", justify="right")
    table.add_row("reward", f"{d['reward_mean']:.2f}", f"± {d['reward_std']:.2f}")
    table.add_row("landmarks", "—" if d["landmarks_mean"] is None else f"{d['landmarks_mean']:.1f}",
                  "")  # fmt: skip
    table.add_row("laps", "—" if d["laps_mean"] is None else f"{d['laps_mean']:.2f}", "")
    table.add_row("finished", f"{100 * d['finish_rate']:.0f} %", f"{d['dnf']} DNF")
    table.add_row(
        "race time (s)",
        fmt_time(d["race_time_mean"]),
        "" if d["race_time_std"] is None else f"± {d['race_time_std']:.2f}",
    )
    console.print(table)
    if result.run:
        console.print(f"stored in {result.run}/run.h5 (evaluations)")
