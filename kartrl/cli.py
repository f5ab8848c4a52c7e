"""The ``kartrl`` command line: parses options, builds a config, calls the core.

Heavy libraries (torch, the simulator) are imported inside the commands so ``kartrl --help``
answers at once. Bad input is reported as one line on stderr with exit code 2.
"""

from __future__ import annotations

import json
import sys
from contextlib import contextmanager
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table

from kartrl.errors import KartrlError

app = typer.Typer(
    name="kartrl",
    help="Deep recurrent Q-learning for kart racing from raw pixels.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
console = Console()
err_console = Console(stderr=True)

TRACKS = ("farm", "raceway", "mountain")
SCRIPTED_AGENTS = ("expert", "straight", "random")
LEARNED_AGENTS = ("drqn",)


def fail(message: str) -> typer.Exit:
    """Print one error line and return the exit to raise (code 2)."""
    err_console.print(f"[bold red]error:[/] {message}", highlight=False, soft_wrap=True)
    return typer.Exit(code=2)


@contextmanager
def user_errors():
    """Turn the errors a user can cause into one line and exit code 2."""
    try:
        yield
    except (KartrlError, ValueError) as exc:
        raise fail(str(exc)) from None


def parse_tracks(track: str) -> list[str]:
    """``all`` or a comma-separated list of track names (or track JSON files)."""
    if track == "all":
        return list(TRACKS)
    names = [t.strip() for t in track.split(",") if t.strip()]
    for name in names:
        if name not in TRACKS and not name.endswith(".json"):
            raise fail(
                f"unknown track {name!r}: choose one of {', '.join(TRACKS)}, all, "
                "or a track .json file"
            )
    return names


def fmt_time(seconds: float | None) -> str:
    return "—" if seconds is None else f"{seconds:.2f}"


def _version(value: bool) -> None:
    if value:
        from kartrl import __version__

        console.print(f"kartrl {__version__}")
        raise typer.Exit()


@app.callback()
def main_options(
    version: Annotated[
        bool, typer.Option("--version", callback=_version, is_eager=True, help="Print the version.")
    ] = False,
):
    """Train and race a deep recurrent Q-network that drives a kart from the screen alone."""


@app.command()
def train(
    track: Annotated[
        str, typer.Option(help="farm, raceway, mountain or a track .json file.")
    ] = "farm",
    preset: Annotated[str, typer.Option(help="paper (GPU), cpu (default) or tiny.")] = "cpu",
    steps: Annotated[
        int | None, typer.Option(min=1, help="Env steps to train for (default: the preset's).")
    ] = None,
    seed: Annotated[int, typer.Option(help="Seed for torch, numpy and the env.")] = 0,
    run_dir: Annotated[
        str | None, typer.Option(help="Run folder (default: runs/<track>-<preset>-<time>).")
    ] = None,
    device: Annotated[str, typer.Option(help="cpu, cuda or auto.")] = "auto",
    checkpoint_every: Annotated[
        int | None, typer.Option(min=0, help="Env steps between checkpoints (0: at the end).")
    ] = None,
    overrides: Annotated[
        list[str] | None,
        typer.Option("--set", help="Override any config field: --set train.lr=1e-3 (repeat)."),
    ] = None,
):
    """Train the paper's DRQN from pixels; Ctrl-C saves a checkpoint and stops cleanly."""
    import signal
    import threading
    import time

    parse_tracks(track)
    sets = list(overrides or [])
    sets += [f"env.track={track}", f"train.seed={seed}", f"train.device={device}"]
    if steps is not None:
        sets.append(f"train.total_steps={steps}")
    if checkpoint_every is not None:
        sets.append(f"train.checkpoint_every={checkpoint_every}")
    with user_errors():
        from kartrl.config import build_config

        cfg = build_config(preset, sets)
        from kartrl.console import LivePanel
        from kartrl.runs import RunStore
        from kartrl.train import make_env_factory
        from kartrl.train import train as run_training
        from kartrl.train.learner import resolve_device

        resolve_device(cfg.train.device)  # fail before creating a run folder
        folder = run_dir or f"runs/{track}-{preset}-{time.strftime('%Y%m%d-%H%M%S')}"
        store = RunStore.create(folder, cfg)
        stop = threading.Event()

        def on_sigint(signum, frame):
            if stop.is_set():  # a second Ctrl-C: stop at once
                raise KeyboardInterrupt
            stop.set()

        previous = signal.signal(signal.SIGINT, on_sigint)
        panel = LivePanel(console, title=f"kartrl train · {track} · {preset} · {folder}")
        try:
            result = run_training(cfg, make_env_factory(cfg), progress=panel, run=store, stop=stop)
        finally:
            signal.signal(signal.SIGINT, previous)
            store.close()
    how = "stopped by Ctrl-C" if result.stopped else "done"
    console.print(
        f"{how}: {result.steps:,} steps, {result.episodes:,} episodes, "
        f"{result.updates:,} updates; checkpoint {result.checkpoint}"
    )
    console.print(f"race it: kartrl race --agent drqn --track {track} --checkpoint {folder}")


@app.command()
def race(
    track: Annotated[
        str, typer.Option(help="farm, raceway, mountain, all, or a comma list.")
    ] = "farm",
    agent: Annotated[
        str, typer.Option(help="Who drives: expert, drqn (a checkpoint), straight or random.")
    ] = "expert",
    checkpoint: Annotated[
        str | None, typer.Option(help="DRQN checkpoint file or run folder (its latest).")
    ] = None,
    episodes: Annotated[int, typer.Option(min=1, help="Races per track (the paper: 10).")] = 10,
    seed: Annotated[int, typer.Option(help="Race i starts from seed + i.")] = 0,
    video: Annotated[
        str | None, typer.Option(help="Record the first race of the first track as mp4.")
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON instead of a table.")] = False,
):
    """Race an agent N times per track: mean race time over finished races and DNFs."""
    tracks = parse_tracks(track)
    if checkpoint is not None and agent == "expert":
        agent = "drqn"
    if agent not in SCRIPTED_AGENTS + LEARNED_AGENTS:
        choices = ", ".join(SCRIPTED_AGENTS + LEARNED_AGENTS)
        raise fail(f"unknown agent {agent!r}: choose one of {choices}")
    if agent == "drqn" and checkpoint is None:
        raise fail("--agent drqn needs --checkpoint PATH (a checkpoint file or a run folder)")
    from kartrl.evaluate.race import drqn_agent, scripted_agent
    from kartrl.evaluate.race import race as run_races

    summaries = []
    with user_errors():
        for i, name in enumerate(tracks):
            driver = drqn_agent(checkpoint) if agent == "drqn" else scripted_agent(agent)
            with (
                console.status(f"racing {agent} on {name}…", spinner="dots")
                if not as_json
                else _nullcontext()
            ):
                summaries.append(
                    run_races(
                        driver, name, episodes=episodes, seed=seed, video=video if i == 0 else None
                    )
                )
    if as_json:
        sys.stdout.write(json.dumps([s.to_dict() for s in summaries], indent=2) + "\n")
        return
    table = Table(title=f"{episodes} race(s) per track · mean race time over finished races")
    for col, justify in (
        ("Track", "left"),
        ("Agent", "left"),
        ("Mean time (s)", "right"),
        ("Best (s)", "right"),
        ("Finished", "right"),
        ("DNF", "right"),
    ):
        table.add_column(col, justify=justify)
    for s in summaries:
        times = s.finished_times
        table.add_row(
            s.track,
            s.agent,
            fmt_time(s.mean_time),
            fmt_time(min(times) if times else None),
            f"{len(times)}/{len(s.races)}",
            str(s.dnf),
        )
    console.print(table)
    if video:
        console.print(f"video of the first race: {video}")


@contextmanager
def _nullcontext():
    yield


def main() -> None:  # pragma: no cover - console entry point
    app()


if __name__ == "__main__":  # pragma: no cover
    main()
