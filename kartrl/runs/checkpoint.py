"""Checkpoints as HDF5 files of tensors: atomic save, validated load, no pickle."""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import torch

from kartrl.config import Config
from kartrl.runs.atomic import atomic_h5
from kartrl.runs.errors import RunError
from kartrl.runs.schema import CHECKPOINT_KIND, SCHEMA_VERSION

__all__ = ["Checkpoint", "save_checkpoint", "load_checkpoint", "resolve_checkpoint"]


@dataclass
class Checkpoint:
    """A loaded checkpoint; ``model`` is rebuilt from the stored config, in eval mode.

    Attributes:
        path: the file read.
        config: the run's config.
        n_actions: size of the action space.
        step: env steps done when it was written.
        model: the online network.
        target_state: target network state dict.
        optimizer_state: optimiser state dict (``torch.optim.Optimizer.load_state_dict`` form).
        counters: learner/loop counters.
        epsilon: exploration rate at save time.
        rng: ``{"torch": uint8 tensor, "numpy": bit-generator state dict}``.
        extra: optional arrays stored beside.
        schema_version: the file's schema version (1 cannot be resumed from).
        actor: the episode in progress (``None`` in version 1 files).
        replay_snapshot: file name of the matching replay snapshot (``None`` in version 1).
    """

    path: Path
    config: Config
    n_actions: int
    step: int
    model: Any
    target_state: dict[str, torch.Tensor]
    optimizer_state: dict[str, Any] | None
    counters: dict[str, Any]
    epsilon: float
    rng: dict[str, Any]
    extra: dict[str, np.ndarray] = field(default_factory=dict)
    schema_version: int = SCHEMA_VERSION
    actor: dict[str, Any] | None = None
    replay_snapshot: str | None = None

    def learner_state(self) -> dict[str, Any]:
        """The dict :meth:`kartrl.train.learner.Learner.load_state_dict` takes."""
        return {
            "online": self.model.state_dict(),
            "target": self.target_state,
            "optimizer": self.optimizer_state,
            "counters": self.counters,
        }


def _write_tensors(group: h5py.Group, tensors: Mapping[str, torch.Tensor]) -> None:
    for key, value in tensors.items():
        group.create_dataset(key.replace("/", "|"), data=value.detach().cpu().numpy())


def _read_tensors(group: h5py.Group, device: str | torch.device) -> dict[str, torch.Tensor]:
    return {
        k.replace("|", "/"): torch.from_numpy(np.array(v[()])).to(device) for k, v in group.items()
    }


def _write_optimizer(group: h5py.Group, state: dict[str, Any]) -> None:
    group.attrs["param_groups"] = json.dumps(state["param_groups"])
    per_param = group.create_group("state")
    for index, values in state["state"].items():
        g = per_param.create_group(str(index))
        for key, value in values.items():
            data = value.detach().cpu().numpy() if torch.is_tensor(value) else np.asarray(value)
            g.create_dataset(key, data=data)


def _read_optimizer(group: h5py.Group) -> dict[str, Any]:
    groups = json.loads(group.attrs["param_groups"])
    for g in groups:
        if "betas" in g:
            g["betas"] = tuple(g["betas"])
    state = {
        int(index): {k: torch.from_numpy(np.array(v[()])) for k, v in values.items()}
        for index, values in group["state"].items()
    }
    return {"state": state, "param_groups": groups}


def save_checkpoint(
    path: str | Path,
    *,
    config: Config,
    n_actions: int,
    step: int,
    model_state: Mapping[str, torch.Tensor],
    target_state: Mapping[str, torch.Tensor],
    optimizer_state: dict[str, Any] | None,
    counters: dict[str, Any],
    epsilon: float,
    torch_rng: torch.Tensor | None = None,
    numpy_rng: dict[str, Any] | None = None,
    extra: Mapping[str, np.ndarray] | None = None,
    actor: Mapping[str, Any] | None = None,
    replay_snapshot: str | None = None,
) -> Path:
    """Write a checkpoint to ``path`` atomically (temp file in the same folder, then rename).

    ``actor`` is the actor's episode in progress (arrays go to datasets, the rest to JSON);
    ``replay_snapshot`` names the snapshot file written for the same step.
    """

    path = Path(path)
    with atomic_h5(path, CHECKPOINT_KIND, SCHEMA_VERSION, config) as f:
        f.attrs["n_actions"] = int(n_actions)
        f.attrs["step"] = int(step)
        f.attrs["counters"] = json.dumps(counters)
        f.attrs["epsilon"] = float(epsilon)
        f.attrs["rng_numpy"] = json.dumps(numpy_rng or {})
        _write_tensors(f.create_group("model"), model_state)
        _write_tensors(f.create_group("target"), target_state)
        if optimizer_state is not None:
            _write_optimizer(f.create_group("optimizer"), optimizer_state)
        rng = f.create_group("rng")
        if torch_rng is not None:
            rng.create_dataset("torch", data=torch_rng.cpu().numpy())
        g = f.create_group("extra")
        for key, value in (extra or {}).items():
            g.create_dataset(key, data=np.asarray(value))
        if actor is not None:
            arrays = {k: v for k, v in actor.items() if isinstance(v, np.ndarray)}
            g = f.create_group("actor")
            for key, value in arrays.items():
                g.create_dataset(key, data=value)
            f.attrs["actor"] = json.dumps({k: v for k, v in actor.items() if k not in arrays})
        if replay_snapshot is not None:
            f.attrs["replay_snapshot"] = str(replay_snapshot)
    return path


