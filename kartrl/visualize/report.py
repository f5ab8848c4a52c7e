"""``kartrl visualize`` as one call: pictures, curves and streams in a folder with an index page.

:func:`make_report` checks its inputs first (layers, counts, runs, checkpoint), then writes into
``out``:

* ``curves.png`` — training curves of the ``runs`` (:mod:`kartrl.visualize.curves`);
* ``streams.png`` — A, V and Q over one greedy race (:mod:`kartrl.visualize.streams`);
* ``<layer>_sheet.png`` — the contact sheet of a layer, and ``<layer>_frameNN.png`` — one
  picture per frame (:mod:`kartrl.visualize.sheet`);
* ``index.html`` — all of them on one page with a line on how to read each.

The deconvolution pictures are made when a checkpoint is in play: ``checkpoint`` given, or no
``runs`` (then the shipped farm model is used). ``runs`` alone only draws curves.
"""

from __future__ import annotations

import html
import time
from dataclasses import dataclass, field
from pathlib import Path

from kartrl.envs import TRACKS
from kartrl.errors import KartrlError
from kartrl.runs import load_checkpoint
from kartrl.visualize.channels import DISTINCT
from kartrl.visualize.curves import plot_curves, read_run
from kartrl.visualize.deconv import BN_MODES, LAYERS, layer_index
from kartrl.visualize.frames import DRIVERS, drive, find_checkpoint, spread, with_track
from kartrl.visualize.sheet import analyse_layer, contact_sheet, layer_pictures
from kartrl.visualize.streams import plot_streams, record_streams

__all__ = ["VisualizeResult", "make_report", "parse_layers"]


def parse_layers(spec: str) -> list[str]:
    """``conv1`` .. ``conv4``, a comma list of them, or ``all``."""
    if spec.strip() == "all":
        return list(LAYERS)
    names = [s.strip() for s in spec.split(",") if s.strip()]
    if not names:
        raise ValueError(f"no layer given: choose from {', '.join(LAYERS)} or all")
    for name in names:
        layer_index(name)
    return sorted(set(names), key=LAYERS.index)


@dataclass
class VisualizeResult:
    """What :func:`make_report` wrote."""

    out: Path
    index: Path
    files: list[Path] = field(default_factory=list)
    checkpoint: Path | None = None
    notes: list[str] = field(default_factory=list)


def _check_counts(**counts: int) -> None:
    for name, value in counts.items():
        if value < 1:
            raise ValueError(f"{name} must be at least 1, got {value}")


def _labels(folders: list[Path]) -> list[str]:
    """Folder names, made unique with the parent folder where two runs share a name."""
    names = [f.resolve().name for f in folders]
    return [
        f"{f.resolve().parent.name}/{n}" if names.count(n) > 1 else n
        for f, n in zip(folders, names, strict=True)
    ]


