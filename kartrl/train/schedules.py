"""Step schedules: linear epsilon decay (1.0 -> 0.1, then 0.1, or a second decay late in the
run), importance-sampling beta and the learner's step size."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "Exploration",
    "LinearSchedule",
    "ThenSchedule",
    "apex_epsilons",
    "beta_schedule",
    "epsilon_schedule",
    "lr_schedule",
]


@dataclass(frozen=True)
class LinearSchedule:
    """``start`` until step ``delay``, linearly to ``end`` over the next ``duration`` steps,
    then ``end``."""

    start: float
    end: float
    duration: int
    delay: int = 0

    def __call__(self, step: int) -> float:
        step -= self.delay
        if self.duration <= 0 or step >= self.duration:
            return self.end
        frac = max(step, 0) / self.duration
        return self.start + frac * (self.end - self.start)


@dataclass(frozen=True)
class ThenSchedule:
    """``first`` before step ``then.delay``, ``then`` from it on."""

    first: LinearSchedule
    then: LinearSchedule

    def __call__(self, step: int) -> float:
        return self.first(step) if step < self.then.delay else self.then(step)


def epsilon_schedule(explore) -> LinearSchedule | ThenSchedule:
    """The exploration schedule of a :class:`~kartrl.config.ExploreConfig` (per env step): the
    decay to ``eps_end`` and, with ``eps_late_steps``, a second one to ``eps_late_end`` that
    starts from wherever the first stands at ``eps_late_start``."""
    first = LinearSchedule(explore.eps_start, explore.eps_end, explore.eps_decay_steps)
    if explore.eps_late_steps <= 0:
        return first
    start = explore.eps_late_start
    late = LinearSchedule(first(start), explore.eps_late_end, explore.eps_late_steps, start)
    return ThenSchedule(first, late)


def beta_schedule(replay_cfg, total_steps: int) -> LinearSchedule:
    """Importance-sampling exponent, ``beta_start`` -> ``beta_end`` over the whole run."""
    return LinearSchedule(replay_cfg.beta_start, replay_cfg.beta_end, total_steps)


def lr_schedule(learner_cfg) -> LinearSchedule | None:
    """The step size per env step: ``lr`` until ``lr_decay_start``, then linearly to ``lr_end``
    over ``lr_decay_steps``; ``None`` when it is constant (the optimiser keeps ``lr``)."""
    t = learner_cfg
    if t.lr_decay_steps <= 0:
        return None
    return LinearSchedule(t.lr, t.lr_end, t.lr_decay_steps, delay=t.lr_decay_start)


def apex_epsilons(base: float, alpha: float, n: int) -> np.ndarray:
    """Ape-X's fixed rates: env ``i`` of ``n`` explores at ``base ** (1 + alpha * i / (n - 1))``
    (``base`` for a single env)."""
    i = np.arange(n)
    return base ** (1 + alpha * i / max(1, n - 1))


class Exploration:
    """The exploration rate of each of ``n`` envs at an env step: the linear schedule for all,
    or with ``explore.per_env`` Ape-X's fixed rates; envs ``first .. first + n - 1`` of ``total``
    (an actor process's share of all envs)."""

    def __init__(self, explore, n: int, first: int = 0, total: int | None = None):
        self.per_env = bool(explore.per_env)
        self.schedule = epsilon_schedule(explore)
        rates = apex_epsilons(explore.apex_base, explore.apex_alpha, total or n)
        self.rates = rates[first : first + n]

    def __call__(self, step: int) -> float | np.ndarray:
        return self.rates if self.per_env else self.schedule(step)
