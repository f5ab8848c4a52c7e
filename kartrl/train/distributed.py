"""Training with actor processes on Ray: K actors with N envs each feed one learner.

    actor 0 ─ N envs ─ batched forward ─┐   chunks of frames    ┌ weights every
    ...                                 ├──────────────────────►│ learner.weight_sync_every
    actor K-1 ─ N envs ─ batched fwd ──┘   (one stream per env) │ updates (object store)
                                          learner (this process): replay, updates,
                                          checkpoints; replay ratio held (limiter)

This process is the learner (on its own core, or the GPU with ``run.device``). It owns the
replay and the run folder, samples, updates, checkpoints and evaluates, exactly as the
single-process loop (:mod:`kartrl.train.loop`) does, through the same
:class:`~kartrl.train.keeper.RunKeeper`. Each :class:`ActorWorker` is a Ray actor process with
one torch thread, ``run.num_envs`` envs and a copy of the network; it steps its envs
``run.chunk_steps`` times per call and returns what it would have written to the replay
(:mod:`kartrl.train.chunks`), with the rows of the episodes that ended. Its exploration is the
schedule at the learner's env-step count, or Ape-X's fixed rate per env (``explore.per_env``).

The replay ratio (:class:`~kartrl.train.limiter.ReplayRatio`) is held both ways: the learner
waits for frames when it is ahead, and an actor gets no new work while the learner is more than
a chunk per actor behind.

Failures: an actor that dies is started again and its envs' episodes in progress are dropped
from the replay (:meth:`~kartrl.replay.SequenceReplay.abandon`); nothing already complete in the
replay is lost. Checkpoints hold the learner, the replay and the learner's random states but no
actor state, so a resumed run (after Ctrl-C or ``kill -9`` of this process) starts new episodes
in every env. It is not bit-for-bit reproducible (actors and learner race each other); the
single-process loop is.

Ray: a local cluster of this machine's cores is started (``ray.init``), or, with ``RAY_ADDRESS``
set (``kartrl train --address``), an existing cluster is joined.
"""

from __future__ import annotations

import os
from collections import deque
from typing import Any

import numpy as np
import ray
import torch
from ray.exceptions import RayActorError

from kartrl.config import Config
from kartrl.envs.factory import EnvFactory, make_env_factory
from kartrl.machine import use_threads
from kartrl.model import build_model
from kartrl.progress import Progress, StopFlag, should_stop
from kartrl.runs import RunStore
from kartrl.runs.store import ResumePoint
from kartrl.train.actor import Actor, make_vector_env
from kartrl.train.chunks import ChunkRecorder
from kartrl.train.keeper import TrainResult, discrete_actions
from kartrl.train.learner import Learner
from kartrl.train.schedules import Exploration
from kartrl.train.session import Session

__all__ = ["ActorWorker", "actor_seed", "train_distributed"]


def actor_seed(seed: int, actor: int, epoch: int) -> int:
    """The env seed of ``actor`` in ``epoch`` (every start or restart is a new epoch, so no
    two of them replay the same starts)."""
    return int(np.random.SeedSequence([seed, actor, epoch]).generate_state(1)[0])


