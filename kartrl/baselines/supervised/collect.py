"""Data for the supervised model: the expert's noisy demonstrations (round 0) and the DAgger
rounds (the model drives, beta-mixed with the expert; the expert labels every state)."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from kartrl.baselines.expert import ExpertDriver
from kartrl.baselines.steering import SteeringNet
from kartrl.baselines.supervised.config import SupervisedConfig
from kartrl.baselines.supervised.env import drive_action, make_supervised_env
from kartrl.baselines.supervised.files import SteeringData
from kartrl.progress import StopFlag, should_stop

__all__ = ["EpisodeStats", "collect", "collect_dagger_data", "collect_expert_data", "net_policy"]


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
