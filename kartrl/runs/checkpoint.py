"""Checkpoints as HDF5 files of tensors: atomic save, validated load, no pickle.

A checkpoint holds the learner's whole state as one group (:meth:`kartrl.train.learner.Learner.
state_dict`: online and target networks, optimiser, counters), the loop's exploration rate and
random states, the episode in progress and the name of the replay snapshot of the same step.
Loading checks every dataset's shape and dtype against the network the stored config builds
before reading it, and refuses non-finite weights (see :mod:`kartrl.runs.h5safe`).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import torch

from kartrl.config import Config
from kartrl.model import DRQN, build_model
from kartrl.model.network import LEGACY_HEAD_LAYERS
from kartrl.runs.atomic import atomic_h5
from kartrl.runs.errors import RunError
from kartrl.runs.h5safe import (
    declared_shape,
    members,
    open_kartrl_file,
    read_array,
    write_array,
)
from kartrl.runs.schema import CHECKPOINT_KIND, SCHEMA_VERSION

__all__ = [
    "Checkpoint",
    "average_checkpoints",
    "load_checkpoint",
    "mean_weights",
    "resolve_checkpoint",
    "save_checkpoint",
]


@dataclass
class Checkpoint:
    """A loaded checkpoint; ``model`` is rebuilt from the stored config, in eval mode.

    Attributes:
        path: the file read.
        config: the run's config.
        n_actions: size of the action space.
        step: env steps done when it was written.
        model: the network that acts and races: the online network, or its moving average
            when the run kept one (``learner.average``).
        learner_state: the learner's state (what :meth:`Learner.load_state_dict` takes):
            ``online``, ``target``, ``optimizer`` (``None`` when absent), ``counters`` and
            ``average`` (``None`` without one).
        epsilon: exploration rate at save time.
        rng: ``{"torch": uint8 tensor or None, "numpy": bit-generator state dict}``.
        schema_version: the file's schema version (1 cannot be resumed from).
        actor: the acting state (``None`` in version 1 files).
        replay_snapshot: file name of the matching replay snapshot (``None`` in version 1).
    """

    path: Path
    config: Config
    n_actions: int
    step: int
    model: DRQN
    learner_state: dict[str, Any]
    epsilon: float
    rng: dict[str, Any]
    schema_version: int = SCHEMA_VERSION
    actor: dict[str, Any] | None = None
    replay_snapshot: str | None = None

    @property
    def target_state(self) -> dict[str, torch.Tensor]:
        return self.learner_state["target"]

    @property
    def optimizer_state(self) -> dict[str, Any] | None:
        return self.learner_state["optimizer"]

    @property
    def counters(self) -> dict[str, Any]:
        return self.learner_state["counters"]


# --- writing --------------------------------------------------------------------------------
def _write_tensors(group: h5py.Group, tensors: Mapping[str, torch.Tensor]) -> None:
    for key, value in tensors.items():
        write_array(group, key.replace("/", "|"), value.detach().cpu().numpy())


def _write_optimizer(group: h5py.Group, state: dict[str, Any]) -> None:
    group.attrs["param_groups"] = json.dumps(state["param_groups"])
    per_param = group.create_group("state")
    for index, values in state["state"].items():
        g = per_param.create_group(str(index))
        for key, value in values.items():
            data = value.detach().cpu().numpy() if torch.is_tensor(value) else np.asarray(value)
            write_array(g, key, data)


def save_checkpoint(
    path: str | Path,
    *,
    config: Config,
    n_actions: int,
    step: int,
    learner: Mapping[str, Any],
    epsilon: float,
    torch_rng: torch.Tensor | None = None,
    numpy_rng: dict[str, Any] | None = None,
    actor: Mapping[str, Any] | None = None,
    replay_snapshot: str | None = None,
) -> Path:
    """Write a checkpoint to ``path`` atomically (temp file in the same folder, then rename).

    ``learner`` is :meth:`kartrl.train.learner.Learner.state_dict`; ``actor`` the acting state
    (arrays go to datasets, the rest to JSON); ``replay_snapshot`` names the snapshot file
    written for the same step.
    """
    path = Path(path)
    with atomic_h5(path, CHECKPOINT_KIND, SCHEMA_VERSION, config) as f:
        f.attrs["n_actions"] = int(n_actions)
        f.attrs["step"] = int(step)
        f.attrs["epsilon"] = float(epsilon)
        f.attrs["rng_numpy"] = json.dumps(numpy_rng or {})
        g = f.create_group("learner")
        g.attrs["counters"] = json.dumps(learner["counters"])
        _write_tensors(g.create_group("online"), learner["online"])
        _write_tensors(g.create_group("target"), learner["target"])
        if learner.get("average") is not None:
            _write_tensors(g.create_group("average"), learner["average"])
        if learner.get("optimizer") is not None:
            _write_optimizer(g.create_group("optimizer"), learner["optimizer"])
        rng = f.create_group("rng")
        if torch_rng is not None:
            write_array(rng, "torch", torch_rng.cpu().numpy())
        if actor is not None:
            arrays = {k: v for k, v in actor.items() if isinstance(v, np.ndarray)}
            g = f.create_group("actor")
            for key, value in arrays.items():
                write_array(g, key, value)
            f.attrs["actor"] = json.dumps({k: v for k, v in actor.items() if k not in arrays})
        if replay_snapshot is not None:
            f.attrs["replay_snapshot"] = str(replay_snapshot)
    return path


# --- finding --------------------------------------------------------------------------------
POINTERS = ("latest", "best")


def _follow(pointer: Path) -> Path:
    """The checkpoint a pointer file names; it must name a file in the pointer's folder."""
    name = pointer.read_text(errors="replace").strip()
    if not name or Path(name).name != name or name in (".", ".."):
        raise RunError(f"{pointer} names {name!r}, not a checkpoint file beside it")
    return pointer.parent / name