class ActorWorker:
    """One actor process: ``run.num_envs`` envs, a copy of the network, one torch thread.

    Args:
        config: the run's config as :meth:`Config.to_dict` gives it.
        actor_id: which of the ``run.actors`` actors this is (its envs feed replay streams
            ``actor_id * N .. actor_id * N + N - 1``).
        seed: seeds its envs (``seed + i`` for env ``i``), its exploration and torch.
    """

    def __init__(self, config: dict[str, Any], actor_id: int, seed: int):
        cfg = Config.from_dict(config)
        use_threads(1)
        torch.manual_seed(seed)
        e, n = cfg.env, cfg.run.num_envs
        factory = make_env_factory(cfg)
        envs = make_vector_env(lambda: factory(**e.training_env_kwargs()), n)
        n_actions = discrete_actions(envs.single_action_space)
        self.model = build_model(cfg.obs_shape, n_actions, cfg.model).eval()
        stored = cfg.replay.initial_state == "stored"
        self.recorder = ChunkRecorder(cfg.obs_shape, cfg.model.lstm_hidden if stored else 0)
        rngs = np.random.default_rng(seed).spawn(n)
        first = actor_id * n
        self.actor = Actor(envs, self.model, self.recorder, rngs, cfg.obs_shape,
                           e.stall_is_terminal, e.finish_is_terminal, e.reward_clip,
                           streams=range(first, first + n), actor_id=actor_id,
                           hold_longest=cfg.explore.hold_longest,
                           hold_exponent=cfg.explore.hold_exponent)  # fmt: skip
        self.explore = Exploration(cfg.explore, n, first=first, total=n * cfg.run.actors)
        self.actor.reset(seeds=seed)

    def pid(self) -> int:
        """This process's id (tests kill it)."""
        return os.getpid()

    def run(self, weights: dict[str, np.ndarray] | None, steps: int, env_step: int) -> dict:
        """Take ``steps`` steps of every env with ``weights`` (``None``: the ones it has),
        exploring as at the learner's ``env_step``; returns the chunk, the finished episodes'
        rows and the env steps taken."""
        if weights is not None:
            self.model.load_state_dict({k: torch.from_numpy(v) for k, v in weights.items()})
        rows = []
        for _ in range(steps):
            rows += self.actor.step(self.explore(env_step)).episodes
        return {"chunk": self.recorder.take(), "rows": rows, "steps": steps * self.actor.n}


class _Actors:
    """The Ray actor handles, their calls in flight and the weights each was sent.

    Each actor gets up to :attr:`DEPTH` calls at once, so it starts its next chunk while the
    learner takes in the last one. An actor's results are taken in the order its calls were
    made (only the oldest call of each actor is waited on): a stream's frames must reach the
    replay in order, and Ray does not promise that results become ready in call order.
    """

    DEPTH = 2

    def __init__(self, cfg: Config, epoch: int):
        self.cfg, self.epoch, self.restarts = cfg, epoch, 0
        self.remote = ray.remote(num_cpus=1, max_restarts=0)(ActorWorker)
        k = cfg.run.actors
        self.handles = [self._start(i) for i in range(k)]
        self.calls: list[deque] = [deque() for _ in range(k)]  # per actor, oldest first
        self.version = [-1] * k

    def _start(self, k: int):
        seed = actor_seed(self.cfg.run.seed, k, self.epoch + self.restarts)
        return self.remote.remote(self.cfg.to_dict(), k, seed)

    def free(self) -> list[int]:
        """Actors that can take another call."""
        return [k for k, calls in enumerate(self.calls) if len(calls) < self.DEPTH]

    def launch(self, k: int, weights_ref, version: int, env_step: int) -> None:
        sent = weights_ref if self.version[k] != version else None
        self.calls[k].append(self.handles[k].run.remote(sent, self.cfg.run.chunk_steps, env_step))
        self.version[k] = version

    def oldest(self) -> dict[Any, int]:
        """The oldest call in flight of each actor, and whose it is."""
        return {calls[0]: k for k, calls in enumerate(self.calls) if calls}

    def done(self, k: int) -> None:
        """Actor ``k``'s oldest call has been taken in."""
        self.calls[k].popleft()

    def restart(self, k: int) -> None:
        """Start actor ``k`` anew; its calls in flight are forgotten (they died with it)."""
        ray.kill(self.handles[k], no_restart=True)
        self.restarts += 1
        self.handles[k] = self._start(k)
        self.calls[k].clear()
        self.version[k] = -1

    def pids(self) -> list[int]:
        return ray.get([handle.pid.remote() for handle in self.handles])

    def close(self) -> None:
        for handle in self.handles:
            ray.kill(handle, no_restart=True)


def _publish(learner: Learner):
    state = learner.policy.state_dict()
    return ray.put({k: v.detach().cpu().numpy() for k, v in state.items()})


