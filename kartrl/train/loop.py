"""The training loop, top to bottom (after CleanRL's single readable loop).

    env  = env_factory()                       # any Gymnasium env with (H, W) uint8 frames
    learner, replay, actor = ...
    for step in range(start, total_steps):
        epsilon = schedule(step)
        actor.step(epsilon)                    # act, store (o, a, r, done) in the replay
        if step >= learning_starts and step % train_every == 0:
            learner.update(replay.sample(...)) # one gradient step on a minibatch of sequences
        checkpoint every checkpoint_every steps (greedy evaluation first, when
        run.eval_episodes > 0; checkpoints/best names the best); stop early when asked
    final checkpoint

Everything is reported once, to a :class:`~kartrl.progress.Progress` object: the caller's, and,
when a :class:`~kartrl.runs.RunStore` is given, the run folder too (a
:class:`~kartrl.progress.Fanout` of both). The loop never prints.

Stopping: pass a ``threading.Event`` (or any zero-argument callable returning ``True`` to stop).
The CLI sets it from a SIGINT handler; the loop then finishes the current step, writes a final
checkpoint and returns with ``stopped=True``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from kartrl.config import Config
from kartrl.envs.factory import EnvFactory
from kartrl.machine import use_threads
from kartrl.progress import Fanout, Progress, StopFlag, should_stop
from kartrl.replay import SequenceReplay
from kartrl.runs import RunStore
from kartrl.train.actor import Actor
from kartrl.train.learner import Learner
from kartrl.train.schedules import beta_schedule, epsilon_schedule
from kartrl.train.validation import best_row, greedy_evaluation, rank
from kartrl.train.warm_start import load_warm_start

__all__ = ["TrainResult", "train", "seed_everything"]


@dataclass
class TrainResult:
    """How a training run ended."""

    steps: int
    episodes: int
    updates: int
    stopped: bool
    checkpoint: Path | None
    learner: Learner


def seed_everything(seed: int) -> np.random.Generator:
    """Seed torch and return the numpy generator the loop uses for sampling and exploration."""
    torch.manual_seed(seed)
    return np.random.default_rng(seed)


def discrete_actions(env: gym.Env) -> int:
    """The size of ``env``'s ``Discrete`` action space (a :class:`ValueError` for any other)."""
    if not isinstance(env.action_space, gym.spaces.Discrete):
        raise ValueError(f"need a Discrete action space, got {env.action_space}")
    return int(env.action_space.n)


