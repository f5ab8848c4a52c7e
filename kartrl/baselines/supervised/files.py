"""On-disk format of the supervised baseline: datasets, the run table and model files (HDF5).

Run folder layout::

    <run>/run.h5                 attrs: kind = "kartrl.supervised_run", schema_version,
                                 kartrl_version, config (JSON), created; group rounds/ of 1-D
                                 resizable datasets, one row per round (:data:`ROUND_FIELDS`)
    <run>/data/round_XX.h5       the samples collected in round XX (kind "kartrl.steering_data")
    <run>/checkpoints/round_XX.h5  the model trained after round XX
    <run>/model.h5               the model kept (``dagger.select``), a copy of one round's

Dataset file (``kind = "kartrl.steering_data"``)::

    frames   (N, H, W) uint8, gzip      the grey screens
    labels   (N,) float32               the expert's stick x for each screen, in [-80, 80]
    driven   (N,) float32               the stick actually executed from that screen
    episode  (N,) int32                 collection episode (unique within the run)
    round    (N,) int32                 0: expert demonstrations; i >= 1: DAgger round i
    val      (N,) bool                  held out for the validation loss

Model file (``kind = "kartrl.supervised_model"``)::

    attrs   kind, schema_version, kartrl_version, config (JSON), round, samples, metrics (JSON),
            complete (written last)
    model/<state_dict key>  tensors

Every file is written to a temporary name in the same folder and renamed (``os.replace``, see
:mod:`kartrl.runs.atomic`), so a
cut-off write never leaves a half file under the real name. Nothing is pickled.
"""

from __future__ import annotations

import json
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import torch

from kartrl.baselines.steering import SteeringNet
from kartrl.baselines.supervised.config import SupervisedConfig
from kartrl.runs.atomic import atomic_h5, rewrite_h5
from kartrl.runs.errors import RunError
from kartrl.runs.h5safe import members, open_kartrl_file, read_array

__all__ = [
    "SCHEMA_VERSION",
    "RUN_KIND",
    "DATA_KIND",
    "MODEL_KIND",
    "ROUND_FIELDS",
    "SteeringData",
    "SupervisedModel",
    "SupervisedRun",
    "save_model",
    "load_model",
    "resolve_model",
]

SCHEMA_VERSION = 1
RUN_KIND = "kartrl.supervised_run"
DATA_KIND = "kartrl.steering_data"
MODEL_KIND = "kartrl.supervised_model"

ROUND_FIELDS: dict[str, type] = {
    "round": np.int64,  # 0: expert demonstrations, i >= 1: DAgger round i
    "beta": np.float64,  # probability the expert's stick was executed while collecting
    "new_samples": np.int64,  # samples collected this round
    "samples": np.int64,  # samples in the aggregated dataset
    "train_loss": np.float64,  # mean squared error of the normalised stick, last epoch
    "val_loss": np.float64,  # same on the held-out samples (NaN: none held out)
    "collect_progress": np.float64,  # mean race progress (0-1) of this round's collection
    "race_finished": np.int64,  # races finished after training (-1: not raced)
    "race_dnf": np.int64,
    "race_mean_time": np.float64,  # mean time of the finished races (NaN: none)
    "race_landmarks": np.float64,  # mean landmarks reached in those races
    "wall_time": np.float64,  # seconds since the run started
}
"""Columns of ``run.h5/rounds``."""

_MISSING = {np.int64: -1, np.float64: float("nan")}


def _check_kind(f: h5py.File, path: Path, kind: str, what: str) -> None:
    if f.attrs.get("kind") != kind:
        raise RunError(f"{path} is not a kartrl {what} file")
    version = int(f.attrs.get("schema_version", -1))
    if not 1 <= version <= SCHEMA_VERSION:
        raise RunError(f"{path}: unsupported {what} schema version {version}")


