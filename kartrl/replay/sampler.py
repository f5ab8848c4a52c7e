"""Sequence sampler: which sequence starts are valid, their priorities, and batch assembly.

A sequence is ``L`` consecutive slots from a start slot ``s``. Steps ``0 .. B-1`` are burn-in
(they only warm the LSTM), steps ``B .. L-2`` get the loss and step ``L-1`` only provides the
target of step ``L-2`` (Figure 2 of the paper: with L = 8, B = 4, states 1-4 warm up, 5-7 are
updated, 8 is the target for 7).

A sequence never crosses an episode start and never reads an overwritten frame: slots are used
only while they are true successors of ``s`` (see :class:`~kartrl.replay.frame_store.FrameStore`).
A sequence may run past the end of its episode; those steps are zero frames with no loss. A
start is valid when at least its first loss step ``B`` has a target (its next frame is stored or
it terminated). So the first ``B`` steps of every episode are only ever burn-in: this is the
price of never padding in front of an episode start.

The sampler keeps one priority per start slot in a :class:`~kartrl.replay.sum_tree.SumTree`
(zero for invalid starts) and refreshes the ``L`` starts whose window contains each newly
written slot. What the priorities are is up to its
:class:`~kartrl.replay.priorities.PriorityRule` (``uniform``, ``reward``, ``td``, ...; see
:mod:`kartrl.replay.priorities`).
"""

from __future__ import annotations

import numpy as np
import torch

from kartrl.replay.batch import SequenceBatch
from kartrl.replay.frame_store import FrameStore
from kartrl.replay.priorities import PriorityRule, UniformPriority
from kartrl.replay.sum_tree import SumTree

__all__ = ["SequenceSampler"]


