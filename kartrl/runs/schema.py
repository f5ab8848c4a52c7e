"""Names and versions of everything the run store writes (one place to read the format).

Run folder layout::

    <run>/run.h5                    attrs: kind, schema_version, kartrl_version, config (JSON),
                                    created, platforms (JSON: where it computed, from which
                                    step; absent in older runs); groups episodes/, updates/
                                    (and evaluations/ once ``kartrl eval`` ran) of 1-D
                                    resizable datasets
    <run>/checkpoints/step_XXXXXXXX.h5
    <run>/checkpoints/latest        text: the file name of the newest complete checkpoint
    <run>/snapshots/replay_XXXXXXXX.h5   the replay buffer at that step (see snapshot.py)
    <run>/tb/events.out.tfevents.*       TensorBoard scalars, when installed (tensorboard.py)

Checkpoint file layout (``kind = "kartrl.checkpoint"``)::

    attrs   kind, schema_version, kartrl_version, config (JSON), n_actions, step, epsilon,
            rng_numpy (JSON of numpy's bit-generator state), complete (written last)
    learner/online/<state_dict key>     online network tensors          (v3; v1-2: model/)
    learner/target/<state_dict key>     target network tensors          (v3; v1-2: target/)
    learner/average/<state_dict key>    the moving average of the online network, when kept
    learner/optimizer/state/<i>/<key>   optimiser per-parameter tensors; attrs param_groups
    learner attrs counters              JSON: updates, episodes, target syncs (v1-2: root)
    rng/torch                       torch CPU RNG state (uint8)
    actor/<name>                    the acting state's arrays (frames, LSTM h and c); attr
                                    ``actor`` (JSON): env states, episode reward/length (v2)
    attrs replay_snapshot           file name of the matching snapshot in ../snapshots (v2)

Every dataset kartrl writes has a Fletcher-32 checksum (v3; see :mod:`kartrl.runs.h5safe`).

Versions: 1 (kartrl 0.1.0 before resume): model, target, optimiser, counters, RNG — enough to
race and evaluate, not to resume. 2: adds the actor state and the replay snapshot. 3: the
learner's state as one group, checksums on every dataset. Every version is read.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "SCHEMA_VERSION",
    "RUN_KIND",
    "CHECKPOINT_KIND",
    "SNAPSHOT_KIND",
    "EPISODE_FIELDS",
    "UPDATE_FIELDS",
    "EVAL_FIELDS",
    "THROUGHPUT_FIELDS",
]

SCHEMA_VERSION = 3
RUN_KIND = "kartrl.run"
CHECKPOINT_KIND = "kartrl.checkpoint"
SNAPSHOT_KIND = "kartrl.replay"

EPISODE_FIELDS: dict[str, type] = {
    "step": np.int64,  # global env step at the episode end
    "reward": np.float64,  # undiscounted return
    "length": np.int64,  # agent steps
    "landmarks": np.int64,  # landmarks reached (-1: env does not report them)
    "laps": np.int64,  # laps completed (-1: not reported)
    "finished": np.bool_,  # the race was finished
    "race_time": np.float64,  # game seconds (NaN: not reported)
    "epsilon": np.float64,  # exploration rate at the episode end
    "wall_time": np.float64,  # unix time
    "actor": np.int64,  # the actor process that drove it (0: the learner's own; -1: unknown)
    "env": np.int64,  # which of that actor's envs (-1: unknown)
}
"""Columns of ``run.h5/episodes``."""

UPDATE_FIELDS: dict[str, type] = {
    "step": np.int64,  # global env step of the update
    "loss": np.float64,
    "mean_q": np.float64,  # mean Q(s, a) over the loss steps
    "td_error": np.float64,  # mean |TD error| over the loss steps
    "grad_norm": np.float64,  # global gradient norm before clipping
    "lr": np.float64,
}
"""Columns of ``run.h5/updates``."""

EVAL_FIELDS: dict[str, type] = {
    "step": np.int64,  # env steps of the checkpoint evaluated
    "episodes": np.int64,  # races run
    "epsilon": np.float64,  # exploration during the evaluation (0: greedy, as the paper)
    "seed": np.int64,  # race i started from seed + i
    "reward_mean": np.float64,
    "reward_std": np.float64,
    "landmarks_mean": np.float64,
    "laps_mean": np.float64,
    "finish_rate": np.float64,  # fraction of races finished
    "dnf": np.int64,  # races not finished
    "race_time_mean": np.float64,  # over finished races (NaN: none finished)
    "race_time_std": np.float64,
    "wall_time": np.float64,
}
"""Columns of ``run.h5/evaluations`` (``kartrl eval``); absent in files that never had one."""

THROUGHPUT_FIELDS: dict[str, type] = {
    "step": np.int64,  # env steps so far
    "wall_time": np.float64,  # unix time
    "env_steps_per_s": np.float64,  # over the interval since the row before
    "updates_per_s": np.float64,
    "replay_ratio": np.float64,  # frames sampled per frame inserted, over the run so far
    "actors": np.int64,  # actor processes (0: acting in the learner's process)
    "envs": np.int64,  # envs in all
}
"""Columns of ``run.h5/throughput``: how fast the run went, a row every few seconds."""
