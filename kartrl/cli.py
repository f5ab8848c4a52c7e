"""The ``kartrl`` command line: parses options, builds a config, calls the core.

Heavy libraries (torch, the simulator) are imported inside the commands so ``kartrl --help``
answers at once. Bad input is reported as one line on stderr with exit code 2.
"""

from __future__ import annotations

import json
import sys
from contextlib import contextmanager, nullcontext
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table

from kartrl.envs import TRACKS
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

RACE_AGENTS = ("expert", "drqn", "supervised", "straight", "random")
TABLE1_AGENTS = {"drqn": "DRQN (kartrl)", "supervised": "Supervised", "expert": "Expert"}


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
        str | None,
        typer.Option(help="farm, raceway, mountain or a track .json file. [default: farm]"),
    ] = None,
    preset: Annotated[
        str | None, typer.Option(help="paper (GPU), cpu or tiny. [default: cpu]")
    ] = None,
    steps: Annotated[
        int | None,
        typer.Option(min=1, help="Total env steps of the run (default: the preset's)."),
    ] = None,
    seed: Annotated[
        int | None, typer.Option(help="Seed for torch, numpy and the env. [default: 0]")
    ] = None,
    run_dir: Annotated[
        str | None, typer.Option(help="Run folder (default: runs/<track>-<preset>-<time>).")
    ] = None,
    device: Annotated[str | None, typer.Option(help="cpu, cuda or auto. [default: auto]")] = None,
    checkpoint_every: Annotated[
        int | None,
        typer.Option(
            min=0, help="Env steps between checkpoints + replay snapshots (0: at the end)."
        ),
    ] = None,
    overrides: Annotated[
        list[str] | None,
        typer.Option("--set", help="Override any config field: --set train.lr=1e-3 (repeat)."),
    ] = None,
    resume: Annotated[
        str | None,
        typer.Option(help="Continue the run in this folder exactly where it stopped."),
    ] = None,
    env: Annotated[
        str | None,
        typer.Option(help="kart (built-in, default), mk64, carracing or gym:<id>."),
    ] = None,
    env_kwargs: Annotated[
        str | None,
        typer.Option(help="Extra env arguments: JSON object or key=value,... (e.g. laps=1)."),
    ] = None,
    algo: Annotated[
        str,
        typer.Option(help="drqn (the paper's RL agent) or supervised (NeuralKart-style + DAgger)."),
    ] = "drqn",
    init_from: Annotated[
        str | None,
        typer.Option(
            help="Start from this checkpoint's network (a file, a run folder, or "
            "RUN/checkpoints/best); replay, optimiser and epsilon start fresh."
        ),
    ] = None,
):
    """Train the paper's DRQN from pixels; Ctrl-C saves a checkpoint and stops cleanly."""
    import time

    if algo == "supervised":
        given = (steps, device, checkpoint_every, resume, env, env_kwargs, init_from)
        if any(v is not None for v in given):
            raise fail("--algo supervised takes --track, --preset, --seed, --run-dir and --set")
        return _train_supervised(track or "farm", preset or "cpu", seed, run_dir, overrides)
    if algo != "drqn":
        raise fail(f"unknown algo {algo!r}: choose drqn or supervised")

    with user_errors():
        from kartrl.config import apply_overrides, build_config
        from kartrl.runs import RunStore, resolve_checkpoint
        from kartrl.train import make_env_factory
        from kartrl.train.learner import resolve_device
        from kartrl.train.loop import load_warm_start

        changes = []
        if steps is not None:
            changes.append(f"train.total_steps={steps}")
        if checkpoint_every is not None:
            changes.append(f"train.checkpoint_every={checkpoint_every}")
        if device is not None:
            changes.append(f"train.device={device}")
        if resume is not None:
            given = (track, preset, seed, run_dir, env, env_kwargs, init_from)
            if any(v is not None for v in given) or overrides:
                raise fail(
                    "--resume continues a run with its own config: only --steps, "
                    "--checkpoint-every and --device can be given with it"
                )
            store = RunStore.open(resume)
            cfg = apply_overrides(store.config, changes)
            resolve_device(cfg.train.device)
            store.resume_point()  # fail now, not after building the learner
            if cfg != store.config:
                store.update_config(cfg)
            folder = resume
        else:
            from kartrl.envs.adapters import parse_env_kwargs

            track, preset, env = track or "farm", preset or "cpu", env or "kart"
            if env == "kart":
                parse_tracks(track)
            elif not (env in ("mk64", "carracing") or env.startswith("gym:")):
                raise fail(f"unknown env {env!r}: choose kart, mk64, carracing or gym:<id>")
            sets = [*(overrides or []), f"env.track={track}", f"train.seed={seed or 0}",
                    f"env.kind={env}", *changes]  # fmt: skip
            if env_kwargs:
                parse_env_kwargs(env_kwargs)
                sets.append(f"env.kwargs={env_kwargs}")
            if init_from is not None:  # record the file itself, not a pointer that moves on
                sets.append(f"train.init_from={resolve_checkpoint(init_from)}")
            cfg = build_config(preset, sets)
            probe = make_env_factory(cfg)()  # a missing adapter or bad kwargs fail here, not later
            n_actions = getattr(probe.action_space, "n", None)
            probe.close()
            if cfg.train.init_from and n_actions is not None:
                load_warm_start(cfg, int(n_actions))  # so does a checkpoint that does not fit
            resolve_device(cfg.train.device)  # fail before creating a run folder
            name = track if env == "kart" else env.replace(":", "-").replace("/", "-")
            folder = run_dir or f"runs/{name}-{preset}-{time.strftime('%Y%m%d-%H%M%S')}"
            store = RunStore.create(folder, cfg)
        result = _train_in_terminal(cfg, store, resume=resume is not None, folder=folder)
    how = "stopped by Ctrl-C" if result.stopped else "done"
    console.print(
        f"{how}: {result.steps:,} steps, {result.episodes:,} episodes, "
        f"{result.updates:,} updates; checkpoint {result.checkpoint}"
    )
    if result.stopped:
        console.print(f"continue it: kartrl train --resume {folder}")
    best = store.best_checkpoint()
    target = f"{folder}/checkpoints/best" if best is not None else folder
    if best is not None:
        console.print(f"best by its greedy evaluations: {best.name}")
    console.print(
        f"race it: kartrl race --agent drqn --track {cfg.env.track} --checkpoint {target}"
    )


