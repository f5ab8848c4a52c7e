"""The single-process training loop, top to bottom (after CleanRL's single readable loop).

    envs = N envs from env_factory             # any Gymnasium env with (H, W) uint8 frames
    learner, replay, actor = ...
    while steps < total_steps:
        epsilon = schedule(steps)
        actor.step(epsilon)                    # N envs act, (o, a, r, done) go to the replay
        steps += N
        for each update the replay ratio asks for:
            learner.update(replay.sample(...)) # one gradient step on a minibatch of sequences
        checkpoint every checkpoint_every steps (greedy evaluation first, when
        run.eval_episodes > 0; checkpoints/best names the best); stop early when asked
    final checkpoint

It is deterministic and resumes exactly, and it is the reference the distributed loop
(:mod:`kartrl.train.distributed`, actor processes on Ray) is measured against. Everything is
reported once, to a :class:`~kartrl.progress.Progress` object: the caller's, and, when a
:class:`~kartrl.runs.RunStore` is given, the run folder too (a
:class:`~kartrl.progress.Fanout` of both). The loop never prints.

Stopping: pass a ``threading.Event`` (or any zero-argument callable returning ``True`` to stop).
The CLI sets it from a SIGINT handler; the loop then finishes the current step, writes a final
checkpoint and returns with ``stopped=True``.
"""

from __future__ import annotations

import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

from kartrl.config import Config
from kartrl.envs.factory import EnvFactory
from kartrl.machine import use_threads
from kartrl.progress import Fanout, Progress, StopFlag, should_stop
from kartrl.replay import SequenceReplay
from kartrl.runs import RunStore
from kartrl.train.actor import Actor, make_vector_env
from kartrl.train.keeper import RunKeeper, TrainResult, discrete_actions, seed_everything
from kartrl.train.learner import Learner
from kartrl.train.limiter import ReplayRatio
from kartrl.train.meter import Throughput, report_status
from kartrl.train.schedules import Exploration, beta_schedule

__all__ = ["TrainResult", "train"]


