"""The one way the core reports: a progress/log object with no-op methods.

Training code never prints. It calls these methods and a front end decides what to show: the
CLI draws a rich live panel, tests use :class:`RecordingProgress`, and a plain :class:`Progress`
discards everything.

Call order: ``start`` once, then any number of ``episode`` / ``update`` / ``evaluation`` /
``status`` / ``message`` calls, then ``finish`` once (also after a stop request or an error).
:class:`Fanout` passes every call on to several receivers: the training loop tells one object,
and the run store (:class:`kartrl.runs.RunStore`, a receiver like any other) and the screen both
hear it.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

__all__ = ["Fanout", "Progress", "RecordingProgress", "StopFlag", "should_stop"]


class _StopEvent(Protocol):
    def is_set(self) -> bool: ...


StopFlag = _StopEvent | Callable[[], bool] | None
"""How a caller asks a long job to stop: a ``threading.Event``, a callable, or ``None``."""


def should_stop(stop: StopFlag) -> bool:
    """Whether ``stop`` asks to stop now."""
    if stop is None:
        return False
    if hasattr(stop, "is_set"):
        return bool(stop.is_set())
    return bool(stop())


class Progress:
    """Base class: every method is a no-op; override the ones you need."""

    def start(self, total_steps: int) -> None:
        """Training is about to run ``total_steps`` env steps (counting from step 0)."""

    def episode(self, row: dict[str, Any]) -> None:
        """An episode ended; ``row`` has :data:`kartrl.runs.EPISODE_FIELDS`."""

    def update(self, row: dict[str, Any]) -> None:
        """A learner update happened; ``row`` has :data:`kartrl.runs.UPDATE_FIELDS`."""

    def evaluation(self, row: dict[str, Any]) -> None:
        """A checkpoint was raced greedily; ``row`` has :data:`kartrl.runs.EVAL_FIELDS`."""

    def throughput(self, row: dict[str, Any]) -> None:
        """How fast the run goes (every few seconds); :data:`kartrl.runs.THROUGHPUT_FIELDS`."""

    def status(self, **fields: Any) -> None:
        """Periodic counters: ``step``, ``episodes``, ``updates``, ``epsilon``,
        ``steps_per_s``, ``updates_per_s``, ``replay_frames``, ``replay_ratio``, ``actors``,
        ``envs`` (about twice a second)."""

    def message(self, text: str) -> None:
        """A one-line human-readable note (checkpoint written, stop requested, ...)."""

    def finish(self) -> None:
        """Training ended (normally, by a stop request, or by an error)."""


def _to_each(method: str) -> Callable[..., None]:
    def call(self: Fanout, *args: Any, **kwargs: Any) -> None:
        for receiver in self.receivers:
            getattr(receiver, method)(*args, **kwargs)

    call.__name__ = method
    call.__doc__ = f"``{method}`` on every receiver."
    return call


class Fanout(Progress):
    """Passes every call on to each of ``receivers``, in order."""

    def __init__(self, *receivers: Progress):
        self.receivers = receivers

    start = _to_each("start")
    episode = _to_each("episode")
    update = _to_each("update")
    evaluation = _to_each("evaluation")
    throughput = _to_each("throughput")
    status = _to_each("status")
    message = _to_each("message")
    finish = _to_each("finish")


class RecordingProgress(Progress):
    """Keeps everything it is told, for tests and notebooks."""

    def __init__(self) -> None:
        self.total_steps: int | None = None
        self.episodes: list[dict[str, Any]] = []
        self.updates: list[dict[str, Any]] = []
        self.evaluations: list[dict[str, Any]] = []
        self.statuses: list[dict[str, Any]] = []
        self.messages: list[str] = []
        self.finished = False

    def start(self, total_steps: int) -> None:
        self.total_steps = total_steps

    def episode(self, row: dict[str, Any]) -> None:
        self.episodes.append(dict(row))

    def update(self, row: dict[str, Any]) -> None:
        self.updates.append(dict(row))

    def evaluation(self, row: dict[str, Any]) -> None:
        self.evaluations.append(dict(row))

    def status(self, **fields: Any) -> None:
        self.statuses.append(fields)

    def message(self, text: str) -> None:
        self.messages.append(text)

    def finish(self) -> None:
        self.finished = True
