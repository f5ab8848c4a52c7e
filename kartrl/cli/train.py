"""``kartrl train``: the DRQN (or the supervised baseline) in a run folder, with a live panel."""

from __future__ import annotations

import os
import signal
import threading
import time
from typing import Annotated

import typer

from kartrl.cli.common import (
    Preset,
    Threads,
    Track,
    console,
    fail,
    parse_tracks,
    say,
    user_errors,
)
from kartrl.envs.registry import ENV_KINDS, env_kind

ENV_HELP = ", ".join(f"{k.usage} ({k.summary})" for k in ENV_KINDS.values())


def train(
    track: Track = None,
    preset: Preset = None,
    steps: Annotated[
        int | None,
        typer.Option(
            min=1, metavar="N", show_default="the preset's", help="Total env steps of the run."
        ),
    ] = None,
    seed: Annotated[
        int | None,
        typer.Option(
            min=0, metavar="N", show_default="0", help="Seed for torch, numpy and the env."
        ),
    ] = None,
    run_dir: Annotated[
        str | None,
        typer.Option(
            metavar="DIR", show_default="runs/<track>-<preset>-<time>", help="Run folder."
        ),
    ] = None,
    device: Annotated[
        str | None,
        typer.Option(metavar="DEVICE", show_default="auto", help="cpu, cuda or auto."),
    ] = None,
    checkpoint_every: Annotated[
        int | None,
        typer.Option(
            min=0,
            metavar="N",
            show_default="the preset's",
            help="Env steps between checkpoints + replay snapshots (0: at the end).",
        ),
    ] = None,
    overrides: Annotated[
        list[str] | None,
        typer.Option(
            "--set",
            metavar="KEY=VALUE",
            help="Override any config field: --set learner.lr=1e-3 (repeat).",
        ),
    ] = None,
    resume: Annotated[
        str | None,
        typer.Option(
            metavar="RUN", help="Continue the run in this folder exactly where it stopped."
        ),
    ] = None,
    env: Annotated[
        str | None, typer.Option(metavar="KIND", show_default="kart", help=ENV_HELP + ".")
    ] = None,
    env_kwargs: Annotated[
        str | None,
        typer.Option(
            metavar="ARGS", help="Extra env arguments: JSON object or key=value,... (e.g. laps=1)."
        ),
    ] = None,
    algo: Annotated[
        str,
        typer.Option(
            metavar="NAME",
            help="drqn (the paper's RL agent) or supervised (NeuralKart-style + DAgger).",
        ),
    ] = "drqn",
    init_from: Annotated[
        str | None,
        typer.Option(
            metavar="CHECKPOINT",
            help="Start from this checkpoint's network (a file, a run folder, or "
            "RUN/checkpoints/best); replay, optimiser and epsilon start fresh.",
        ),
    ] = None,
    threads: Threads = None,
    envs: Annotated[
        int | None,
        typer.Option(
            min=1,
            metavar="N",
            show_default="1",
            help="Envs each actor steps together, one batched forward for all.",
        ),
    ] = None,
    actors: Annotated[
        int | None,
        typer.Option(
            min=0,
            metavar="K",
            show_default="0: act in the learner's process",
            help="Actor processes on Ray, each with --envs envs (the ray extra).",
        ),
    ] = None,
    address: Annotated[
        str | None,
        typer.Option(
            metavar="ADDRESS",
            show_default="a local Ray, or RAY_ADDRESS",
            help="Join this Ray cluster (ray://host:10001 or host:6379) for --actors.",
        ),
    ] = None,
    tensorboard: Annotated[
        bool | None,
        typer.Option(
            "--tensorboard/--no-tensorboard",
            metavar="",
            show_default="on when the tensorboard extra is installed",
            help="Write TensorBoard scalars to RUN/tb/ as it trains.",
        ),
    ] = None,
):
    """Train the paper's DRQN from pixels; Ctrl-C saves a checkpoint and stops cleanly."""
    if address is not None:
        os.environ["RAY_ADDRESS"] = address  # ray.init() reads it
    if algo == "supervised":
        given = (steps, device, checkpoint_every, resume, env, env_kwargs, init_from, envs, actors,
                 tensorboard)  # fmt: skip
        if any(v is not None for v in given):
            raise fail("--algo supervised takes --track, --preset, --seed, --run-dir and --set")
        return _train_supervised(track or "farm", preset or "cpu", seed, run_dir, overrides)
    if algo != "drqn":
        raise fail(f"unknown algo {algo!r}: choose drqn or supervised")

    with user_errors():
        from kartrl.runs.tensorboard import check_tensorboard  # lazy: CLI start-up
        from kartrl.train.start import new_run, resume_run  # lazy: CLI start-up

        tensorboard = check_tensorboard(tensorboard)

        if resume is not None:
            given = (track, preset, seed, run_dir, env, env_kwargs, init_from, envs, actors)
            if any(v is not None for v in given) or overrides:
                raise fail(
                    "--resume continues a run with its own config: only --steps, "
                    "--checkpoint-every, --device and --threads can be given with it"
                )
            start = resume_run(resume, steps=steps, checkpoint_every=checkpoint_every,
                               device=device, threads=threads)  # fmt: skip
            if start is None:
                console.print(f"{resume} already ran all its steps: nothing to do "
                              "(give more with --steps)")  # fmt: skip
                return
        else:
            if (env or "kart") == "kart":
                parse_tracks(track or "farm")
            start = new_run(preset=preset, track=track or "farm",
                            env=env or "kart", env_kwargs=env_kwargs, seed=seed or 0,
                            overrides=overrides or [], init_from=init_from, run_dir=run_dir,
                            steps=steps,
                            checkpoint_every=checkpoint_every, device=device,
                            threads=threads, envs=envs, actors=actors)  # fmt: skip
        result = _train_in_terminal(start, tensorboard)
    folder, store = start.folder, start.store
    how = "stopped by Ctrl-C" if result.stopped else "done"
    console.print(
        f"{how}: {result.steps:,} steps, {result.episodes:,} episodes, "
        f"{result.updates:,} updates; checkpoint {result.checkpoint}"
    )
    if result.stopped:
        say(f"continue it: kartrl train --resume {folder}")
    best = store.best_checkpoint()
    target = f"{folder}/checkpoints/best" if best is not None else str(folder)
    if best is not None and best in store.checkpoints():
        console.print(f"best by its greedy evaluations: {best.name}")
    elif best is not None:  # run.end_average: the mean of the last checkpoints
        console.print(f"the run's model: {best.name}, the mean of its last checkpoints "
                      f"(run.end_average={start.cfg.run.end_average})")  # fmt: skip
    if env_kind(start.cfg.env.kind).tracks:
        say(f"race it: kartrl race --track {start.cfg.env.track} --checkpoint {target}")
    else:
        say(f"evaluate it: kartrl eval --checkpoint {target}")
    if tensorboard:
        say(f"watch it: tensorboard --logdir {folder.parent}  (scalars in {folder}/tb)")


