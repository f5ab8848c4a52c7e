"""Q heads: how the DRQN turns its LSTM outputs (and its conv features) into Q values.

Every head is a small :class:`Head` module that :class:`~kartrl.model.network.DRQN` builds
from :data:`HEADS` by the name in ``ModelConfig.head``. It gets, per step, the LSTM output
``out`` ``(B, T, hidden)`` and the flattened conv features ``feats`` ``(B, T, feature_dim)``, and
returns Q ``(B, T, n_actions)`` together with the named streams Q is made of.

``paper``  LSTM -> Linear -> V (one value per action); conv features -> Linear -> softmax -> A;
           Q = V * A element-wise (the paper's "V(s,a)^T * A(s,a)", one Q per action).
``plain``  LSTM -> Linear -> Q.
``dueling`` LSTM -> Linear -> V (scalar) and Linear -> advantage; Q = V + adv - mean(adv).

The layers keep the names they had when they were attributes of the DRQN itself (``value``,
``attention``, ``advantage``), so older checkpoints map onto them key for key (the DRQN moves
their top-level keys under ``head.``; see :mod:`kartrl.model.network`).

Adding a head
-------------
Write one subclass of :class:`Head`: build its layers in ``__init__(hidden, feature_dim,
n_actions)`` and return ``{"q": Q, **streams}`` from :meth:`Head.parts`. Then add one line to
:data:`HEADS`, e.g. ``"mine": MyHead``; ``model.head=mine`` then selects it (once the config
accepts the name). Set :attr:`Head.factors` if Q is the element-wise product of two of the
streams, so that :meth:`~kartrl.model.network.DRQN.head_parts` can return them.
"""

from __future__ import annotations

import torch
from torch import nn

__all__ = ["HEADS", "DuelingHead", "Head", "PaperHead", "PlainHead"]


class Head(nn.Module):
    """The head interface: Q and its named streams from LSTM outputs and conv features.

    Args:
        hidden: LSTM size (last dimension of ``out``).
        feature_dim: conv feature size (last dimension of ``feats``).
        n_actions: number of discrete actions (last dimension of Q).
    """

    factors: tuple[str, ...] = ()
    """Names of the two streams whose element-wise product is Q; empty where Q is not one."""

    def __init__(self, hidden: int, feature_dim: int, n_actions: int):
        super().__init__()
        self.hidden = hidden
        self.feature_dim = feature_dim
        self.n_actions = n_actions

    def parts(self, out: torch.Tensor, feats: torch.Tensor) -> dict[str, torch.Tensor]:
        """``{"q": Q, name: stream, ...}``: Q ``(B, T, n_actions)`` first, then its streams."""
        raise NotImplementedError

    def forward(self, out: torch.Tensor, feats: torch.Tensor) -> torch.Tensor:
        """Q ``(B, T, n_actions)``."""
        return self.parts(out, feats)["q"]


class PaperHead(Head):
    """Chen et al.: Q = V * A, V from the LSTM and A a softmax over actions of the conv features.

    Streams: ``"v"`` (V, one value per action) and ``"a"`` (the softmax weights A).
    """

    factors = ("v", "a")

    def __init__(self, hidden: int, feature_dim: int, n_actions: int):
        super().__init__(hidden, feature_dim, n_actions)
        self.value = nn.Linear(hidden, n_actions)
        self.attention = nn.Linear(feature_dim, n_actions)

    def parts(self, out: torch.Tensor, feats: torch.Tensor) -> dict[str, torch.Tensor]:
        v = self.value(out)
        a = torch.softmax(self.attention(feats), dim=-1)
        return {"q": v * a, "v": v, "a": a}


class PlainHead(Head):
    """LSTM -> Linear -> Q; no streams besides Q."""

    def __init__(self, hidden: int, feature_dim: int, n_actions: int):
        super().__init__(hidden, feature_dim, n_actions)
        self.value = nn.Linear(hidden, n_actions)

    def parts(self, out: torch.Tensor, feats: torch.Tensor) -> dict[str, torch.Tensor]:
        return {"q": self.value(out)}


class DuelingHead(Head):
    """Wang et al.: Q = V + adv - mean(adv), both from the LSTM.

    Streams: ``"v"`` ``(B, T, 1)`` and ``"advantage"`` ``(B, T, n_actions)``.
    """

    def __init__(self, hidden: int, feature_dim: int, n_actions: int):
        super().__init__(hidden, feature_dim, n_actions)
        self.value = nn.Linear(hidden, 1)
        self.advantage = nn.Linear(hidden, n_actions)

    def parts(self, out: torch.Tensor, feats: torch.Tensor) -> dict[str, torch.Tensor]:
        adv = self.advantage(out)
        v = self.value(out)
        return {"q": v + adv - adv.mean(dim=-1, keepdim=True), "v": v, "advantage": adv}


HEADS: dict[str, type[Head]] = {
    "paper": PaperHead,
    "plain": PlainHead,
    "dueling": DuelingHead,
}
"""Head classes by ``ModelConfig.head`` name."""
