"""How a sequence's sampling priority is computed, for each priority mode.

``uniform``
    every valid sequence start has priority 1.
``reward`` (the paper's "important experiences ... in proportion to their rewards")
    ``p = eps + |sum of rewards over the loss steps|``, sampled with probability ``p / sum p``.
    The absolute value makes punishments as memorable as rewards; ``eps`` (``priority_eps``,
    in reward units) keeps zero-reward sequences (most of a sparse-reward race) sampleable.
    It is fixed by the data, so no importance weights are applied: like the paper, this mode
    deliberately changes the training distribution.
``td`` (Schaul et al. 2016, proportional variant)
    new sequences get the largest priority seen so far; after each update
    ``p = eps + eta * max|delta| + (1 - eta) * mean|delta|`` over the sequence's loss steps
    (R2D2's mixture), the sum tree holds ``p ** alpha``, and samples carry importance weights
    ``(N * P(i)) ** -beta`` normalised by the batch maximum, with beta annealed to 1.
"""

from __future__ import annotations

import numpy as np

__all__ = ["MODES", "reward_priority", "td_priority"]

MODES = ("uniform", "reward", "td")


def reward_priority(rewards: np.ndarray, loss_mask: np.ndarray, eps: float) -> np.ndarray:
    """``eps + |sum_k rewards[:, k] * loss_mask[:, k]|`` per sequence (row)."""
    return eps + np.abs((rewards * loss_mask).sum(axis=1))


def td_priority(abs_td: np.ndarray, loss_mask: np.ndarray, eta: float, eps: float) -> np.ndarray:
    """R2D2's ``eta * max + (1 - eta) * mean`` of ``|delta|`` over the loss steps, plus ``eps``."""
    mask = loss_mask > 0
    count = np.maximum(mask.sum(axis=1), 1)
    masked = np.where(mask, np.abs(abs_td), 0.0)
    return eps + eta * masked.max(axis=1) + (1.0 - eta) * masked.sum(axis=1) / count
