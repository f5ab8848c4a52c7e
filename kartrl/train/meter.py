"""How fast a run goes: steps and updates per second for the live panel, and a row of the run's
``throughput`` table every few seconds (:data:`kartrl.runs.THROUGHPUT_FIELDS`)."""

from __future__ import annotations

import time

__all__ = ["Throughput", "report_status"]


class Throughput:
    """Steps and updates per second, for the panel (twice a second) and the run's
    ``throughput`` table (a row every ``row_every`` seconds)."""

    def __init__(self, steps: int, updates: int, row_every: float = 10.0):
        self.last = self.last_row = time.monotonic()
        self.steps, self.updates, self.row_every = steps, updates, row_every

    def due(self, every: float = 0.5) -> bool:
        return time.monotonic() - self.last >= every

    def rates(self, steps: int, updates: int) -> tuple[float, float]:
        """Rates since the last call."""
        now = time.monotonic()
        dt = max(now - self.last, 1e-9)
        rates = ((steps - self.steps) / dt, (updates - self.updates) / dt)
        self.last, self.steps, self.updates = now, steps, updates
        return rates

    def row_due(self, force: bool = False) -> bool:
        """Whether a throughput row is due (and, if so, the next one starts counting now)."""
        if not force and time.monotonic() - self.last_row < self.row_every:
            return False
        self.last_row = time.monotonic()
        return True


def report_status(report, meter, steps, learner, epsilon, replay, ratio, cfg, last=False) -> None:
    """The panel's counters, and a throughput row when one is due (always with ``last``)."""
    steps_per_s, updates_per_s = meter.rates(steps, learner.updates)
    measured = ratio.measured(replay.inserted, learner.updates)
    envs = cfg.run.num_envs * max(1, cfg.run.actors)
    report.status(step=steps, episodes=learner.episodes, updates=learner.updates,
                  epsilon=epsilon, steps_per_s=steps_per_s, updates_per_s=updates_per_s,
                  replay_frames=len(replay), replay_ratio=measured, actors=cfg.run.actors,
                  envs=envs)  # fmt: skip
    if meter.row_due(force=last):
        report.throughput({"step": steps, "wall_time": time.time(), "env_steps_per_s": steps_per_s,
                           "updates_per_s": updates_per_s, "replay_ratio": measured,
                           "actors": cfg.run.actors, "envs": envs})  # fmt: skip