def make_report(
    *,
    checkpoint: str | Path | None = None,
    layers: str = "conv4",
    track: str | None = None,
    frames: int = 6,
    top: int = 4,
    out: str | Path = "visualize-out",
    runs: list[str] | tuple[str, ...] = (),
    streams: bool = False,
    driver: str = "policy",
    steps: int = 300,
    seed: int = 0,
    bn: str = "skip",
    distinct: float = DISTINCT,
) -> VisualizeResult:
    """Make the pictures (see the module docstring) and return what was written.

    Args:
        checkpoint: checkpoint file or run folder (its latest); ``None``: the shipped farm
            model ``models/drqn-farm.h5``.
        layers: ``conv1`` .. ``conv4``, a comma list, or ``all``.
        track: track to drive for frames and streams (``None``: the model's own).
        frames: frames picked, spread over the drive.
        top: channels projected per frame: the strongest that differ (see ``distinct``).
        out: output folder (created).
        runs: run folders for the training curves (overlaid).
        streams: also plot A, V and Q over one greedy race.
        driver: ``policy`` (greedy DRQN) or ``expert`` drives for the frames.
        steps: agent steps driven to pick the frames from.
        seed: race seed.
        bn: batch norm in the projection, ``skip`` or ``scale`` (:mod:`kartrl.visualize.deconv`).
        distinct: a channel whose picture correlates above this with one already shown is
            passed over for the next strongest (``1``: the ``top`` strongest channels;
            :mod:`kartrl.visualize.channels`).

    Raises:
        KartrlError, ValueError: bad input, before anything is written.
    """

    # --- check everything cheap before the slow parts ----------------------------------
    layer_names = parse_layers(layers)
    _check_counts(frames=frames, top=top, steps=steps)
    if not 0 < distinct <= 1:
        raise ValueError(f"distinct must be above 0 and at most 1, got {distinct}")
    if driver not in DRIVERS:
        raise ValueError(f"unknown driver {driver!r}: choose one of {', '.join(DRIVERS)}")
    if bn not in BN_MODES:
        raise ValueError(f"unknown batch-norm mode {bn!r}: choose one of {', '.join(BN_MODES)}")
    if track is not None and track not in TRACKS and not str(track).endswith(".json"):
        raise ValueError(f"unknown track {track!r}: choose one of {', '.join(TRACKS)}")
    folders = [Path(r) for r in runs]
    tables = [read_run(f, label) for f, label in zip(folders, _labels(folders), strict=True)]
    for t in tables:
        if t.n_episodes == 0:
            raise KartrlError(f"{t.folder}: the run has no episodes yet, nothing to plot")
    deconv = checkpoint is not None or not tables
    ckpt = None
    if deconv or streams:
        ckpt = load_checkpoint(find_checkpoint(checkpoint))

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    result = VisualizeResult(out=out, index=out / "index.html")
    sections: list[str] = []
    if ckpt is not None:
        result.checkpoint = ckpt.path
        sections.append(_checkpoint_section(ckpt, track, driver))

    if ckpt is not None and deconv:
        sections += _deconvolution(
            ckpt, layer_names, track, frames, top, out, driver, steps, seed, (bn, distinct), result
        )
    if ckpt is not None and streams:
        sections.append(_streams(ckpt, track, seed, out, result))
    if tables:
        summaries = plot_curves(tables, out / "curves.png")
        result.files.append(out / "curves.png")
        lines = [summary.describe() for summary in summaries]
        result.notes += lines
        sections.append(
            _section(
                "Training curves",
                "Reward per episode with its moving average and ε (dashed, right axis), the "
                "first finished race starred; landmarks and laps per episode; mean Q and loss "
                "per update. Compare with the paper's Figure 4: reward climbs as ε falls.",
                ["curves.png"],
                lines,
            )
        )
    result.index.write_text(_page(sections), encoding="utf-8")
    result.files.append(result.index)
    return result


def _deconvolution(ckpt, layer_names, track, n_frames, top, out, driver, steps, seed, how, result):
    bn, distinct = how

    cfg = with_track(ckpt.config, track)
    drove = drive(ckpt.model, cfg, steps=steps, driver=driver, seed=seed)
    picks = spread(len(drove.frames), n_frames)
    stack = cfg.model.frame_stack
    inputs = drove.inputs(picks, stack) if stack > 1 else None
    title = f"{ckpt.path.name} (step {ckpt.step:,}) on {cfg.env.track}, driven by {driver}"
    sections = []
    for layer in layer_names:
        analysis = analyse_layer(ckpt.model, drove.frames[picks], picks, layer, top, bn, distinct,
                                 inputs)  # fmt: skip
        sheet = contact_sheet(analysis, out / f"{layer}_sheet.png", f"{layer} · {title}")
        pictures = layer_pictures(analysis, out, f"{layer} · {title}")
        result.files += [sheet, *(p.path for p in pictures)]
        c, h, w = analysis.maps.shape[1:]
        k = analysis.recons.shape[1]
        which = (f"the {k} strongest channels" if distinct >= 1 else
                 f"{k} channels: the strongest, passing over one whose picture correlates above "
                 f"{distinct:g} with one already shown")  # fmt: skip
        sections.append(_section(
            f"{layer}: feature maps and deconvolution",
            f"{layer} has {c} channels of {h}x{w}. Each row of the sheet: the frame the "
            f"network saw{_stacked_note(stack)}, an overlay of where the {k} channels shown look, "
            "and the strongest "
            f"activation of {which}, projected back to pixels (red: brighter there raises it, "
            "blue: darker there raises it; the title gives each channel's rank by peak on the "
            "frame). Below, one picture per frame adds the layer's feature maps, the paper's "
            "direct view.",
            [sheet.name, *(p.path.name for p in pictures)],
        ))  # fmt: skip
    result.notes.append(
        f"deconvolution: {len(picks)} frames of {len(drove.frames)} steps, "
        f"layers {', '.join(layer_names)}"
    )
    return sections


