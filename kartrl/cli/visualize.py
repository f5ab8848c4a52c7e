"""``kartrl visualize``: deconvolution pictures, training curves and race streams."""

from __future__ import annotations

from typing import Annotated

import typer

from kartrl.cli.common import Threads, console, fail, parse_tracks, say, user_errors


def visualize(
    checkpoint: Annotated[
        str | None,
        typer.Option(
            metavar="CHECKPOINT",
            show_default="the shipped farm model models/drqn-farm.h5",
            help="Checkpoint file, run folder (its latest) or latest-run.",
        ),
    ] = None,
    layer: Annotated[
        str, typer.Option(metavar="LAYER", help="conv1, conv2, conv3, conv4, a comma list, or all.")
    ] = "conv4",
    track: Annotated[
        str | None,
        typer.Option(
            metavar="TRACK", show_default="the one the model learned", help="Track to drive."
        ),
    ] = None,
    frames: Annotated[
        int, typer.Option(metavar="N", help="Frames to analyse, spread over the drive.")
    ] = 6,
    top: Annotated[int, typer.Option(metavar="N", help="Channels deconvolved per frame.")] = 4,
    distinct: Annotated[
        float,
        typer.Option(
            metavar="R",
            help="Pass over a channel whose picture correlates above R (0 < R <= 1) with one "
            "already shown (1: the N strongest channels, alike or not).",
        ),
    ] = 0.75,  # kartrl.visualize.channels.DISTINCT (not imported: CLI start-up)
    out: Annotated[
        str, typer.Option(metavar="DIR", help="Output folder (PNGs and index.html).")
    ] = ("visualize-out"),
    run: Annotated[
        list[str] | None,
        typer.Option(
            "--run",
            metavar="RUN",
            help="Run folder to draw training curves of (repeat to overlay runs); without "
            "--checkpoint, only curves (and --streams) are drawn.",
        ),
    ] = None,
    streams: Annotated[
        bool, typer.Option("--streams", metavar="", help="Plot A, V and Q over one greedy race.")
    ] = False,
    driver: Annotated[
        str,
        typer.Option(
            metavar="NAME", help="Who drives for the frames: policy (greedy, ε=0) or expert."
        ),
    ] = "policy",
    steps: Annotated[
        int, typer.Option(metavar="N", help="Agent steps driven to pick frames from.")
    ] = 300,
    seed: Annotated[
        int, typer.Option(min=0, metavar="N", help="Seed of the drive and the race.")
    ] = 0,
    threads: Threads = None,
):
    """Pictures of what the network sees: feature maps, deconvolution, curves, race streams."""
    if track is not None and len(parse_tracks(track)) != 1:
        raise fail(f"--track takes one track, got {track!r}")
    with user_errors():
        from kartrl.evaluate.agents import LATEST_RUN, drqn_checkpoint  # lazy: CLI start-up
        from kartrl.machine import use_threads  # lazy: CLI start-up
        from kartrl.visualize import make_report  # lazy: CLI start-up

        use_threads(1 if threads is None else threads)
        if checkpoint == LATEST_RUN:
            checkpoint = drqn_checkpoint(track or "farm", checkpoint)[0]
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
                distinct=distinct,
            )
    for note in result.notes:
        console.print(f"  {note}", highlight=False)
    pngs = sum(1 for f in result.files if f.suffix == ".png")
    say(f"wrote {pngs} picture(s) to {result.out}; open {result.index}")
