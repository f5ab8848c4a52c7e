"""The terminal front end of training: a rich live panel over :class:`kartrl.progress.Progress`."""

from __future__ import annotations

import time
from collections import deque
from typing import Any

from rich.console import Console, Group
from rich.live import Live
from rich.panel import Panel
from rich.progress_bar import ProgressBar
from rich.table import Table

from kartrl.progress import Progress


def _eta(seconds: float | None) -> str:
    if seconds is None or seconds != seconds or seconds == float("inf"):
        return "—"
    h, rest = divmod(int(seconds), 3600)
    m, s = divmod(rest, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"


class LivePanel(Progress):
    """Steps, episodes, ε, reward, landmarks, laps, loss, speed and ETA, redrawn in place.

    On a console that is not a terminal (``kartrl train ... | tee log``) nothing can be redrawn:
    each message is printed as a line when it comes, and the panel once, whole, at the end.

    Args:
        console: where to draw.
        title: shown on the panel's border (track, preset, run folder).
        window: episodes and updates averaged for the "recent" figures.
    """

    def __init__(self, console: Console, title: str, window: int = 20):
        self.console = console
        self.title = title
        self.total = 0
        self.first_step = 0
        self.fields: dict[str, Any] = {}
        self.rewards: deque[float] = deque(maxlen=window)
        self.landmarks: deque[int] = deque(maxlen=window)
        self.finishes: deque[bool] = deque(maxlen=window)
        self.losses: deque[float] = deque(maxlen=window * 5)
        self.last: dict[str, Any] | None = None
        self.best_landmarks = 0
        self.first_finish: int | None = None
        self.episodes_seen = 0
        self.notes: deque[str] = deque(maxlen=3)
        self.started = time.monotonic()
        self.live: Live | None = None

    # --- Progress ------------------------------------------------------------------------
    def start(self, total_steps: int) -> None:
        self.total = total_steps
        self.started = time.monotonic()
        if not self.console.is_terminal:
            return
        self.live = Live(
            self._render(), console=self.console, refresh_per_second=2, transient=False
        )
        self.live.start()

    def episode(self, row: dict[str, Any]) -> None:
        self.episodes_seen += 1
        self.last = row
        self.rewards.append(float(row["reward"]))
        self.landmarks.append(int(row["landmarks"]))
        self.finishes.append(bool(row["finished"]))
        self.best_landmarks = max(self.best_landmarks, int(row["landmarks"]))
        if row["finished"] and self.first_finish is None:
            self.first_finish = self.episodes_seen
            self.notes.append(
                f"first finished race: episode {self.episodes_seen}, "
                f"{float(row['race_time']):.2f} s"
            )

    def update(self, row: dict[str, Any]) -> None:
        self.losses.append(float(row["loss"]))

    def status(self, **fields: Any) -> None:
        if not self.fields and "step" in fields:
            self.first_step = int(fields["step"])
        self.fields.update(fields)
        if self.live is not None:
            self.live.update(self._render())

    def message(self, text: str) -> None:
        self.notes.append(text)
        if self.live is not None:
            self.live.update(self._render())
        elif not self.console.is_terminal:
            self.console.print(text, highlight=False, markup=False, soft_wrap=True)

    def finish(self) -> None:
        if self.live is not None:
            self.live.update(self._render())
            self.live.stop()
            self.live = None
        elif not self.console.is_terminal:
            self.notes.clear()  # printed as they came
            self.console.print(self._render())

    # --- drawing -------------------------------------------------------------------------
    def _render(self) -> Panel:
        f = self.fields
        step = int(f.get("step", 0))
        sps = float(f.get("steps_per_s", 0.0))
        eta = (self.total - step) / sps if sps > 0 else None
        grid = Table.grid(padding=(0, 1))
        for _ in range(3):
            grid.add_column(justify="right", style="bold")
            grid.add_column(justify="left", min_width=14)

        def mean(values) -> str:
            return f"{sum(values) / len(values):.2f}" if values else "—"

        last = self.last or {}
        grid.add_row(
            "step", f"{step:,}/{self.total:,}",
            "episodes", f"{int(f.get('episodes', self.episodes_seen)):,}",
            "ε", f"{float(f.get('epsilon', 1.0)):.3f}",
        )  # fmt: skip
        grid.add_row(
            "reward", f"{float(last.get('reward', 0.0)):.1f} ~{mean(self.rewards)}",
            "landmarks", f"{last.get('landmarks', 0)} (best {self.best_landmarks})",
            "laps", f"{last.get('laps', 0)}, {sum(self.finishes)}/{len(self.finishes)} fin.",
        )  # fmt: skip
        grid.add_row(
            "loss", mean(self.losses),
            "steps/s", f"{sps:,.0f} · {float(f.get('updates_per_s', 0.0)):,.1f} upd/s",
            "ETA", _eta(eta),
        )  # fmt: skip
        ratio = float(f.get("replay_ratio", float("nan")))
        actors = int(f.get("actors", 0))
        grid.add_row(
            "acting", (f"{actors} actors, " if actors else "in-process, ")
            + f"{int(f.get('envs', 1))} envs",
            "replay", f"{int(f.get('replay_frames', 0)):,} frames",
            "ratio", "—" if ratio != ratio else f"{ratio:.2f} sampled/frame",
        )  # fmt: skip
        bar = ProgressBar(total=max(1, self.total), completed=step, width=60)
        bar_row = Table.grid()
        bar_row.add_row(bar)  # a grid row ends its line; a bare bar would run into the notes
        parts = [grid, bar_row] + [f"[dim]{note}[/]" for note in self.notes]
        return Panel(Group(*parts), title=self.title, title_align="left")


class MessageLog(Progress):
    """One printed line per message (for jobs made of a few long rounds, like DAgger)."""

    def __init__(self, console: Console, title: str):
        self.console = console
        self.title = title

    def start(self, total_steps: int) -> None:
        self.console.rule(self.title)

    def message(self, text: str) -> None:
        self.console.print(text, highlight=False)
