"""Fitting the supervised model: the squared error of the normalised stick (label / 80)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch

from kartrl.baselines.steering import STICK_MAX, SteeringNet
from kartrl.baselines.supervised.config import SupervisedConfig
from kartrl.baselines.supervised.files import SteeringData
from kartrl.progress import StopFlag, should_stop

__all__ = ["fit"]


@torch.no_grad()
def _mean_loss(net: SteeringNet, frames: np.ndarray, labels: np.ndarray, batch: int) -> float:
    if len(labels) == 0:
        return float("nan")
    net.eval()
    total = 0.0
    for i in range(0, len(labels), batch):
        pred = net(torch.from_numpy(frames[i : i + batch]))
        target = torch.from_numpy(labels[i : i + batch]) / STICK_MAX
        total += float(((pred - target) ** 2).sum())
    return total / len(labels)


def fit(
    net: SteeringNet,
    data: SteeringData,
    epochs: int,
    optimizer: torch.optim.Optimizer,
    cfg: SupervisedConfig,
    rng: np.random.Generator,
    *,
    on_epoch: Callable[[float], None] | None = None,
    stop: StopFlag = None,
) -> tuple[float, float]:
    """Regress the normalised stick (label / 80) on ``data``'s training samples.

    Returns:
        ``(train_loss, val_loss)``: the last epoch's mean squared error over the training
        samples (in train mode, as seen while fitting) and over the held-out ones (eval mode;
        NaN when none is held out).
    """
    train_idx = np.flatnonzero(~data.val)
    val_idx = np.flatnonzero(data.val)
    batch = cfg.train.batch_size
    train_loss = float("nan")
    for _ in range(epochs):
        net.train()
        order = rng.permutation(train_idx)
        total, seen = 0.0, 0
        for i in range(0, len(order), batch):
            if should_stop(stop):
                return train_loss, float("nan")
            idx = np.sort(order[i : i + batch])
            if len(idx) < 2:  # batch norm needs two samples
                continue
            frames = torch.from_numpy(data.frames[idx])
            target = torch.from_numpy(data.labels[idx]) / STICK_MAX
            loss = ((net(frames) - target) ** 2).mean()
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            total += loss.item() * len(idx)
            seen += len(idx)
        train_loss = total / seen if seen else float("nan")
        if on_epoch is not None:
            on_epoch(train_loss)
    val_loss = _mean_loss(net, data.frames[val_idx], data.labels[val_idx], 256)
    net.eval()
    return train_loss, val_loss