def _train_supervised(track, preset, seed, run_dir, overrides) -> None:
    """The supervised baseline: expert data, DAgger rounds, the best round kept."""
    import threading
    import time

    parse_tracks(track)
    with user_errors():
        from kartrl.baselines.supervised import train_supervised
        from kartrl.baselines.supervised_config import build_supervised_config
        from kartrl.console import MessageLog

        sets = [*(overrides or []), f"env.track={track}"]
        if seed is not None:
            sets.append(f"train.seed={seed}")
        cfg = build_supervised_config(preset, sets)
        folder = run_dir or f"runs/supervised-{track}-{time.strftime('%Y%m%d-%H%M%S')}"
        stop = threading.Event()
        log = MessageLog(console, f"kartrl train --algo supervised · {track} · {folder}")
        result = train_supervised(cfg, folder, progress=log, stop=stop)
    if result.model_path is None:
        console.print("no round finished a race: no model kept")
        return
    console.print(f"model {result.model_path} (round {result.selected_round})")
    console.print(f"race it: kartrl race --agent supervised --track {track} "
                  f"--checkpoint {result.model_path}")  # fmt: skip


def _train_in_terminal(cfg, store, resume: bool, folder: str):
    """Run training with the live panel; the first Ctrl-C asks the loop to save and stop."""
    import signal
    import threading

    from kartrl.console import LivePanel
    from kartrl.train import make_env_factory
    from kartrl.train import train as run_training

    stop = threading.Event()

    def on_sigint(signum, frame):
        if stop.is_set():  # a second Ctrl-C: stop at once
            raise KeyboardInterrupt
        stop.set()

    previous = signal.signal(signal.SIGINT, on_sigint)
    title = f"kartrl train · {cfg.env.track} · {cfg.preset} · {folder}"
    try:
        return run_training(cfg, make_env_factory(cfg), progress=LivePanel(console, title),
                            run=store, stop=stop, resume=resume)  # fmt: skip
    finally:
        signal.signal(signal.SIGINT, previous)
        store.close()


