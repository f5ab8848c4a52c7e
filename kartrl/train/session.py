"""What both training loops share once their envs are made: the learner, the replay, the random
generator, the schedules, the reports and the checkpoints (:class:`Session`).

:mod:`kartrl.train.loop` steps the envs itself; :mod:`kartrl.train.distributed` has actor
processes step them. Everything else a run does (an update with its priorities and its row, a
checkpoint with its evaluation, the panel's counters, the throughput rows, the end of the run)
is here, once.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from kartrl.config import Config
from kartrl.envs.factory import EnvFactory
from kartrl.machine import use_threads
from kartrl.progress import Fanout, Progress
from kartrl.replay import SequenceReplay
from kartrl.runs import RunStore
from kartrl.runs.store import ResumePoint
from kartrl.train.keeper import RunKeeper, TrainResult, seed_everything
from kartrl.train.learner import Learner
from kartrl.train.limiter import ReplayRatio
from kartrl.train.meter import Throughput, report_status
from kartrl.train.schedules import Exploration, beta_schedule, lr_schedule

__all__ = ["Session"]


class Session:
    """The learning side of a run.

    Args:
        cfg: the run's config (``run.torch_threads`` and ``run.seed`` are applied here).
        env_factory: makes the evaluation env.
        n_actions: the env's action count.
        streams: replay streams (one per env, over all actors).
        progress: the caller's receiver; with ``run`` the run store hears everything too.
        run: the run folder, or ``None``.
    """

    def __init__(
        self,
        cfg: Config,
        env_factory: EnvFactory,
        n_actions: int,
        streams: int,
        progress: Progress | None,
        run: RunStore | None,
    ):
        self.cfg = cfg
        progress = progress or Progress()
        self.report = Fanout(progress, run) if run is not None else progress
        use_threads(cfg.run.torch_threads)
        self.rng = seed_everything(cfg.run.seed)
        self.learner = Learner(cfg, n_actions)
        self.replay = SequenceReplay(cfg.replay, cfg.obs_shape, self.learner.policy.hidden,
                                     streams=streams)  # fmt: skip
        self.explore = Exploration(cfg.explore, streams)
        self.beta_at = beta_schedule(cfg.replay, cfg.run.total_steps)
        self.lr_at = lr_schedule(cfg.learner)
        self.ratio = ReplayRatio(cfg)
        self.keeper = RunKeeper(cfg, run, self.report, env_factory, n_actions)
        self.meter = Throughput(0, 0)
        self.started = time.monotonic()

    def begin(self, resume: bool | ResumePoint) -> ResumePoint | None:
        """Start or resume: the learner, the replay and the random states come back from the
        resume point (which is returned, for the caller's own part); the report starts."""
        point, notes = self.keeper.begin(self.learner, resume)
        if point is not None and point.checkpoint is not None:
            self.replay.load_state_dict(point.replay_state)
            # the snapshot's arrays are in the replay now: let go of them, or a resumed run
            # holds its replay twice for as long as it trains (the caller keeps the point)
            point.replay_state = None
            self.rng.bit_generator.state = point.checkpoint.rng["numpy"]
            if point.checkpoint.rng["torch"] is not None:
                torch.set_rng_state(point.checkpoint.rng["torch"])
        self.report.start(self.cfg.run.total_steps)
        for note in notes:
            self.report.message(note)
        self.meter = Throughput(point.step if point else 0, self.learner.updates)
        return point

    def update(self, row_step: int, beta_step: int | None = None) -> None:
        """One gradient step on a minibatch, priorities fed back, an update row at
        ``row_step`` (the importance-sampling exponent and the step size are those of
        ``beta_step``)."""
        step = row_step if beta_step is None else beta_step
        if self.lr_at is not None:
            self.learner.set_lr(self.lr_at(step))
        batch = self.replay.sample(self.cfg.learner.batch_size, self.rng, beta=self.beta_at(step))
        info = self.learner.update(batch)
        self.replay.update_priorities(batch, info.abs_td)
        self.report.update({"step": row_step, "loss": info.loss, "mean_q": info.mean_q,
                            "td_error": info.td_error, "grad_norm": info.grad_norm,
                            "lr": info.lr})  # fmt: skip

    def epsilon(self, step: int) -> float:
        return float(np.mean(self.explore(step)))

    def save(self, step: int, actor: dict[str, Any] | None, evaluate: bool = True) -> Path | None:
        """A checkpoint at ``step`` (an evaluation first when the run has them)."""
        return self.keeper.save(step, self.learner, epsilon=self.epsilon(step), rng=self.rng,
                                actor=actor, replay_state=self.replay.state_dict(),
                                evaluate=evaluate)  # fmt: skip

    def crossed(self, before: int, after: int) -> bool:
        """Whether a checkpoint falls in ``(before, after]`` env steps."""
        every = self.cfg.run.checkpoint_every
        return bool(every) and after // every > before // every

    def status(self, steps: int, last: bool = False) -> None:
        """The panel's counters (twice a second) and the throughput rows."""
        if last or self.meter.due():
            report_status(self.report, self.meter, steps, self.learner, self.epsilon(steps),
                          self.replay, self.ratio, self.cfg, last=last)  # fmt: skip

    def end(self, steps: int, stopped: bool, actor: dict[str, Any] | None) -> TrainResult:
        """The last counters, the last checkpoint (no evaluation after a stop), the run's end
        model (``run.end_average``, not after a stop) and a summary."""
        self.status(steps, last=True)
        if not self.keeper.saved_at(steps):
            self.save(steps, actor, evaluate=not stopped)
        if not stopped:
            self.keeper.end(self.learner)
        learner = self.learner
        self.report.message(
            f"{steps} steps, {learner.episodes} episodes, {learner.updates} updates "
            f"in {time.monotonic() - self.started:.1f} s"
        )
        return TrainResult(steps, learner.episodes, learner.updates, stopped, self.keeper.last,
                           learner)  # fmt: skip

    def close(self) -> None:
        self.keeper.close()
        self.report.finish()
