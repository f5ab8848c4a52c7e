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

import gymnasium as gym

from kartrl.config import Config
from kartrl.envs.factory import EnvFactory
from kartrl.progress import Progress, StopFlag, should_stop
from kartrl.runs import RunStore
from kartrl.runs.store import ResumePoint
from kartrl.train.actor import Actor, make_vector_env
from kartrl.train.keeper import TrainResult, discrete_actions
from kartrl.train.session import Session

__all__ = ["TrainResult", "train"]


def train(
    cfg: Config,
    env_factory: EnvFactory,
    *,
    progress: Progress | None = None,
    run: RunStore | None = None,
    stop: StopFlag = None,
    resume: bool | ResumePoint = False,
) -> TrainResult:
    """Train a DRQN on envs from ``env_factory`` as configured by ``cfg``.

    With ``run.actors > 0`` this hands over to :func:`kartrl.train.distributed.train_distributed`
    (actor processes on Ray); otherwise everything runs here.

    Args:
        cfg: full configuration.
        env_factory: callable returning a Gymnasium env with ``(H, W)`` uint8 observations
            matching ``cfg.env`` and a ``Discrete`` action space. It is called without
            arguments, except for the training envs with ``env.stall_seconds`` or
            ``env.wall_seconds`` set (``env_factory(stall_seconds=...)``,
            :meth:`~kartrl.config.EnvConfig.training_env_kwargs`); the evaluation env always
            gets none.
        progress: receives episode rows, update rows, evaluations, status and messages.
        run: run folder to write tables and checkpoints to (``None``: nothing is written).
        stop: stop flag (``threading.Event`` or callable); checked after every step.
        resume: continue ``run`` from its newest resumable checkpoint (``True``, or the
            :class:`~kartrl.runs.store.ResumePoint` already read): learner, optimiser,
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
    e, r, lr, x = cfg.env, cfg.run, cfg.learner, cfg.explore
    n = r.num_envs

    # --- build: envs, then the learner, replay and the rest (session), then the actor ------
    def training_env() -> gym.Env:
        return env_factory(**e.training_env_kwargs())

    envs = make_vector_env(training_env, n)
    session = Session(cfg, env_factory, discrete_actions(envs.single_action_space), n,
                      progress, run)  # fmt: skip
    learner, replay, report = session.learner, session.replay, session.report
    rngs = [session.rng] if n == 1 else session.rng.spawn(n)  # one env: the loop's generator
    actor = Actor(envs, learner.policy, replay, rngs, cfg.obs_shape,
                  e.stall_is_terminal, e.finish_is_terminal, e.reward_clip,
                  hold_longest=x.hold_longest, hold_exponent=x.hold_exponent)  # fmt: skip

    # --- start: fresh, from a warm start, or where the run stopped ---------------------------
    point = session.begin(resume)
    if point is not None and point.checkpoint is not None:
        actor.load_state_dict(point.checkpoint.actor or {})
    else:
        actor.reset(seeds=r.seed)

    steps, stopped = (point.step if point else 0), False
    every_update = not lr.replay_ratio  # the paper-style rule: one update every train_every
    try:
        while steps < r.total_steps:
            result = actor.step(session.explore(steps), step=steps + n)
            for row in result.episodes:
                learner.on_episode_end()
                report.episode(row)

            # ALGO LOGIC: the updates the replay ratio asks for, after the warm-up
            if every_update:
                due = sum(1 for s in range(steps, steps + n)
                          if s >= lr.learning_starts and s % lr.train_every == 0)  # fmt: skip
            else:
                due = session.ratio.updates_due(replay.inserted, learner.updates)
            for _ in range(due if replay.num_sequences else 0):
                session.update(steps + n, beta_step=steps)
            steps += n

            if session.crossed(steps - n, steps):
                session.save(steps, actor.state_dict())
            session.status(steps)
            if should_stop(stop):
                stopped = True
                report.message(f"stop requested at step {steps}; saving")
                break
        return session.end(steps, stopped, actor.state_dict())
    finally:
        envs.close()
        session.close()
