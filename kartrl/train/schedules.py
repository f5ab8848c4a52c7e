"""Step schedules: linear epsilon decay (1.0 -> 0.1, then 0.1) and importance-sampling beta."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["LinearSchedule", "epsilon_schedule", "beta_schedule"]


@dataclass(frozen=True)
class LinearSchedule:
    """``start`` at step 0, linearly to ``end`` at step ``duration``, then ``end``."""

    start: float
    end: float
    duration: int

    def __call__(self, step: int) -> float:
        if self.duration <= 0 or step >= self.duration:
            return self.end
        frac = max(step, 0) / self.duration
        return self.start + frac * (self.end - self.start)


def epsilon_schedule(explore) -> LinearSchedule:
    """The exploration schedule of a :class:`~kartrl.config.ExploreConfig` (per env step)."""
    return LinearSchedule(explore.eps_start, explore.eps_end, explore.eps_decay_steps)


def beta_schedule(replay_cfg, total_steps: int) -> LinearSchedule:
    """Importance-sampling exponent, ``beta_start`` -> ``beta_end`` over the whole run."""
    return LinearSchedule(replay_cfg.beta_start, replay_cfg.beta_end, total_steps)
