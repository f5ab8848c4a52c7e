"""The paper head's two streams over one race: A(s, ·), V(s, ·) and Q = V ⊙ A against time.

:func:`record_streams` races the greedy policy (ε = 0) once and keeps, per step, what
:meth:`kartrl.model.DRQN.streams` returns (for the ``paper`` head: the softmax weights A, the
LSTM's values V and their product Q; other heads give Q, and the dueling head also V and the
advantage). :func:`key_moments` picks the steps worth a thumbnail: where the action A ranks
first changes, and where A's entropy drops most (the network suddenly "pays attention").
:func:`plot_streams` draws one line per action (names from :mod:`kartrl.envs.actions`) with the
moments marked and their frames shown above.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from matplotlib.figure import Figure

from kartrl.config import Config
from kartrl.envs.actions import ACTION_SETS
from kartrl.evaluate.protocol import run_episode
from kartrl.visualize.frames import make_drive_env

__all__ = ["RaceStreams", "entropy", "key_moments", "plot_streams", "record_streams"]

_LABELS = {
    "a": "A(s, a): softmax weights",
    "v": "V(s, a): LSTM stream",
    "advantage": "advantage (dueling)",
    "q": "Q(s, a) = V ⊙ A",
}


@dataclass
class RaceStreams:
    """Per-step streams of one race.

    Attributes:
        streams: ``{"q": (T, n), ...}`` as from :meth:`DRQN.streams` (``"a"``, ``"v"`` for the
            paper head).
        actions: the action taken at each step (argmax Q).
        frames: ``(T, H, W)`` uint8 observations.
        action_names: one name per action.
        dt: game seconds per agent step.
        finished: the race was finished.
        race_time: game seconds at the end.
        head: the model's head.
    """

    streams: dict[str, np.ndarray]
    actions: np.ndarray
    frames: np.ndarray
    action_names: list[str]
    dt: float
    finished: bool
    race_time: float
    head: str
    rewards: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def times(self) -> np.ndarray:
        """Game seconds of each step."""
        return np.arange(len(self.actions)) * self.dt


def action_names(cfg: Config, n_actions: int) -> list[str]:
    """The names of the config's action set (``a0, a1, ..`` if they do not fit)."""
    names = [name for name, _ in ACTION_SETS.get(cfg.env.action_set, [])]
    return names if len(names) == n_actions else [f"a{i}" for i in range(n_actions)]


class StreamsDriver:
    """Drives greedily by the network's Q and keeps, every step, the streams Q is made of
    (:meth:`kartrl.model.DRQN.streams`): a driver of the race protocol."""

    name = "drqn"

    def __init__(self, model):
        self.model = model.eval()
        self.device = next(model.parameters()).device
        self.parts: dict[str, list[np.ndarray]] = {}
        self.state = None

    def reset(self, env) -> None:
        self.state = self.model.initial_state(1, self.device)

    def act(self, obs, info) -> int:
        frame = torch.as_tensor(np.asarray(obs)).to(self.device)
        out, self.state = self.model.streams(frame.view(1, 1, *frame.shape), self.state)
        for key, value in out.items():
            self.parts.setdefault(key, []).append(value[0, 0].cpu().numpy())
        return int(out["q"][0, 0].argmax())


def record_streams(model, cfg: Config, seed: int = 0, max_steps: int = 3000) -> RaceStreams:
    """Race ``model`` greedily once in ``cfg``'s env (its track) and record its streams."""
    driver = StreamsDriver(model)
    frames, actions, rewards = [], [], []

    def keep(obs, action, reward, info) -> None:
        frames.append(np.asarray(obs, np.uint8))
        actions.append(action)
        rewards.append(reward)

    env = make_drive_env(cfg)
    try:
        record = run_episode(driver, env, seed, on_step=keep, max_steps=max_steps)
        frame_skip = getattr(env.unwrapped, "frame_skip", cfg.env.frame_skip)
    finally:
        env.close()
    race_time = record.race_time
    if not np.isfinite(race_time):
        race_time = len(actions) * frame_skip / 30.0
    return RaceStreams(
        streams={k: np.stack(v) for k, v in driver.parts.items()},
        actions=np.asarray(actions),
        frames=np.stack(frames),
        action_names=action_names(cfg, model.n_actions),
        dt=frame_skip / 30.0,
        finished=record.finished,
        race_time=race_time,
        head=cfg.model.head,
        rewards=np.asarray(rewards),
    )


