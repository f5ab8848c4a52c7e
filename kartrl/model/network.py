"""The DRQN of Chen et al.: conv trunk, LSTM and a Q head, for any grey input size (H, W).

Architecture
------------
Four conv blocks ``conv1 .. conv4`` (named modules, each a :class:`ConvBlock`):

======  ======  ======  =======  ======================================
block   kernel  stride  padding  then
======  ======  ======  =======  ======================================
conv1   8x8     4       0        batch norm, ReLU, 2x2 max-pool (*)
conv2   4x4     4       0        batch norm, ReLU, 2x2 max-pool (*)
conv3   3x3     1       1        batch norm, ReLU, 2x2 max-pool (*)
conv4   3x3     1       1        batch norm, ReLU, 2x2 max-pool (*)
======  ======  ======  =======  ======================================

(*) a block pools only while its conv output is at least 2x2 (the paper pools after every layer,
which at 240x320 would leave nothing). The 3x3 layers are padded so they keep their map size.
Pools record their switches (``return_indices=True``) so a Zeiler-Fergus deconvnet can unpool
(:meth:`ConvBlock.forward_with_switches`).

Resulting shapes (C x H x W after each block):

* ``paper`` preset, 240x320, channels 32-64-128-256:
  conv1 32x59x79 -> pool 32x29x39; conv2 64x7x9 -> pool 64x3x4; conv3 128x3x4 -> pool 128x1x2;
  conv4 256x1x2 (no pool). Features: 512.
* ``cpu`` preset, 72x136, channels 16-32-32-64:
  conv1 16x17x33 -> pool 16x8x16; conv2 32x2x4 -> pool 32x1x2; conv3 32x1x2 (no pool);
  conv4 64x1x2. Features: 128.
* ``tiny`` preset, 36x36, channels 4-8-8-8:
  conv1 4x8x8 -> pool 4x4x4; conv2 8x1x1; conv3 8x1x1; conv4 8x1x1. Features: 8.

Stride-4 layers and pools drop the rows/columns that do not fill a whole window, so some sizes
leave parts of the frame unseen: at 60x80, conv2 reads only the top 4 of 7 pooled rows; at
72x96 it misses the right 3 of 11 columns. The cpu and tiny sizes tile the frame exactly.

:func:`conv_shapes` computes these for any size; inputs smaller than 36 pixels on a side (with
pooling) are rejected because conv2's 4x4 kernel would not fit.

There is no fully connected layer before the LSTM: the flattened conv map feeds it directly.

Heads
-----
``DRQN.head`` is the :class:`~kartrl.model.heads.Head` named by ``ModelConfig.head``, built from
:data:`~kartrl.model.heads.HEADS` (``paper``, ``plain``, ``dueling``; see
:mod:`kartrl.model.heads`). It makes Q from the LSTM outputs and the conv features; the DRQN
never looks at the head's name.

Checkpoints written while the heads' layers were attributes of the DRQN itself store them at the
top level (``value.weight``, ``attention.bias``, ``advantage.weight``, ...). A load-state-dict
pre-hook moves such keys under ``head.``, so those files load unchanged (strictly, and into the
same parameter order, so their optimiser moments fit too); new state dicts have ``head.*`` keys.

Batch norm and recurrence
-------------------------
The conv part folds time into the batch: a (B, T, H, W) input runs through the convs as B*T
images, so in training mode the batch statistics are taken over all B*T frames of a minibatch.
The actor steps one frame at a time; a batch of one frame has no useful statistics, so the actor
runs the network in **eval mode** (running statistics), and so does the target network. The
learner's online network is in train mode during updates.

Inputs: uint8 frames are scaled by 1/255; float frames are used as given (expected in [0, 1]).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import torch
import torch.nn.functional as F
from torch import nn

from kartrl.model.heads import HEADS

if TYPE_CHECKING:
    from kartrl.config import ModelConfig

__all__ = [
    "KERNELS", "PADDINGS", "STRIDES",
    "ConvBlock", "DRQN", "LayerShape", "LSTMState", "build_model", "conv_shapes",
]  # fmt: skip

KERNELS = (8, 4, 3, 3)
STRIDES = (4, 4, 1, 1)
PADDINGS = (0, 0, 1, 1)

LSTMState = tuple[torch.Tensor, ...]
"""``(h, c)``, each of shape ``(1, B, hidden)``; with ``frame_stack = k > 1`` also the last
``k - 1`` frames, ``(1, B, k - 1, H, W)`` uint8. The batch is on dimension 1 of every part."""


@dataclass(frozen=True)
class LayerShape:
    """Shapes through one block: ``conv`` (C, H, W) after the conv, ``out`` after pooling."""

    name: str
    conv: tuple[int, int, int]
    pooled: bool
    out: tuple[int, int, int]


def conv_shapes(
    obs_shape: tuple[int, int],
    channels: tuple[int, ...] = (32, 64, 128, 256),
    pool: bool = True,
) -> list[LayerShape]:
    """The (C, H, W) shapes through conv1..conv4 for an ``(H, W)`` input.

    Raises:
        ValueError: when a kernel does not fit its input map.
    """
    h, w = obs_shape
    shapes = []
    for i, (c, k, s, p) in enumerate(zip(channels, KERNELS, STRIDES, PADDINGS, strict=True)):
        if h + 2 * p < k or w + 2 * p < k:
            raise ValueError(
                f"input {obs_shape} is too small: conv{i + 1} ({k}x{k}) gets a {h}x{w} map"
            )
        h, w = (h + 2 * p - k) // s + 1, (w + 2 * p - k) // s + 1
        conv = (c, h, w)
        pooled = pool and h >= 2 and w >= 2
        if pooled:
            h, w = h // 2, w // 2
        shapes.append(LayerShape(f"conv{i + 1}", conv, pooled, (c, h, w)))
    return shapes


class ConvBlock(nn.Module):
    """Conv -> (batch norm) -> ReLU -> (2x2 max-pool with switches)."""

    def __init__(
        self, c_in: int, c_out: int, kernel: int, stride: int, padding: int, bn: bool, pool: bool
    ):
        super().__init__()
        self.conv = nn.Conv2d(c_in, c_out, kernel, stride, padding, bias=not bn)
        self.bn = nn.BatchNorm2d(c_out) if bn else nn.Identity()
        self.relu = nn.ReLU()
        self.pool = nn.MaxPool2d(2, return_indices=True) if pool else None

    def forward_with_switches(
        self, x: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor | None, torch.Size]:
        """Output, pooling switches (``None`` without a pool) and the pre-pool size.

        The pre-pool size is what ``nn.MaxUnpool2d(2)(y, switches, output_size=size)`` needs.
        """
        y = self.relu(self.bn(self.conv(x)))
        size = y.shape
        if self.pool is None:
            return y, None, size
        y, switches = self.pool(y)
        return y, switches, size

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """The output alone: pooled without recording switches, which costs a third of the
        learner's time on a CPU when recorded."""
        y = self.relu(self.bn(self.conv(x)))
        return y if self.pool is None else F.max_pool2d(y, 2)