POINTERS = ("latest", "best")


def resolve_checkpoint(path: str | Path) -> Path:
    """A checkpoint file from a file path, a run folder, or its ``checkpoints`` folder (its
    latest checkpoint), or one of the pointer files ``checkpoints/latest`` and
    ``checkpoints/best``."""
    path = Path(path)
    if path.is_dir():
        folder = path / "checkpoints" if (path / "checkpoints").is_dir() else path
        pointer = folder / "latest"
        if not pointer.is_file():
            raise RunError(f"{path}: no checkpoint found (missing {pointer})")
        path = folder / pointer.read_text().strip()
    elif path.name in POINTERS and path.is_file() and path.stat().st_size < 256:
        path = path.parent / path.read_text().strip()  # checkpoints/latest or checkpoints/best
    if not path.is_file():
        raise RunError(f"checkpoint {path} does not exist")
    return path


def load_checkpoint(
    path: str | Path, *, expect: Config | None = None, device: str | torch.device = "cpu"
) -> Checkpoint:
    """Read a checkpoint and rebuild its network from the config stored in it.

    Args:
        path: a checkpoint file, or a run folder (its latest checkpoint).
        expect: if given, the checkpoint's architecture (obs size, model section) must match
            this config's.
        device: where the tensors go.

    Raises:
        RunError: missing, unreadable, incomplete or non-kartrl file, newer schema, or an
            architecture that does not match ``expect`` or the stored tensors.
    """
    from kartrl.model import build_model

    path = resolve_checkpoint(path)
    try:
        with h5py.File(path, "r") as f:
            if f.attrs.get("kind") != CHECKPOINT_KIND:
                raise RunError(f"{path} is not a kartrl checkpoint")
            version = int(f.attrs.get("schema_version", -1))
            if version > SCHEMA_VERSION or version < 1:
                raise RunError(
                    f"{path}: checkpoint schema version {version} is not readable by this "
                    f"kartrl (it reads versions 1 to {SCHEMA_VERSION})"
                )
            if not f.attrs.get("complete", False):
                raise RunError(f"{path}: checkpoint is incomplete")
            config = Config.from_dict(json.loads(f.attrs["config"]))
            n_actions = int(f.attrs["n_actions"])
            model_state = _read_tensors(f["model"], device)
            target_state = _read_tensors(f["target"], device)
            optimizer_state = _read_optimizer(f["optimizer"]) if "optimizer" in f else None
            torch_rng = torch.from_numpy(np.array(f["rng/torch"])) if "rng/torch" in f else None
            numpy_rng = json.loads(f.attrs["rng_numpy"])
            counters = json.loads(f.attrs["counters"])
            step = int(f.attrs["step"])
            epsilon = float(f.attrs["epsilon"])
            extra = {k: np.array(v) for k, v in f["extra"].items()} if "extra" in f else {}
            actor = None
            if "actor" in f.attrs:
                actor = json.loads(f.attrs["actor"])
                actor.update({k: np.array(v) for k, v in f["actor"].items()})
            snapshot = f.attrs.get("replay_snapshot")
            snapshot = None if snapshot is None else str(snapshot)
    except RunError:
        raise
    except (OSError, KeyError, ValueError, json.JSONDecodeError) as exc:
        raise RunError(f"cannot read checkpoint {path}: {exc}") from exc
    if expect is not None:
        mine = (config.obs_shape, config.model)
        theirs = (expect.obs_shape, expect.model)
        if mine != theirs:
            raise RunError(
                f"{path}: architecture mismatch: checkpoint has input {config.obs_shape} and "
                f"{config.model}, expected input {expect.obs_shape} and {expect.model}"
            )
    model = build_model(config.obs_shape, n_actions, config.model).to(device)
    try:
        model.load_state_dict(model_state)
        model.load_state_dict(target_state)  # checks the target fits too
        model.load_state_dict(model_state)
    except RuntimeError as exc:
        raise RunError(f"{path}: stored tensors do not fit the stored architecture: {exc}") from exc
    model.eval()
    return Checkpoint(
        path=path,
        config=config,
        n_actions=n_actions,
        step=step,
        model=model,
        target_state=target_state,
        optimizer_state=optimizer_state,
        counters=counters,
        epsilon=epsilon,
        rng={"torch": torch_rng, "numpy": numpy_rng},
        extra=extra,
        schema_version=version,
        actor=actor,
        replay_snapshot=snapshot,
    )
