"""TensorBoard scalars of a run: :class:`TensorBoardWriter` is one more progress receiver.

Training reports through one :class:`~kartrl.progress.Progress` object; this receiver turns what
it hears into TensorBoard scalars in ``<run>/tb/``, written with TensorBoard's own writer
(:class:`torch.utils.tensorboard.SummaryWriter`, which needs the ``tensorboard`` package: the
``kartrl[tensorboard]`` extra). ``kartrl train`` adds it to its fanout when the package is
installed; a ``train(..., progress=...)`` caller can pass it the same way::

    from kartrl.progress import Fanout
    from kartrl.runs.tensorboard import TensorBoardWriter
    train(cfg, factory, progress=Fanout(my_progress, TensorBoardWriter(folder / "tb")), run=store)

Every scalar is keyed by env step (the rows' ``step``), so ``tensorboard --logdir runs`` lines up
runs and sweeps. The tags (:data:`TAGS`):

=========================  ======================================================================
``episode/reward``         undiscounted return, at each episode's end
``episode/landmarks``      landmarks reached (envs that report them)
``episode/finish_rate``    finished fraction of the last :attr:`~TensorBoardWriter.finish_window`
                           episodes (a moving mean)
``episode/race_time``      game seconds of each finished race
``train/epsilon``          exploration rate at each episode's end
``train/loss``             mean over the updates of each :attr:`~TensorBoardWriter.update_bin`
``train/mean_q``           env steps (one point per bin, at its last update's step)
``train/td_error``
``speed/env_steps_per_s``  each ``throughput`` row (every 10 s of training)
``speed/updates_per_s``
``speed/replay_ratio``     frames sampled per frame inserted, over the run so far
``eval/reward_mean``       each greedy evaluation (the loop's at every checkpoint, ``kartrl eval``)
``eval/finish_rate``
``eval/race_time_mean``    over finished races
``eval/landmarks_mean``
``eval/dnf``
=========================  ======================================================================

Missing values (NaN, ``-1`` for "not reported") are left out rather than drawn as zeros.

It does not slow training: the rows it hears are cheap to keep, updates are averaged into bins
before anything is written (a few scalars per hundred env steps), and writing goes through the
writer's own queue and background flush (every ``flush_secs``), never one flush per point.
:func:`kartrl.runs.tensorboard_export.export_tensorboard` feeds an existing ``run.h5`` through
this same receiver, so an export has the same tags and values as a live run.
"""

from __future__ import annotations

import importlib.util
import math
from collections import deque
from pathlib import Path
from typing import Any

from kartrl.errors import KartrlError
from kartrl.progress import Progress

__all__ = [
    "INSTALL_HINT",
    "TAGS",
    "TensorBoardWriter",
    "check_tensorboard",
    "tensorboard_installed",
]

INSTALL_HINT = "pip install 'kartrl[tensorboard]'"

EPISODE_TAGS = ("episode/reward", "episode/landmarks", "episode/finish_rate",
                "episode/race_time", "train/epsilon")  # fmt: skip
UPDATE_TAGS = {"train/loss": "loss", "train/mean_q": "mean_q", "train/td_error": "td_error"}
SPEED_TAGS = {"speed/env_steps_per_s": "env_steps_per_s", "speed/updates_per_s": "updates_per_s",
              "speed/replay_ratio": "replay_ratio"}  # fmt: skip
EVAL_TAGS = {"eval/reward_mean": "reward_mean", "eval/finish_rate": "finish_rate",
             "eval/race_time_mean": "race_time_mean", "eval/landmarks_mean": "landmarks_mean",
             "eval/dnf": "dnf"}  # fmt: skip
TAGS: tuple[str, ...] = (*EPISODE_TAGS, *UPDATE_TAGS, *SPEED_TAGS, *EVAL_TAGS)
"""Every tag a run can have (a run without evaluations has no ``eval/*``, and so on)."""


def tensorboard_installed() -> bool:
    """Whether the ``tensorboard`` package is there (looked up, not imported)."""
    return importlib.util.find_spec("tensorboard") is not None


def check_tensorboard(wanted: bool | None) -> bool:
    """Whether to write TensorBoard scalars: ``wanted``, or (``None``) whether the package is
    installed. :class:`~kartrl.errors.KartrlError` naming the install when asked for and
    missing."""
    if wanted is None:
        return tensorboard_installed()
    if wanted and not tensorboard_installed():
        raise KartrlError(f"--tensorboard needs TensorBoard, which is not installed: "
                          f"{INSTALL_HINT}")  # fmt: skip
    return bool(wanted)


