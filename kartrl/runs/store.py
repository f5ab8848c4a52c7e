"""``RunStore``: one folder per run, tables in ``run.h5``, checkpoints beside it.

Rows are buffered in memory and appended to the resizable ``episodes/*``, ``updates/*`` and
``evaluations/*`` datasets on :meth:`RunStore.flush` (automatically every ``flush_every``
seconds and on close). A flush never edits ``run.h5`` in place: it copies it, appends to the
copy and renames the copy over it, so a crash at any moment leaves the previous complete file,
and a reader (plots, ``kartrl runs``) can open ``run.h5`` read-only at any time while training
writes it.

The store is a :class:`~kartrl.progress.Progress` receiver: the training loop reports episodes,
updates and evaluations once, to a :class:`~kartrl.progress.Fanout` of the screen and the store.

Checkpoints and replay snapshots are separate files written atomically (see
:mod:`kartrl.runs.checkpoint` and :mod:`kartrl.runs.snapshot`), the snapshot first, then the
checkpoint that names it, then the ``latest`` pointer. The newest ``keep`` pairs keep their
snapshots, so a damaged newest pair still leaves an older one to resume from; older checkpoint
files stay (they are small and can still be raced) without their snapshot.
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
from kartrl.progress import Progress
from kartrl.runs.atomic import atomic_h5, rewrite_h5
from kartrl.runs.checkpoint import Checkpoint, load_checkpoint, resolve_checkpoint, save_checkpoint
from kartrl.runs.errors import RunError
from kartrl.runs.h5safe import members, open_kartrl_file, read_array
from kartrl.runs.schema import (
    CHECKPOINT_KIND,
    EPISODE_FIELDS,
    EVAL_FIELDS,
    RUN_KIND,
    SCHEMA_VERSION,
    THROUGHPUT_FIELDS,
    UPDATE_FIELDS,
)
from kartrl.runs.snapshot import load_snapshot, save_snapshot

__all__ = ["ResumePoint", "RunStore"]

_TABLES = {"episodes": EPISODE_FIELDS, "updates": UPDATE_FIELDS, "evaluations": EVAL_FIELDS,
           "throughput": THROUGHPUT_FIELDS}  # fmt: skip
_MISSING = {np.int64: -1, np.float64: float("nan"), np.bool_: False}


def _new_column(group: h5py.Group, name: str, dtype: type, rows: int) -> h5py.Dataset:
    """A resizable, checksummed column; ``rows`` existing rows get the missing value."""
    ds = group.create_dataset(name, shape=(rows,), maxshape=(None,), dtype=dtype,
                              chunks=(1024,), fletcher32=True)  # fmt: skip
    if rows:
        ds[:] = _MISSING[dtype]
    return ds


def _not_resumable(path: Path, version: int) -> str:
    return (f"{path.name} has schema version {version} and no replay snapshot: it can be raced "
            "and evaluated but not resumed")  # fmt: skip


class ResumePoint:
    """Where a resume starts: a checkpoint with its replay state, or (``checkpoint is None``)
    step 0 of a run killed before its first checkpoint. ``skipped`` says which newer pairs
    could not be used, and why. The trainer sets ``replay_state`` to ``None`` once the replay
    holds it."""

    def __init__(self, checkpoint: Checkpoint | None, replay_state: dict | None, skipped: list):
        self.checkpoint = checkpoint
        self.replay_state = replay_state
        self.skipped: list[str] = skipped

    @property
    def step(self) -> int:
        return 0 if self.checkpoint is None else self.checkpoint.step


class RunStore(Progress):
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
        self.snapshot_dir = self.root / "snapshots"
        self.flush_every = float(flush_every)
        self._rows: dict[str, list[dict[str, Any]]] = {name: [] for name in _TABLES}
        self._last_flush = time.monotonic()
        self._config: Config | None = None
        self.schema_version = SCHEMA_VERSION
        self.created = time.time()

    # --- creating and opening -------------------------------------------------------------
    @classmethod
    def create(cls, root: str | Path, config: Config, flush_every: float = 5.0) -> RunStore:
        """Make a new run folder (it may exist but must not hold a run yet)."""

        store = cls(root, flush_every)
        if store.path.exists():
            raise RunError(f"{store.path} already exists; open it or choose another folder")
        with atomic_h5(store.path, RUN_KIND, SCHEMA_VERSION, config) as f:
            f.attrs["created"] = time.time()
            for table, columns in _TABLES.items():
                group = f.create_group(table)
                for name, dtype in columns.items():
                    _new_column(group, name, dtype, 0)
        store._config = config
        return store

    @classmethod
    def open(cls, root: str | Path, flush_every: float = 5.0) -> RunStore:
        """Open an existing run folder, checking that it is a kartrl run of a known schema."""
        store = cls(root, flush_every)
        if not store.path.is_file():
            raise RunError(f"{root} is not a run folder (no {cls.FILE})")
        with open_kartrl_file(store.path, RUN_KIND, (1, SCHEMA_VERSION), "run") as f:
            store.schema_version = int(f.attrs["schema_version"])
            store._config = Config.from_dict(json.loads(f.attrs["config"]))
            store.created = float(f.attrs.get("created", 0.0))
        return store

    def update_config(self, config: Config) -> None:
        """Record a changed config (a resumed run given more steps, another device)."""
        self.set_attrs(config=json.dumps(config.to_dict()))
        self._config = config

    def set_attrs(self, **attrs: str) -> None:
        """Write attributes of ``run.h5`` (the buffered rows are flushed first)."""
        self.flush()

        def write(f: h5py.File) -> None:
            f.attrs.update(attrs)

        self._rewrite(write)

    @property
    def config(self) -> Config:
        """The config the run was created with (or last updated to)."""
        assert self._config is not None
        return self._config

    # --- Progress: what the training loop reports -------------------------------------------
    def episode(self, row: dict[str, Any]) -> None:
        self.append_episode(row)

    def update(self, row: dict[str, Any]) -> None:
        self.append_update(row)

    def evaluation(self, row: dict[str, Any]) -> None:
        self.append_evaluation(row)

    def throughput(self, row: dict[str, Any]) -> None:
        self._append("throughput", row)

    def finish(self) -> None:
        self.flush()

    # --- tables ---------------------------------------------------------------------------
    def append_episode(self, row: dict[str, Any]) -> None:
        """Buffer one episode row (fields of :data:`EPISODE_FIELDS`; missing ones get a
        sentinel, unknown ones raise :class:`ValueError`)."""
        self._append("episodes", row)

    def append_update(self, row: dict[str, Any]) -> None:
        """Buffer one update row (fields of :data:`UPDATE_FIELDS`)."""
        self._append("updates", row)

    def append_evaluation(self, row: dict[str, Any]) -> None:
        """Write one evaluation row (fields of :data:`EVAL_FIELDS`) at once."""
        self._append("evaluations", row)
        self.flush()

    def _append(self, table: str, row: dict[str, Any]) -> None:
        unknown = set(row) - set(_TABLES[table])
        if unknown:
            raise ValueError(f"unknown {table} fields {sorted(unknown)}")
        self._rows[table].append(row)
        if time.monotonic() - self._last_flush >= self.flush_every:
            self.flush()

    def flush(self) -> None:
        """Append buffered rows to ``run.h5`` (copy, append, rename: never in place)."""
        self._last_flush = time.monotonic()
        if not any(self._rows.values()):
            return

        def append(f: h5py.File) -> None:
            for table, rows in self._rows.items():
                if not rows:
                    continue
                group = f.require_group(table)  # files from before a table existed lack it
                length = max((ds.shape[0] for ds in group.values()), default=0)
                for name, dtype in _TABLES[table].items():
                    column = np.array([r.get(name, _MISSING[dtype]) for r in rows], dtype=dtype)
                    # a column newer than the file gets the missing value on its old rows
                    ds = group[name] if name in group else _new_column(group, name, dtype, length)
                    n = ds.shape[0]
                    ds.resize((n + len(column),))
                    ds[n:] = column

        self._rewrite(append)
        for rows in self._rows.values():
            rows.clear()

    def _rewrite(self, edit) -> None:
        """Apply ``edit(h5py.File)`` to ``run.h5`` through a renamed copy (never in place)."""
        rewrite_h5(self.path, edit)

    def truncate_after(self, step: int) -> None:
        """Drop table rows newer than ``step`` (written after the checkpoint a resume uses)."""
        self.flush()

        def cut(f: h5py.File) -> None:
            for table in _TABLES:
                if table not in f:
                    continue
                keep = np.array(f[table]["step"]) <= step
                for ds in f[table].values():
                    ds[: int(keep.sum())] = np.array(ds)[keep]
                    ds.resize((int(keep.sum()),))

        self._rewrite(cut)

    def read_table(self, table: str) -> dict[str, np.ndarray]:
        """All rows of a table (``episodes``, ``updates``, ``evaluations``) written so far,
        column by column."""
        if table not in _TABLES:
            raise ValueError(f"unknown table {table!r}: expected one of {sorted(_TABLES)}")
        self.flush()
        with open_kartrl_file(self.path, RUN_KIND, (1, SCHEMA_VERSION), "run") as f:
            if table not in f:
                return {name: np.zeros(0, dtype) for name, dtype in _TABLES[table].items()}
            return {name: read_array(ds, self.path) for name, ds in members(f[table], self.path)}

    # --- checkpoints ----------------------------------------------------------------------
    def checkpoint_path(self, step: int) -> Path:
        """``checkpoints/step_XXXXXXXX.h5`` for ``step``."""
        return self.checkpoint_dir / f"step_{int(step):08d}.h5"

    def snapshot_path(self, step: int) -> Path:
        """``snapshots/replay_XXXXXXXX.h5`` for ``step``."""
        return self.snapshot_dir / f"replay_{int(step):08d}.h5"

    def save_checkpoint(
        self,
        step: int,
        *,
        replay_state: dict[str, Any] | None = None,
        keep: int = 2,
        **payload: Any,
    ) -> Path:
        """Write a checkpoint (arguments of :func:`save_checkpoint`) and point ``latest`` at it.

        With ``replay_state`` the replay snapshot for the same step is written first and named
        in the checkpoint; once ``latest`` points at the new pair, snapshots older than the
        newest ``keep`` are removed. Rows buffered so far are flushed first, so the tables are
        at least as new as it.
        """
        self.flush()
        snapshot = None
        if replay_state is not None:
            snapshot = save_snapshot(self.snapshot_path(step), replay_state, step).name
        path = save_checkpoint(
            self.checkpoint_path(step), step=step, replay_snapshot=snapshot, **payload
        )
        self._write_pointer("latest", path)
        if snapshot is not None:
            for old in sorted(self.snapshot_dir.glob("replay_*.h5"))[: -max(1, keep)]:
                old.unlink()
        return path

    def set_best(self, checkpoint: Path | None) -> None:
        """Point ``checkpoints/best`` at ``checkpoint`` (``None``: remove the pointer)."""
        if checkpoint is None:
            (self.checkpoint_dir / "best").unlink(missing_ok=True)
        else:
            self._write_pointer("best", checkpoint)

    def _write_pointer(self, name: str, checkpoint: Path) -> None:
        """Atomically write the text file ``checkpoints/<name>`` naming ``checkpoint``."""
        tmp = self.checkpoint_dir / f"{name}.tmp"
        try:
            tmp.write_text(Path(checkpoint).name + "\n")
            os.replace(tmp, self.checkpoint_dir / name)
        except OSError as exc:
            raise RunError(f"cannot write {self.checkpoint_dir / name}: {exc.strerror}") from None

    def best_checkpoint(self) -> Path | None:
        """The checkpoint ``checkpoints/best`` names (see :mod:`kartrl.train.validation`)."""
        pointer = self.checkpoint_dir / "best"
        if not pointer.is_file():
            return None
        try:
            return resolve_checkpoint(pointer)
        except RunError:
            return None

    def remove_temporaries(self) -> list[Path]:
        """Delete ``*.tmp`` files left by writes that were cut off (they are never read)."""
        stale = [p for d in (self.root, self.checkpoint_dir, self.snapshot_dir) if d.is_dir()
                 for p in d.glob("*.tmp")]  # fmt: skip
        for p in stale:
            p.unlink()
        return stale

    def checkpoints(self) -> list[Path]:
        """Checkpoint files, oldest first."""
        return sorted(self.checkpoint_dir.glob("step_*.h5"))

    def _headers(self):
        """``(path, attrs or RunError)`` of every checkpoint, newest first (headers only)."""
        for path in reversed(self.checkpoints()):
            try:
                with open_kartrl_file(
                    path, CHECKPOINT_KIND, (1, SCHEMA_VERSION), "checkpoint"
                ) as f:
                    yield path, dict(f.attrs)
            except RunError as exc:
                yield path, exc

    def progress(self) -> int:
        """Env steps of the newest checkpoint that opens (0 when there is none)."""
        for _, attrs in self._headers():
            if not isinstance(attrs, RunError):
                return int(attrs["step"])
        return 0

    def check_resumable(self) -> None:
        """Raise :class:`RunError` when checkpoints exist but none names a replay snapshot
        that is there (a look at the headers; :meth:`resume_point` reads the pair)."""
        problems = []
        for path, attrs in self._headers():
            if isinstance(attrs, RunError):
                problems.append(str(attrs))
                continue
            version, snapshot = int(attrs["schema_version"]), attrs.get("replay_snapshot")
            if version < 2 or snapshot is None:
                problems.append(_not_resumable(path, version))
            elif not (self.snapshot_dir / str(snapshot)).is_file():
                problems.append(f"{path.name}: its replay snapshot {snapshot} is missing")
            else:
                return
        if problems:
            raise RunError(f"{self.root}: nothing to resume from: {problems[0]}")

    def resume_point(self) -> ResumePoint:
        """The newest checkpoint that can be resumed from, with its replay snapshot's state.

        Checkpoints that cannot be read (cut off, damaged) or whose snapshot is missing or
        unreadable are passed over for the one before, and named in ``skipped``. A run with no
        checkpoint at all resumes from step 0; :class:`RunError` when checkpoints exist but
        none can be resumed from.
        """
        problems = []
        for path in reversed(self.checkpoints()):
            try:
                ckpt = load_checkpoint(path)
                if ckpt.schema_version < 2 or ckpt.replay_snapshot is None:
                    raise RunError(_not_resumable(path, ckpt.schema_version))
                step, state = load_snapshot(self.snapshot_dir / ckpt.replay_snapshot)
                if step != ckpt.step:
                    raise RunError(f"{ckpt.replay_snapshot} is for step {step}, not {ckpt.step}")
                return ResumePoint(ckpt, state, problems)
            except RunError as exc:
                problems.append(str(exc))
        if not problems:
            return ResumePoint(None, None, [])
        raise RunError(f"{self.root}: nothing to resume from: {problems[0]}")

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
