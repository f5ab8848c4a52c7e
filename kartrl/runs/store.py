"""``RunStore``: one folder per run, tables in ``run.h5``, checkpoints beside it.

Rows are buffered in memory and appended to the resizable ``episodes/*`` and ``updates/*``
datasets on :meth:`RunStore.flush` (automatically every ``flush_every`` seconds and on close);
the file is open only during a flush, so a crash between flushes loses at most the buffered rows.
Checkpoints are separate files written atomically (see :mod:`kartrl.runs.checkpoint`) with a
``latest`` pointer file replaced atomically after each one.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from kartrl.config import Config
from kartrl.runs.checkpoint import resolve_checkpoint, save_checkpoint
from kartrl.runs.errors import RunError
from kartrl.runs.schema import EPISODE_FIELDS, RUN_KIND, SCHEMA_VERSION, UPDATE_FIELDS

__all__ = ["RunStore"]

_TABLES = {"episodes": EPISODE_FIELDS, "updates": UPDATE_FIELDS}
_MISSING = {np.int64: -1, np.float64: float("nan"), np.bool_: False}


class RunStore:
    """A run folder. Use :meth:`create` for a new run and :meth:`open` for an existing one.

    Args:
        root: the run folder.
        flush_every: seconds between automatic flushes of buffered rows.
    """

    FILE = "run.h5"

    def __init__(self, root: str | Path, flush_every: float = 5.0):
        self.root = Path(root)
        self.path = self.root / self.FILE
        self.checkpoint_dir = self.root / "checkpoints"
        self.flush_every = float(flush_every)
        self._rows: dict[str, list[dict[str, Any]]] = {name: [] for name in _TABLES}
        self._last_flush = time.monotonic()
        self._config: Config | None = None

    # --- creating and opening -------------------------------------------------------------
    @classmethod
    def create(cls, root: str | Path, config: Config, flush_every: float = 5.0) -> RunStore:
        """Make a new run folder (it may exist but must not hold a run yet)."""
        from kartrl import __version__

        store = cls(root, flush_every)
        if store.path.exists():
            raise RunError(f"{store.path} already exists; open it or choose another folder")
        store.root.mkdir(parents=True, exist_ok=True)
        tmp = store.path.with_name(cls.FILE + ".tmp")
        with h5py.File(tmp, "w") as f:
            f.attrs["kind"] = RUN_KIND
            f.attrs["schema_version"] = SCHEMA_VERSION
            f.attrs["kartrl_version"] = __version__
            f.attrs["config"] = json.dumps(config.to_dict())
            f.attrs["created"] = time.time()
            for table, columns in _TABLES.items():
                group = f.create_group(table)
                for name, dtype in columns.items():
                    group.create_dataset(name, shape=(0,), maxshape=(None,), dtype=dtype,
                                         chunks=(1024,))  # fmt: skip
        os.replace(tmp, store.path)
        store._config = config
        return store

    @classmethod
    def open(cls, root: str | Path, flush_every: float = 5.0) -> RunStore:
        """Open an existing run folder, checking that it is a kartrl run of a known schema."""
        store = cls(root, flush_every)
        if not store.path.is_file():
            raise RunError(f"{root} is not a run folder (no {cls.FILE})")
        try:
            with h5py.File(store.path, "r") as f:
                if f.attrs.get("kind") != RUN_KIND:
                    raise RunError(f"{store.path} is not a kartrl run file")
                version = int(f.attrs.get("schema_version", -1))
                if not 1 <= version <= SCHEMA_VERSION:
                    raise RunError(f"{store.path}: unsupported schema version {version}")
                store._config = Config.from_dict(json.loads(f.attrs["config"]))
        except RunError:
            raise
        except (OSError, KeyError, ValueError) as exc:
            raise RunError(f"cannot read {store.path}: {exc}") from exc
        return store

    @property
    def config(self) -> Config:
        """The config the run was created with."""
        assert self._config is not None
        return self._config

    # --- tables ---------------------------------------------------------------------------
    def append_episode(self, row: dict[str, Any]) -> None:
        """Buffer one episode row (fields of :data:`EPISODE_FIELDS`; missing ones get a
        sentinel, unknown ones raise :class:`ValueError`)."""
        self._append("episodes", row)

    def append_update(self, row: dict[str, Any]) -> None:
        """Buffer one update row (fields of :data:`UPDATE_FIELDS`)."""
        self._append("updates", row)

    def _append(self, table: str, row: dict[str, Any]) -> None:
        unknown = set(row) - set(_TABLES[table])
        if unknown:
            raise ValueError(f"unknown {table} fields {sorted(unknown)}")
        self._rows[table].append(row)
        if time.monotonic() - self._last_flush >= self.flush_every:
            self.flush()

    def flush(self) -> None:
        """Append buffered rows to ``run.h5``."""
        self._last_flush = time.monotonic()
        if not any(self._rows.values()):
            return
        with h5py.File(self.path, "a") as f:
            for table, rows in self._rows.items():
                if not rows:
                    continue
                for name, dtype in _TABLES[table].items():
                    column = np.array([r.get(name, _MISSING[dtype]) for r in rows], dtype=dtype)
                    ds = f[table][name]
                    n = ds.shape[0]
                    ds.resize((n + len(column),))
                    ds[n:] = column
                rows.clear()

    def read_table(self, table: str) -> dict[str, np.ndarray]:
        """All rows of ``episodes`` or ``updates`` written so far, column by column."""
        if table not in _TABLES:
            raise ValueError(f"unknown table {table!r}: expected one of {sorted(_TABLES)}")
        self.flush()
        with h5py.File(self.path, "r") as f:
            return {name: np.array(ds) for name, ds in f[table].items()}

    # --- checkpoints ----------------------------------------------------------------------
    def checkpoint_path(self, step: int) -> Path:
        """``checkpoints/step_XXXXXXXX.h5`` for ``step``."""
        return self.checkpoint_dir / f"step_{int(step):08d}.h5"

    def save_checkpoint(self, step: int, **payload: Any) -> Path:
        """Write a checkpoint (arguments of :func:`save_checkpoint`) and point ``latest`` at it.

        Rows buffered so far are flushed first, so the tables are at least as new as it.
        """
        self.flush()
        path = save_checkpoint(self.checkpoint_path(step), step=step, **payload)
        pointer = self.checkpoint_dir / "latest"
        tmp = pointer.with_name("latest.tmp")
        tmp.write_text(path.name + "\n")
        os.replace(tmp, pointer)
        return path

    def latest_checkpoint(self) -> Path | None:
        """The newest complete checkpoint, or ``None``."""
        try:
            return resolve_checkpoint(self.root)
        except RunError:
            return None

    def close(self) -> None:
        """Flush buffered rows."""
        self.flush()

    def __enter__(self) -> RunStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