def resolve_checkpoint(path: str | Path) -> Path:
    """A checkpoint file from a file path, a run folder, or its ``checkpoints`` folder (its
    latest checkpoint), or one of the pointer files ``checkpoints/latest`` and
    ``checkpoints/best``. A pointer may only name a file in its own folder."""
    path = Path(path)
    if path.is_dir():
        folder = path / "checkpoints" if (path / "checkpoints").is_dir() else path
        pointer = folder / "latest"
        if not pointer.is_file():
            raise RunError(f"{path}: no checkpoint found (missing {pointer})")
        path = _follow(pointer)
    elif path.name in POINTERS and path.is_file() and path.stat().st_size < 256:
        path = _follow(path)  # checkpoints/latest or checkpoints/best
    if not path.is_file():
        raise RunError(f"checkpoint {path} does not exist")
    return path


# --- reading --------------------------------------------------------------------------------
def _read_tensors(
    group: h5py.Group, path: Path, like: Mapping[str, torch.Tensor], device, version: int
) -> dict[str, torch.Tensor]:
    """The tensors of ``group``, each checked against the same key of ``like`` first (files
    before version 3 name the head's layers without the ``head.`` prefix)."""
    stored = dict(members(group, path))
    if version < 3:
        stored = {(f"head.{k}" if k.split(".")[0] in LEGACY_HEAD_LAYERS else k): v
                  for k, v in stored.items()}  # fmt: skip
    out = {}
    names = {k.replace("/", "|"): k for k in like}
    if set(stored) != set(names):
        missing, extra = sorted(set(names) - set(stored)), sorted(set(stored) - set(names))
        raise RunError(
            f"{path}: stored tensors do not fit the stored architecture: {group.name} misses "
            f"{missing[:3]} and has unexpected {extra[:3]}"
        )
    for name, key in names.items():
        ref = like[key]
        if declared_shape(stored[name]) != tuple(ref.shape):
            raise RunError(f"{path}: stored tensors do not fit the stored architecture: "
                           f"{group.name}/{name} has shape {declared_shape(stored[name])}, "
                           f"expected {tuple(ref.shape)}")  # fmt: skip
        data = read_array(stored[name], path, shape=tuple(ref.shape))
        tensor = torch.from_numpy(np.array(data, dtype=ref.numpy().dtype))
        if tensor.is_floating_point() and not torch.isfinite(tensor).all():
            raise RunError(f"{path}: {group.name}/{name} holds non-finite values")
        out[key] = tensor.to(device)
    return out


def _read_optimizer(group: h5py.Group, path: Path, params: list[torch.Tensor]) -> dict[str, Any]:
    groups = json.loads(group.attrs["param_groups"])
    for g in groups:
        if "betas" in g:
            g["betas"] = tuple(g["betas"])
    state = {}
    for index, values in members(group["state"], path):
        i = int(index)
        if not 0 <= i < len(params):
            raise RunError(f"{path}: optimiser state for parameter {i} of {len(params)}")
        entry = {}
        for key, ds in members(values, path):
            shape = () if key == "step" else tuple(params[i].shape)  # step: a 0-d count
            data = read_array(ds, path, shape=shape)
            tensor = torch.from_numpy(np.array(data))
            if tensor.is_floating_point() and not torch.isfinite(tensor).all():
                raise RunError(f"{path}: optimiser {key} of parameter {i} is not finite")
            entry[key] = tensor
        state[i] = entry
    return {"state": state, "param_groups": groups}