def _start_ray(cfg: Config) -> bool:
    """Start a local Ray (or join ``RAY_ADDRESS``); ``False`` when one was already running."""
    if ray.is_initialized():
        return False
    options = {"include_dashboard": False, "log_to_driver": False, "logging_level": "ERROR"}
    if not os.environ.get("RAY_ADDRESS"):
        options["num_cpus"] = max(cfg.run.actors, os.cpu_count() or 1)
    ray.init(**options)
    return True


def train_distributed(
    cfg: Config,
    env_factory: EnvFactory,
    *,
    progress: Progress | None = None,
    run: RunStore | None = None,
    stop: StopFlag = None,
    resume: bool | ResumePoint = False,
) -> TrainResult:
    """Train with ``run.actors`` actor processes; the arguments of :func:`kartrl.train.train`
    (``env_factory`` makes the learner's evaluation env; the actors make theirs from the
    config)."""
    r, lr = cfg.run, cfg.learner
    probe = env_factory()
    n_actions = discrete_actions(probe.action_space)
    probe.close()
    streams = r.actors * r.num_envs
    session = Session(cfg, env_factory, n_actions, streams, progress, run)
    learner, replay, report, ratio = session.learner, session.replay, session.report, session.ratio

    def catch_up(step: int) -> None:
        """The updates the frames in already paid for (a checkpoint holds the ratio)."""
        while replay.num_sequences and ratio.updates_due(replay.inserted, learner.updates):
            session.update(step)

    point = session.begin(resume)
    steps = point.step if point else 0
    if point is not None and point.checkpoint is not None:
        dropped = sum(replay.abandon(s) for s in range(streams))  # their actors start anew
        report.message(f"{dropped} frames of episodes in progress dropped; new episodes start")

    owns_ray = _start_ray(cfg)
    actors = _Actors(cfg, epoch=steps)
    report.message(f"actor processes: {actors.pids()}")
    version, weights = 0, _publish(learner)
    slack = actors.DEPTH * r.actors * r.num_envs * r.chunk_steps  # frames that may be in flight
    stopped = False
    report.message(f"{r.actors} actors x {r.num_envs} envs on Ray; replay ratio {ratio.ratio:g}")
    try:
        while steps < r.total_steps:
            for k in actors.free():
                learner_behind = replay.num_sequences and not ratio.may_insert(
                    replay.inserted, learner.updates, slack
                )
                if not learner_behind:
                    actors.launch(k, weights, version, steps)
            due = ratio.updates_due(replay.inserted, learner.updates) if replay.num_sequences else 0
            if due:
                session.update(steps)
                if learner.updates % lr.weight_sync_every == 0:
                    version, weights = version + 1, _publish(learner)
            timeout = 0 if due else 1.0
            oldest = actors.oldest()
            ready, _ = ray.wait(list(oldest), num_returns=1, timeout=timeout) \
                if oldest else ([], [])  # fmt: skip
            for ref in ready:
                k = oldest[ref]
                actors.done(k)
                try:
                    out = ray.get(ref)
                except RayActorError:
                    own = range(k * r.num_envs, (k + 1) * r.num_envs)
                    dropped = sum(replay.abandon(s) for s in own)
                    actors.restart(k)
                    report.message(f"actor {k} died: restarted, {dropped} frames of its "
                                   "episodes in progress dropped; actor processes: "
                                   f"{actors.pids()}")  # fmt: skip
                    continue
                replay.add_chunk(out["chunk"])
                before, steps = steps, steps + out["steps"]
                for row in out["rows"]:
                    learner.on_episode_end()
                    report.episode({**row, "step": steps})
                if session.crossed(before, steps):
                    catch_up(steps)
                    session.save(steps, None)
            session.status(steps)
            if should_stop(stop):
                stopped = True
                report.message(f"stop requested at step {steps}; saving")
                break
        if not stopped:
            catch_up(steps)
        return session.end(steps, stopped, None)
    finally:
        actors.close()
        if owns_ray:
            ray.shutdown()
        session.close()
