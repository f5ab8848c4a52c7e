"""Which channels a deconvolution picture shows: the strongest ones that show different things.

The K strongest channels of a layer (by their peak activation on the frame) can all project to
nearly the same picture. On the shipped farm model's conv4 (the ``cpu`` preset, a 1x2 map) the
four strongest channels of a frame correlate 0.83 to 0.99 with each other: every projection
flows back through the same pooling switches, and the first forty-odd channels weigh the same
conv2 evidence. Four copies of one picture say nothing about the other channels.

:func:`distinct_reconstructions` walks each frame's channels from the strongest down, projects
each (:func:`kartrl.visualize.deconv.project`) and keeps it unless its picture correlates above
``threshold`` (Pearson's r over the pixels) with one kept already, until K are kept. When fewer
than K pass, the rest are the candidates whose highest correlation with those kept is lowest.
``threshold >= 1`` keeps the K strongest, as they come. Candidates are the ``pool`` strongest
channels of a frame whose peak reaches ``floor`` times the frame's strongest peak (a channel that
barely fires is not a view of the frame), so a wide layer costs at most ``pool`` projections per
frame.
"""

from __future__ import annotations

import torch

from kartrl.model import DRQN
from kartrl.visualize.deconv import LayerRecord, Trace, activation_signal, on_newest, project

__all__ = ["DISTINCT", "FLOOR", "distinct_reconstructions", "frame_trace", "picture_correlations"]

DISTINCT = 0.75
"""The default ``threshold``: a channel whose picture correlates above this with one already
shown is passed over."""

FLOOR = 0.03
"""The default ``floor``: candidates peak at no less than this share of the strongest peak."""


def frame_trace(trace: Trace, n: int) -> Trace:
    """The part of ``trace`` that belongs to frame ``n`` (a trace of one frame)."""

    def one(size: torch.Size) -> torch.Size:
        return torch.Size((1, *size[1:]))

    layers = [
        LayerRecord(r.name, one(r.input_size), one(r.pre_pool_size),
                    None if r.switches is None else r.switches[n : n + 1], r.output[n : n + 1])
        for r in trace.layers
    ]  # fmt: skip
    return Trace(trace.input[n : n + 1], layers)


def _unit(image: torch.Tensor) -> torch.Tensor | None:
    """The picture centred and scaled to norm 1 (dot products are then Pearson's r); ``None``
    for a flat picture."""
    x = image.flatten().double()
    x = x - x.mean()
    norm = x.norm()
    return None if norm == 0 else x / norm


def picture_correlations(images: torch.Tensor) -> torch.Tensor:
    """Pearson's r between the pictures of each frame: ``(N, K, H, W)`` -> ``(N, K, K)``."""
    x = images.flatten(2).double()
    x = x - x.mean(dim=2, keepdim=True)
    x = x / x.norm(dim=2, keepdim=True).clamp_min(1e-300)
    return x @ x.transpose(1, 2)


def _likeness(r: int, units: dict, kept: list[int]) -> tuple[int, float, int]:
    """How a candidate ranks for a place left over: flat or never projected last, then by its
    highest r with a picture kept, then by rank."""
    u = units.get(r)
    if u is None:
        return (1, 0.0, r)
    alike = [float(u @ units[q]) for q in kept if units.get(q) is not None]
    return (0, max(alike, default=0.0), r)


def _pick(model, one: Trace, layer, k, order, peaks, threshold, where, bn, floor, pool):
    """The ranks kept for one frame (a trace of it) and their pictures, by rank."""
    c = order.shape[0]
    images: dict[int, torch.Tensor] = {}
    units: dict[int, torch.Tensor | None] = {}
    kept: list[int] = []
    weakest = max(0.0, floor * float(peaks[order[0]]))
    for rank in range(min(c, max(pool, k))):
        channel = int(order[rank])
        if peaks[channel] <= 0 or peaks[channel] < weakest:  # nor do the weaker ones
            break
        image = on_newest(project(model, one, layer, activation_signal(one, layer, channel, where),
                                  bn))[0]  # fmt: skip
        images[rank], units[rank] = image, _unit(image)
        if units[rank] is not None and all(
            float(units[rank] @ units[q]) <= threshold for q in kept
        ):
            kept.append(rank)
        if len(kept) == k:
            break
    while len(kept) < k:  # fewer than k differ: the least alike of the rest
        rest = (r for r in range(c) if r not in kept)
        kept.append(min(rest, key=lambda r: _likeness(r, units, kept)))
    kept.sort()
    for r in kept:
        if r not in images:  # a channel never projected (beyond the pool, or weak)
            signal = activation_signal(one, layer, int(order[r]), where)
            images[r] = on_newest(project(model, one, layer, signal, bn))[0]
    return kept, torch.stack([images[r] for r in kept])


@torch.no_grad()
def distinct_reconstructions(
    model: DRQN,
    trace: Trace,
    layer: str,
    k: int,
    *,
    threshold: float = DISTINCT,
    where: str | tuple[int, int] = "max",
    bn: str = "skip",
    floor: float = FLOOR,
    pool: int = 64,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Deconvolutions of ``k`` channels per frame that differ (see the module docstring).

    Returns:
        ``(channels, values, images, ranks)``: the channels kept and their peak activations
        ``(N, k)``, their reconstructions ``(N, k, H, W)``, and each channel's rank by peak in
        its frame ``(N, k)`` (0: the strongest); strongest first.
    """
    out = trace.output(layer)
    n, c = out.shape[:2]
    k = min(k, c)
    peaks = out.flatten(2).amax(dim=2)
    order = torch.sort(peaks, dim=1, descending=True, stable=True).indices
    picked = [
        _pick(model, frame_trace(trace, f), layer, k, order[f], peaks[f], threshold, where, bn,
              floor, pool)
        for f in range(n)
    ]  # fmt: skip
    ranks = torch.tensor([kept for kept, _ in picked], dtype=torch.long, device=order.device)
    channels = torch.gather(order, 1, ranks)
    values = torch.gather(peaks, 1, channels)
    return channels, values, torch.stack([images for _, images in picked]), ranks
