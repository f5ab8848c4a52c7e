"""Pictures of one conv layer on some frames: feature maps, deconvolutions and overlays.

For each frame, :func:`layer_pictures` draws one PNG with

* the **input**: the grey frame exactly as the network saw it;
* the layer's **feature maps**: every channel's output map tiled into one mosaic, all on one
  scale (black 0, white the frame's strongest activation in the layer), so a bright tile is a
  channel that fires (the paper's Figure 5, left);
* the **deconvolutions** of K channels that show different things: the strongest channels (by
  their peak activation), passing over one whose picture repeats one already shown
  (:mod:`kartrl.visualize.channels`); each channel's strongest activation projected back to
  pixels (:mod:`kartrl.visualize.deconv`), red where more light would raise the activation,
  blue where less would, white for no effect (the paper's Figure 5, right);
* an **overlay**: the summed magnitude of those K reconstructions as a heat map on the frame.

:func:`contact_sheet` puts all frames on one page, a row each: input, overlay, reconstructions.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from matplotlib import colormaps
from matplotlib.figure import Figure

from kartrl.visualize.channels import DISTINCT, distinct_reconstructions, picture_correlations
from kartrl.visualize.deconv import record

__all__ = [
    "FramePicture",
    "LayerAnalysis",
    "analyse_layer",
    "contact_sheet",
    "frame_picture",
    "heat_overlay",
    "layer_pictures",
    "mosaic",
]


@dataclass
class FramePicture:
    """One analysed frame: where its PNG is and what it shows."""

    path: Path
    step: int
    channels: list[int]
    activations: list[float]


def mosaic(maps: np.ndarray, aspect: float = 1.0, gap: int = 1) -> np.ndarray:
    """Tile ``(C, h, w)`` maps into one 2-D image with ``gap``-pixel NaN separators.

    The number of columns is chosen so the mosaic's height/width is close to ``aspect``.
    """
    c, h, w = maps.shape
    best = None
    for cols in range(1, c + 1):
        rows = -(-c // cols)
        ratio = (rows * (h + gap)) / (cols * (w + gap))
        score = abs(np.log(ratio / aspect))
        if best is None or score < best[0]:
            best = (score, cols, rows)
    _, cols, rows = best
    out = np.full((rows * (h + gap) - gap, cols * (w + gap) - gap), np.nan)
    for i in range(c):
        r, q = divmod(i, cols)
        out[r * (h + gap) : r * (h + gap) + h, q * (w + gap) : q * (w + gap) + w] = maps[i]
    return out


def heat_overlay(frame: np.ndarray, heat: np.ndarray, strength: float = 0.75) -> np.ndarray:
    """RGB ``(H, W, 3)`` floats: the grey ``frame`` (uint8, or floats in [0, 1]) with ``heat``
    (any scale, >= 0) blended in.

    The heat is scaled to [0, 1] by its maximum and coloured with ``inferno``; its own value is
    the blend weight, so cold areas show the frame.
    """

    frame = np.asarray(frame)
    grey = frame / 255.0 if frame.dtype == np.uint8 else frame.astype(np.float64)
    peak = float(np.max(heat)) if np.size(heat) else 0.0
    h = np.asarray(heat, np.float64) / peak if peak > 0 else np.zeros_like(grey)
    colour = colormaps["inferno"](h)[..., :3]
    alpha = (strength * h)[..., None]
    return (1 - alpha) * grey[..., None] + alpha * colour


def _rank(rank: int) -> str:
    """``1st``, ``2nd``, ``3rd``, ``4th`` ... strongest on the frame."""
    n = int(rank) + 1
    suffix = "th" if 10 <= n % 100 <= 20 else {1: "st", 2: "nd", 3: "rd"}.get(n % 10, "th")
    return f"{n}{suffix}"


def _shown(a: LayerAnalysis) -> str:
    """What the K pictures of a row are."""
    k = a.recons.shape[1]
    if a.distinct >= 1:
        return f"deconvolution of the {k} strongest channels (1st = highest peak on the frame)"
    return (f"deconvolution of {k} channels that differ: the strongest, passing over one "
            f"whose picture correlates above {a.distinct:g} with one shown (1st = highest "
            "peak)")  # fmt: skip


def _signed(image: np.ndarray) -> tuple[np.ndarray, float]:
    """The image and the symmetric colour limit for a diverging map."""
    limit = float(np.abs(image).max())
    return image, limit if limit > 0 else 1.0


@dataclass
class LayerAnalysis:
    """One layer on N frames: its maps and the deconvolutions of each frame's top channels.

    Attributes:
        layer: ``conv1`` .. ``conv4``.
        frames: ``(N, H, W)`` uint8 input frames.
        steps: the drive step of each frame.
        maps: ``(N, C, h, w)`` block outputs.
        channels: ``(N, K)`` the channels shown, strongest first.
        values: ``(N, K)`` their peak activations.
        recons: ``(N, K, H, W)`` their deconvolutions.
        ranks: ``(N, K)`` each channel's rank by peak activation in its frame (0: strongest).
        distinct: the correlation above which a channel was passed over (1: none was).
    """

    layer: str
    frames: np.ndarray
    steps: np.ndarray
    maps: np.ndarray
    channels: np.ndarray
    values: np.ndarray
    recons: np.ndarray
    ranks: np.ndarray
    distinct: float = DISTINCT

    def correlations(self) -> np.ndarray:
        """Pearson's r between the K pictures of each frame, ``(N, K, K)``."""
        return picture_correlations(torch.from_numpy(self.recons)).numpy()