class SequenceSampler:
    """Samples length-``seq_len`` sequences with ``burn_in`` warm-up steps from a store.

    Args:
        store: the frame store to read.
        seq_len: sequence length ``L``.
        burn_in: warm-up steps ``B`` (``0 <= B <= L - 2``).
        rule: the priority rule (:mod:`kartrl.replay.priorities`); ``None`` is uniform.
        stored_state: also return the stored LSTM state at each start.
    """

    def __init__(
        self,
        store: FrameStore,
        seq_len: int,
        burn_in: int,
        rule: PriorityRule | None = None,
        stored_state: bool = False,
    ):
        if not 0 <= burn_in <= seq_len - 2:
            raise ValueError(f"need 0 <= burn_in <= seq_len - 2, got {burn_in=} {seq_len=}")
        if stored_state and store.hidden_size == 0:
            raise ValueError("stored_state needs a frame store with hidden_size > 0")
        self.store = store
        self.seq_len = int(seq_len)
        self.burn_in = int(burn_in)
        self.rule = rule if rule is not None else UniformPriority()
        self.stored_state = stored_state
        self.tree = SumTree(store.capacity)
        self.valid = np.zeros(store.capacity, dtype=bool)

    @property
    def num_valid(self) -> int:
        """Number of sequence starts that can be sampled now."""
        return int(self.valid.sum())

    def loss_mask(self, slots: np.ndarray, present: np.ndarray) -> np.ndarray:
        """``(n, L)`` bool: steps that get the loss (see :class:`SequenceBatch`)."""
        store = self.store
        acted = present & (store.action[slots] >= 0)
        has_target = np.zeros_like(present)
        has_target[:, :-1] = store.terminated[slots[:, :-1]] | present[:, 1:]
        mask = acted & has_target
        mask[:, : self.burn_in] = False
        mask[:, -1] = False
        return mask

    def on_add(self, slot: int) -> None:
        """Refresh the starts whose window contains the just-written ``slot``."""
        self.refresh(self.store.starts_reaching(slot, self.seq_len))

    def on_slots(self, slots: np.ndarray) -> None:
        """Refresh, once each, the starts whose windows contain ``slots`` (frames written in a
        batch, or a partial episode dropped)."""
        if len(slots):
            starts = np.unique(np.concatenate([self.store.starts_reaching(int(s), self.seq_len)
                                               for s in slots]))  # fmt: skip
            self.refresh(starts)

    def refresh(self, starts: np.ndarray) -> None:
        """Recompute validity and priority of ``starts``."""
        slots, present = self.store.windows(starts, self.seq_len)
        mask = self.loss_mask(slots, present)
        valid = mask.any(axis=1)
        new = valid & ~self.valid[starts]
        leaf = self.rule.refresh(self.store, slots, mask, new, self.tree.get(starts))
        leaf = np.where(valid, leaf, 0.0)
        self.valid[starts] = valid
        self.tree.set(starts, leaf)

    def probabilities(self) -> np.ndarray:
        """Sampling probability of every start slot (for tests and analysis)."""
        leaves = np.array(self.tree.leaves)
        return leaves / leaves.sum()

    def sample(self, batch_size: int, rng: np.random.Generator, beta: float = 1.0) -> SequenceBatch:
        """A :class:`SequenceBatch` of ``batch_size`` sequences (with replacement)."""
        if self.num_valid == 0:
            raise ValueError("replay holds no complete sequence yet; collect more steps first")
        starts = self.tree.sample_stratified(batch_size, rng)
        store = self.store
        slots, present = store.windows(starts, self.seq_len)
        mask = self.loss_mask(slots, present)
        obs = store.obs[slots]
        obs[~present] = 0
        actions = np.where(present, np.maximum(store.action[slots], 0), 0)
        rewards = np.where(present, store.reward[slots], 0.0).astype(np.float32)
        terminated = (present & store.terminated[slots]).astype(np.float32)
        prob = self.tree.get(starts) / self.tree.total
        weights = self.rule.weights(prob, self.num_valid, beta)
        initial_state = None
        if self.stored_state:
            hidden = torch.from_numpy(store.hidden[starts].astype(np.float32))  # (N, 2, hidden)
            initial_state = (
                hidden[:, 0].unsqueeze(0).contiguous(),
                hidden[:, 1].unsqueeze(0).contiguous(),
            )
        return SequenceBatch(
            obs=torch.from_numpy(obs),
            actions=torch.from_numpy(actions.astype(np.int64)),
            rewards=torch.from_numpy(rewards),
            terminated=torch.from_numpy(terminated),
            loss_mask=torch.from_numpy(mask.astype(np.float32)),
            weights=torch.from_numpy(weights.astype(np.float32)),
            starts=torch.from_numpy(starts.astype(np.int64)),
            start_ids=torch.from_numpy(store.step_id[starts].copy()),
            initial_state=initial_state,
            burn_in=self.burn_in,
        )

    def update_priorities(
        self, starts: np.ndarray, start_ids: np.ndarray, abs_td: np.ndarray, loss_mask: np.ndarray
    ) -> None:
        """Give the rule per-step ``|TD error|`` of sampled sequences (:meth:`PriorityRule.feedback
        <kartrl.replay.priorities.PriorityRule.feedback>`; only ``td`` changes priorities).

        Starts overwritten since they were sampled (``start_ids`` no longer match) or no longer
        valid are left out.
        """
        starts = np.asarray(starts, dtype=np.int64)
        keep = (self.store.step_id[starts] == np.asarray(start_ids)) & self.valid[starts]
        leaf = self.rule.feedback(np.asarray(abs_td)[keep], np.asarray(loss_mask)[keep])
        if leaf is not None:
            self.tree.set(starts[keep], leaf)

    def state_dict(self) -> dict[str, np.ndarray | float]:
        """Priorities, validity and the rule's state as arrays and scalars (no pickle).

        ``max_priority`` is there for every rule: ``td`` writes its own, the others the 1.0
        that snapshots have always held, so snapshots keep one layout whatever the mode.
        """
        return {
            "leaves": self.tree.state_dict()["leaves"],
            "valid": self.valid.copy(),
            "max_priority": 1.0,
            **self.rule.state_dict(),
        }

    def load_state_dict(self, state: dict) -> None:
        """Restore from :meth:`state_dict`."""
        self.tree.load_state_dict({"leaves": state["leaves"]})
        self.valid[...] = np.asarray(state["valid"], dtype=bool)
        self.rule.load_state_dict(state)
