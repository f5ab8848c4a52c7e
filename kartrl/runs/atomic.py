"""All-or-nothing HDF5 writes: the one way kartrl writes a file that must never be half there."""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import h5py

from kartrl import __version__
from kartrl.errors import first_line
from kartrl.runs.errors import RunError

try:
    import fcntl
except ImportError:  # pragma: no cover - Windows has no flock: one writer per run is assumed
    fcntl = None

__all__ = ["atomic_h5", "rewrite_h5"]


@contextmanager
def atomic_h5(
    path: str | Path, kind: str, schema_version: int, config: Any = None
) -> Iterator[h5py.File]:
    """Write the HDF5 file ``path`` so that it is either complete or not there at all.

    Every kartrl file starts with the same identity: attrs ``kind``, ``schema_version``,
    ``kartrl_version`` and, when ``config`` is given, ``config`` (its ``to_dict()`` as JSON).
    Yields a new file opened at ``<path>.tmp`` with those written. When the block ends without
    an error the file gets ``attrs["complete"] = True``, is flushed and synced to disk, and is
    renamed over ``path``; on an error the temporary file is removed. A process killed inside
    the block leaves only the ``.tmp`` file, which readers never open.
    """
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    with _writing(path), _moved_into_place(tmp, path), h5py.File(tmp, "w") as f:
        f.attrs["kind"] = kind
        f.attrs["schema_version"] = int(schema_version)
        f.attrs["kartrl_version"] = __version__
        if config is not None:
            f.attrs["config"] = json.dumps(config.to_dict())
        yield f
        f.attrs["complete"] = True
        _sync(f)


def rewrite_h5(path: str | Path, edit: Callable[[h5py.File], None]) -> None:
    """Change an existing HDF5 file without ever editing it in place.

    ``edit(f)`` is applied to a copy at ``<path>.tmp``, which is synced and renamed over
    ``path``: a crash leaves the previous complete file, and readers that have ``path`` open
    keep reading a consistent (older) file. Writers in different processes (training and a
    ``kartrl eval`` of the same run) take turns through an exclusive lock on ``<path>.lock``,
    so neither loses the other's rows.
    """
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    with _writing(path), open(path.with_name(path.name + ".lock"), "a") as lock:
        if fcntl is not None:
            fcntl.flock(lock, fcntl.LOCK_EX)
        with _moved_into_place(tmp, path):  # a copy cut off (a full disk) is removed too
            shutil.copyfile(path, tmp)
            with h5py.File(tmp, "a") as f:
                edit(f)
                _sync(f)


@contextmanager
def _writing(path: Path) -> Iterator[None]:
    """Make the folder, and turn a failed write (a full disk, a read-only folder) into one
    :class:`RunError` line; what was there before is left as it was."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        yield
    except (OSError, RuntimeError) as exc:
        raise RunError(f"cannot write {path}: {first_line(exc)}") from None


@contextmanager
def _moved_into_place(tmp: Path, path: Path) -> Iterator[None]:
    """Rename ``tmp`` over ``path`` when the block (which writes and closes ``tmp``) succeeds;
    remove ``tmp`` when it fails."""
    try:
        yield
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def _sync(f: h5py.File) -> None:
    """Flush an open HDF5 file and sync it to disk."""
    f.flush()
    os.fsync(f.id.get_vfd_handle())
