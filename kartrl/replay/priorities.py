"""Priority rules: how likely each sequence start is to be sampled, one class per mode.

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

After Dopamine's sampling distributions (``dopamine/jax/replay_memory/samplers.py``): each mode is
a small :class:`PriorityRule` with one interface, and the
:class:`~kartrl.replay.sampler.SequenceSampler` holds one of them. The sampler keeps what every
mode shares (the :class:`~kartrl.replay.sum_tree.SumTree` of start priorities, which starts are
valid, dropping overwritten starts) and asks its rule for

* :meth:`PriorityRule.refresh`: the sum-tree values of starts that just became valid or whose
  window changed, from the stored data;
* :meth:`PriorityRule.weights`: the importance weights of a sample (ones for most rules);
* :meth:`PriorityRule.feedback`: new values from the TD errors of a learner update (none for
  most rules);
* :meth:`PriorityRule.state_dict`: its own state for replay snapshots (``td``: the largest
  priority so far, ``sampler/max_priority``).

Adding a priority rule
----------------------
Write one subclass of :class:`PriorityRule` that implements :meth:`~PriorityRule.refresh` (and
overrides the other methods it needs, and :meth:`~PriorityRule.from_config` if it has
parameters), then add one line to :data:`PRIORITIES`, e.g. ``"mine": MyPriority``;
``replay.priority=mine`` then selects it (once the config accepts the name).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from kartrl.config import ReplayConfig
    from kartrl.replay.frame_store import FrameStore

__all__ = [
    "PRIORITIES",
    "PriorityRule",
    "RewardPriority",
    "TDPriority",
    "UniformPriority",
    "make_priority",
    "reward_priority",
    "td_priority",
]


def reward_priority(rewards: np.ndarray, loss_mask: np.ndarray, eps: float) -> np.ndarray:
    """``eps + |sum_k rewards[:, k] * loss_mask[:, k]|`` per sequence (row)."""
    return eps + np.abs((rewards * loss_mask).sum(axis=1))


def td_priority(abs_td: np.ndarray, loss_mask: np.ndarray, eta: float, eps: float) -> np.ndarray:
    """R2D2's ``eta * max + (1 - eta) * mean`` of ``|delta|`` over the loss steps, plus ``eps``."""
    mask = loss_mask > 0
    count = np.maximum(mask.sum(axis=1), 1)
    masked = np.where(mask, np.abs(abs_td), 0.0)
    return eps + eta * masked.max(axis=1) + (1.0 - eta) * masked.sum(axis=1) / count


class PriorityRule:
    """The interface of a priority mode; the defaults are those of a rule fixed by the data.

    All arrays are per sequence start (rows); sum-tree values are unnormalised sampling
    probabilities (the sampler draws start ``i`` with probability ``value_i / sum value``).
    """

    @classmethod
    def from_config(cls, cfg: ReplayConfig) -> PriorityRule:
        """The rule with its parameters from the replay config (none by default)."""
        return cls()

    def refresh(
        self,
        store: FrameStore,
        slots: np.ndarray,
        mask: np.ndarray,
        new: np.ndarray,
        current: np.ndarray,
    ) -> np.ndarray:
        """Sum-tree values ``(n,)`` of ``n`` starts that just became valid or whose window changed.

        Args:
            store: the frame store the windows are read from.
            slots: ``(n, L)`` slots of the windows (:meth:`FrameStore.windows`).
            mask: ``(n, L)`` bool loss mask; a start is valid where its row has a loss step,
                and the sampler sets the value of the others to 0 whatever is returned.
            new: ``(n,)`` bool, the starts that were not valid before.
            current: ``(n,)`` their sum-tree values now (0 for the new ones).
        """
        raise NotImplementedError

    def weights(self, prob: np.ndarray, num_valid: int, beta: float) -> np.ndarray:
        """Importance weights ``(n,)`` of a sample drawn with probabilities ``prob`` ``(n,)``
        from ``num_valid`` starts, with exponent ``beta``; ones by default."""
        return np.ones(len(prob))

    def feedback(self, abs_td: np.ndarray, loss_mask: np.ndarray) -> np.ndarray | None:
        """New sum-tree values of sampled starts from the learner's ``|TD error|`` ``(n, L)`` and
        loss mask ``(n, L)`` of their sequences, or ``None`` to leave them (the default)."""
        return None

    def state_dict(self) -> dict[str, float]:
        """Scalars for replay snapshots, stored beside the sampler's as ``sampler/<key>`` (so not
        named ``leaves`` or ``valid``); none by default."""
        return {}

    def load_state_dict(self, state: dict) -> None:
        """Restore from the sampler's state dict (which holds :meth:`state_dict`'s keys)."""