def _stacked_note(stack: int) -> str:
    """How the deconvolution section names a network's input of ``stack`` frames."""
    if stack == 1:
        return ""
    return (f" (the newest of the {stack} it stacks; the pictures are the projection onto that "
            "frame)")  # fmt: skip


def _streams(ckpt, track, seed, out, result) -> str:

    race = record_streams(ckpt.model, with_track(ckpt.config, track), seed=seed)
    plot_streams(race, out / "streams.png")
    result.files.append(out / "streams.png")
    how = "finished" if race.finished else "did not finish"
    result.notes.append(f"streams: one greedy race, {len(race.actions)} steps, {how}")
    text = (
        "One greedy race (ε = 0). A(s, ·) is the softmax attention stream of the conv features; "
        "V(s, ·) the LSTM's value stream; Q = V ⊙ A, whose argmax is the action. Thumbnails: "
        "where the action A ranks first changes, or A sharpens most."
        if "a" in race.streams
        else f"One greedy race (ε = 0); the {race.head} head has no A stream, so Q is shown."
    )
    return _section("Streams during a race", text, ["streams.png"])


def _checkpoint_section(ckpt, track, driver) -> str:
    cfg = ckpt.config
    rows = [
        f"checkpoint {ckpt.path} · step {ckpt.step:,} · ε at save {ckpt.epsilon:.2f}",
        f"preset {cfg.preset} · input {cfg.env.obs_height}x{cfg.env.obs_width} · channels "
        f"{'-'.join(map(str, cfg.model.channels))} · head {cfg.model.head}",
        f"trained on {cfg.env.track} · pictures on {track or cfg.env.track} · frames driven by "
        f"{driver}",
    ]
    return _section("Model", "", [], rows)


def _section(title: str, text: str, images: list[str], lines: list[str] | None = None) -> str:
    parts = [f"<section><h2>{html.escape(title)}</h2>"]
    if text:
        parts.append(f"<p>{html.escape(text)}</p>")
    if lines:
        items = "".join(f"<li>{html.escape(line)}</li>" for line in lines)
        parts.append(f"<ul>{items}</ul>")
    for name in images:
        src = html.escape(name, quote=True)
        parts.append(f'<figure><a href="{src}"><img src="{src}" alt="{src}"></a>'
                     f"<figcaption>{src}</figcaption></figure>")  # fmt: skip
    parts.append("</section>")
    return "\n".join(parts)


def _page(sections: list[str]) -> str:
    stamp = html.escape(time.strftime("%Y-%m-%d %H:%M:%S"))
    body = "\n".join(sections)
    return f"""<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>kartrl visualize</title>
<style>
body {{ font-family: sans-serif; max-width: 1400px; margin: 2em auto; padding: 0 1em; }}
figure {{ margin: 1em 0; }} img {{ max-width: 100%; border: 1px solid #ddd; }}
figcaption {{ color: #666; font-size: 0.85em; }} h2 {{ border-bottom: 1px solid #ccc; }}
</style></head><body>
<h1>kartrl visualize</h1>
<p>Made {stamp}. How to read these pictures: docs/visualize.md.</p>
{body}
</body></html>
"""
