"""The drivers that race (the :class:`~kartrl.evaluate.protocol.RaceAgent` protocol): the
expert and the scripted references, a trained DRQN, and the supervised model.

:func:`make_race_agent` picks one by name, a learned one from a checkpoint or the shipped model
of the track (:mod:`kartrl.shipped`).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from kartrl.baselines import ExpertDriver, RandomDriver, StraightDriver
from kartrl.baselines.supervised.env import drive_action, make_supervised_env
from kartrl.baselines.supervised.files import SupervisedModel, load_model
from kartrl.config import Config
from kartrl.envs.factory import make_env_factory
from kartrl.envs.kart import make_env
from kartrl.errors import KartrlError
from kartrl.runs import Checkpoint, load_checkpoint
from kartrl.runs.summary import newest_run, race_checkpoint
from kartrl.shipped import shipped_model
from kartrl.train.policy import RecurrentPolicy

__all__ = [
    "LATEST_RUN",
    "DRQNAgent",
    "PoseDriverAgent",
    "SCRIPTED",
    "SupervisedAgent",
    "drqn_checkpoint",
    "make_race_agent",
    "scripted_agent",
]


class PoseDriverAgent:
    """Races a driver that reads the true pose (expert, straight, random) on the raw controller.

    ``factory(env)`` builds the driver for the env's track; its observation is not used, so the
    env draws a small grey screen.
    """

    def __init__(self, name: str, factory: Callable):
        self.name = name
        self.factory = factory
        self.driver = None

    def make_env(self, track: str, render_mode: str | None):
        return make_env(
            track,
            obs_size=(32, 32),
            grayscale=True,
            frame_skip=1,
            action_set=None,
            start_jitter=True,
            render_mode=render_mode,
        )

    def reset(self, env) -> None:
        self.driver = self.factory(env.unwrapped)
        self.driver.reset()

    def act(self, obs, info):
        return self.driver.act(info["pose"])


SCRIPTED: dict[str, Callable] = {
    "expert": lambda env: ExpertDriver(env.track, env.params),
    "straight": lambda env: StraightDriver(),
    "random": lambda env: RandomDriver(seed=int(env.np_random.integers(2**31))),
}
"""The pose drivers by name: ``factory(sim) -> driver``."""


def scripted_agent(name: str) -> PoseDriverAgent:
    """``expert``, ``straight`` or ``random`` as a race agent."""
    if name not in SCRIPTED:
        raise ValueError(f"unknown scripted agent {name!r}: choose one of {', '.join(SCRIPTED)}")
    return PoseDriverAgent(name, SCRIPTED[name])


class DRQNAgent(RecurrentPolicy):
    """Races a DRQN through the env factory its training used, with the race protocol's start
    jitter, greedily (ε = 0) unless asked otherwise.

    Args:
        model: the network.
        config: its training config (the env section says how the env is made).
        checkpoint: the checkpoint it came from, if any.
        epsilon: exploration rate while racing.
        seed: seed of the exploration generator.
    """

    def __init__(
        self,
        model,
        config: Config,
        checkpoint: Checkpoint | None = None,
        epsilon: float = 0.0,
        seed: int | None = None,
    ):
        super().__init__(model, epsilon=epsilon, seed=seed)
        self.config = config
        self.checkpoint = checkpoint

    @classmethod
    def load(
        cls, checkpoint: str | Path, epsilon: float = 0.0, device: str = "cpu", seed: int = 0
    ) -> DRQNAgent:
        """The agent of a checkpoint file or run folder (:func:`kartrl.runs.load_checkpoint`)."""
        ckpt = load_checkpoint(checkpoint, device=device)
        return cls(ckpt.model, ckpt.config, ckpt, epsilon=epsilon, seed=seed)

    def make_env(self, track: str, render_mode: str | None):
        cfg = self.config
        if track != cfg.env.track:  # racing a model on another track than it learned on
            data = cfg.to_dict()
            cfg = Config.from_dict({**data, "env": {**data["env"], "track": track}})
        return make_env_factory(cfg, render_mode=render_mode, start_jitter=True)()


class SupervisedAgent:
    """Races a supervised steering model (:mod:`kartrl.baselines.supervised`).

    Args:
        checkpoint: a model file, a supervised run folder (its ``model.h5``) or an already
            loaded :class:`~kartrl.baselines.supervised.files.SupervisedModel`.
        device: where the network runs.

    Raises:
        RunError: the file is missing, unreadable or not a supervised model.
    """

    name = "supervised"

    def __init__(self, checkpoint: str | Path | SupervisedModel, device: str = "cpu"):
        if isinstance(checkpoint, SupervisedModel):
            model = checkpoint
        else:
            model = load_model(checkpoint, device)
        self.model = model
        self.config = model.config
        self.net = model.net.eval()
        self.device = next(self.net.parameters()).device

    def make_env(self, track: str, render_mode: str | None):
        """The env with the model's own preprocessing and the race protocol's start jitter."""
        return make_supervised_env(self.config, track, render_mode=render_mode)

    def reset(self, env) -> None:
        """Nothing to reset: the network has no memory."""

    def act(self, obs, info) -> np.ndarray:
        """``[stick_x, 0, 1, 0, 0]`` from the screen alone (``info`` is not used)."""
        frame = torch.from_numpy(np.ascontiguousarray(obs)).to(self.device)
        return drive_action(self.net.stick(frame))


def fine_drqn(checkpoint: str | Path) -> DRQNAgent:
    """A DRQN that drives with the ``fine`` actions, named ``drqn-fine`` in race tables.

    Raises:
        KartrlError: the checkpoint's network learnt another action set.
    """
    agent = DRQNAgent.load(checkpoint)
    actions = agent.config.env.action_set
    if actions != "fine":
        raise KartrlError(f"{checkpoint} drives with the {actions!r} actions, not 'fine': race "
                          "it as --agent drqn")  # fmt: skip
    agent.name = "drqn-fine"
    return agent


LEARNED = {"drqn": DRQNAgent.load, "drqn-fine": fine_drqn, "supervised": SupervisedAgent}
"""The learned agents by name: ``load(checkpoint)``."""

LATEST_RUN = "latest-run"
"""The ``--checkpoint`` that names the newest DRQN run under ``runs/`` (its best checkpoint)."""


def drqn_checkpoint(
    track: str,
    checkpoint: str | None = None,
    *,
    newest_run_first: bool = True,
    runs: str | Path = "runs",
) -> tuple[str, str]:
    """Which DRQN to drive on ``track``, and how it was found.

    ``checkpoint`` as given; or :data:`LATEST_RUN`: the newest DRQN run on the track under
    ``runs`` (its ``checkpoints/best``, else its latest checkpoint); or ``None``: that run
    when ``newest_run_first`` and there is one, else the shipped model (:mod:`kartrl.shipped`).

    Returns:
        ``(path, how)``; ``how`` is a few words for the screen.
    """
    if checkpoint is not None and checkpoint != LATEST_RUN:
        return checkpoint, "as given"
    run = newest_run(runs, track=track) if newest_run_first or checkpoint else None
    if run is not None:
        return str(race_checkpoint(run)), f"the newest {track} run in {runs}/"
    if checkpoint == LATEST_RUN:
        raise KartrlError(f"--checkpoint {LATEST_RUN}: no DRQN run on {track} with a checkpoint "
                          f"in {runs}/")  # fmt: skip
    return str(shipped_model("drqn", track)), "the shipped model"


def make_race_agent(name: str, track: str, checkpoint: str | None = None):
    """The race agent ``name`` for ``track``: ``expert``, ``straight``, ``random``, or a learned
    ``drqn`` / ``supervised`` model from ``checkpoint`` (default: the shipped one for the track,
    see :mod:`kartrl.shipped`)."""
    if name not in LEARNED:
        return scripted_agent(name)
    path = checkpoint if checkpoint is not None else str(shipped_model(name, track))
    return LEARNED[name](path)