@app.command()
def race(
    track: Annotated[
        str, typer.Option(help="farm, raceway, mountain, all, or a comma list.")
    ] = "farm",
    agent: Annotated[
        str,
        typer.Option(
            help="Who drives: expert, drqn, supervised (shipped models unless --checkpoint), "
            "straight or random."
        ),
    ] = "expert",
    checkpoint: Annotated[
        str | None,
        typer.Option(help="A drqn checkpoint file or run folder, or a supervised model file."),
    ] = None,
    compare: Annotated[
        bool,
        typer.Option(help="The paper's Table 1: drqn, supervised and expert side by side."),
    ] = False,
    episodes: Annotated[int, typer.Option(min=1, help="Races per track (the paper: 10).")] = 10,
    seed: Annotated[int, typer.Option(help="Race i starts from seed + i.")] = 0,
    video: Annotated[
        str | None, typer.Option(help="Record the first race of the first track as mp4.")
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON instead of a table.")] = False,
):
    """Race agents N times per track: mean race time over finished races and DNFs."""
    tracks = parse_tracks(track)
    if checkpoint is not None and agent == "expert":
        agent = "drqn"
    if agent not in RACE_AGENTS:
        raise fail(f"unknown agent {agent!r}: choose one of {', '.join(RACE_AGENTS)}")
    if compare and checkpoint is not None:
        raise fail("--compare races the shipped models; drop --checkpoint (or race one agent)")
    agents = list(TABLE1_AGENTS) if compare else [agent]
    from kartrl.evaluate.race import make_race_agent
    from kartrl.evaluate.race import race as run_races

    summaries, missing = [], {}
    with user_errors():
        for i, name in enumerate(tracks):
            for who in agents:
                try:
                    driver = make_race_agent(who, name, checkpoint)
                except KartrlError as exc:
                    if not compare:
                        raise
                    missing[(name, who)] = str(exc)  # a Table 1 cell without a model
                    continue
                status = f"racing {who} on {name}…"
                with console.status(status, spinner="dots") if not as_json else nullcontext():
                    first = i == 0 and who == agents[0]
                    summaries.append(run_races(driver, name, episodes=episodes, seed=seed,
                                               video=video if first else None))  # fmt: skip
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
    if video:
        console.print(f"video of the first race: {video}")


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


@app.command("eval")
def eval_command(
    checkpoint: Annotated[
        str | None, typer.Option(help="Checkpoint file or run folder (its latest checkpoint).")
    ] = None,
    track: Annotated[
        str | None, typer.Option(help="Track to drive (default: the one it trained on).")
    ] = None,
    episodes: Annotated[int, typer.Option(min=1, help="Episodes to run.")] = 10,
    epsilon: Annotated[float, typer.Option(help="Exploration during evaluation (paper: 0).")] = 0.0,
    seed: Annotated[int, typer.Option(help="Episode i starts from seed + i.")] = 0,
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON instead of a table.")] = False,
):
    """Evaluate a DRQN checkpoint: reward, landmarks, laps, finish rate and race time."""
    if track is not None:
        parse_tracks(track)
    with user_errors():
        from kartrl.evaluate.evaluation import evaluate
        from kartrl.shipped import shipped_model

        if checkpoint is None:
            checkpoint = str(shipped_model("drqn", track or "farm"))
        result = evaluate(checkpoint, track=track, episodes=episodes, epsilon=epsilon, seed=seed)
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
    table.add_row("landmarks", f"{d['landmarks_mean']:.1f}", "")
    table.add_row("laps", f"{d['laps_mean']:.2f}", "")
    table.add_row("finished", f"{100 * d['finish_rate']:.0f} %", f"{d['dnf']} DNF")
    table.add_row(
        "race time (s)",
        fmt_time(d["race_time_mean"]),
        "" if d["race_time_std"] is None else f"± {d['race_time_std']:.2f}",
    )
    console.print(table)
    if result.run:
        console.print(f"stored in {result.run}/run.h5 (evaluations)")


runs_app = typer.Typer(help="List and inspect run folders.", no_args_is_help=True)
app.add_typer(runs_app, name="runs")


@runs_app.command("list")
def runs_list(
    folder: Annotated[str, typer.Argument(help="Folder holding run folders.")] = "runs",
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON instead of a table.")] = False,
):
    """One line per run: steps, episodes, best reward, finish rate, last checkpoint."""
    with user_errors():
        from kartrl.runs import RunError
        from kartrl.runs.summary import find_runs, summarize_run

        rows, skipped = [], []
        for path in find_runs(folder):
            try:
                rows.append(summarize_run(path))
            except RunError as exc:  # another kind of run, or a damaged one: say so, go on
                skipped.append(str(exc))
    if as_json:
        for row in rows:
            row.pop("config")
        sys.stdout.write(json.dumps(rows, indent=2) + "\n")
        return
    table = Table(title=f"runs in {folder}")
    for col in ("Run", "Track", "Preset", "Steps", "Episodes", "Best reward",
                "Finished", "Checkpoint"):  # fmt: skip
        table.add_column(col, justify="left" if col in ("Run", "Track", "Preset") else "right")
    for r in rows:
        rate = r["finish_rate_recent"]
        table.add_row(
            Path(r["run"]).name, r["track"], r["preset"], f"{r['steps']:,}/{r['total_steps']:,}",
            f"{r['episodes']:,}", fmt_time(r["best_reward"]),
            "—" if rate is None else f"{100 * rate:.0f} %", r["latest_checkpoint"] or "—",
        )  # fmt: skip
    console.print(table)
    for note in skipped:
        console.print(f"[dim]skipped: {note}[/]", highlight=False)


@runs_app.command("show")
def runs_show(
    run: Annotated[str, typer.Argument(help="A run folder.")],
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON.")] = False,
):
    """Everything about one run: progress, results, checkpoints and the full config."""
    with user_errors():
        from kartrl.runs.summary import summarize_run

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


@app.command()
def visualize(
    checkpoint: Annotated[
        str | None,
        typer.Option(
            help="Checkpoint file or run folder (its latest); default: the shipped farm model "
            "models/drqn-farm.h5."
        ),
    ] = None,
    layer: Annotated[
        str, typer.Option(help="conv1, conv2, conv3, conv4, a comma list, or all.")
    ] = "conv4",
    track: Annotated[
        str | None, typer.Option(help="Track to drive (default: the one the model learned).")
    ] = None,
    frames: Annotated[int, typer.Option(help="Frames to analyse, spread over the drive.")] = 6,
    top: Annotated[int, typer.Option(help="Strongest channels deconvolved per frame.")] = 4,
    out: Annotated[str, typer.Option(help="Output folder (PNGs and index.html).")] = (
        "visualize-out"
    ),
    run: Annotated[
        list[str] | None,
        typer.Option(
            "--run",
            help="Run folder to draw training curves of (repeat to overlay runs); without "
            "--checkpoint, only curves (and --streams) are drawn.",
        ),
    ] = None,
    streams: Annotated[
        bool, typer.Option("--streams", help="Plot A, V and Q over one greedy race.")
    ] = False,
    driver: Annotated[
        str, typer.Option(help="Who drives for the frames: policy (greedy, ε=0) or expert.")
    ] = "policy",
    steps: Annotated[int, typer.Option(help="Agent steps driven to pick frames from.")] = 300,
    seed: Annotated[int, typer.Option(help="Seed of the drive and the race.")] = 0,
):
    """Pictures of what the network sees: feature maps, deconvolution, curves, race streams."""
    if track is not None and len(parse_tracks(track)) != 1:
        raise fail(f"--track takes one track, got {track!r}")
    with user_errors():
        from kartrl.visualize import make_report

        with console.status("making pictures…", spinner="dots"):
            result = make_report(
                checkpoint=checkpoint,
                layers=layer,
                track=track,
                frames=frames,
                top=top,
                out=out,
                runs=list(run or []),
                streams=streams,
                driver=driver,
                steps=steps,
                seed=seed,
            )
    for note in result.notes:
        console.print(f"  {note}", highlight=False)
    pngs = sum(1 for f in result.files if f.suffix == ".png")
    console.print(
        f"wrote {pngs} picture(s) to {result.out}; open {result.index}",
        highlight=False,
        soft_wrap=True,
    )


@runs_app.command("export")
def runs_export(
    run: Annotated[str, typer.Argument(help="A run folder.")],
    out: Annotated[str, typer.Option(help="Model file to write, e.g. models/drqn-farm.h5.")],
    checkpoint: Annotated[
        str | None,
        typer.Option(
            help="Which checkpoint file (default: the run's latest; RUN/checkpoints/best for the "
            "best evaluated one)."
        ),
    ] = None,
    races: Annotated[
        int, typer.Option(min=0, help="Race it this many times and keep the result in the log.")
    ] = 10,
):
    """Ship a run's model: checkpoint, run tables and a JSON log (with a race result)."""
    with user_errors():
        from kartrl.evaluate.evaluation import evaluate
        from kartrl.runs.summary import export_model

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


def main() -> None:  # pragma: no cover - console entry point
    app()


if __name__ == "__main__":  # pragma: no cover
    main()
