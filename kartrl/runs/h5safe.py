"""Reading and writing kartrl's HDF5 files defensively: one place for every check.

Writing: :func:`write_array` stores an array with a Fletcher-32 checksum (0-d arrays as one
element marked ``scalar``, empty ones plainly), so bit rot or a damaged copy is found on read.

Reading: :func:`open_kartrl_file` opens a file and checks its identity (``kind``, a readable
``schema_version``, ``complete``), turning every h5py and HDF5 error into a one-line
:class:`~kartrl.runs.errors.RunError`. :func:`read_array` reads one dataset only after checking
what it declares: a plain numeric dtype (no object, string or variable-length data), the shape
expected when one is given, no external storage, and no more bytes than the file could hold.
:func:`members` lists a group's members and refuses soft and external links, so nothing is
ever read from outside the file.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import h5py
import numpy as np

from kartrl.errors import first_line
from kartrl.runs.errors import RunError

__all__ = [
    "H5_ERRORS",
    "declared_shape",
    "file_kind",
    "members",
    "open_kartrl_file",
    "read_array",
    "write_array",
]

H5_ERRORS = (OSError, KeyError, ValueError, RuntimeError, TypeError, IndexError)
"""What h5py raises for damaged files (B-tree errors are ``RuntimeError``, bad checksums and
truncation ``OSError``)."""

COMPRESSION_ROOM = 64
"""A compressed dataset may declare at most this many times the file's size."""

_NUMERIC = "biuf"  # bool, signed and unsigned integers, floats


def write_array(group: h5py.Group, name: str, value, **options) -> h5py.Dataset:
    """Store ``value`` as dataset ``name`` with a Fletcher-32 checksum (``options``: chunks,
    compression)."""
    data = np.asarray(value)
    if data.ndim == 0:
        ds = group.create_dataset(name, data=data.reshape(1), fletcher32=True)
        ds.attrs["scalar"] = True
        return ds
    if data.size == 0:
        return group.create_dataset(name, data=data)
    return group.create_dataset(name, data=data, fletcher32=True, **options)


def members(group: h5py.Group, path: Path) -> Iterator[tuple[str, h5py.Group | h5py.Dataset]]:
    """``(name, object)`` of each member of ``group``; links out of the file are refused."""
    for name in group:
        link = group.get(name, getlink=True)
        if isinstance(link, h5py.ExternalLink | h5py.SoftLink):
            raise RunError(f"{path}: {group.name}/{name} is a link; kartrl files hold no links")
        yield name, group[name]


def declared_shape(ds: h5py.Dataset) -> tuple[int, ...]:
    """The shape the writer gave: ``()`` for a 0-d array stored as one marked element."""
    if ds.attrs.get("scalar", False) and ds.shape == (1,):
        return ()
    return tuple(ds.shape)


def read_array(
    ds: h5py.Dataset,
    path: Path,
    *,
    shape: tuple[int, ...] | None = None,
    kinds: str = _NUMERIC,
) -> np.ndarray:
    """The data of ``ds`` after checking its dtype kind (``kinds``), its ``shape`` when given,
    that it is stored in the file, and that its size fits the file."""
    where = f"{path}: {ds.name}"
    if not isinstance(ds, h5py.Dataset):
        raise RunError(f"{where} is not a dataset")
    dtype = ds.dtype
    if dtype.kind not in kinds or dtype.fields is not None or h5py.check_vlen_dtype(dtype):
        raise RunError(f"{where} has dtype {dtype}, not plain numbers")
    if ds.external:
        raise RunError(f"{where} is stored outside the file")
    got = declared_shape(ds)
    if shape is not None and got != tuple(shape):
        raise RunError(f"{where} has shape {got}, expected {tuple(shape)}")
    size = os.path.getsize(path)
    room = size * (COMPRESSION_ROOM if ds.compression else 1) + 4096
    if int(np.prod(ds.shape, dtype=np.int64)) * dtype.itemsize > room:
        raise RunError(f"{where} declares more data ({ds.shape}, {dtype}) than the file holds")
    return ds[()].reshape(got)


@contextmanager
def open_kartrl_file(
    path: str | Path, kind: str, versions: tuple[int, int], what: str
) -> Iterator[h5py.File]:
    """Open a kartrl file for reading and check its identity.

    Args:
        path: the file.
        kind: the ``kind`` attribute it must have.
        versions: the lowest and highest ``schema_version`` this kartrl reads.
        what: how errors name it (``"checkpoint"``, ``"replay snapshot"``).

    Raises:
        RunError: missing, foreign, of another schema, incomplete, or damaged; also for any
            h5py error inside the ``with`` block.
    """
    path = Path(path)
    if not path.is_file():
        raise RunError(f"{what} {path} does not exist")
    try:
        with h5py.File(path, "r", locking=False) as f:
            if f.attrs.get("kind") != kind:
                raise RunError(f"{path} is not a kartrl {what}")
            version = int(f.attrs.get("schema_version", -1))
            low, high = versions
            if not low <= version <= high:
                raise RunError(
                    f"{path}: {what} schema version {version} is not readable by this kartrl "
                    f"(it reads versions {low} to {high})"
                )
            if not f.attrs.get("complete", False):
                raise RunError(f"{path}: {what} is incomplete")
            yield f
    except RunError:
        raise
    except H5_ERRORS as exc:
        raise RunError(f"cannot read {what} {path}: {first_line(exc)}") from None


def file_kind(path: str | Path) -> str | None:
    """The ``kind`` attribute of the HDF5 file ``path`` (``None`` when it has none), to tell
    which reader to use; :class:`RunError` when the file cannot be opened."""
    path = Path(path)
    try:
        with h5py.File(path, "r", locking=False) as f:
            kind = f.attrs.get("kind")
    except H5_ERRORS as exc:
        raise RunError(f"cannot read {path}: {first_line(exc)}") from None
    return None if kind is None else str(kind)
