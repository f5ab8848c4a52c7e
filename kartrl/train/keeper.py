"""What every training loop does around the learning: checkpoints, the greedy evaluation that
comes with each, the ``best`` pointer, and picking up a run where it stopped.

:class:`RunKeeper` is shared by the single-process loop (:mod:`kartrl.train.loop`) and the
distributed one (:mod:`kartrl.train.distributed`), so both write the same run folder.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from kartrl.config import Config
from kartrl.envs.factory import EnvFactory
from kartrl.evaluate.protocol import races_finished
from kartrl.machine import compute_platform
from kartrl.progress import Progress
from kartrl.runs import RunStore, average_checkpoints, load_checkpoint
from kartrl.runs.platforms import record_platform
from kartrl.runs.store import ResumePoint
from kartrl.train.learner import Learner
from kartrl.train.validation import best_row, greedy_evaluation, rank
from kartrl.train.warm_start import load_warm_start

__all__ = ["END_MODEL", "RunKeeper", "TrainResult", "discrete_actions", "seed_everything"]

END_MODEL = "mean_last_{}.h5"
"""The file name of a run's end model, the mean of its last K checkpoints (``run.end_average``)."""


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


def discrete_actions(space: gym.Space) -> int:
    """The size of a ``Discrete`` action space (a :class:`ValueError` for any other)."""
    if not isinstance(space, gym.spaces.Discrete):
        raise ValueError(f"need a Discrete action space, got {space}")
    return int(space.n)