def load_checkpoint(
    path: str | Path, *, expect: Config | None = None, device: str | torch.device = "cpu"
) -> Checkpoint:
    """Read a checkpoint and rebuild its network from the config stored in it.

    Args:
        path: a checkpoint file, a run folder (its latest checkpoint) or a pointer file.
        expect: if given, the checkpoint's architecture (obs size, model section) must match
            this config's.
        device: where the tensors go.

    Raises:
        RunError: missing, unreadable, incomplete, damaged or non-kartrl file, newer schema,
            tensors that do not fit the stored architecture or are not finite, or an
            architecture that does not match ``expect``.
    """
    path = resolve_checkpoint(path)
    with open_kartrl_file(path, CHECKPOINT_KIND, (1, SCHEMA_VERSION), "checkpoint") as f:
        version = int(f.attrs["schema_version"])
        config = Config.from_dict(json.loads(f.attrs["config"]))
        n_actions = int(f.attrs["n_actions"])
        if not 1 <= n_actions <= 4096:
            raise RunError(f"{path}: {n_actions} actions is not a discrete action space")
        if expect is not None and (config.obs_shape, config.model) != (
            expect.obs_shape,
            expect.model,
        ):
            raise RunError(
                f"{path}: architecture mismatch: checkpoint has input {config.obs_shape} and "
                f"{config.model}, expected input {expect.obs_shape} and {expect.model}"
            )
        model = build_model(config.obs_shape, n_actions, config.model)
        like = model.state_dict()
        # version 3 keeps the learner in one group; versions 1-2 kept its parts at the top
        root = f["learner"] if version >= 3 else f
        names = ("online", "target") if version >= 3 else ("model", "target")
        online = _read_tensors(root[names[0]], path, like, device, version)
        target = _read_tensors(root[names[1]], path, like, device, version)
        average = None
        if version >= 3 and "average" in root:
            average = _read_tensors(root["average"], path, like, device, version)
        optimizer = None
        if "optimizer" in root:
            optimizer = _read_optimizer(root["optimizer"], path, list(model.parameters()))
        counters = json.loads(root.attrs["counters"])
        torch_rng = None
        if "rng/torch" in f:
            torch_rng = torch.from_numpy(np.array(read_array(f["rng/torch"], path, kinds="u")))
        numpy_rng = json.loads(f.attrs["rng_numpy"])
        step = int(f.attrs["step"])
        epsilon = float(f.attrs["epsilon"])
        if step < 0 or not math.isfinite(epsilon):
            raise RunError(f"{path}: step {step}, epsilon {epsilon} are not a training state")
        actor = None
        if "actor" in f.attrs:
            actor = json.loads(f.attrs["actor"])
            actor.update({k: read_array(v, path) for k, v in members(f["actor"], path)})
        snapshot = f.attrs.get("replay_snapshot")
        snapshot = None if snapshot is None else str(snapshot)
    model.load_state_dict(average if average is not None else online)
    model.to(device).eval()
    learner_state = {"online": online, "target": target, "optimizer": optimizer,
                     "counters": counters, "average": average}  # fmt: skip
    return Checkpoint(
        path=path,
        config=config,
        n_actions=n_actions,
        step=step,
        model=model,
        learner_state=learner_state,
        epsilon=epsilon,
        rng={"torch": torch_rng, "numpy": numpy_rng},
        schema_version=version,
        actor=actor,
        replay_snapshot=snapshot,
    )


# --- averaging ------------------------------------------------------------------------------
def mean_weights(checkpoints: list[Checkpoint]) -> dict[str, torch.Tensor]:
    """The element-wise mean of the acting networks' weights (stochastic weight averaging over
    checkpoints, Izmailov et al. 2018); integer buffers are the last checkpoint's.

    Raises:
        RunError: no checkpoints, or checkpoints of different networks.
    """
    if not checkpoints:
        raise RunError("no checkpoints to average")
    last = checkpoints[-1]
    for ckpt in checkpoints[:-1]:
        if (ckpt.config.obs_shape, ckpt.config.model, ckpt.n_actions) != (
            last.config.obs_shape,
            last.config.model,
            last.n_actions,
        ):
            raise RunError(f"{ckpt.path} and {last.path} hold different networks: cannot average")
    states = [c.model.state_dict() for c in checkpoints]
    return {
        k: (sum(s[k].double() for s in states) / len(states)).to(v.dtype)
        if v.is_floating_point()
        else v
        for k, v in states[-1].items()
    }


def average_checkpoints(paths: list[str | Path], out: str | Path) -> Path:
    """Write to ``out`` a checkpoint whose network is the mean of ``paths``' acting networks.

    The file races, evaluates, visualises and exports like any checkpoint: it keeps the last
    checkpoint's config, step and counters, with the mean weights as both online and target
    network and no optimiser, actor or replay state (training from it starts those afresh, as
    ``--init-from`` does).
    """
    ckpts = [load_checkpoint(p) for p in paths]
    mean = mean_weights(ckpts)
    last = ckpts[-1]
    learner = {"online": mean, "target": mean, "counters": last.counters}
    return save_checkpoint(out, config=last.config, n_actions=last.n_actions, step=last.step,
                           learner=learner, epsilon=last.epsilon)  # fmt: skip
