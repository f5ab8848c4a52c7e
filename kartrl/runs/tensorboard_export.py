"""``kartrl runs export --tensorboard``: a run's ``run.h5`` as TensorBoard event files.

The tables are fed, row by row, through the receiver training uses
(:class:`kartrl.runs.tensorboard.TensorBoardWriter`), so an export has the tags and values a live
run writes, whether the run trained before TensorBoard was there or is a shipped model's
``models/*.run.h5``.

Runs older than the ``throughput`` table (the shipped models' among them) get their ``speed/*``
scalars derived from what they have: a row at the first episode end at least 10 s after the row
before, with env steps/s from the episodes' steps and wall times, updates/s from the updates
made by then, and the replay ratio as updates × batch size × sequence length per env step (one
env, as those runs had). Intervals holding a pause (a run stopped and resumed later) give no row.
Update rows carry no wall time; theirs is interpolated from the episodes'.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from kartrl.config import Config
from kartrl.runs.errors import RunError
from kartrl.runs.h5safe import members, open_kartrl_file, read_array
from kartrl.runs.schema import RUN_KIND, SCHEMA_VERSION
from kartrl.runs.tensorboard import TensorBoardWriter

__all__ = ["derived_throughput", "export_tensorboard", "read_run_tables"]

ROW_EVERY = 10.0  # seconds between derived throughput rows, as training writes them
EVENT_FILES = "events.out.tfevents.*"


def _run_file(run: str | Path) -> Path:
    path = Path(run)
    return path / "run.h5" if path.is_dir() else path


def read_run_tables(run: str | Path) -> tuple[Config, dict[str, dict[str, np.ndarray]]]:
    """``(config, {table: {column: array}})`` of a run folder or a ``run.h5`` file."""
    path = _run_file(run)
    if not path.is_file():
        raise RunError(f"{run} is not a run folder or a run.h5 file")
    with open_kartrl_file(path, RUN_KIND, (1, SCHEMA_VERSION), "run") as f:
        config = Config.from_dict(json.loads(f.attrs["config"]))
        tables = {}
        for table in ("episodes", "updates", "evaluations", "throughput"):
            if table in f:
                tables[table] = {name: read_array(ds, path) for name, ds in members(f[table], path)}
    return config, tables


def derived_throughput(config: Config, episodes: dict[str, np.ndarray],
                       update_steps: np.ndarray) -> list[dict]:  # fmt: skip
    """Throughput rows of a run that has no ``throughput`` table (see the module's notes)."""
    steps = np.asarray(episodes.get("step", []), dtype=np.int64)
    walls = np.asarray(episodes.get("wall_time", []), dtype=np.float64)
    keep = np.isfinite(walls)
    steps, walls = steps[keep], walls[keep]
    if len(steps) < 2:
        return []
    gaps = np.diff(walls)
    pause = max(120.0, 10.0 * float(np.median(gaps)))
    frames_per_update = config.learner.batch_size * config.replay.seq_len
    done = np.searchsorted(np.sort(update_steps), steps, side="right")
    rows, last = [], 0
    for i in range(1, len(steps)):
        if gaps[i - 1] > pause:  # stopped here: start counting again after the pause
            last = i
            continue
        dt = walls[i] - walls[last]
        if dt < ROW_EVERY:
            continue
        ratio = done[i] * frames_per_update / max(1, steps[i])
        rows.append({"step": int(steps[i]), "wall_time": float(walls[i]),
                     "env_steps_per_s": float((steps[i] - steps[last]) / dt),
                     "updates_per_s": float((done[i] - done[last]) / dt),
                     "replay_ratio": float(ratio)})  # fmt: skip
        last = i
    return rows


def _rows(table: dict[str, np.ndarray]) -> list[dict]:
    columns = {name: values.tolist() for name, values in table.items()}
    n = min((len(v) for v in columns.values()), default=0)
    return [{name: values[i] for name, values in columns.items()} for i in range(n)]


def export_tensorboard(run: str | Path, out: str | Path | None = None, *,
                       force: bool = False) -> Path:  # fmt: skip
    """Write the scalars of ``run`` (a run folder or a ``run.h5`` file) as TensorBoard event
    files in ``out`` (default: the run folder's ``tb/``); returns the folder.

    Raises:
        RunError: not a readable run; ``out`` missing for a file; event files already in
            ``out`` (``force``: remove them first, and nothing else).
    """
    config, tables = read_run_tables(run)
    if out is None:
        if not Path(run).is_dir():
            raise RunError(f"{run} is a file: say where the event files go with --out DIR")
        out = Path(run) / "tb"
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise RunError(f"{out} is a file, not a folder")
    old = sorted(out.glob(EVENT_FILES)) if out.is_dir() else []
    if old and not force:
        raise RunError(f"{out} already holds TensorBoard event files: pass --force to replace "
                       "them")  # fmt: skip
    for path in old:
        path.unlink()

    writer = TensorBoardWriter(out, flush_secs=60.0)
    try:
        episodes = tables.get("episodes", {})
        for row in _rows(episodes):
            writer.episode(row)
        updates = tables.get("updates", {})
        update_steps = np.asarray(updates.get("step", []), dtype=np.int64)
        ep_steps = np.asarray(episodes.get("step", []), dtype=np.float64)
        ep_walls = np.asarray(episodes.get("wall_time", []), dtype=np.float64)
        timed = np.isfinite(ep_walls)
        walls = (np.interp(update_steps, ep_steps[timed], ep_walls[timed]).tolist()
                 if timed.any() else [None] * len(update_steps))  # fmt: skip
        for row, wall in zip(_rows(updates), walls, strict=False):
            writer.update(row, wall_time=wall)
        speed = _rows(tables.get("throughput", {}))
        for row in speed or derived_throughput(config, episodes, update_steps):
            writer.throughput(row)
        # ``kartrl eval`` appends rows for older checkpoints: in step order they draw a line
        for row in sorted(_rows(tables.get("evaluations", {})), key=lambda r: r["step"]):
            writer.evaluation(row)
    finally:
        writer.finish()
    return out