def train(
    cfg: Config,
    env_factory: EnvFactory,
    *,
    progress: Progress | None = None,
    run: RunStore | None = None,
    stop: StopFlag = None,
    resume: bool = False,
) -> TrainResult:
    """Train a DRQN on the env from ``env_factory`` as configured by ``cfg``.

    Args:
        cfg: full configuration.
        env_factory: callable returning a Gymnasium env with ``(H, W)`` uint8 observations
            matching ``cfg.env`` and a ``Discrete`` action space. It is called without
            arguments, except for the training env with ``env.stall_seconds > 0``
            (``env_factory(stall_seconds=...)``); the evaluation env always gets none.
        progress: receives episode rows, update rows, evaluations, status and messages.
        run: run folder to write tables and checkpoints to (``None``: nothing is written).
        stop: stop flag (``threading.Event`` or callable); checked after every env step.
        resume: continue ``run`` from its newest resumable checkpoint: learner, optimiser,
            replay contents, random states, the episode in progress and the step counter are
            restored, and table rows written after that checkpoint are dropped. With the same
            config (``total_steps`` may grow), the result equals an uninterrupted run. A run
            stopped before its first checkpoint starts again from step 0.

    Returns:
        a :class:`TrainResult` with the counters, the learner and the last checkpoint path.
    """
    e, r = cfg.env, cfg.run
    progress = progress or Progress()
    report = Fanout(progress, run) if run is not None else progress
    use_threads(r.torch_threads)
    rng = seed_everything(r.seed)

    # --- build: env, learner (online + target nets), replay, actor -------------------------
    env = env_factory(stall_seconds=e.stall_seconds) if e.stall_seconds > 0 else env_factory()
    n_actions = discrete_actions(env)
    learner = Learner(cfg, n_actions)
    replay = SequenceReplay(cfg.replay, cfg.obs_shape, learner.policy.hidden)
    actor = Actor(
        env, learner.policy, replay, rng, cfg.obs_shape,
        e.stall_is_terminal, e.finish_is_terminal, e.reward_clip,
    )  # fmt: skip
    epsilon_at = epsilon_schedule(cfg.explore)
    beta_at = beta_schedule(cfg.replay, r.total_steps)

    eval_env: gym.Env | None = None
    best: dict[str, Any] | None = None

    def checkpoint(step: int, epsilon: float, evaluate: bool = True) -> Path | None:
        nonlocal eval_env, best
        if run is None:
            return None
        row = None
        if evaluate and r.eval_episodes > 0:
            if eval_env is None:
                eval_env = env_factory()
            row = greedy_evaluation(learner.policy, eval_env, r.eval_episodes, r.eval_seed, step)
            report.evaluation(row)
            report.message(
                f"evaluation at step {step:,}: {r.eval_episodes - row['dnf']}/{r.eval_episodes} "
                f"finished, mean reward {row['reward_mean']:.1f}"
            )
        path = run.save_checkpoint(
            step,
            keep=r.keep_checkpoints,
            config=cfg,
            n_actions=n_actions,
            learner=learner.state_dict(),
            epsilon=epsilon,
            torch_rng=torch.get_rng_state(),
            numpy_rng=rng.bit_generator.state,
            actor=actor.state_dict(),
            replay_state=replay.state_dict(),
        )
        report.message(f"checkpoint {path.name}")
        if row is not None and (best is None or rank(row) > rank(best)):
            best = row
            run.set_best(path)
            report.message(f"best so far: {path.name}")
        return path

    # --- start: fresh, from a warm start, or where the run stopped ---------------------------
    start, notes = 0, []
    point = run.resume_point() if resume and run is not None else None
    if resume and run is None:
        raise ValueError("resume=True needs the run to resume")
    if point is not None and point.checkpoint is not None:
        ckpt = point.checkpoint
        learner.load_state_dict(ckpt.learner_state)
        replay.load_state_dict(point.replay_state)
        rng.bit_generator.state = ckpt.rng["numpy"]
        if ckpt.rng["torch"] is not None:
            torch.set_rng_state(ckpt.rng["torch"])
        actor.load_state_dict(ckpt.actor or {})
        start = ckpt.step
        notes = [f"passed over {s}" for s in point.skipped]
        notes.append(f"resumed from {ckpt.path.name} at step {start:,}")
    else:
        if point is not None:
            notes.append("no checkpoint yet: starting again from step 0")
        if r.init_from:
            warm = load_warm_start(cfg, n_actions)
            moments = warm.optimizer_state if r.init_optimizer else None
            learner.start_from(warm.model.state_dict(), moments)
            notes.append(f"network from {r.init_from} (step {warm.step:,})")
        actor.reset(seed=r.seed)
    if point is not None:
        run.truncate_after(start)
        run.remove_temporaries()
        best = best_row(run.read_table("evaluations"), r.eval_episodes, r.eval_seed, start)
        run.set_best(run.checkpoint_path(best["step"]) if best is not None else None)
    report.start(r.total_steps)
    for note in notes:
        report.message(note)

    steps_done, stopped, last_ckpt, epsilon = start, False, None, epsilon_at(start)
    started = last_status = time.monotonic()
    status_step, status_updates = start, learner.updates
    lr = cfg.learner
    try:
        for step in range(start, r.total_steps):
            epsilon = epsilon_at(step)
            result = actor.step(epsilon, step=step + 1)
            if result.done:
                learner.on_episode_end()
                report.episode(result.episode)

            # ALGO LOGIC: one learner update every train_every env steps after the warm-up
            if step >= lr.learning_starts and step % lr.train_every == 0 and replay.num_sequences:
                batch = replay.sample(lr.batch_size, rng, beta=beta_at(step))
                info = learner.update(batch)
                replay.update_priorities(batch, info.abs_td)
                report.update({"step": step + 1, "loss": info.loss, "mean_q": info.mean_q,
                               "td_error": info.td_error, "grad_norm": info.grad_norm,
                               "lr": info.lr})  # fmt: skip

            if r.checkpoint_every and (step + 1) % r.checkpoint_every == 0:
                last_ckpt = checkpoint(step + 1, epsilon)

            now = time.monotonic()
            if now - last_status >= 0.5:
                dt = now - last_status
                report.status(
                    step=step + 1,
                    episodes=learner.episodes,
                    updates=learner.updates,
                    epsilon=epsilon,
                    steps_per_s=(step + 1 - status_step) / dt,
                    updates_per_s=(learner.updates - status_updates) / dt,
                    replay_frames=len(replay),
                )
                last_status, status_step, status_updates = now, step + 1, learner.updates

            steps_done = step + 1
            if should_stop(stop):
                stopped = True
                report.message(f"stop requested at step {step + 1}; saving")
                break
        if last_ckpt is None or not last_ckpt.name.endswith(f"{steps_done:08d}.h5"):
            last_ckpt = checkpoint(steps_done, epsilon, evaluate=not stopped) or last_ckpt
        elapsed = time.monotonic() - started
        report.message(
            f"{steps_done} steps, {learner.episodes} episodes, {learner.updates} updates "
            f"in {elapsed:.1f} s"
        )
    finally:
        env.close()
        if eval_env is not None:
            eval_env.close()
        report.finish()
    return TrainResult(steps_done, learner.episodes, learner.updates, stopped, last_ckpt, learner)
