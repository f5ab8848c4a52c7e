"""Training curves from run folders, including runs that are still being written.

Reading a live run
------------------
Training appends rows to ``run.h5`` every few seconds (:meth:`kartrl.runs.RunStore.flush`).
A reader must never take HDF5's file lock: while a reader holds the default (shared) lock, a
writer that opens the file in place fails with ``BlockingIOError``. So :func:`read_run` opens
the file with ``locking=False`` and takes a consistent snapshot: it reads everything, checks
that the file (inode, size, modification time) did not change meanwhile, else tries again, and
cuts every table to its shortest column (a flush caught between two columns). This works
whether the writer appends in place or writes a copy and renames it over ``run.h5`` (then
every snapshot is complete anyway). After a few failed tries it raises
:class:`~kartrl.errors.KartrlError`.

The picture
-----------
:func:`plot_curves` draws, for one or more runs (labelled by folder name), against episodes:

1. reward per episode (thin) with its moving average (thick), ε on a second axis (dashed), and
   the first finished race marked (dotted line and star);
2. landmarks reached per episode and laps completed (moving averages, laps on a second axis);
3. when the runs have update rows: mean Q and loss per update, placed at the episode during
   which the update happened.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np
from matplotlib.figure import Figure

from kartrl.errors import KartrlError

__all__ = ["CurveSummary", "RunTables", "moving_average", "plot_curves", "read_run"]

_RUN_KIND = "kartrl.run"


@dataclass
class RunTables:
    """A snapshot of a run's tables, column by column."""

    folder: Path
    label: str
    episodes: dict[str, np.ndarray] = field(default_factory=dict)
    updates: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def n_episodes(self) -> int:
        return len(self.episodes.get("reward", ()))

    @property
    def first_finish(self) -> int | None:
        """0-based index of the first finished episode, ``None`` when none finished."""
        finished = np.flatnonzero(self.episodes.get("finished", np.zeros(0, bool)))
        return int(finished[0]) if finished.size else None


def _stamp(path: Path) -> tuple[int, int, int]:
    """Identity and version of a file: a rename over it or a write to it changes this."""
    st = os.stat(path)
    return st.st_ino, st.st_mtime_ns, st.st_size


