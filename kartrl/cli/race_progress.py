"""Progress of ``kartrl race`` and ``kartrl eval``: a bar per track and agent, race by race.

On a terminal each (track, agent) gets a rich bar that moves through the race in progress (the
env's ``info["progress"]``, 0 to 1 over the race, where it reports one), with ``race k/n``, the
last race's time (or DNF) as it ends, how many finished, and, when all are done, the mean time.
Anywhere else (a pipe, a log file) each race that ends prints one plain line instead. With
``--json`` the bars go to stderr, and only when it is a terminal: stdout holds nothing but JSON.
"""

from __future__ import annotations

from types import TracebackType

from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

__all__ = ["RaceProgress", "Series"]


def _seconds(value: float) -> str:
    return f"{value:.2f} s"


class Series:
    """The races of one agent on one track: pass :meth:`on_step` and :meth:`on_race` to
    :func:`kartrl.evaluate.protocol.race` (or :func:`~kartrl.evaluate.evaluation.evaluate`)."""

    def __init__(self, owner: RaceProgress, label: str, episodes: int):
        self.owner, self.label, self.episodes = owner, label, episodes
        self.times: list[float] = []
        self.ended = 0
        self._shown = -1.0
        self.task = None
        if owner.bars is not None:
            self.task = owner.bars.add_task(label, total=episodes, race=f"race 1/{episodes}",
                                            last="", done="")  # fmt: skip

    def on_step(self, i: int, info: dict) -> None:
        """After each step of race ``i``: move the bar through the race."""
        progress = info.get("progress")
        if self.task is None or progress is None:
            return
        at = i + min(1.0, max(0.0, float(progress)))
        if at - self._shown >= 0.01:  # redraw at most a hundred times a race
            self._shown = at
            self.owner.bars.update(self.task, completed=at)

    def on_race(self, i: int, record) -> None:
        """Race ``i`` ended: show its time (or DNF)."""
        self.ended = i + 1
        if record.finished:
            self.times.append(float(record.race_time))
            result = _seconds(record.race_time)
        else:
            result = f"[red]DNF[/] at {_seconds(record.race_time)}"
        finished = f"{len(self.times)}/{self.ended} finished"
        if self.task is None:
            if self.owner.lines is not None:
                self.owner.lines.print(f"{self.label} · race {self.ended}/{self.episodes}: "
                                       f"{result}", highlight=False)  # fmt: skip
            return
        if self.ended < self.episodes:
            last = f"last {result}"
        else:
            last = (
                f"mean {_seconds(sum(self.times) / len(self.times))}" if self.times else "no finish"
            )
        nxt = min(self.ended + 1, self.episodes)
        self._shown = float(self.ended)
        # drawn now, not at the next tick: a short next race would otherwise hide this result
        self.owner.bars.update(self.task, completed=self.ended, race=f"race {nxt}/{self.episodes}",
                               last=last, done=finished, refresh=True)  # fmt: skip


class RaceProgress:
    """Bars on a terminal console, plain lines on any other, nothing without one.

    Args:
        console: where to show progress (``None``: nowhere).
    """

    def __init__(self, console: Console | None):
        self.console = console
        terminal = console is not None and console.is_terminal and not console.is_dumb_terminal
        self.bars: Progress | None = None
        self.lines: Console | None = None if terminal else console
        if terminal:
            self.bars = Progress(
                TextColumn("[bold]{task.description}"),
                BarColumn(bar_width=30),
                TextColumn("{task.fields[race]}"),
                TextColumn("{task.fields[last]}"),
                TextColumn("[dim]{task.fields[done]}"),
                TimeElapsedColumn(),
                console=console,
            )

    @classmethod
    def for_output(cls, console: Console, err_console: Console, as_json: bool) -> RaceProgress:
        """Progress on ``console``; with ``as_json`` on ``err_console``, when a terminal."""
        if not as_json:
            return cls(console)
        return cls(err_console if err_console.is_terminal else None)

    def series(self, track: str, agent: str, episodes: int) -> Series:
        """A new bar (or line prefix) for ``agent`` on ``track``."""
        return Series(self, f"{track} · {agent}", episodes)

    def note(self, text: str) -> None:
        """A line above the bars (nothing when progress goes nowhere)."""
        if self.console is not None:
            self.console.print(text, highlight=False)

    def __enter__(self) -> RaceProgress:
        if self.bars is not None:
            self.bars.start()
        return self

    def __exit__(self, kind: type | None, exc: BaseException | None, tb: TracebackType | None):
        if self.bars is not None:
            self.bars.stop()
