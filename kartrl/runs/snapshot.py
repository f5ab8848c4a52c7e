"""Replay snapshots: the whole replay buffer in one HDF5 file, chunked and compressed.

A snapshot holds the flat state dict of :class:`kartrl.replay.SequenceReplay` (``store/obs``,
``store/action``, ..., ``sampler/leaves``, ...): arrays become datasets at those paths, scalars
go into the ``scalars`` attribute as JSON. Frames are stored in chunks of 64 whole frames with
LZF compression (fast both ways, in every h5py build). The file is written under a temporary
name and renamed when complete, so a cut-off write never replaces a good snapshot.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from kartrl.runs.atomic import atomic_h5
from kartrl.runs.errors import RunError
from kartrl.runs.schema import SCHEMA_VERSION, SNAPSHOT_KIND

__all__ = ["load_snapshot", "save_snapshot"]

FRAME_CHUNK = 64


def save_snapshot(path: str | Path, state: dict[str, Any], step: int) -> Path:
    """Write ``state`` (arrays and scalars) atomically to ``path``; returns the path."""

    path = Path(path)
    scalars = {}
    with atomic_h5(path, SNAPSHOT_KIND, SCHEMA_VERSION) as f:
        f.attrs["step"] = int(step)
        for key, value in state.items():
            if isinstance(value, np.ndarray) and value.ndim > 0:
                chunks = None
                if value.ndim >= 3 and value.size > 0:  # frames: whole frames per chunk
                    chunks = (min(FRAME_CHUNK, value.shape[0]), *value.shape[1:])
                compression = "lzf" if value.size > 1024 else None
                f.create_dataset(key, data=value, chunks=chunks, compression=compression)
            else:
                scalars[key] = value.item() if isinstance(value, np.generic | np.ndarray) else value
        f.attrs["scalars"] = json.dumps(scalars)
    return path


def load_snapshot(path: str | Path) -> tuple[int, dict[str, Any]]:
    """``(step, state)`` from a snapshot; :class:`RunError` if missing, cut off or foreign."""
    path = Path(path)
    if not path.is_file():
        raise RunError(f"replay snapshot {path} does not exist")
    state: dict[str, Any] = {}
    try:
        with h5py.File(path, "r") as f:
            if f.attrs.get("kind") != SNAPSHOT_KIND:
                raise RunError(f"{path} is not a kartrl replay snapshot")
            version = int(f.attrs.get("schema_version", -1))
            if not 2 <= version <= SCHEMA_VERSION:
                raise RunError(f"{path}: unsupported snapshot schema version {version}")
            if not f.attrs.get("complete", False):
                raise RunError(f"{path}: snapshot is incomplete")

            def visit(name, obj):
                if isinstance(obj, h5py.Dataset):
                    state[name] = obj[()]

            f.visititems(visit)
            state.update(json.loads(f.attrs["scalars"]))
            step = int(f.attrs["step"])
    except RunError:
        raise
    except (OSError, KeyError, ValueError) as exc:
        raise RunError(f"cannot read replay snapshot {path}: {exc}") from exc
    return step, state