def _summary_writer_class():
    if not tensorboard_installed():
        raise KartrlError(f"TensorBoard is not installed: {INSTALL_HINT}")
    from torch.utils.tensorboard import SummaryWriter  # lazy: optional dependency (tensorboard)

    return SummaryWriter


def _number(value: Any) -> float | None:
    """``value`` as a float, or ``None`` when it is missing (NaN, infinite or absent)."""
    if value is None:
        return None
    value = float(value)
    return value if math.isfinite(value) else None


class TensorBoardWriter(Progress):
    """Writes a run's scalars (:data:`TAGS`) to a TensorBoard log folder as training reports them.

    Args:
        log_dir: the folder of the event files (a run's ``tb/``); made if missing.
        resumed_at: on a resume, the step it resumes from: TensorBoard then hides the events
            after it that the interrupted process wrote (the rows the run store dropped).
        update_bin: env steps whose updates are averaged into one point of ``train/*``.
        finish_window: episodes in the ``episode/finish_rate`` moving mean.
        flush_secs: how often the writer's background thread flushes to disk.
    """

    def __init__(
        self,
        log_dir: str | Path,
        *,
        resumed_at: int | None = None,
        update_bin: int = 100,
        finish_window: int = 20,
        flush_secs: float = 10.0,
    ):
        if update_bin < 1 or finish_window < 1:
            raise ValueError("update_bin and finish_window must be at least 1")
        writer_class = _summary_writer_class()
        self.log_dir = Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        purge = None if resumed_at is None else int(resumed_at) + 1
        self.writer = writer_class(str(self.log_dir), purge_step=purge, max_queue=1000,
                                   flush_secs=flush_secs)  # fmt: skip
        self.update_bin = int(update_bin)
        self.finishes: deque[bool] = deque(maxlen=int(finish_window))
        self._bin: int | None = None
        self._bin_step = 0
        self._bin_wall: float | None = None
        self._sums = dict.fromkeys(UPDATE_TAGS, 0.0)
        self._counts = dict.fromkeys(UPDATE_TAGS, 0)
        self._closed = False

    @property
    def finish_window(self) -> int:
        return int(self.finishes.maxlen or 0)

    def _scalar(self, tag: str, value: Any, step: int, wall_time: Any = None) -> None:
        number = _number(value)
        if number is not None:
            self.writer.add_scalar(tag, number, int(step), walltime=_number(wall_time))

    # --- Progress -------------------------------------------------------------------------
    def episode(self, row: dict[str, Any]) -> None:
        step, wall = int(row["step"]), row.get("wall_time")
        finished = bool(row.get("finished", False))
        self.finishes.append(finished)
        self._scalar("episode/reward", row.get("reward"), step, wall)
        landmarks = row.get("landmarks", -1)
        if landmarks is not None and int(landmarks) >= 0:
            self._scalar("episode/landmarks", landmarks, step, wall)
        self._scalar("episode/finish_rate", sum(self.finishes) / len(self.finishes), step, wall)
        if finished:
            self._scalar("episode/race_time", row.get("race_time"), step, wall)
        self._scalar("train/epsilon", row.get("epsilon"), step, wall)

    def update(self, row: dict[str, Any], wall_time: float | None = None) -> None:
        """One learner update, averaged into its bin (``wall_time``: an export's own clock)."""
        step = int(row["step"])
        which = step // self.update_bin
        if self._bin is not None and which != self._bin:
            self._write_bin()
        self._bin, self._bin_step, self._bin_wall = which, step, wall_time
        for tag, column in UPDATE_TAGS.items():
            value = _number(row.get(column))
            if value is not None:
                self._sums[tag] += value
                self._counts[tag] += 1

    def _write_bin(self) -> None:
        for tag in UPDATE_TAGS:
            if self._counts[tag]:
                self._scalar(tag, self._sums[tag] / self._counts[tag], self._bin_step,
                             self._bin_wall)  # fmt: skip
            self._sums[tag], self._counts[tag] = 0.0, 0
        self._bin = None

    def throughput(self, row: dict[str, Any]) -> None:
        for tag, column in SPEED_TAGS.items():
            self._scalar(tag, row.get(column), row["step"], row.get("wall_time"))

    def evaluation(self, row: dict[str, Any]) -> None:
        for tag, column in EVAL_TAGS.items():
            self._scalar(tag, row.get(column), row["step"], row.get("wall_time"))

    def finish(self) -> None:
        """Write the last update bin and close the event file (called once, at the end)."""
        if self._closed:
            return
        if self._bin is not None:
            self._write_bin()
        self.writer.close()
        self._closed = True