def analyse_layer(
    model,
    frames: np.ndarray,
    steps: np.ndarray,
    layer: str,
    top: int,
    bn: str = "skip",
    distinct: float = DISTINCT,
    inputs: np.ndarray | None = None,
) -> LayerAnalysis:
    """Feature maps of ``layer`` and deconvolutions of ``top`` channels per frame: the strongest
    that differ, a channel passed over when its picture correlates above ``distinct`` with one
    shown already (``1``: the ``top`` strongest). ``inputs``: what the network saw at each
    frame when that is more than the frame, ``(N, k, H, W)`` for a network that stacks ``k``
    frames (:meth:`Drive.inputs <kartrl.visualize.frames.Drive.inputs>`); the pictures are then
    on the newest frame of each stack, the frame itself."""

    trace = record(model, frames if inputs is None else inputs, upto=layer)
    channels, values, recons, ranks = distinct_reconstructions(
        model, trace, layer, top, threshold=distinct, bn=bn
    )
    return LayerAnalysis(
        layer=layer,
        frames=np.asarray(frames),
        steps=np.asarray(steps),
        maps=trace.output(layer).cpu().numpy(),
        channels=channels.cpu().numpy(),
        values=values.cpu().numpy(),
        recons=recons.cpu().numpy(),
        ranks=ranks.cpu().numpy(),
        distinct=float(distinct),
    )


def frame_picture(analysis: LayerAnalysis, n: int, path: str | Path, title: str = "") -> Path:
    """The PNG of frame ``n``: input, feature maps, overlay, and the K deconvolutions."""

    a = analysis
    frame, maps, recons = a.frames[n], a.maps[n], a.recons[n]
    h, w = frame.shape
    k = recons.shape[0]
    cols = max(k, 3)
    cell = (2.4 * max(w / h, 0.8), 2.4)
    fig = Figure(figsize=(cell[0] * cols, cell[1] * 2 + 0.8), layout="constrained")
    grid = fig.add_gridspec(2, cols)
    ax = fig.add_subplot(grid[0, 0])
    ax.imshow(frame, cmap="gray", vmin=0, vmax=255)
    ax.set_title(f"input {h}x{w}, step {int(a.steps[n])}", fontsize=8)
    ax.set_axis_off()
    ax = fig.add_subplot(grid[0, 1:-1])
    c, mh, mw = maps.shape
    peak = float(maps.max()) or 1.0
    ax.imshow(mosaic(maps, aspect=h / w), cmap="gray", vmin=0, vmax=peak,
              interpolation="nearest", aspect="auto")  # fmt: skip
    ax.set_title(f"{a.layer}: {c} maps {mh}x{mw}, white = {peak:.2f}", fontsize=8)
    ax.set_axis_off()
    ax = fig.add_subplot(grid[0, -1])
    ax.imshow(heat_overlay(frame, np.abs(recons).sum(axis=0)))
    ax.set_title(f"overlay of the {k} shown", fontsize=8)
    ax.set_axis_off()
    for r in range(k):
        ax = fig.add_subplot(grid[1, r])
        image, limit = _signed(recons[r])
        ax.imshow(image, cmap="RdBu_r", vmin=-limit, vmax=limit)
        ax.set_title(f"channel {a.channels[n, r]}: {_rank(a.ranks[n, r])}, peak "
                     f"{a.values[n, r]:.2f}", fontsize=8)  # fmt: skip
        ax.set_axis_off()
    fig.suptitle(f"{title}\n{_shown(a)}" if title else _shown(a), fontsize=9)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    return path


def layer_pictures(analysis: LayerAnalysis, out: str | Path, title: str = "") -> list[FramePicture]:
    """:func:`frame_picture` for every frame, as ``<out>/<layer>_frame<NN>.png``."""
    a = analysis
    return [
        FramePicture(
            frame_picture(a, n, Path(out) / f"{a.layer}_frame{n:02d}.png", title),
            int(a.steps[n]),
            a.channels[n].tolist(),
            a.values[n].tolist(),
        )
        for n in range(len(a.frames))
    ]


def contact_sheet(analysis: LayerAnalysis, path: str | Path, title: str = "") -> Path:
    """All frames on one page, a row each: input, overlay, then the K deconvolutions."""

    a = analysis
    n, k = a.recons.shape[:2]
    h, w = a.frames.shape[1:]
    cols = k + 2
    fig = Figure(figsize=(2.0 * cols * max(w / h, 0.8), 2.0 * n + 0.7), layout="constrained")
    axes = np.asarray(fig.subplots(n, cols, squeeze=False))
    for i in range(n):
        axes[i, 0].imshow(a.frames[i], cmap="gray", vmin=0, vmax=255)
        axes[i, 0].set_title(f"step {int(a.steps[i])}", fontsize=8)
        axes[i, 1].imshow(heat_overlay(a.frames[i], np.abs(a.recons[i]).sum(axis=0)))
        axes[i, 1].set_title("overlay", fontsize=8)
        for r in range(k):
            image, limit = _signed(a.recons[i, r])
            axes[i, r + 2].imshow(image, cmap="RdBu_r", vmin=-limit, vmax=limit)
            axes[i, r + 2].set_title(f"ch {a.channels[i, r]} · {_rank(a.ranks[i, r])} · "
                                     f"{a.values[i, r]:.2f}", fontsize=8)  # fmt: skip
        for ax in axes[i]:
            ax.set_axis_off()
    fig.suptitle(f"{title}\n{_shown(a)}" if title else f"{a.layer}: {_shown(a)}", fontsize=10)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    return path
