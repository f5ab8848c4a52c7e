"""Zeiler-Fergus deconvolution on the DRQN's own conv layers.

A deconvnet (Zeiler & Fergus, "Visualizing and Understanding Convolutional Networks", 2014)
maps one activation of a layer back to the input pixels that excited it:

1. :func:`record` runs the frames forward through ``conv1 .. convK`` and keeps, per block, the
   size of its input, the max-pool switches (where each pooled maximum came from) and the
   pre-pool size.
2. :func:`activation_signal` picks what to project from the block's output map (all other
   entries zero): one activation at a given place, a channel's strongest activation, or a
   channel's whole map.
3. :func:`project` walks back from block K to block 1, undoing each step of a block with its
   approximate inverse: **max-unpool** with the recorded switches (where the block pooled),
   **ReLU**, and a **transposed convolution** with the block's own conv weights (same stride and
   padding, ``output_padding`` chosen so the result has the block input's size exactly).

The reconstruction has the input's shape, ``(N, 1, H, W)``, or ``(N, k, H, W)`` for a network
that stacks ``k`` frames (``model.frame_stack``), one picture per frame of the stack, oldest
first. :func:`on_newest` keeps the newest frame's, the frame the step decides on: the pictures
are drawn over it. It is signed: positive where more light would raise the activation,
negative where less would.

Batch norm
----------
A block is conv -> batch norm -> ReLU -> pool. In eval mode batch norm is a per-channel affine
map ``y = s * z + b`` with ``s = gamma / sqrt(running_var + eps)``. The projection ignores the
shift ``b`` (a deconvnet ignores biases) and, by default (``bn="skip"``), the scale ``s`` too:
each channel's signal goes to its filters as it is, as in Zeiler & Fergus, whose network had no
batch norm. ``bn="scale"`` multiplies by ``s`` instead, the transpose of batch norm's linear part,
so channels count as much as batch norm makes them count; at conv1 that makes the projection of
one positive activation equal to its gradient with respect to the input pixels. Conv biases
(present when batch norm is off) are ignored the same way.

The projections run on the model's weights without changing them; :func:`record` puts the model
in eval mode for the forward pass (running batch-norm statistics, as the actor drives) and
restores its mode afterwards.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from kartrl.model import DRQN

__all__ = [
    "BN_MODES",
    "LAYERS",
    "LayerRecord",
    "Trace",
    "activation_signal",
    "layer_index",
    "on_newest",
    "prepare_frames",
    "project",
    "record",
    "strongest_channels",
    "top_reconstructions",
]

LAYERS = ("conv1", "conv2", "conv3", "conv4")
BN_MODES = ("skip", "scale")


def layer_index(name: str) -> int:
    """0 for ``conv1`` .. 3 for ``conv4``; :class:`ValueError` for any other name."""
    if name not in LAYERS:
        raise ValueError(f"unknown layer {name!r}: choose one of {', '.join(LAYERS)}")
    return LAYERS.index(name)


@dataclass
class LayerRecord:
    """What the forward pass through one block leaves for the backward projection.

    Attributes:
        name: ``conv1`` .. ``conv4``.
        input_size: ``(N, C_in, H_in, W_in)`` of the block input.
        pre_pool_size: ``(N, C, H, W)`` after conv, batch norm and ReLU, before pooling.
        switches: max-pool indices (flat positions in the pre-pool map), ``None`` without a pool.
        output: the block output ``(N, C, h, w)`` (after pooling when the block pools).
    """

    name: str
    input_size: torch.Size
    pre_pool_size: torch.Size
    switches: torch.Tensor | None
    output: torch.Tensor


@dataclass
class Trace:
    """The forward pass of some frames: the network input and one record per block."""

    input: torch.Tensor
    layers: list[LayerRecord]

    def __getitem__(self, name: str) -> LayerRecord:
        return self.layers[layer_index(name)]

    def output(self, name: str) -> torch.Tensor:
        """The block output (feature maps) of layer ``name``: ``(N, C, h, w)``."""
        return self[name].output


def prepare_frames(frames, device: torch.device | str = "cpu") -> torch.Tensor:
    """``(H, W)`` or ``(N, H, W)`` frames, or ``(N, k, H, W)`` stacks of ``k`` frames for a
    network with ``model.frame_stack = k`` (numpy or torch) -> the ``(N, 1 or k, H, W)`` network
    input.

    uint8 frames are scaled by 1/255 and float frames used as given, as :class:`DRQN` does.
    """
    x = torch.as_tensor(np.asarray(frames) if not torch.is_tensor(frames) else frames)
    x = x.float() / 255.0 if x.dtype == torch.uint8 else x.float()
    if x.dim() == 2:
        x = x.unsqueeze(0)
    if x.dim() == 3:
        x = x.unsqueeze(1)
    if x.dim() != 4:
        raise ValueError(
            f"frames must be (H, W), (N, H, W) or (N, k, H, W), got shape {tuple(x.shape)}"
        )
    return x.to(device)


def on_newest(images: torch.Tensor) -> torch.Tensor:
    """The newest frame's picture of :func:`project`'s ``(N, 1 or k, H, W)``: ``(N, H, W)``."""
    return images[:, -1]


@torch.no_grad()
def record(model: DRQN, frames, upto: str = "conv4") -> Trace:
    """Run ``frames`` (see :func:`prepare_frames`) through ``conv1 .. upto`` (eval mode),
    recording switches and sizes."""
    last = layer_index(upto)
    device = next(model.parameters()).device
    was_training = model.training
    model.eval()
    try:
        x = prepare_frames(frames, device)
        if x.shape[1] != model.conv1.conv.in_channels:
            raise ValueError(
                f"the network takes {model.conv1.conv.in_channels} frame(s) a step, the input "
                f"has {x.shape[1]}"
            )
        trace = Trace(input=x, layers=[])
        for name, block in zip(LAYERS[: last + 1], model.conv_blocks, strict=False):
            size_in = x.shape
            x, switches, pre_pool = block.forward_with_switches(x)
            trace.layers.append(LayerRecord(name, size_in, pre_pool, switches, x))
    finally:
        model.train(was_training)
    return trace


def activation_signal(
    trace: Trace,
    layer: str,
    channel: int | torch.Tensor | np.ndarray,
    where: str | tuple[int, int] = "max",
) -> torch.Tensor:
    """What to project: layer ``layer``'s output map with everything zeroed but the choice.

    Args:
        trace: from :func:`record`.
        layer: ``conv1`` .. ``conv4``.
        channel: one channel for all frames, or one per frame (length N).
        where: ``"max"`` keeps the channel's strongest activation (per frame), ``"map"`` keeps
            the channel's whole map, ``(i, j)`` keeps the activation at row i, column j.

    Returns:
        a tensor of the layer output's shape ``(N, C, h, w)``.
    """
    out = trace.output(layer)
    n, c, h, w = out.shape
    channels = torch.as_tensor(np.asarray(channel), dtype=torch.long).reshape(-1).to(out.device)
    if channels.numel() == 1:
        channels = channels.expand(n)
    if channels.numel() != n:
        raise ValueError(f"need one channel or one per frame ({n}), got {channels.numel()}")
    if (channels < 0).any() or (channels >= c).any():
        raise ValueError(f"channel out of range for {layer} ({c} channels): {channels.tolist()}")
    rows = torch.arange(n, device=out.device)
    maps = out[rows, channels]  # (N, h, w)
    keep = torch.zeros_like(maps)
    if where == "map":
        keep = maps.clone()
    elif where == "max":
        flat = maps.reshape(n, -1)
        best = flat.argmax(dim=1)
        keep.view(n, -1)[rows, best] = flat[rows, best]
    elif isinstance(where, tuple) and len(where) == 2:
        i, j = where
        if not (0 <= i < h and 0 <= j < w):
            raise ValueError(f"position {where} is outside the {h}x{w} map of {layer}")
        keep[:, i, j] = maps[:, i, j]
    else:
        raise ValueError(f"where must be 'max', 'map' or (row, col), got {where!r}")
    signal = torch.zeros_like(out)
    signal[rows, channels] = keep
    return signal


def _bn_scale(bn: nn.Module) -> torch.Tensor | None:
    """Eval-mode batch norm's per-channel scale ``gamma / sqrt(var + eps)``; ``None`` if no BN."""
    if not isinstance(bn, nn.BatchNorm2d):
        return None
    scale = torch.rsqrt(bn.running_var + bn.eps)
    return scale * bn.weight if bn.weight is not None else scale