class DRQN(nn.Module):
    """Conv stack -> LSTM -> Q head; see the module docstring.

    Args:
        obs_shape: ``(H, W)`` of the grey input frames.
        n_actions: number of discrete actions.
        cfg: the model section of the config.
    """

    def __init__(self, obs_shape: tuple[int, int], n_actions: int, cfg: ModelConfig):
        super().__init__()
        self.obs_shape = tuple(obs_shape)
        self.n_actions = n_actions
        self.cfg = cfg
        self.shapes = conv_shapes(self.obs_shape, cfg.channels, cfg.pool)
        self.stack = int(getattr(cfg, "frame_stack", 1))
        c_in = self.stack
        for i, shape in enumerate(self.shapes):
            block = ConvBlock(
                c_in, shape.conv[0], KERNELS[i], STRIDES[i], PADDINGS[i], cfg.batch_norm,
                shape.pooled,
            )  # fmt: skip
            self.add_module(shape.name, block)
            c_in = shape.conv[0]
        c, h, w = self.shapes[-1].out
        self.feature_dim = c * h * w
        self.hidden = cfg.lstm_hidden
        self.lstm = nn.LSTM(self.feature_dim, self.hidden, batch_first=True)
        if cfg.head not in HEADS:
            raise ValueError(f"unknown head {cfg.head!r}: expected one of {tuple(HEADS)}")
        self.head = HEADS[cfg.head](self.hidden, self.feature_dim, n_actions)
        self.register_load_state_dict_pre_hook(_move_legacy_head_keys)

    @property
    def conv_blocks(self) -> list[ConvBlock]:
        """``[conv1, conv2, conv3, conv4]``."""
        return [self.conv1, self.conv2, self.conv3, self.conv4]

    def initial_state(self, batch_size: int = 1, device: torch.device | str | None = None):
        """Zero state for ``batch_size`` sequences: the LSTM's ``(h, c)``, and with
        ``frame_stack = k > 1`` the ``k - 1`` frames before the first (zeros, uint8,
        ``(1, B, k - 1, H, W)``). Every part has the batch on dimension 1."""
        device = device if device is not None else next(self.parameters()).device
        zeros = torch.zeros(1, batch_size, self.hidden, device=device)
        if self.stack == 1:
            return zeros, zeros.clone()
        past = torch.zeros(1, batch_size, self.stack - 1, *self.obs_shape, dtype=torch.uint8,
                           device=device)  # fmt: skip
        return zeros, zeros.clone(), past

    def features(self, frames: torch.Tensor) -> torch.Tensor:
        """Flattened conv features of ``(N, H, W)`` frames, or ``(N, k, H, W)`` stacks of them:
        ``(N, feature_dim)``."""
        x = frames.to(torch.float32).div_(255.0) if frames.dtype == torch.uint8 else frames.float()
        if x.dim() == 3:
            x = x.unsqueeze(1)
        for block in self.conv_blocks:
            x = block(x)
        return x.flatten(1)

    def _stacked(self, obs: torch.Tensor, state) -> tuple[torch.Tensor, torch.Tensor | None]:
        """``(B, T, k, H, W)``: each step with the ``k - 1`` frames before it (from ``state``
        before the first, zeros without one), and the last ``k - 1`` frames to carry on; the
        plain ``(B, T, H, W)`` and ``None`` without frame stacking."""
        if self.stack == 1:
            return obs, None
        b, t = obs.shape[:2]
        if state is not None and len(state) > 2:
            past = state[2][0].to(obs.dtype)
        else:
            past = obs.new_zeros((b, self.stack - 1, *obs.shape[2:]))
        seq = torch.cat([past, obs], dim=1)
        stacked = torch.stack([seq[:, j : j + t] for j in range(self.stack)], dim=2)
        return stacked, seq[:, -(self.stack - 1) :]

    def forward(
        self, obs: torch.Tensor, state: LSTMState | None = None, burn_in: int = 0
    ) -> tuple[torch.Tensor, LSTMState]:
        """Q values of a batch of frame sequences.

        Args:
            obs: ``(B, T, H, W)`` uint8 or float frames.
            state: initial ``(h, c)``, each ``(1, B, hidden)``; ``None`` is the zero state.
            burn_in: the first ``burn_in`` steps only warm the LSTM: they run without gradient
                and the state after them is detached (R2D2); their Q values are still returned.

        Returns:
            ``(q, state)``: Q of shape ``(B, T, n_actions)`` and the LSTM state after step T.
        """
        feats, out, state = self._trunk(obs, state, burn_in)
        return self.head(out, feats), state

    def _trunk(
        self, obs: torch.Tensor, state: LSTMState | None, burn_in: int = 0
    ) -> tuple[torch.Tensor, torch.Tensor, LSTMState]:
        """Conv features ``(B, T, F)``, LSTM outputs ``(B, T, hidden)`` and the state after."""
        b, t = obs.shape[:2]
        stacked, past = self._stacked(obs, state)
        feats = self.features(stacked.reshape(b * t, *stacked.shape[2:])).view(b, t, -1)
        state = self.initial_state(b, obs.device)[:2] if state is None else state[:2]
        out, state = self._lstm(feats, state, burn_in)
        if past is not None:
            state = (*state, past.to(torch.uint8).unsqueeze(0))
        return feats, out, state

    def _lstm(self, feats: torch.Tensor, state, burn_in: int) -> tuple[torch.Tensor, tuple]:
        b, t = feats.shape[:2]
        if not self.cfg.recurrent:
            out, _ = self.lstm(feats.reshape(b * t, 1, -1))
            return out.view(b, t, -1), state
        if burn_in > 0:
            with torch.no_grad():
                warm, state = self.lstm(feats[:, :burn_in].detach(), state)
            state = (state[0].detach(), state[1].detach())
            rest, state = self.lstm(feats[:, burn_in:], state)
            return torch.cat([warm, rest], dim=1), state
        return self.lstm(feats, state)

    def head_parts(
        self, obs: torch.Tensor, state: LSTMState | None = None
    ) -> tuple[torch.Tensor, ...]:
        """The streams whose product is Q (:attr:`Head.factors <kartrl.model.heads.Head>`):
        ``(V, A)`` with ``Q = V * A`` for the ``paper`` head; for analysis and tests.

        Raises:
            ValueError: for a head whose Q is not such a product (``plain``, ``dueling``).
        """
        if not self.head.factors:
            raise ValueError(f"head_parts needs a head with Q = V * A, not {self.cfg.head!r}")
        b, t = obs.shape[:2]
        stacked, _ = self._stacked(obs, state)
        feats = self.features(stacked.reshape(b * t, *stacked.shape[2:])).view(b, t, -1)
        state = self.initial_state(b, obs.device)[:2] if state is None else state[:2]
        out, _ = self.lstm(feats, state)
        parts = self.head.parts(out, feats)
        return tuple(parts[name] for name in self.head.factors)

    @torch.no_grad()
    def streams(
        self, obs: torch.Tensor, state: LSTMState | None = None
    ) -> tuple[dict[str, torch.Tensor], LSTMState]:
        """Q and the streams it is made of, per step, for analysis (runs without gradient).

        Same inputs and state handling as :meth:`forward`. The dict always has ``"q"``
        ``(B, T, n_actions)``, equal to what :meth:`forward` returns, then the streams of the
        head (:mod:`kartrl.model.heads`): ``"v"`` and ``"a"`` (Q = V * A) for ``paper``,
        ``"v"`` and ``"advantage"`` for ``dueling``, none for ``plain``.
        """
        feats, out, state = self._trunk(obs, state)
        return self.head.parts(out, feats), state

    @torch.no_grad()
    def step(
        self, frame: torch.Tensor, state: LSTMState | None = None
    ) -> tuple[torch.Tensor, LSTMState]:
        """One step for the actor: ``(H, W)`` or ``(B, H, W)`` frames -> Q ``(B, n_actions)``.

        Runs without gradient; call it with the network in eval mode (see the module docstring).
        """
        if frame.dim() == 2:
            frame = frame.unsqueeze(0)
        q, state = self.forward(frame.unsqueeze(1), state)
        if not self.cfg.recurrent:  # forget the LSTM's state; a frame stack carries on
            state = (*self.initial_state(frame.shape[0], frame.device)[:2], *state[2:])
        return q[:, 0], state


LEGACY_HEAD_LAYERS = ("value", "attention", "advantage")
"""Head layers that were attributes of the DRQN itself before heads were modules."""


def _move_legacy_head_keys(module: DRQN, state_dict: dict, prefix: str, *_args) -> None:
    """Load-state-dict pre-hook: ``value.weight`` (an old checkpoint) -> ``head.value.weight``.

    Only keys of the head's own tensors under one of :data:`LEGACY_HEAD_LAYERS` are moved, and
    only where the new key is absent, so a current state dict passes through untouched.
    """
    for key in module.head.state_dict():
        old, new = prefix + key, prefix + "head." + key
        if key.split(".")[0] in LEGACY_HEAD_LAYERS and old in state_dict and new not in state_dict:
            state_dict[new] = state_dict.pop(old)


def build_model(obs_shape: tuple[int, int], n_actions: int, cfg: ModelConfig) -> DRQN:
    """The DRQN for this input size, action count and model config."""
    return DRQN(obs_shape, n_actions, cfg)