@dataclass
class SteeringData:
    """Screens with the expert's stick labels (see the module docstring for the columns)."""

    frames: np.ndarray
    labels: np.ndarray
    driven: np.ndarray
    episode: np.ndarray
    round: np.ndarray
    val: np.ndarray

    def __len__(self) -> int:
        return int(self.labels.shape[0])

    @classmethod
    def empty(cls, obs_shape: tuple[int, int]) -> SteeringData:
        """No samples, frames of shape ``(0, H, W)``."""
        return cls(
            frames=np.zeros((0, *obs_shape), np.uint8),
            labels=np.zeros(0, np.float32),
            driven=np.zeros(0, np.float32),
            episode=np.zeros(0, np.int32),
            round=np.zeros(0, np.int32),
            val=np.zeros(0, bool),
        )

    @classmethod
    def concat(cls, parts: list[SteeringData]) -> SteeringData:
        """All samples of ``parts``, in order."""
        return cls(
            **{
                name: np.concatenate([getattr(p, name) for p in parts])
                for name in ("frames", "labels", "driven", "episode", "round", "val")
            }
        )

    def save(self, path: str | Path) -> Path:
        """Write the samples to ``path`` atomically."""
        path = Path(path)
        with atomic_h5(path, DATA_KIND, SCHEMA_VERSION) as f:
            chunks = (min(max(len(self), 1), 64), *self.frames.shape[1:])
            f.create_dataset("frames", data=self.frames, compression="gzip", chunks=chunks)
            for name in ("labels", "driven", "episode", "round", "val"):
                f.create_dataset(name, data=getattr(self, name))
        return path

    @classmethod
    def load(cls, path: str | Path) -> SteeringData:
        """Read a dataset file; a missing or foreign file raises :class:`RunError`."""
        path = Path(path)
        if not path.is_file():
            raise RunError(f"steering dataset {path} does not exist")
        try:
            with h5py.File(path, "r") as f:
                _check_kind(f, path, DATA_KIND, "steering dataset")
                return cls(
                    frames=np.array(f["frames"]),
                    labels=np.array(f["labels"], np.float32),
                    driven=np.array(f["driven"], np.float32),
                    episode=np.array(f["episode"], np.int32),
                    round=np.array(f["round"], np.int32),
                    val=np.array(f["val"], bool),
                )
        except RunError:
            raise
        except (OSError, KeyError, ValueError) as exc:
            raise RunError(f"cannot read steering dataset {path}: {exc}") from exc


class SupervisedRun:
    """A supervised run folder: ``run.h5`` with the rounds table, data and model files."""

    FILE = "run.h5"

    def __init__(self, root: str | Path):
        self.root = Path(root)
        self.path = self.root / self.FILE
        self.model_path = self.root / "model.h5"

    @classmethod
    def create(cls, root: str | Path, config: SupervisedConfig) -> SupervisedRun:
        """Make a new run folder (it may exist but must not hold a run yet)."""

        run = cls(root)
        if run.path.exists():
            raise RunError(f"{run.path} already exists; choose another run folder")
        with atomic_h5(run.path, RUN_KIND, SCHEMA_VERSION, config) as f:
            f.attrs["created"] = time.time()
            group = f.create_group("rounds")
            for name, dtype in ROUND_FIELDS.items():
                group.create_dataset(name, shape=(0,), maxshape=(None,), dtype=dtype)
        return run

    def config(self) -> SupervisedConfig:
        """The config the run was created with."""
        try:
            with h5py.File(self.path, "r") as f:
                _check_kind(f, self.path, RUN_KIND, "supervised run")
                return SupervisedConfig.from_dict(json.loads(f.attrs["config"]))
        except RunError:
            raise
        except (OSError, KeyError, ValueError) as exc:
            raise RunError(f"cannot read {self.path}: {exc}") from exc

    def data_path(self, round_index: int) -> Path:
        """``data/round_XX.h5``."""
        return self.root / "data" / f"round_{round_index:02d}.h5"

    def checkpoint_path(self, round_index: int) -> Path:
        """``checkpoints/round_XX.h5``."""
        return self.root / "checkpoints" / f"round_{round_index:02d}.h5"

    def append_round(self, row: Mapping[str, Any]) -> None:
        """Append one row to ``rounds/`` (missing fields get -1 / NaN)."""
        unknown = set(row) - set(ROUND_FIELDS)
        if unknown:
            raise ValueError(f"unknown round fields {sorted(unknown)}")

        def append(f: h5py.File) -> None:
            for name, dtype in ROUND_FIELDS.items():
                ds = f["rounds"][name]
                n = ds.shape[0]
                ds.resize((n + 1,))
                ds[n] = np.asarray(row.get(name, _MISSING[dtype]), dtype=dtype)

        rewrite_h5(self.path, append)

    def read_rounds(self) -> dict[str, np.ndarray]:
        """The rounds table, column by column."""
        with h5py.File(self.path, "r", locking=False) as f:
            return {name: np.array(ds) for name, ds in f["rounds"].items()}


