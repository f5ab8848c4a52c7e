"""The paper's race protocol: N races per track, mean race time over finished races, DNFs counted.

A race agent chooses the env it drives (its own preprocessing) and its actions; :func:`race`
runs the races with start jitter drawn from ``seed + i`` for race ``i``, so every agent meets
the same ten starts.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Protocol

import numpy as np

from kartrl.config import Config
from kartrl.evaluate.video import VideoWriter


class RaceAgent(Protocol):
    """What :func:`race` needs from a driver."""

    name: str

    def make_env(self, track: str, render_mode: str | None):
        """The env this agent races in (with its own observation and action preprocessing)."""

    def reset(self, env) -> None:
        """Start of a race (recurrent agents clear their state here)."""

    def act(self, obs, info):
        """The action for the current observation (``info`` is the env's last info)."""


@dataclass
class RaceRecord:
    """One race's outcome. ``race_time`` is game seconds at the finish (or when it stopped)."""

    finished: bool
    dnf: bool
    race_time: float
    reward: float
    landmarks: int
    steps: int
    laps: int = 0


@dataclass
class RaceSummary:
    """All races of one agent on one track."""

    track: str
    agent: str
    races: list[RaceRecord] = field(default_factory=list)

    @property
    def finished_times(self) -> list[float]:
        return [r.race_time for r in self.races if r.finished]

    @property
    def mean_time(self) -> float | None:
        """Mean race time over finished races; ``None`` when none finished."""
        times = self.finished_times
        return float(np.mean(times)) if times else None

    @property
    def dnf(self) -> int:
        return sum(1 for r in self.races if not r.finished)

    def to_dict(self) -> dict:
        return {
            "track": self.track,
            "agent": self.agent,
            "races": [asdict(r) for r in self.races],
            "mean_time": self.mean_time,
            "dnf": self.dnf,
        }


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
        from kartrl.envs import make_env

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


def scripted_agent(name: str) -> PoseDriverAgent:
    """``expert``, ``straight`` or ``random`` as a race agent."""
    from kartrl.baselines import ExpertDriver, RandomDriver, StraightDriver

    factories = {
        "expert": lambda env: ExpertDriver(env.track, env.params),
        "straight": lambda env: StraightDriver(),
        "random": lambda env: RandomDriver(seed=int(env.np_random.integers(2**31))),
    }
    if name not in factories:
        raise ValueError(f"unknown scripted agent {name!r}: choose one of {', '.join(factories)}")
    return PoseDriverAgent(name, factories[name])


class DRQNAgent:
    """Races a trained DRQN greedily (ε = 0) through the same env factory training used."""

    name = "drqn"

    def __init__(self, checkpoint: str, epsilon: float = 0.0, device: str = "cpu", seed: int = 0):
        from kartrl.runs import load_checkpoint
        from kartrl.train.policy import RecurrentPolicy

        self.checkpoint = load_checkpoint(checkpoint, device=device)
        self.config = self.checkpoint.config
        self.policy = RecurrentPolicy(self.checkpoint.model, epsilon=epsilon, seed=seed)

    def make_env(self, track: str, render_mode: str | None):
        from kartrl.train.loop import make_env_factory

        cfg = self.config
        if track != cfg.env.track:  # racing a model on another track than it learned on
            cfg = Config.from_dict(
                {**cfg.to_dict(), "env": {**cfg.to_dict()["env"], "track": track}}
            )
        jitter = {"start_jitter": True} if cfg.env.kind == "kart" else {}
        return make_env_factory(cfg, render_mode=render_mode, **jitter)()

    def reset(self, env) -> None:
        self.policy.reset()

    def act(self, obs, info):
        return self.policy.act(obs)


def make_race_agent(name: str, track: str, checkpoint: str | None = None) -> RaceAgent:
    """The race agent ``name`` for ``track``: ``expert``, ``straight``, ``random``, or a learned
    ``drqn`` / ``supervised`` model from ``checkpoint`` (default: the shipped one for the track,
    see :mod:`kartrl.shipped`)."""
    if name not in ("drqn", "supervised"):
        return scripted_agent(name)
    from kartrl.shipped import shipped_model

    path = checkpoint if checkpoint is not None else str(shipped_model(name, track))
    if name == "drqn":
        return DRQNAgent(path)
    from kartrl.baselines.supervised import SupervisedAgent

    return SupervisedAgent(path)


def run_race(agent: RaceAgent, env, seed: int, video: VideoWriter | None = None) -> RaceRecord:
    """Drive one race from ``env.reset(seed=seed)`` to its end."""
    obs, info = env.reset(seed=seed)
    agent.reset(env)
    reward, steps = 0.0, 0
    if video is not None:
        video.write(env.render())
    while True:
        obs, r, terminated, truncated, info = env.step(agent.act(obs, info))
        reward += float(r)
        steps += 1
        if video is not None:
            video.write(env.render())
        if terminated or truncated:
            break
    return RaceRecord(
        finished=bool(info["finished"]),
        dnf=not bool(info["finished"]),
        race_time=round(float(info["race_time"]), 4),
        reward=round(reward, 4),
        landmarks=int(info["landmark"]),
        steps=steps,
        laps=int(info.get("laps_completed", 0)),
    )


def race(
    agent: RaceAgent,
    track: str,
    episodes: int = 10,
    seed: int = 0,
    video: str | None = None,
    on_race: Callable[[int, RaceRecord], None] | None = None,
) -> RaceSummary:
    """Race ``agent`` ``episodes`` times on ``track``; ``video`` records the first race as mp4."""
    if episodes < 1:
        raise ValueError(f"episodes must be at least 1, got {episodes}")
    env = agent.make_env(track, render_mode="rgb_array" if video else None)
    summary = RaceSummary(track=track, agent=agent.name)
    try:
        for i in range(episodes):
            if video and i == 0:
                fps = 30.0 / getattr(env.unwrapped, "frame_skip", 1)
                with VideoWriter(video, fps) as writer:
                    record = run_race(agent, env, seed + i, writer)
            else:
                record = run_race(agent, env, seed + i)
            summary.races.append(record)
            if on_race is not None:
                on_race(i, record)
    finally:
        env.close()
    return summary
