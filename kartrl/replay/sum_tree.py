"""A vectorised sum tree: O(log n) proportional sampling and priority updates (Schaul et al.)."""

from __future__ import annotations

import numpy as np

__all__ = ["SumTree"]


class SumTree:
    """Binary tree whose internal nodes hold the sums of their leaves.

    Leaves are float64 priorities, one per item index ``0 .. capacity-1``. Updates and samples
    take arrays of indices / uniform draws and walk the tree one level at a time for all of them.

    Args:
        capacity: number of leaves.
    """

    def __init__(self, capacity: int):
        self.capacity = int(capacity)
        self._size = 1 << max(0, (self.capacity - 1).bit_length())
        self._tree = np.zeros(2 * self._size, dtype=np.float64)

    @property
    def total(self) -> float:
        """Sum of all leaves."""
        return float(self._tree[1])

    @property
    def leaves(self) -> np.ndarray:
        """A read-only view of the leaf values."""
        view = self._tree[self._size : self._size + self.capacity]
        view.flags.writeable = False
        return view

    def get(self, indices: np.ndarray) -> np.ndarray:
        """Leaf values at ``indices``."""
        return self._tree[self._size + np.asarray(indices, dtype=np.int64)]

    def set(self, indices: np.ndarray, values: np.ndarray) -> None:
        """Set leaves and refresh their ancestors (last write wins for repeated indices)."""
        indices = np.asarray(indices, dtype=np.int64)
        values = np.asarray(values, dtype=np.float64)
        if indices.size == 0:
            return
        if np.any(values < 0) or not np.all(np.isfinite(values)):
            raise ValueError("priorities must be finite and non-negative")
        node = self._size + indices
        self._tree[node] = values
        for _ in range(self._size.bit_length() - 1):
            node = node // 2  # a parent listed twice is summed twice, to the same value
            self._tree[node] = self._tree[2 * node] + self._tree[2 * node + 1]

    def find(self, mass: np.ndarray) -> np.ndarray:
        """Leaf index holding each cumulative ``mass`` in ``[0, total)``."""
        mass = np.array(mass, dtype=np.float64, copy=True)
        node = np.ones(mass.shape, dtype=np.int64)
        for _ in range(self._size.bit_length() - 1):
            left = self._tree[2 * node]
            right = mass >= left
            mass -= left * right
            node = 2 * node + right
        return np.minimum(node - self._size, self.capacity - 1)

    def sample_stratified(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """``n`` leaf indices drawn in proportion to their values, one per equal-mass stratum.

        Draws that land on a zero leaf through rounding are moved to a positive leaf.
        """
        total = self.total
        if total <= 0:
            raise ValueError("cannot sample from a sum tree with zero total priority")
        bounds = np.arange(n, dtype=np.float64) / n
        mass = (bounds + rng.random(n) / n) * total
        idx = self.find(np.minimum(mass, np.nextafter(total, 0)))
        bad = self.get(idx) <= 0
        if np.any(bad):
            positive = np.flatnonzero(self.leaves > 0)
            idx[bad] = rng.choice(positive, size=int(bad.sum()))
        return idx

    def state_dict(self) -> dict[str, np.ndarray]:
        """The leaves (the tree is rebuilt from them)."""
        return {"leaves": np.array(self.leaves)}

    def load_state_dict(self, state: dict[str, np.ndarray]) -> None:
        """Restore from :meth:`state_dict`."""
        leaves = np.asarray(state["leaves"], dtype=np.float64)
        if leaves.shape != (self.capacity,):
            raise ValueError(f"sum tree state has {leaves.shape} leaves, expected {self.capacity}")
        self._tree[:] = 0
        self._tree[self._size : self._size + self.capacity] = leaves
        level = self._size
        while level > 1:
            parents = np.arange(level // 2, level)
            self._tree[parents] = self._tree[2 * parents] + self._tree[2 * parents + 1]
            level //= 2