def _transposed_conv(x: torch.Tensor, conv: nn.Conv2d, size: torch.Size) -> torch.Tensor:
    """Transposed conv with ``conv``'s weights (no bias) to spatial size ``size[-2:]``.

    A strided conv drops the input rows/columns that do not fill a whole window; the
    ``output_padding`` brings them back (as zeros) so the shape matches the conv's input.
    """
    (sh, sw), (ph, pw), (kh, kw) = conv.stride, conv.padding, conv.kernel_size
    height, width = size[-2:]
    pad_h = height - ((x.shape[-2] - 1) * sh - 2 * ph + kh)
    pad_w = width - ((x.shape[-1] - 1) * sw - 2 * pw + kw)
    if not (0 <= pad_h < max(sh, 1) and 0 <= pad_w < max(sw, 1)):  # pragma: no cover - guard
        raise ValueError(f"cannot invert a conv from {tuple(size)} to {tuple(x.shape)}")
    return F.conv_transpose2d(
        x, conv.weight, None, conv.stride, conv.padding, output_padding=(pad_h, pad_w)
    )


@torch.no_grad()
def project(
    model: DRQN, trace: Trace, layer: str, signal: torch.Tensor, bn: str = "skip"
) -> torch.Tensor:
    """Project ``signal`` (in ``layer``'s output space) back to pixels: ``(N, 1, H, W)``, or
    ``(N, k, H, W)`` for a network that stacks ``k`` frames.

    For each block from ``layer`` down to conv1: max-unpool with the recorded switches (if the
    block pooled), ReLU, batch norm's scale when ``bn="scale"`` (see the module docstring), and a
    transposed convolution with the block's conv weights.
    """
    if bn not in BN_MODES:
        raise ValueError(f"unknown batch-norm mode {bn!r}: choose one of {', '.join(BN_MODES)}")
    k = layer_index(layer)
    if len(trace.layers) <= k:
        raise ValueError(f"the trace stops before {layer}; record it with upto={layer!r}")
    if signal.shape != trace.output(layer).shape:
        raise ValueError(
            f"signal shape {tuple(signal.shape)} is not {layer}'s output shape "
            f"{tuple(trace.output(layer).shape)}"
        )
    x = signal
    for i in range(k, -1, -1):
        block, rec = model.conv_blocks[i], trace.layers[i]
        if rec.switches is not None:
            x = F.max_unpool2d(x, rec.switches, 2, 2, output_size=rec.pre_pool_size[-2:])
        x = F.relu(x)
        scale = _bn_scale(block.bn) if bn == "scale" else None
        if scale is not None:
            x = x * scale.view(1, -1, 1, 1)
        x = _transposed_conv(x, block.conv, rec.input_size)
    return x


def strongest_channels(trace: Trace, layer: str, k: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The ``k`` channels with the largest activation anywhere in their map, per frame.

    Returns:
        ``(channels, values)``, each ``(N, k)``, strongest first (``k`` is capped at C).
    """
    out = trace.output(layer)
    peak = out.flatten(2).amax(dim=2)  # (N, C)
    values, channels = peak.topk(min(k, out.shape[1]), dim=1)
    return channels, values


def top_reconstructions(
    model: DRQN,
    trace: Trace,
    layer: str,
    k: int,
    where: str | tuple[int, int] = "max",
    bn: str = "skip",
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Deconvolutions of each frame's ``k`` strongest channels of ``layer``.

    Returns:
        ``(channels, values, images)``: channels and their peak activations ``(N, k)`` and the
        reconstructions ``(N, k, H, W)`` (on the newest frame, :func:`on_newest`).
    """
    channels, values = strongest_channels(trace, layer, k)
    images = [
        on_newest(project(model, trace, layer,
                          activation_signal(trace, layer, channels[:, r], where), bn))
        for r in range(channels.shape[1])
    ]  # fmt: skip
    return channels, values, torch.stack(images, dim=1)
