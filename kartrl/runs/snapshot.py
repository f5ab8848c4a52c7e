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
from kartrl.runs.h5safe import members, open_kartrl_file, read_array, write_array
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
                write_array(f, key, value, chunks=chunks, compression=compression)
            else:
                scalars[key] = value.item() if isinstance(value, np.generic | np.ndarray) else value
        f.attrs["scalars"] = json.dumps(scalars)
    return path


def _read_all(group: h5py.Group, path: Path, prefix: str, state: dict[str, Any]) -> None:
    for name, obj in members(group, path):
        key = f"{prefix}{name}"
        if isinstance(obj, h5py.Group):
            _read_all(obj, path, f"{key}/", state)
        else:
            state[key] = read_array(obj, path)


def load_snapshot(path: str | Path) -> tuple[int, dict[str, Any]]:
    """``(step, state)`` from a snapshot; :class:`RunError` if missing, cut off, damaged or
    foreign (every dataset's dtype and size are checked before it is read)."""
    path = Path(path)
    state: dict[str, Any] = {}
    with open_kartrl_file(path, SNAPSHOT_KIND, (2, SCHEMA_VERSION), "replay snapshot") as f:
        _read_all(f, path, "", state)
        state.update(json.loads(f.attrs["scalars"]))
        step = int(f.attrs["step"])
    return step, state