@dataclass
class SupervisedModel:
    """A loaded model file; ``net`` is in eval mode."""

    path: Path
    config: SupervisedConfig
    net: SteeringNet
    round: int
    samples: int
    metrics: dict[str, Any]


def save_model(
    path: str | Path,
    net: SteeringNet,
    config: SupervisedConfig,
    *,
    round_index: int,
    samples: int,
    metrics: Mapping[str, Any] | None = None,
) -> Path:
    """Write the network's tensors and config to ``path`` atomically (no pickle)."""

    path = Path(path)
    with atomic_h5(path, MODEL_KIND, SCHEMA_VERSION, config) as f:
        f.attrs["round"] = int(round_index)
        f.attrs["samples"] = int(samples)
        f.attrs["metrics"] = json.dumps(dict(metrics or {}))
        group = f.create_group("model")
        for key, value in net.state_dict().items():
            group.create_dataset(key, data=value.detach().cpu().numpy())
    return path


def resolve_model(path: str | Path) -> Path:
    """A model file from a file path or a supervised run folder (its ``model.h5``)."""
    path = Path(path)
    if path.is_dir():
        path = path / "model.h5"
    if not path.is_file():
        raise RunError(f"supervised model {path} does not exist")
    return path


def load_model(path: str | Path, device: str | torch.device = "cpu") -> SupervisedModel:
    """Read a model file (or a run folder's ``model.h5``) and rebuild its network.

    Every tensor is checked against the network the stored config builds before it is read,
    through :mod:`kartrl.runs.h5safe` (plain numbers of the expected shape, stored in the file,
    no links), and must be finite.

    Raises:
        RunError: missing, unreadable, incomplete or foreign file, newer schema, or tensors
            that do not fit the stored architecture or are not finite.
    """
    path = resolve_model(path)
    with open_kartrl_file(path, MODEL_KIND, (1, SCHEMA_VERSION), "supervised model") as f:
        config = SupervisedConfig.from_dict(json.loads(f.attrs["config"]))
        net = SteeringNet(config.obs_shape, config.model)
        like = net.state_dict()
        stored = dict(members(f["model"], path))
        if set(stored) != set(like):
            missing, extra = sorted(set(like) - set(stored)), sorted(set(stored) - set(like))
            raise RunError(f"{path}: stored tensors do not fit the stored architecture: "
                           f"missing {missing[:3]}, unexpected {extra[:3]}")  # fmt: skip
        state = {}
        for key, ref in like.items():
            data = read_array(stored[key], path, shape=tuple(ref.shape))
            tensor = torch.from_numpy(np.array(data, dtype=ref.numpy().dtype))
            if tensor.is_floating_point() and not torch.isfinite(tensor).all():
                raise RunError(f"{path}: model/{key} holds non-finite values")
            state[key] = tensor
        round_index = int(f.attrs["round"])
        samples = int(f.attrs["samples"])
        metrics = json.loads(f.attrs["metrics"])
    net.load_state_dict(state)
    net.to(device).eval()
    return SupervisedModel(path, config, net, round_index, samples, metrics)