def _cut(table: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Cut every column to the shortest one (a flush may be between two columns)."""
    if not table:
        return table
    n = min(len(col) for col in table.values())
    return {name: col[:n] for name, col in table.items()}


def read_run(
    folder: str | Path, label: str | None = None, retries: int = 10, wait: float = 0.2
) -> RunTables:
    """A consistent snapshot of a run folder's ``episodes`` and ``updates`` tables.

    Safe while the run is being written (see the module docstring): never locks the file.

    Raises:
        KartrlError: not a run folder, not a kartrl run, or no consistent read after
            ``retries`` tries.
    """
    folder = Path(folder)
    path = folder if folder.is_file() else folder / "run.h5"
    if path.is_file() and folder.is_file():
        folder = folder.parent
    if not path.is_file():
        raise KartrlError(f"{folder} is not a run folder (no run.h5)")
    last_error: Exception | None = None
    for attempt in range(max(retries, 1)):
        if attempt:
            time.sleep(wait)
        try:
            before = _stamp(path)
            with h5py.File(path, "r", locking=False) as f:
                if f.attrs.get("kind") != _RUN_KIND:
                    raise KartrlError(f"{path} is not a kartrl run file")
                tables = {
                    name: {col: np.array(ds) for col, ds in f[name].items()}
                    for name in ("episodes", "updates")
                    if name in f
                }
            if _stamp(path) != before:
                last_error = RuntimeError("the file changed while it was read")
                continue
        except KartrlError:
            raise
        except (OSError, KeyError, ValueError, RuntimeError) as exc:
            last_error = exc
            continue
        return RunTables(
            folder=folder,
            label=label or folder.resolve().name,
            episodes=_cut(tables.get("episodes", {})),
            updates=_cut(tables.get("updates", {})),
        )
    raise KartrlError(f"cannot read a consistent snapshot of {path}: {last_error}")


def moving_average(values: np.ndarray, window: int) -> np.ndarray:
    """Trailing mean over up to ``window`` values (shorter at the start); NaNs are skipped."""
    values = np.asarray(values, np.float64)
    ok = np.isfinite(values)
    sums = np.cumsum(np.where(ok, values, 0.0))
    counts = np.cumsum(ok)
    lo = np.arange(len(values)) - window
    prev_sums = np.where(lo >= 0, sums[np.maximum(lo, 0)], 0.0)
    prev_counts = np.where(lo >= 0, counts[np.maximum(lo, 0)], 0)
    n = counts - prev_counts
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, (sums - prev_sums) / np.maximum(n, 1), np.nan)


def _window(n: int) -> int:
    return int(np.clip(n // 20, 1, 50))


@dataclass
class CurveSummary:
    """What :func:`plot_curves` drew for one run."""

    label: str
    episodes: int
    updates: int
    first_finish: int | None
    window: int

    def describe(self) -> str:
        """One line: episodes, updates and the first finished race."""
        first = (
            f"first finish at episode {self.first_finish + 1}"
            if self.first_finish is not None
            else "no finished race yet"
        )
        return f"{self.label}: {self.episodes} episodes, {self.updates} updates, {first}"


def plot_curves(
    runs: list[RunTables], path: str | Path, window: int | None = None
) -> list[CurveSummary]:
    """Draw the training curves of ``runs`` into the PNG ``path`` (see the module docstring).

    Args:
        runs: snapshots from :func:`read_run`; each must have at least one episode.
        path: the PNG to write.
        window: moving-average window in episodes (default: about a twentieth of the run,
            between 1 and 50).

    Raises:
        KartrlError: no runs, or a run without episodes.
    """

    if not runs:
        raise KartrlError("no runs to plot")
    for run in runs:
        if run.n_episodes == 0:
            raise KartrlError(f"{run.folder}: the run has no episodes yet, nothing to plot")
    with_updates = any(len(r.updates.get("step", ())) for r in runs)
    rows = 3 if with_updates else 2
    fig = Figure(figsize=(11, 3.2 * rows), layout="constrained")
    axes = fig.subplots(rows, 1, sharex=True, squeeze=True)
    ax_reward, ax_marks = axes[0], axes[1]
    ax_eps, ax_laps = ax_reward.twinx(), ax_marks.twinx()
    ax_q = axes[2] if with_updates else None
    ax_loss = ax_q.twinx() if ax_q is not None else None
    colors = [f"C{i % 10}" for i in range(len(runs))]
    summaries = []
    for run, color in zip(runs, colors, strict=True):
        ep = run.episodes
        n = run.n_episodes
        w = window or _window(n)
        x = np.arange(1, n + 1)
        reward = ep["reward"]
        ax_reward.plot(x, reward, color=color, alpha=0.25, lw=0.8)
        ax_reward.plot(x, moving_average(reward, w), color=color, lw=2.0, label=run.label)
        if "epsilon" in ep:
            ax_eps.plot(x, ep["epsilon"], color=color, ls="--", lw=1.0, alpha=0.8)
        first = run.first_finish
        if first is not None:
            for ax in (ax_reward, ax_marks):
                ax.axvline(first + 1, color=color, ls=":", lw=1.2)
            ax_reward.plot(
                [first + 1], [reward[first]], marker="*", ms=14, color=color, mec="black",
                ls="none", label=f"{run.label}: first finish (ep {first + 1})",
            )  # fmt: skip
        landmarks = ep.get("landmarks", np.full(n, -1))
        if (landmarks >= 0).any():
            marks = np.where(landmarks >= 0, landmarks, np.nan)
            ax_marks.plot(x, marks, color=color, alpha=0.2, lw=0.8)
            ax_marks.plot(x, moving_average(marks, w), color=color, lw=2.0, label=run.label)
        laps = ep.get("laps", np.full(n, -1))
        if (laps >= 0).any():
            laps = np.where(laps >= 0, laps, np.nan)
            ax_laps.plot(x, moving_average(laps, w), color=color, ls="--", lw=1.2, alpha=0.9)
        n_updates = len(run.updates.get("step", ()))
        if ax_q is not None and n_updates:
            up = run.updates
            at = np.interp(up["step"], ep["step"], x) if n > 1 else np.ones(n_updates)
            uw = int(np.clip(n_updates // 50, 1, 500))
            ax_q.plot(at, moving_average(up["mean_q"], uw), color=color, lw=1.6, label=run.label)
            ax_loss.plot(at, moving_average(up["loss"], uw), color=color, ls="--", lw=1.0)
        summaries.append(CurveSummary(run.label, n, n_updates, first, w))

    windows = sorted({s.window for s in summaries})
    ax_reward.set_title(
        f"Reward per episode (thin) and moving average over {'/'.join(map(str, windows))} "
        "episodes (thick); ε dashed, right axis; ★ first finished race"
    )
    ax_reward.set_ylabel("reward")
    ax_eps.set_ylabel("ε")
    ax_eps.set_ylim(0, 1.05)
    ax_reward.legend(loc="upper left", fontsize=8)
    ax_marks.set_title(
        "Landmarks reached per episode (moving average); laps completed dashed, right axis"
    )
    ax_marks.set_ylabel("landmarks")
    ax_laps.set_ylabel("laps")
    ax_laps.set_ylim(bottom=0)
    if ax_q is not None:
        ax_q.set_title("Per update: mean Q (solid) and loss (dashed, right axis, log scale)")
        ax_q.set_ylabel("mean Q")
        ax_loss.set_ylabel("loss")
        ax_loss.set_yscale("log")
    axes[-1].set_xlabel("episode")
    for ax in axes:
        ax.grid(alpha=0.3)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    return summaries
