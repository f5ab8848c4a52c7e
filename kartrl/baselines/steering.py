"""The steering CNN of the supervised baseline: grey screen in, stick x out.

After Stanford's NeuralKart (a PilotNet-style CNN regressing the joystick from the screen), made
small enough to train on one CPU core in minutes. The conv stack starts like the DRQN's
(:mod:`kartrl.model`: 8x8 stride 4, then 4x4) so both see the screen at the same coarse grain:

========  =======================================  ===========================
layer     cpu preset (72x136 input)                output (C x H x W)
========  =======================================  ===========================
conv1     16 @ 8x8 / 4, batch norm, ReLU            16 x 17 x 33
conv2     32 @ 4x4 / 2, batch norm, ReLU            32 x 7 x 15
conv3     32 @ 3x3 / 1, batch norm, ReLU            32 x 5 x 13
fc        dropout, 2080 -> 64, ReLU
out       dropout, 64 -> 1, tanh                    stick x / 80 in [-1, 1]
========  =======================================  ===========================

There is no pooling, so the map keeps where the road is. Inputs are uint8 frames scaled by
1/255 (float frames are taken as already scaled). :func:`conv_output_shape` gives the shapes
for any input size and rejects sizes a kernel does not fit.
"""

from __future__ import annotations

import torch
from torch import nn

from kartrl.baselines.supervised.config import SupModelConfig
from kartrl.envs.sim.physics import STICK_MAX

__all__ = ["SteeringNet", "conv_output_shape", "STICK_MAX"]


def conv_output_shape(obs_shape: tuple[int, int], cfg: SupModelConfig) -> tuple[int, int, int]:
    """``(C, H, W)`` after the conv stack for an ``(H, W)`` input.

    Raises:
        ValueError: when a kernel does not fit its input map.
    """
    h, w = obs_shape
    c = 1
    for i, (c_out, k, s) in enumerate(zip(cfg.channels, cfg.kernels, cfg.strides, strict=True)):
        if h < k or w < k:
            raise ValueError(
                f"input {tuple(obs_shape)} is too small: conv{i + 1} ({k}x{k}) gets {h}x{w}"
            )
        h, w, c = (h - k) // s + 1, (w - k) // s + 1, c_out
    return c, h, w


class SteeringNet(nn.Module):
    """Conv blocks -> fully connected layers -> tanh: the normalised stick x.

    Args:
        obs_shape: ``(H, W)`` of the grey input frames.
        cfg: the model section of the supervised config.
    """

    def __init__(self, obs_shape: tuple[int, int], cfg: SupModelConfig):
        super().__init__()
        self.obs_shape = tuple(int(v) for v in obs_shape)
        self.cfg = cfg
        c, h, w = conv_output_shape(self.obs_shape, cfg)
        layers: list[nn.Module] = []
        c_in = 1
        for c_out, k, s in zip(cfg.channels, cfg.kernels, cfg.strides, strict=True):
            layers += [nn.Conv2d(c_in, c_out, k, s, bias=False), nn.BatchNorm2d(c_out), nn.ReLU()]
            c_in = c_out
        self.convs = nn.Sequential(*layers)
        self.feature_dim = c * h * w
        head: list[nn.Module] = []
        width = self.feature_dim
        for hidden in cfg.hidden:
            head += [nn.Dropout(cfg.dropout), nn.Linear(width, hidden), nn.ReLU()]
            width = hidden
        head += [nn.Dropout(cfg.dropout), nn.Linear(width, 1)]
        self.head = nn.Sequential(*head)

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        """``(N, H, W)`` frames -> ``(N,)`` normalised stick x in [-1, 1]."""
        x = frames.float() / 255.0 if frames.dtype == torch.uint8 else frames.float()
        x = self.convs(x.unsqueeze(1)).flatten(1)
        return torch.tanh(self.head(x)).squeeze(1)

    @torch.no_grad()
    def stick(self, frame: torch.Tensor) -> float:
        """Stick x in [-80, 80] for one ``(H, W)`` frame; call it in eval mode."""
        return float(self.forward(frame.unsqueeze(0))[0]) * STICK_MAX
