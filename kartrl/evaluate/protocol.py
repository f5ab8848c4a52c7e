"""The paper's race protocol: N races per track, mean race time over finished races, DNFs counted.

This module knows no agent: anything with the :class:`RaceAgent` methods races
(:mod:`kartrl.evaluate.agents` has the expert, the scripted drivers, the DRQN and the supervised
model). :func:`run_episode` drives one episode and is the one episode loop of kartrl: the
greedy evaluations during training, ``kartrl race`` and ``kartrl eval``, and the picture tools
all call it. :func:`race` runs ``N`` of them with start jitter drawn from ``seed + i`` for race
``i``, so every agent meets the same starts. :func:`evaluation_row` turns races into a row of a
run's ``evaluations`` table.
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from kartrl.evaluate.video import VideoSpec, VideoWriter, race_clock

__all__ = [
    "RaceAgent",
    "RaceRecord",
    "RaceSummary",
    "evaluation_row",
    "race",
    "races_finished",
    "run_episode",
]


class RaceAgent(Protocol):
    """What :func:`run_episode` and :func:`race` need from a driver."""

    name: str

    def make_env(self, track: str, render_mode: str | None):
        """The env this agent races in (with its own observation and action preprocessing)."""

    def reset(self, env) -> None:
        """Start of a race (recurrent agents clear their state here)."""

    def act(self, obs, info):
        """The action for the current observation (``info`` is the env's last info)."""


@dataclass
class RaceRecord:
    """One race's outcome. ``race_time`` is game seconds at the finish (or when it stopped);
    ``landmarks`` and ``laps`` are -1 where the env does not report them."""

    finished: bool
    dnf: bool
    race_time: float
    reward: float
    landmarks: int
    steps: int
    laps: int = 0

    @classmethod
    def from_info(cls, info: dict[str, Any], reward: float, steps: int) -> RaceRecord:
        """The record of an episode from its last ``info`` (the race protocol's keys)."""
        finished = bool(info.get("finished", False))
        return cls(
            finished=finished,
            dnf=not finished,
            race_time=round(float(info.get("race_time", math.nan)), 4),
            reward=round(float(reward), 4),
            landmarks=int(info.get("landmark", -1)),
            steps=int(steps),
            laps=int(info.get("laps_completed", -1)),
        )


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


StepHook = Callable[[Any, Any, float, dict], None]
"""``hook(obs, action, reward, info)``: the frame acted on, the action, what the step gave."""


def run_episode(
    agent: RaceAgent,
    env,
    seed: int | None,
    *,
    video: VideoWriter | None = None,
    on_step: StepHook | None = None,
    max_steps: int | None = None,
) -> RaceRecord:
    """Drive one episode from ``env.reset(seed=seed)`` to its end (or ``max_steps`` steps).

    Args:
        agent: the driver; ``agent.reset(env)`` is called after the env's reset.
        env: the env to drive (``agent.make_env`` made it, or the caller's own).
        seed: the reset seed (the start jitter of race ``i`` is ``seed + i``).
        video: records ``env.render()`` before the first step and after every step.
        on_step: called after every step (see :data:`StepHook`).
        max_steps: stop after this many steps (the record then is a DNF unless it finished).
    """
    obs, info = env.reset(seed=seed)
    agent.reset(env)
    reward, steps = 0.0, 0
    if video is not None:
        video.write(env.render())
    while True:
        action = agent.act(obs, info)
        before = obs
        obs, r, terminated, truncated, info = env.step(action)
        reward += float(r)
        steps += 1
        if on_step is not None:
            on_step(before, action, float(r), info)
        if video is not None:
            video.write(env.render())
        if terminated or truncated or (max_steps is not None and steps >= max_steps):
            return RaceRecord.from_info(info, reward, steps)


def result_text(record: RaceRecord) -> str:
    """How a video's last frame names a race's result: ``FINISH 1'28.27"`` or ``DNF``."""
    if record.finished and math.isfinite(record.race_time):
        return f"FINISH {race_clock(record.race_time)}"
    return "FINISH" if record.finished else "DNF"


def race(
    agent: RaceAgent,
    track: str,
    episodes: int = 10,
    seed: int = 0,
    video: str | Path | VideoSpec | None = None,
    on_race: Callable[[int, RaceRecord], None] | None = None,
    on_step: Callable[[int, dict], None] | None = None,
) -> RaceSummary:
    """Race ``agent`` ``episodes`` times on ``track``.

    Args:
        video: record the first race (a file, see :mod:`kartrl.evaluate.video`, or a
            :class:`~kartrl.evaluate.video.VideoSpec` with a width and a clip), captioned with
            the agent and the track, its last frame held with the result.
        on_race: called with ``(i, RaceRecord)`` after race ``i``.
        on_step: called with ``(i, info)`` after every step of race ``i`` (progress bars).
    """
    if episodes < 1:
        raise ValueError(f"episodes must be at least 1, got {episodes}")
    spec = video if isinstance(video, VideoSpec) or video is None else VideoSpec(Path(video))
    env = agent.make_env(track, render_mode="rgb_array" if spec else None)
    summary = RaceSummary(track=track, agent=agent.name)
    try:
        for i in range(episodes):
            hook = None
            if on_step is not None:
                hook = functools.partial(_step_hook, on_step, i)
            if spec is not None and i == 0:
                fps = 30.0 / getattr(env.unwrapped, "frame_skip", 1)
                with VideoWriter(spec.path, fps, width=spec.width, clip=spec.clip,
                                 caption=f"{agent.name} on {track}") as writer:  # fmt: skip
                    record = run_episode(agent, env, seed + i, video=writer, on_step=hook)
                    writer.end(result_text(record))
            else:
                record = run_episode(agent, env, seed + i, on_step=hook)
            summary.races.append(record)
            if on_race is not None:
                on_race(i, record)
    finally:
        env.close()
    return summary


def _step_hook(on_step: Callable[[int, dict], None], i: int, obs, action, reward, info) -> None:
    on_step(i, info)


def races_finished(row: Mapping[str, Any]) -> int:
    """How many of an evaluation row's races (:func:`evaluation_row`) finished."""
    return int(row["episodes"]) - int(row["dnf"])


def evaluation_row(
    records: Sequence[RaceRecord], *, step: int, epsilon: float, seed: int
) -> dict[str, Any]:
    """A row of a run's ``evaluations`` table (:data:`kartrl.runs.EVAL_FIELDS`) from races
    ``seed``, ``seed + 1``, ... at exploration rate ``epsilon``, of the checkpoint at ``step``.

    Landmark and lap means are NaN for envs that do not report them; race-time statistics are
    over finished races (NaN when none finished).
    """
    rewards = np.array([r.reward for r in records])
    times = np.array([r.race_time for r in records if r.finished])
    landmarks = [r.landmarks for r in records if r.landmarks >= 0]
    laps = [r.laps for r in records if r.laps >= 0]
    finished = [r.finished for r in records]
    return {
        "step": int(step),
        "episodes": len(records),
        "epsilon": float(epsilon),
        "seed": int(seed),
        "reward_mean": float(rewards.mean()),
        "reward_std": float(rewards.std()),
        "landmarks_mean": float(np.mean(landmarks)) if landmarks else math.nan,
        "laps_mean": float(np.mean(laps)) if laps else math.nan,
        "finish_rate": float(np.mean(finished)),
        "dnf": int(len(records) - sum(finished)),
        "race_time_mean": float(times.mean()) if len(times) else math.nan,
        "race_time_std": float(times.std()) if len(times) else math.nan,
        "wall_time": time.time(),
    }
