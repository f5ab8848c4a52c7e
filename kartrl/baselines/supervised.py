"""The supervised baseline: a NeuralKart-style CNN that imitates the expert, trained with DAgger.

Stanford's NeuralKart (see ``reference/mk64-neuralkart.md`` §2) regresses the joystick from
the screen, trains on frames labelled by a search-based expert, and corrects its mistakes
DAgger-style: the CNN drives, the expert labels the states it reaches, retrain. The kart always
holds the gas and never brakes. Here the expert is :class:`kartrl.baselines.ExpertDriver` (pure
pursuit on the true pose), and the network sees exactly the screens the DRQN sees
(``kartrl.envs.make_env`` grey, 72x136, frame skip 4 in the ``cpu`` preset).

The loop, top to bottom (:func:`train_supervised`)::

    round 0: the expert drives with the gas held and AR(1) noise added to the *executed*
             stick (so the kart wanders off the centre line); every screen is labelled with
             the expert's own stick for that state; train for train.epochs
    round i = 1..R: the model drives (each step the expert's stick instead with probability
             beta_i = beta * beta_decay**(i-1)); the expert labels every visited state;
             aggregate; retrain (warm start) for train.epochs_per_round
    after each round: race dagger.race_episodes times, write a row to run.h5/rounds and a
             checkpoint; model.h5 is the best round so far (dagger.select)

At drive time the model outputs ``[stick_x, 0, 1, 0, 0]``: gas on, brakes ignored.

Reporting goes only through a :class:`kartrl.progress.Progress` (the core never prints):

* ``start(total_steps)`` with the number of rounds (``dagger.rounds + 1``); "steps" are rounds;
* ``episode(row)`` after each collection episode, with :data:`kartrl.runs.EPISODE_FIELDS`
  (``step`` is the dataset size so far, ``epsilon`` holds the round's beta, round 0: 1.0);
* ``update(row)`` after each epoch with ``step`` (epochs so far), ``loss`` (train MSE of the
  normalised stick) and ``lr``;
* ``status(step=round, round=..., phase=..., samples=..., train_loss=..., val_loss=...)``;
* ``message(text)`` one line per round; ``finish()`` once, also after a stop or an error.

Run it from Python (``python -m kartrl.baselines.supervised --help``) or with
``benchmarks/supervised.py``, which also races the result and exports it to ``models/``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from kartrl.baselines.expert import ExpertDriver
from kartrl.baselines.steering import STICK_MAX, SteeringNet
from kartrl.baselines.supervised_config import SupervisedConfig, build_supervised_config
from kartrl.baselines.supervised_io import (
    SteeringData,
    SupervisedModel,
    SupervisedRun,
    load_model,
    save_model,
)
from kartrl.errors import KartrlError
from kartrl.progress import Progress, StopFlag, should_stop

__all__ = [
    "EpisodeStats",
    "SupervisedAgent",
    "SupervisedResult",
    "collect",
    "collect_expert_data",
    "collect_dagger_data",
    "fit",
    "load_supervised",
    "make_supervised_env",
    "train_supervised",
]


def drive_action(stick: float) -> np.ndarray:
    """The controller vector the model drives with: ``[stick_x, 0, 1, 0, 0]`` (gas, no brake)."""
    return np.array([float(np.clip(stick, -STICK_MAX, STICK_MAX)), 0, 1, 0, 0], np.float32)


def make_supervised_env(
    cfg: SupervisedConfig,
    track: str | None = None,
    render_mode: str | None = None,
    laps: int = 3,
):
    """The built-in simulator as this model sees it: grey, ``cfg.obs_shape``, the raw controller,
    start jitter on (the race protocol's starts)."""
    from kartrl.envs import make_env

    try:
        return make_env(
            track or cfg.env.track,
            obs_size=cfg.obs_shape,
            grayscale=True,
            frame_skip=cfg.env.frame_skip,
            action_set=None,
            start_jitter=True,
            render_mode=render_mode,
            laps=laps,
        )
    except (FileNotFoundError, ValueError) as exc:
        name = track or cfg.env.track
        raise KartrlError(f"cannot make the env for track {name!r}: {exc}") from exc


# --- data collection ------------------------------------------------------------------------
@dataclass
class EpisodeStats:
    """How one collection episode went."""

    seed: int
    steps: int
    reward: float
    landmarks: int
    laps: int
    finished: bool
    race_time: float
    progress: float


def collect(
    env,
    seed: int,
    *,
    policy: Callable[[np.ndarray], float] | None = None,
    beta: float = 1.0,
    noise_std: float = 0.0,
    noise_corr: float = 0.0,
    max_steps: int = 0,
    rng: np.random.Generator,
) -> tuple[dict[str, np.ndarray], EpisodeStats]:
    """Drive one episode from ``env.reset(seed=seed)``; the expert labels every state.

    Each step, the executed stick is the expert's (always when ``policy`` is ``None``, else
    with probability ``beta``) or ``policy(obs)``, plus AR(1) noise of standard deviation
    ``noise_std`` (stick units) and coefficient ``noise_corr``; the gas is held, no brake.
    The label is the expert's noise-free stick for the state. A fresh expert is made for the
    episode and asked every step, so its position along the track stays current.

    Returns:
        ``({"frames", "labels", "driven"}, stats)``: frames ``(T, H, W)`` uint8 and the label
        and executed stick ``(T,)`` float32 of each.
    """
    obs, info = env.reset(seed=seed)
    kart = env.unwrapped
    expert = ExpertDriver(kart.track, kart.params)
    expert.reset()
    frames, labels, driven = [], [], []
    noise, reward = 0.0, 0.0
    scale = noise_std * math.sqrt(max(0.0, 1.0 - noise_corr**2))
    while True:
        label = float(expert.act(info["pose"])[0])
        use_expert = policy is None or rng.random() < beta
        stick = label if use_expert else float(policy(obs))
        if noise_std > 0:
            noise = noise_corr * noise + scale * float(rng.standard_normal())
            stick += noise
        action = drive_action(stick)
        frames.append(obs)
        labels.append(label)
        driven.append(action[0])
        obs, r, terminated, truncated, info = env.step(action)
        reward += float(r)
        if terminated or truncated or (max_steps and len(frames) >= max_steps):
            break
    stats = EpisodeStats(
        seed=seed,
        steps=len(frames),
        reward=reward,
        landmarks=int(info["landmark"]),
        laps=int(info.get("laps_completed", -1)),
        finished=bool(info["finished"]),
        race_time=float(info["race_time"]),
        progress=float(info["progress"]),
    )
    arrays = {
        "frames": np.asarray(frames, np.uint8),
        "labels": np.asarray(labels, np.float32),
        "driven": np.asarray(driven, np.float32),
    }
    return arrays, stats


def _val_mask(steps: int, cfg: SupervisedConfig, rng: np.random.Generator) -> np.ndarray:
    chunks = -(-steps // cfg.data.val_chunk)
    held = rng.random(chunks) < cfg.data.val_fraction
    return np.repeat(held, cfg.data.val_chunk)[:steps]


def _collect_round(
    cfg: SupervisedConfig,
    round_index: int,
    episodes: int,
    *,
    policy: Callable[[np.ndarray], float] | None,
    beta: float,
    noise_std: float,
    rng: np.random.Generator,
    on_episode: Callable[[EpisodeStats, int], None] | None = None,
    stop: StopFlag = None,
) -> tuple[SteeringData, list[EpisodeStats]]:
    env = make_supervised_env(cfg, laps=cfg.data.laps)
    parts, stats = [], []
    try:
        for ep in range(episodes):
            if should_stop(stop):
                break
            seed = cfg.data.seed + 1000 * round_index + ep
            arrays, st = collect(
                env,
                seed,
                policy=policy,
                beta=beta,
                noise_std=noise_std,
                noise_corr=cfg.data.noise_corr,
                max_steps=cfg.data.max_steps,
                rng=rng,
            )
            n = st.steps
            parts.append(
                SteeringData(
                    **arrays,
                    episode=np.full(n, 1000 * round_index + ep, np.int32),
                    round=np.full(n, round_index, np.int32),
                    val=_val_mask(n, cfg, rng),
                )
            )
            stats.append(st)
            if on_episode is not None:
                on_episode(st, sum(len(p) for p in parts))
    finally:
        env.close()
    data = SteeringData.concat(parts) if parts else SteeringData.empty(cfg.obs_shape)
    return data, stats


def collect_expert_data(
    cfg: SupervisedConfig, episodes: int | None = None, rng: np.random.Generator | None = None
) -> tuple[SteeringData, list[EpisodeStats]]:
    """Round 0: the expert drives with steering noise (``cfg.data``); labels are its own."""
    return _collect_round(
        cfg,
        0,
        cfg.data.expert_episodes if episodes is None else episodes,
        policy=None,
        beta=1.0,
        noise_std=cfg.data.noise_std,
        rng=rng if rng is not None else np.random.default_rng(cfg.train.seed),
    )


def net_policy(net: SteeringNet) -> Callable[[np.ndarray], float]:
    """``obs -> stick x`` for a network (put in eval mode here)."""
    net.eval()
    return lambda obs: net.stick(torch.from_numpy(np.ascontiguousarray(obs)))


def collect_dagger_data(
    cfg: SupervisedConfig,
    net: SteeringNet,
    round_index: int,
    episodes: int | None = None,
    rng: np.random.Generator | None = None,
) -> tuple[SteeringData, list[EpisodeStats]]:
    """DAgger round ``round_index``: the model drives (beta-mixed with the expert), the expert
    labels every visited state."""
    return _collect_round(
        cfg,
        round_index,
        cfg.dagger.episodes if episodes is None else episodes,
        policy=net_policy(net),
        beta=cfg.beta_at(round_index),
        noise_std=0.0,
        rng=rng if rng is not None else np.random.default_rng(cfg.train.seed + round_index),
    )


# --- training -------------------------------------------------------------------------------
@torch.no_grad()
def _mean_loss(net: SteeringNet, frames: np.ndarray, labels: np.ndarray, batch: int) -> float:
    if len(labels) == 0:
        return float("nan")
    net.eval()
    total = 0.0
    for i in range(0, len(labels), batch):
        pred = net(torch.from_numpy(frames[i : i + batch]))
        target = torch.from_numpy(labels[i : i + batch]) / STICK_MAX
        total += float(((pred - target) ** 2).sum())
    return total / len(labels)


def fit(
    net: SteeringNet,
    data: SteeringData,
    epochs: int,
    optimizer: torch.optim.Optimizer,
    cfg: SupervisedConfig,
    rng: np.random.Generator,
    *,
    on_epoch: Callable[[float], None] | None = None,
    stop: StopFlag = None,
) -> tuple[float, float]:
    """Regress the normalised stick (label / 80) on ``data``'s training samples.

    Returns:
        ``(train_loss, val_loss)``: the last epoch's mean squared error over the training
        samples (in train mode, as seen while fitting) and over the held-out ones (eval mode;
        NaN when none is held out).
    """
    train_idx = np.flatnonzero(~data.val)
    val_idx = np.flatnonzero(data.val)
    batch = cfg.train.batch_size
    train_loss = float("nan")
    for _ in range(epochs):
        net.train()
        order = rng.permutation(train_idx)
        total, seen = 0.0, 0
        for i in range(0, len(order), batch):
            if should_stop(stop):
                return train_loss, float("nan")
            idx = np.sort(order[i : i + batch])
            if len(idx) < 2:  # batch norm needs two samples
                continue
            frames = torch.from_numpy(data.frames[idx])
            target = torch.from_numpy(data.labels[idx]) / STICK_MAX
            loss = ((net(frames) - target) ** 2).mean()
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            total += loss.item() * len(idx)
            seen += len(idx)
        train_loss = total / seen if seen else float("nan")
        if on_epoch is not None:
            on_epoch(train_loss)
    val_loss = _mean_loss(net, data.frames[val_idx], data.labels[val_idx], 256)
    net.eval()
    return train_loss, val_loss


# --- the race agent -------------------------------------------------------------------------
class SupervisedAgent:
    """Races a supervised steering model (race protocol of :mod:`kartrl.evaluate.race`).

    Args:
        checkpoint: a model file, a supervised run folder (its ``model.h5``) or an already
            loaded :class:`~kartrl.baselines.supervised_io.SupervisedModel`.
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


def load_supervised(path: str | Path, device: str = "cpu") -> SupervisedAgent:
    """The race agent of a supervised model file or run folder."""
    return SupervisedAgent(path, device=device)


# --- the DAgger loop ------------------------------------------------------------------------
@dataclass
class SupervisedResult:
    """How a supervised run ended.

    Attributes:
        run_dir: the run folder.
        model_path: ``model.h5`` (the kept round's model), ``None`` if no round completed.
        selected_round: the round kept in ``model.h5``.
        rounds: one dict per completed round (the :data:`ROUND_FIELDS` row).
        samples: samples in the aggregated dataset.
        stopped: a stop request ended the run early.
        wall_time: seconds the run took.
    """

    run_dir: Path
    model_path: Path | None
    selected_round: int | None
    rounds: list[dict[str, Any]] = field(default_factory=list)
    samples: int = 0
    stopped: bool = False
    wall_time: float = 0.0


def _race_score(row: dict[str, Any]) -> tuple[float, float, float]:
    """Larger is better: races finished, then a faster mean time, then landmarks reached."""
    finished = row["race_finished"]
    mean_time = row["race_mean_time"]
    speed = -mean_time if finished > 0 and math.isfinite(mean_time) else -math.inf
    return (float(finished), speed, float(row["race_landmarks"]))


def _race_round(net: SteeringNet, cfg: SupervisedConfig, samples: int) -> dict[str, Any]:
    from kartrl.evaluate.race import race

    if cfg.dagger.race_episodes == 0:
        return {}
    model = SupervisedModel(Path("<memory>"), cfg, net.eval(), -1, samples, {})
    summary = race(
        SupervisedAgent(model), cfg.env.track, cfg.dagger.race_episodes, seed=cfg.dagger.race_seed
    )
    return {
        "race_finished": len(summary.finished_times),
        "race_dnf": summary.dnf,
        "race_mean_time": summary.mean_time if summary.mean_time is not None else float("nan"),
        "race_landmarks": float(np.mean([r.landmarks for r in summary.races])),
    }


def train_supervised(
    cfg: SupervisedConfig,
    run_dir: str | Path,
    progress: Progress | None = None,
    stop: StopFlag = None,
) -> SupervisedResult:
    """Collect expert data, run the DAgger rounds and keep the best model (module docstring).

    Args:
        cfg: the supervised config (:func:`build_supervised_config`).
        run_dir: a new run folder (it may exist but must not hold a ``run.h5`` yet).
        progress: receives episode rows, epoch losses, status and one message per round.
        stop: a ``threading.Event`` or a zero-argument callable; checked between episodes and
            minibatches. The run then ends after the last completed round, whose files are
            complete, and returns with ``stopped=True``.

    Returns:
        a :class:`SupervisedResult`.

    Raises:
        RunError: ``run_dir`` already holds a run.
        KartrlError: the track cannot be loaded.
    """
    progress = progress or Progress()
    start = time.monotonic()
    if cfg.train.torch_threads > 0:
        torch.set_num_threads(cfg.train.torch_threads)
    torch.manual_seed(cfg.train.seed)
    rng = np.random.default_rng(cfg.train.seed)

    run = SupervisedRun.create(run_dir, cfg)
    net = SteeringNet(cfg.obs_shape, cfg.model)
    optimizer = torch.optim.Adam(
        net.parameters(), lr=cfg.train.lr, weight_decay=cfg.train.weight_decay
    )
    result = SupervisedResult(run_dir=Path(run_dir), model_path=None, selected_round=None)
    parts: list[SteeringData] = []
    best_score: tuple[float, float, float] | None = None
    epochs_done = 0

    progress.start(cfg.dagger.rounds + 1)
    try:
        for round_index in range(cfg.dagger.rounds + 1):
            beta = 1.0 if round_index == 0 else cfg.beta_at(round_index)
            samples_before = sum(len(p) for p in parts)

            def on_episode(st: EpisodeStats, n: int, beta=beta, before=samples_before) -> None:
                progress.episode(
                    {
                        "step": before + n,
                        "reward": st.reward,
                        "length": st.steps,
                        "landmarks": st.landmarks,
                        "laps": st.laps,
                        "finished": st.finished,
                        "race_time": st.race_time,
                        "epsilon": beta,
                        "wall_time": time.time(),
                    }
                )

            def on_epoch(loss: float) -> None:
                nonlocal epochs_done
                epochs_done += 1
                progress.update({"step": epochs_done, "loss": loss, "lr": cfg.train.lr})

            # 1. collect: the expert with noise (round 0) or the model, beta-mixed
            progress.status(step=round_index, round=round_index, phase="collect",
                            samples=samples_before)  # fmt: skip
            new, stats = _collect_round(
                cfg,
                round_index,
                cfg.data.expert_episodes if round_index == 0 else cfg.dagger.episodes,
                policy=None if round_index == 0 else net_policy(net),
                beta=beta,
                noise_std=cfg.data.noise_std if round_index == 0 else 0.0,
                rng=rng,
                on_episode=on_episode,
                stop=stop,
            )
            if should_stop(stop):
                result.stopped = True
                break
            new.save(run.data_path(round_index))
            parts.append(new)
            data = SteeringData.concat(parts)

            # 2. train on the aggregate (warm start)
            progress.status(step=round_index, round=round_index, phase="train",
                            samples=len(data))  # fmt: skip
            epochs = cfg.train.epochs if round_index == 0 else cfg.train.epochs_per_round
            train_loss, val_loss = fit(
                net, data, epochs, optimizer, cfg, rng, on_epoch=on_epoch, stop=stop
            )
            if should_stop(stop):
                result.stopped = True
                break

            # 3. score it by racing, record the round, keep the best model
            progress.status(step=round_index, round=round_index, phase="race",
                            samples=len(data), train_loss=train_loss,
                            val_loss=val_loss)  # fmt: skip
            row: dict[str, Any] = {
                "round": round_index,
                "beta": beta,
                "new_samples": len(new),
                "samples": len(data),
                "train_loss": train_loss,
                "val_loss": val_loss,
                "collect_progress": float(np.mean([s.progress for s in stats])),
                "race_finished": -1,
                "race_dnf": -1,
                "race_mean_time": float("nan"),
                "race_landmarks": float("nan"),
                **_race_round(net, cfg, len(data)),
            }
            row["wall_time"] = time.monotonic() - start
            run.append_round(row)
            save_model(run.checkpoint_path(round_index), net, cfg, round_index=round_index,
                       samples=len(data), metrics=row)  # fmt: skip
            result.rounds.append(row)
            result.samples = len(data)
            score = _race_score(row) if cfg.dagger.race_episodes else (0.0, 0.0, 0.0)
            keep = cfg.dagger.select == "last" or best_score is None or score >= best_score
            if keep:
                best_score = score
                save_model(run.model_path, net, cfg, round_index=round_index,
                           samples=len(data), metrics=row)  # fmt: skip
                result.model_path, result.selected_round = run.model_path, round_index
            progress.message(_round_line(row, kept=keep))
    finally:
        result.wall_time = time.monotonic() - start
        progress.finish()
    return result


def _round_line(row: dict[str, Any], kept: bool) -> str:
    text = (
        f"round {row['round']}: {row['samples']} samples (+{row['new_samples']}), "
        f"train {row['train_loss']:.4f}, val {row['val_loss']:.4f}"
    )
    if row["race_finished"] >= 0:
        mean = row["race_mean_time"]
        text += f", races {row['race_finished']} finished / {row['race_dnf']} DNF" + (
            f", mean {mean:.2f} s" if math.isfinite(mean) else ""
        )
    return text + (" (kept)" if kept else "")


def main(argv: list[str] | None = None) -> None:
    """``python -m kartrl.baselines.supervised RUN_DIR [--preset cpu] [key=value ...]``."""
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("run_dir", help="new run folder")
    parser.add_argument("--preset", default="cpu", help="cpu (default) or tiny")
    parser.add_argument("overrides", nargs="*", help="section.field=value")
    args = parser.parse_args(argv)

    class _Print(Progress):
        def message(self, text: str) -> None:
            print(text, flush=True)

    cfg = build_supervised_config(args.preset, args.overrides)
    result = train_supervised(cfg, args.run_dir, progress=_Print())
    print(f"model: {result.model_path} (round {result.selected_round}), {result.wall_time:.0f} s")


if __name__ == "__main__":
    main()