def train(
    cfg: Config,
    env_factory: EnvFactory,
    *,
    progress: Progress | None = None,
    run: RunStore | None = None,
    stop: StopFlag = None,
    resume: bool = False,
) -> TrainResult:
    """Train a DRQN on envs from ``env_factory`` as configured by ``cfg``.

    With ``run.actors > 0`` this hands over to :func:`kartrl.train.distributed.train_distributed`
    (actor processes on Ray); otherwise everything runs here.

    Args:
        cfg: full configuration.
        env_factory: callable returning a Gymnasium env with ``(H, W)`` uint8 observations
            matching ``cfg.env`` and a ``Discrete`` action space. It is called without
            arguments, except for the training envs with ``env.stall_seconds > 0``
            (``env_factory(stall_seconds=...)``); the evaluation env always gets none.
        progress: receives episode rows, update rows, evaluations, status and messages.
        run: run folder to write tables and checkpoints to (``None``: nothing is written).
        stop: stop flag (``threading.Event`` or callable); checked after every step.
        resume: continue ``run`` from its newest resumable checkpoint: learner, optimiser,
            replay contents, random states, the episodes in progress and the step counter are
            restored, and table rows written after that checkpoint are dropped. With the same
            config (``total_steps`` may grow), the result equals an uninterrupted run. A run
            stopped before its first checkpoint starts again from step 0.

    Returns:
        a :class:`TrainResult` with the counters, the learner and the last checkpoint path.
    """
    if cfg.run.actors > 0:
        from kartrl.train.distributed import train_distributed  # lazy: optional dependency (ray)

        return train_distributed(cfg, env_factory, progress=progress, run=run, stop=stop,
                                 resume=resume)  # fmt: skip
    e, r, lr = cfg.env, cfg.run, cfg.learner
    progress = progress or Progress()
    report = Fanout(progress, run) if run is not None else progress
    use_threads(r.torch_threads)
    rng = seed_everything(r.seed)
    n = r.num_envs

    # --- build: envs, learner (online + target nets), replay, actor -------------------------
    def training_env() -> gym.Env:
        return env_factory(stall_seconds=e.stall_seconds) if e.stall_seconds else env_factory()

    envs = make_vector_env(training_env, n)
    n_actions = discrete_actions(envs.single_action_space)
    learner = Learner(cfg, n_actions)
    replay = SequenceReplay(cfg.replay, cfg.obs_shape, learner.policy.hidden, streams=n)
    rngs = [rng] if n == 1 else rng.spawn(n)  # one env keeps the loop's own generator
    actor = Actor(envs, learner.policy, replay, rngs, cfg.obs_shape,
                  e.stall_is_terminal, e.finish_is_terminal, e.reward_clip)  # fmt: skip
    explore = Exploration(cfg.explore, n)
    beta_at = beta_schedule(cfg.replay, r.total_steps)
    ratio = ReplayRatio(cfg)
    keeper = RunKeeper(cfg, run, report, env_factory, n_actions)

    def save(step: int, evaluate: bool = True) -> Path | None:
        return keeper.save(step, learner, epsilon=float(np.mean(explore(step))), rng=rng,
                           actor=actor.state_dict(), replay_state=replay.state_dict(),
                           evaluate=evaluate)  # fmt: skip

    def update(step: int) -> None:
        """One gradient step, after env step ``step`` (its row says ``step + n``)."""
        batch = replay.sample(lr.batch_size, rng, beta=beta_at(step))
        info = learner.update(batch)
        replay.update_priorities(batch, info.abs_td)
        report.update({"step": step + n, "loss": info.loss, "mean_q": info.mean_q,
                       "td_error": info.td_error, "grad_norm": info.grad_norm,
                       "lr": info.lr})  # fmt: skip

    # --- start: fresh, from a warm start, or where the run stopped ---------------------------
    point, notes = keeper.begin(learner, resume)
    start = 0
    if point is not None and point.checkpoint is not None:
        ckpt = point.checkpoint
        replay.load_state_dict(point.replay_state)
        rng.bit_generator.state = ckpt.rng["numpy"]
        if ckpt.rng["torch"] is not None:
            torch.set_rng_state(ckpt.rng["torch"])
        actor.load_state_dict(ckpt.actor or {})
        start = ckpt.step
    else:
        actor.reset(seeds=r.seed)
    report.start(r.total_steps)
    for note in notes:
        report.message(note)

    steps, stopped = start, False
    started, meter = time.monotonic(), Throughput(start, learner.updates)
    every_update = not lr.replay_ratio  # the paper-style rule: one update every train_every
    try:
        while steps < r.total_steps:
            result = actor.step(explore(steps), step=steps + n)
            for row in result.episodes:
                learner.on_episode_end()
                report.episode(row)

            # ALGO LOGIC: the updates the replay ratio asks for, after the warm-up
            if every_update:
                due = sum(1 for s in range(steps, steps + n)
                          if s >= lr.learning_starts and s % lr.train_every == 0)  # fmt: skip
            else:
                due = ratio.updates_due(replay.inserted, learner.updates)
            for _ in range(due if replay.num_sequences else 0):
                update(steps)
            steps += n

            if (
                r.checkpoint_every
                and steps // r.checkpoint_every > (steps - n) // r.checkpoint_every
            ):
                save(steps)
            if meter.due():
                epsilon = float(np.mean(explore(steps)))
                report_status(report, meter, steps, learner, epsilon, replay, ratio, cfg)
            if should_stop(stop):
                stopped = True
                report.message(f"stop requested at step {steps}; saving")
                break
        epsilon = float(np.mean(explore(steps)))
        report_status(report, meter, steps, learner, epsilon, replay, ratio, cfg, last=True)
        if not keeper.saved_at(steps):
            save(steps, evaluate=not stopped)
        report.message(
            f"{steps} steps, {learner.episodes} episodes, {learner.updates} updates "
            f"in {time.monotonic() - started:.1f} s"
        )
    finally:
        envs.close()
        keeper.close()
        report.finish()
    return TrainResult(steps, learner.episodes, learner.updates, stopped, keeper.last, learner)