class UniformPriority(PriorityRule):
    """Every valid start has priority 1."""

    def refresh(self, store, slots, mask, new, current) -> np.ndarray:
        return np.ones(len(slots))


class RewardPriority(PriorityRule):
    """The paper's: ``eps + |sum of rewards over the loss steps|``, no importance weights.

    Args:
        eps: priority floor, in reward units.
    """

    def __init__(self, eps: float = 0.5):
        self.eps = float(eps)

    @classmethod
    def from_config(cls, cfg: ReplayConfig) -> RewardPriority:
        return cls(eps=cfg.priority_eps)

    def refresh(self, store, slots, mask, new, current) -> np.ndarray:
        return reward_priority(store.reward[slots], mask, self.eps)


class TDPriority(PriorityRule):
    """Schaul et al.'s proportional priorities from TD errors, with R2D2's max/mean mixture.

    Args:
        alpha: priority exponent (the sum tree holds ``p ** alpha``).
        eta: max/mean mixture of a sequence's ``|TD error|``.
        eps: priority floor, in TD-error units.
    """

    def __init__(self, alpha: float = 0.6, eta: float = 0.9, eps: float = 0.5):
        self.alpha = float(alpha)
        self.eta = float(eta)
        self.eps = float(eps)
        self.max_priority = 1.0

    @classmethod
    def from_config(cls, cfg: ReplayConfig) -> TDPriority:
        return cls(alpha=cfg.alpha, eta=cfg.td_eta, eps=cfg.priority_eps)

    def refresh(self, store, slots, mask, new, current) -> np.ndarray:
        """New starts get the largest priority so far; the others keep theirs."""
        return np.where(new, self.max_priority**self.alpha, current)

    def weights(self, prob: np.ndarray, num_valid: int, beta: float) -> np.ndarray:
        weights = (num_valid * prob) ** (-beta)
        return weights / weights.max()

    def feedback(self, abs_td: np.ndarray, loss_mask: np.ndarray) -> np.ndarray:
        p = td_priority(abs_td, loss_mask, self.eta, self.eps)
        if len(p):
            self.max_priority = max(self.max_priority, float(p.max()))
        return p**self.alpha

    def state_dict(self) -> dict[str, float]:
        return {"max_priority": float(self.max_priority)}

    def load_state_dict(self, state: dict) -> None:
        self.max_priority = float(state["max_priority"])


PRIORITIES: dict[str, type[PriorityRule]] = {
    "uniform": UniformPriority,
    "reward": RewardPriority,
    "td": TDPriority,
}
"""Priority rules by ``ReplayConfig.priority`` name."""


def make_priority(cfg: ReplayConfig) -> PriorityRule:
    """The rule ``cfg.priority`` names, built from ``cfg``.

    Raises:
        ValueError: for a name that is not in :data:`PRIORITIES`.
    """
    if cfg.priority not in PRIORITIES:
        raise ValueError(
            f"unknown priority mode {cfg.priority!r}: expected one of {tuple(PRIORITIES)}"
        )
    return PRIORITIES[cfg.priority].from_config(cfg)
