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

Run it with ``kartrl train --algo supervised`` or ``benchmarks/supervised.py``, which also races
the result and exports it to ``models/``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from kartrl.baselines.steering import SteeringNet
from kartrl.baselines.supervised.collect import EpisodeStats, _collect_round, net_policy
from kartrl.baselines.supervised.config import SupervisedConfig
from kartrl.baselines.supervised.files import (
    SteeringData,
    SupervisedModel,
    SupervisedRun,
    save_model,
)
from kartrl.baselines.supervised.fit import fit
from kartrl.evaluate.agents import SupervisedAgent
from kartrl.evaluate.protocol import race
from kartrl.progress import Progress, StopFlag, should_stop

__all__ = ["SupervisedResult", "train_supervised"]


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