def entropy(weights: np.ndarray) -> np.ndarray:
    """Entropy (nats) of each row of ``(T, n)`` probabilities."""
    p = np.clip(np.asarray(weights, np.float64), 1e-12, 1.0)
    return -(p * np.log(p)).sum(axis=-1)


def key_moments(streams: dict[str, np.ndarray], count: int = 6, min_gap: int = 5) -> list[int]:
    """Up to ``count`` steps worth a look, in time order.

    Candidates are the steps where the first-ranked action of A (of Q without an A stream)
    changes, scored by A's entropy drop there, plus the largest entropy drops anywhere;
    the best-scored are kept at least ``min_gap`` steps apart. Step 0 is always a candidate
    (the start), so a race without changes still gets a picture.
    """
    ranked = streams.get("a", streams["q"])
    t = len(ranked)
    if t == 0 or count < 1:
        return []
    h = entropy(streams["a"]) if "a" in streams else np.zeros(t)
    drop = np.zeros(t)
    drop[1:] = h[:-1] - h[1:]
    top = ranked.argmax(axis=1)
    changes = np.flatnonzero(np.diff(top) != 0) + 1
    score = drop.copy()  # changes of the leading action first, then the largest drops
    score[changes] += 1e3
    chosen: list[int] = []
    for step in np.argsort(-score, kind="stable"):
        if all(abs(int(step) - c) >= min_gap for c in chosen):
            chosen.append(int(step))
        if len(chosen) == count:
            break
    return sorted(chosen)


def plot_streams(race: RaceStreams, path: str | Path, moments: int = 6) -> list[int]:
    """Draw the race's streams into the PNG ``path``; returns the steps shown as thumbnails."""
    keys = [k for k in ("a", "v", "advantage", "q") if k in race.streams]
    picks = key_moments(race.streams, moments)
    t = race.times
    n_thumbs = max(len(picks), 1)
    fig = Figure(figsize=(12, 2.2 + 2.6 * len(keys)), layout="constrained")
    grid = fig.add_gridspec(1 + len(keys), n_thumbs, height_ratios=[1.1] + [1.6] * len(keys))
    letters = "ABCDEFGHIJKLMNOPQRSTUVWXYZ"
    for i, step in enumerate(picks):
        ax = fig.add_subplot(grid[0, i])
        ax.imshow(race.frames[step], cmap="gray", vmin=0, vmax=255)
        ax.set_title(
            f"{letters[i % 26]}  t={t[step]:.1f}s  {race.action_names[race.actions[step]]}",
            fontsize=8,
        )
        ax.set_axis_off()
    ax = None
    for row, key in enumerate(keys, start=1):
        ax = fig.add_subplot(grid[row, :], sharex=ax)
        values = race.streams[key]
        if values.shape[1] == 1:
            ax.plot(t, values[:, 0], color="black", lw=1.2, label="V(s)")
        else:
            for a, name in enumerate(race.action_names):
                ax.plot(t, values[:, a], lw=1.2, label=name, color=f"C{a % 10}")
        for i, step in enumerate(picks):
            ax.axvline(t[step], color="grey", ls=":", lw=1)
            if row == 1:
                ax.annotate(letters[i % 26], (t[step], 1.0), xycoords=("data", "axes fraction"),
                            ha="center", va="bottom", fontsize=9)  # fmt: skip
        label = _LABELS.get(key, key) if "a" in race.streams or key != "q" else "Q(s, a)"
        ax.set_ylabel(label, fontsize=9)
        ax.grid(alpha=0.3)
        if row == 1:
            ax.legend(loc="best", fontsize=8, ncol=len(race.action_names), framealpha=0.7)
    ax.set_xlabel("race time (game seconds)")
    how = "finished" if race.finished else "did not finish"
    where = ("the leading action of A changes or A sharpens" if "a" in race.streams
             else "the greedy action changes")  # fmt: skip
    fig.suptitle(
        f"Streams of one greedy race ({race.head} head): {how}, {race.race_time:.1f} s, "
        f"{len(t)} steps; thumbnails where {where}",
        fontsize=10,
    )
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    return picks