class RunKeeper:
    """Checkpoints and evaluations of one run.

    Args:
        cfg: the run's config.
        run: its folder (``None``: nothing is written, nothing evaluated).
        report: where evaluations and messages go.
        env_factory: makes the evaluation env (called without arguments, once, when needed).
        n_actions: the env's action count (written into checkpoints).
    """

    def __init__(
        self,
        cfg: Config,
        run: RunStore | None,
        report: Progress,
        env_factory: EnvFactory,
        n_actions: int,
    ):
        self.cfg, self.run, self.report = cfg, run, report
        self.env_factory, self.n_actions = env_factory, n_actions
        self.eval_env: gym.Env | None = None
        self.best: dict[str, Any] | None = None
        self.last: Path | None = None

    def begin(
        self, learner: Learner, resume: bool | ResumePoint
    ) -> tuple[ResumePoint | None, list[str]]:
        """Start the run: ``(resume point, notes)``. On a resume (``True``, or the point
        already read) the learner gets the checkpoint's state (the caller restores the rest
        from the point), rows newer than it are dropped and ``best`` is recomputed; a new run
        may start from ``run.init_from``."""
        r, notes = self.cfg.run, []
        point = None
        if resume is not False:
            if self.run is None:
                raise ValueError("resume=True needs the run to resume")
            point = resume if isinstance(resume, ResumePoint) else self.run.resume_point()
            notes += [f"passed over {s}" for s in point.skipped]
            if point.checkpoint is not None:
                learner.load_state_dict(point.checkpoint.learner_state)
                notes.append(f"resumed from {point.checkpoint.path.name} at step {point.step:,}")
            else:
                notes.append("no checkpoint yet: starting again from step 0")
            self.run.truncate_after(point.step)
            self.run.remove_temporaries()
            for stale in self.run.checkpoint_dir.glob(END_MODEL.format("*")):
                stale.unlink()  # the end model of a run that now trains on (see end())
            self.best = best_row(self.run.read_table("evaluations"), r.eval_episodes,
                                 r.eval_seed, point.step)  # fmt: skip
            self.run.set_best(self.run.checkpoint_path(self.best["step"]) if self.best else None)
        if self.run is not None:
            step = point.step if point is not None else 0
            if record_platform(self.run, compute_platform(learner.device), step):
                notes.append("this platform differs from the one before step "
                             f"{step:,} (kartrl runs show): the run goes on, but will not "
                             "repeat an uninterrupted one bit for bit")  # fmt: skip
        if (point is None or point.checkpoint is None) and r.init_from:
            warm = load_warm_start(self.cfg, self.n_actions)
            learner.start_from(warm.learner_state["online"],
                               warm.optimizer_state if r.init_optimizer else None)  # fmt: skip
            notes.append(f"network from {r.init_from} (step {warm.step:,})")
        return point, notes

    def save(
        self,
        step: int,
        learner: Learner,
        *,
        epsilon: float,
        rng: np.random.Generator,
        actor: dict[str, Any] | None,
        replay_state: dict[str, Any],
        evaluate: bool = True,
    ) -> Path | None:
        """Evaluate (when ``run.eval_episodes > 0`` and ``evaluate``), then write a checkpoint
        and its replay snapshot; returns the checkpoint (``None`` without a run folder)."""
        r = self.cfg.run
        if self.run is None:
            return None
        row = None
        if evaluate and r.eval_episodes > 0:
            row = self._race(learner.policy, step)
            self.report.evaluation(row)
            self.report.message(
                f"evaluation at step {step:,}: {races_finished(row)}/{r.eval_episodes} "
                f"finished, mean reward {row['reward_mean']:.1f}"
            )
        path = self.run.save_checkpoint(
            step,
            keep=r.keep_checkpoints,
            config=self.cfg,
            n_actions=self.n_actions,
            learner=learner.state_dict(),
            epsilon=epsilon,
            torch_rng=torch.get_rng_state(),
            numpy_rng=rng.bit_generator.state,
            actor=actor,
            replay_state=replay_state,
        )
        self.report.message(f"checkpoint {path.name}")
        if row is not None and (self.best is None or rank(row) > rank(self.best)):
            self.best = row
            self.run.set_best(path)
            self.report.message(f"best so far: {path.name}")
        self.last = path
        return path

    def end(self, learner: Learner) -> Path | None:
        """With ``run.end_average = K``: write ``checkpoints/mean_last_N.h5``, the mean of the
        last ``N = min(K, checkpoints written)`` checkpoints' networks
        (:func:`kartrl.runs.average_checkpoints`), race it as a checkpoint is raced (reported,
        not a row of the table: those are the checkpoints') and, as one more checkpoint, point
        ``checkpoints/best`` at it when its race ranks above the best evaluated checkpoint's
        (:func:`kartrl.train.validation.rank`: races finished, then mean reward; a tie keeps
        the checkpoint, as between checkpoints). Without evaluations the mean is the model.
        Returns the mean's file, written either way; ``None`` when off, without a run, or when
        the run wrote one checkpoint (a run cut short: nothing to average). A resume that
        trains on removes the file and names the best evaluated checkpoint again
        (:meth:`begin`) until its own end. Why this rule: ``docs/training.md``, "The run's
        model: whichever ranks first, the mean one more checkpoint"."""
        r = self.cfg.run
        if self.run is None or r.end_average == 0:
            return None
        kept = self.run.checkpoints()[-r.end_average :]
        if len(kept) < 2:
            self.report.message(f"run.end_average={r.end_average}: one checkpoint, no mean")
            return None
        path = average_checkpoints(kept, self.run.checkpoint_dir / END_MODEL.format(len(kept)))
        what = f"the mean of {len(kept)} checkpoints, {kept[0].name} to {kept[-1].name}"
        if r.eval_episodes > 0:
            mean = load_checkpoint(path, device=learner.device)
            row = self._race(mean.model, mean.step)
            what += (f": {races_finished(row)}/{r.eval_episodes} finished, "
                     f"mean reward {row['reward_mean']:.1f}")  # fmt: skip
            if self.best is not None and rank(row) <= rank(self.best):
                best = self.run.checkpoint_path(int(self.best["step"]))
                self.report.message(
                    f"{path.name} ({what}) ranks no higher than {best.name} "
                    f"({races_finished(self.best)}/{r.eval_episodes} finished, mean reward "
                    f"{self.best['reward_mean']:.1f}): the run's model stays {best.name}, the "
                    "best evaluated checkpoint (checkpoints/best)"
                )
                return path
        self.run.set_best(path)
        self.report.message(f"the run's model ({path.name}, checkpoints/best): {what}")
        return path

    def _race(self, model, step: int) -> dict[str, Any]:
        """The loop's greedy evaluation of ``model`` (an ``evaluations`` row for ``step``), on
        the evaluation env, made on first use."""
        if self.eval_env is None:
            self.eval_env = self.env_factory()
        r = self.cfg.run
        return greedy_evaluation(model, self.eval_env, r.eval_episodes, r.eval_seed, step)

    def saved_at(self, step: int) -> bool:
        """Whether the last checkpoint written is of ``step``."""
        return self.last is not None and self.last.name.endswith(f"{step:08d}.h5")

    def close(self) -> None:
        if self.eval_env is not None:
            self.eval_env.close()