def _train_supervised(track, preset, seed, run_dir, overrides) -> None:
    """The supervised baseline: expert data, DAgger rounds, the best round kept."""
    parse_tracks(track)
    with user_errors():
        from kartrl.baselines.supervised.config import (  # lazy: CLI start-up
            build_supervised_config,
        )
        from kartrl.baselines.supervised.dagger import train_supervised  # lazy: CLI start-up
        from kartrl.console import MessageLog  # lazy: CLI start-up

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
    say(f"race it: kartrl race --agent supervised --track {track} --checkpoint {result.model_path}")


def _train_in_terminal(start, tensorboard: bool = False):
    """Run training with the live panel (and, with ``tensorboard``, TensorBoard scalars in
    RUN/tb/); the first Ctrl-C (or SIGTERM, as a batch scheduler sends) asks the loop to save
    and stop, a second stops at once."""
    from kartrl.console import LivePanel  # lazy: CLI start-up
    from kartrl.envs.factory import make_env_factory  # lazy: CLI start-up
    from kartrl.progress import Fanout  # lazy: CLI start-up
    from kartrl.runs.tensorboard import TensorBoardWriter  # lazy: CLI start-up
    from kartrl.train import train as run_training  # lazy: CLI start-up
    from kartrl.train.start import run_label  # lazy: CLI start-up

    stop = threading.Event()

    def on_sigint(signum, frame):
        if stop.is_set():  # a second Ctrl-C: stop at once
            raise KeyboardInterrupt
        stop.set()

    cfg = start.cfg
    previous = {sig: signal.signal(sig, on_sigint) for sig in (signal.SIGINT, signal.SIGTERM)}
    title = f"kartrl train · {run_label(cfg)} · {cfg.preset} · {start.folder}"
    progress, writer = LivePanel(console, title), None
    try:
        if tensorboard:
            resumed_at = start.point.step if start.point is not None else None
            writer = TensorBoardWriter(start.folder / "tb", resumed_at=resumed_at)
            progress = Fanout(progress, writer)
        return run_training(cfg, make_env_factory(cfg), progress=progress, run=start.store,
                            stop=stop, resume=start.resume)  # fmt: skip
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        if writer is not None:
            writer.finish()  # a no-op after the loop's own finish
        start.close()
