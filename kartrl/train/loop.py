"""The training loop, top to bottom (after CleanRL's single readable loop).

    env  = env_factory()                       # any Gymnasium env with (H, W) uint8 frames
    learner, replay, actor = ...
    for step in range(start, total_steps):
        epsilon = schedule(step)
        actor.step(epsilon)                    # act, store (o, a, r, done) in the replay
        if step >= learning_starts and step % train_every == 0:
            learner.update(replay.sample(...)) # one gradient step on a minibatch of sequences
        checkpoint every checkpoint_every steps (greedy evaluation first, when
        train.eval_episodes > 0; checkpoints/best names the best); stop early when asked
    final checkpoint

Everything is reported through a :class:`~kartrl.progress.Progress` object and, when a
:class:`~kartrl.runs.RunStore` is given, written to the run folder. The loop never prints.

Stopping: pass a ``threading.Event`` (or any zero-argument callable returning ``True`` to stop).
The CLI sets it from a SIGINT handler; the loop then finishes the current step, writes a final
checkpoint and returns with ``stopped=True``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from kartrl.config import Config
from kartrl.progress import Progress, StopFlag, should_stop
from kartrl.replay import SequenceReplay
from kartrl.runs import Checkpoint, RunStore, load_checkpoint
from kartrl.train.actor import Actor
from kartrl.train.learner import Learner
from kartrl.train.schedules import beta_schedule, epsilon_schedule
from kartrl.train.validation import best_row, greedy_evaluation, rank

__all__ = ["TrainResult", "train", "make_env_factory", "load_warm_start", "seed_everything"]

EnvFactory = Callable[..., gym.Env]


@dataclass
class TrainResult:
    """How a training run ended."""

    steps: int
    episodes: int
    updates: int
    stopped: bool
    checkpoint: Path | None
    learner: Learner


def make_env_factory(cfg: Config, render_mode: str | None = None, **env_kwargs: Any) -> EnvFactory:
    """A factory for the env of the config's env section (any kind, see
    :func:`kartrl.envs.adapters.make_agent_env`); ``env_kwargs`` add to ``cfg.env.kwargs``, and
    keyword arguments given to the factory add to both (``factory(stall_seconds=3)``)."""
    from kartrl.envs.adapters import make_agent_env, parse_env_kwargs

    kwargs = parse_env_kwargs(cfg.env.kwargs)  # fail at once on bad text
    if cfg.env.kind == "kart":
        kwargs = {"start_jitter": cfg.env.start_jitter, **kwargs}
    kwargs.update(env_kwargs)

    def factory(**extra: Any) -> gym.Env:
        env = make_agent_env(
            cfg.env.kind,
            track=cfg.env.track,
            obs_size=cfg.obs_shape,
            grayscale=True,
            frame_skip=cfg.env.frame_skip,
            action_set=cfg.env.action_set,
            seed=cfg.train.seed,
            render_mode=render_mode,
            env_kwargs={**kwargs, **extra},
        )
        if cfg.env.max_episode_steps is not None:
            env = gym.wrappers.TimeLimit(env, cfg.env.max_episode_steps)
        return env

    return factory


def load_warm_start(cfg: Config, n_actions: int) -> Checkpoint:
    """The checkpoint named by ``train.init_from``, checked against the config's network, the
    env's ``n_actions`` and, with ``train.init_optimizer``, its optimiser; a mismatch raises
    :class:`ValueError` (a bad file :class:`~kartrl.runs.RunError`)."""
    t = cfg.train
    warm = load_checkpoint(t.init_from, expect=cfg)
    if warm.n_actions != n_actions:
        raise ValueError(
            f"train.init_from={t.init_from}: {warm.n_actions} actions, the env has {n_actions}"
        )
    moments = (warm.optimizer_state or {}).get("state")
    if t.init_optimizer and (not moments or warm.config.train.optimizer != t.optimizer):
        raise ValueError(f"train.init_optimizer: {t.init_from} has no {t.optimizer} moments")
    return warm


def seed_everything(seed: int) -> np.random.Generator:
    """Seed torch and return the numpy generator the loop uses for sampling and exploration."""
    torch.manual_seed(seed)
    return np.random.default_rng(seed)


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
            arguments, except for the training env with ``train.stall_seconds > 0``
            (``env_factory(stall_seconds=...)``); the evaluation env always gets none.
        progress: receives episode rows, update rows, status and messages.
        run: run folder to write tables and checkpoints to (``None``: nothing is written).
        stop: stop flag (``threading.Event`` or callable); checked after every env step.
        resume: continue ``run`` from its newest resumable checkpoint: learner, optimiser,
            replay contents, random states, the episode in progress and the step counter are
            restored, and table rows written after that checkpoint are dropped. With the same
            config (``total_steps`` may grow), the result equals an uninterrupted run.

    Returns:
        a :class:`TrainResult` with the counters, the learner and the last checkpoint path.
    """
    progress = progress or Progress()
    t = cfg.train
    if t.torch_threads > 0:
        torch.set_num_threads(t.torch_threads)
    rng = seed_everything(t.seed)

    # --- build: env, learner (online + target nets), replay, actor -------------------------
    env = env_factory(stall_seconds=t.stall_seconds) if t.stall_seconds > 0 else env_factory()
    if not isinstance(env.action_space, gym.spaces.Discrete):
        raise ValueError(f"need a Discrete action space, got {env.action_space}")
    n_actions = int(env.action_space.n)
    learner = Learner(cfg, n_actions)
    replay = SequenceReplay(cfg.replay, cfg.obs_shape, learner.online.hidden)
    actor = Actor(
        env, learner.online, replay, rng, cfg.obs_shape,
        t.stall_is_terminal, t.finish_is_terminal, t.reward_clip,
    )  # fmt: skip
    epsilon_at = epsilon_schedule(t)
    beta_at = beta_schedule(cfg.replay, t.total_steps)

    eval_env: gym.Env | None = None
    best: dict[str, Any] | None = None

    def checkpoint(step: int, epsilon: float, evaluate: bool = True) -> Path | None:
        nonlocal eval_env, best
        if run is None:
            return None
        row = None
        if evaluate and t.eval_episodes > 0:
            if eval_env is None:
                eval_env = env_factory()
            row = greedy_evaluation(learner.online, eval_env, t.eval_episodes, t.eval_seed, step)
            run.append_evaluation(row)
            progress.message(
                f"evaluation at step {step:,}: {t.eval_episodes - row['dnf']}/{t.eval_episodes} "
                f"finished, mean reward {row['reward_mean']:.1f}"
            )
        path = run.save_checkpoint(
            step,
            config=cfg,
            n_actions=n_actions,
            model_state=learner.online.state_dict(),
            target_state=learner.target.state_dict(),
            optimizer_state=learner.optimizer.state_dict(),
            counters={**learner.counters(), "step": step},
            epsilon=epsilon,
            torch_rng=torch.get_rng_state(),
            numpy_rng=rng.bit_generator.state,
            actor=actor.state_dict(),
            replay_state=replay.state_dict(),
        )
        progress.message(f"checkpoint {path.name}")
        if row is not None and (best is None or rank(row) > rank(best)):
            best = row
            run.set_best(path)
            progress.message(f"best so far: {path.name}")
        return path

    # --- the loop --------------------------------------------------------------------------
    start = 0
    if resume:
        if run is None:
            raise ValueError("resume=True needs the run to resume")
        ckpt, replay_state = run.resume_point()
        learner.load_state_dict(ckpt.learner_state())
        replay.load_state_dict(replay_state)
        rng.bit_generator.state = ckpt.rng["numpy"]
        if ckpt.rng["torch"] is not None:
            torch.set_rng_state(ckpt.rng["torch"])
        actor.load_state_dict(ckpt.actor or {})
        start = ckpt.step
        run.truncate_after(start)
        run.remove_temporaries()
        best = best_row(run.read_table("evaluations"), t.eval_episodes, t.eval_seed, start)
        run.set_best(run.checkpoint_path(best["step"]) if best is not None else None)
    else:
        if t.init_from:
            warm = load_warm_start(cfg, n_actions)
            moments = warm.optimizer_state if t.init_optimizer else None
            learner.start_from(warm.model.state_dict(), moments)
            progress.message(f"network from {t.init_from} (step {warm.step:,})")
        actor.reset(seed=t.seed)
    progress.start(t.total_steps)
    if resume:
        progress.message(f"resumed from {ckpt.path.name} at step {start:,}")
    steps_done, stopped, last_ckpt, epsilon = start, False, None, epsilon_at(start)
    started = last_status = time.monotonic()
    status_step, status_updates = start, learner.updates
    try:
        for step in range(start, t.total_steps):
            epsilon = epsilon_at(step)
            result = actor.step(epsilon, step=step + 1)
            if result.done:
                learner.on_episode_end()
                progress.episode(result.episode)
                if run is not None:
                    run.append_episode(result.episode)

            # ALGO LOGIC: one learner update every train_every env steps after the warm-up
            if step >= t.learning_starts and step % t.train_every == 0 and replay.num_sequences > 0:
                batch = replay.sample(t.batch_size, rng, beta=beta_at(step))
                info = learner.update(batch)
                replay.update_priorities(batch, info.abs_td)
                row = {
                    "step": step + 1,
                    "loss": info.loss,
                    "mean_q": info.mean_q,
                    "td_error": info.td_error,
                    "lr": info.lr,
                }
                progress.update(row)
                if run is not None:
                    run.append_update(row)

            if t.checkpoint_every and (step + 1) % t.checkpoint_every == 0:
                last_ckpt = checkpoint(step + 1, epsilon)

            now = time.monotonic()
            if now - last_status >= 0.5:
                dt = now - last_status
                progress.status(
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
                progress.message(f"stop requested at step {step + 1}; saving")
                break
        if last_ckpt is None or not last_ckpt.name.endswith(f"{steps_done:08d}.h5"):
            last_ckpt = checkpoint(steps_done, epsilon, evaluate=not stopped) or last_ckpt
        if run is not None:
            run.flush()
        elapsed = time.monotonic() - started
        progress.message(
            f"{steps_done} steps, {learner.episodes} episodes, {learner.updates} updates "
            f"in {elapsed:.1f} s"
        )
    finally:
        env.close()
        if eval_env is not None:
            eval_env.close()
        progress.finish()
    return TrainResult(steps_done, learner.episodes, learner.updates, stopped, last_ckpt, learner)
