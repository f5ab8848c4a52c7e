"""What is in a run folder, at a glance: for ``kartrl runs`` and scripts.

Reads only: safe on a run that is training (``run.h5`` is replaced atomically by the writer).
"""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path
from typing import Any

import numpy as np

from kartrl.envs.registry import env_label
from kartrl.runs.checkpoint import load_checkpoint, resolve_checkpoint
from kartrl.runs.errors import RunError
from kartrl.runs.store import RunStore


def find_runs(folder: str | Path) -> list[Path]:
    """Run folders directly in ``folder`` (or ``folder`` itself if it is one), sorted."""
    folder = Path(folder)
    if (folder / RunStore.FILE).is_file():
        return [folder]
    if not folder.is_dir():
        raise RunError(f"{folder} is not a folder")
    return sorted(p for p in folder.iterdir() if (p / RunStore.FILE).is_file())


def newest_run(folder: str | Path = "runs", track: str | None = None) -> Path | None:
    """The most recently created DRQN run in ``folder`` (on ``track`` when given) that has a
    checkpoint, or ``None``; runs that cannot be read are passed over."""
    try:
        candidates = find_runs(folder)
    except RunError:
        return None
    found = []
    for path in candidates:
        try:
            store = RunStore.open(path)
        except RunError:
            continue
        if track is not None and store.config.env.track != track:
            continue
        if store.latest_checkpoint() is not None:
            found.append((store.created, path))
    return max(found)[1] if found else None


def race_checkpoint(run: str | Path) -> Path:
    """The checkpoint of a run to race: ``checkpoints/best`` when the run has one, else its
    latest (:class:`RunError` when it has neither)."""
    store = RunStore.open(run)
    best = store.best_checkpoint()
    if best is not None:
        return best
    latest = store.latest_checkpoint()
    if latest is None:
        raise RunError(f"{run} has no checkpoint yet")
    return latest


def summarize_run(path: str | Path, recent: int = 100) -> dict[str, Any]:
    """Steps, episodes, rewards, finish rate and checkpoints of one run folder."""
    store = RunStore.open(path)
    cfg = store.config
    episodes = store.read_table("episodes")
    updates = store.read_table("updates")
    checkpoints = store.checkpoints()
    latest = store.latest_checkpoint()
    best = store.best_checkpoint()
    snapshots = sorted(store.snapshot_dir.glob("replay_*.h5"))
    rewards = episodes["reward"]
    finished = episodes["finished"].astype(bool)
    first = int(np.argmax(finished)) + 1 if finished.any() else None

    def number(x) -> float | None:
        return None if x is None or math.isnan(float(x)) else round(float(x), 4)

    return {
        "run": str(path),
        "kind": "drqn",
        "track": env_label(cfg.env.kind, cfg.env.track),
        "preset": cfg.preset,
        "schema_version": store.schema_version,
        "total_steps": cfg.run.total_steps,
        "steps": int(
            max(
                episodes["step"].max(initial=0),
                updates["step"].max(initial=0),
                int(latest.stem.split("_")[1]) if latest else 0,
            )
        ),  # fmt: skip
        "episodes": int(len(rewards)),
        "updates": int(len(updates["loss"])),
        "best_reward": number(rewards.max()) if len(rewards) else None,
        "mean_reward_recent": number(rewards[-recent:].mean()) if len(rewards) else None,
        "finish_rate_recent": number(finished[-recent:].mean()) if len(rewards) else None,
        "finished": int(finished.sum()),
        "first_finish_episode": first,
        "best_race_time": number(episodes["race_time"][finished].min()) if first else None,
        "checkpoints": [p.name for p in checkpoints],
        "latest_checkpoint": latest.name if latest else None,
        "best_checkpoint": best.name if best else None,
        "replay_snapshot": snapshots[-1].name if snapshots else None,
        "config": cfg.to_dict(),
    }


def export_paths(out: str | Path) -> dict[str, Path]:
    """The files :func:`export_model` writes for ``out``: the model, its run tables, its log."""
    out = Path(out)
    stem = out.with_suffix("")
    return {"model": out, "run": Path(f"{stem}.run.h5"), "log": Path(f"{stem}.log.json")}


def export_model(
    run: str | Path,
    out: str | Path,
    checkpoint: str | Path | None = None,
    evaluation: dict[str, Any] | None = None,
) -> dict[str, Path]:
    """Ship a run's model: the checkpoint, the run's tables and a JSON log beside it.

    Writes ``out`` (a copy of the checkpoint: the run's latest unless given), ``<out stem>.run.h5``
    (a copy of ``run.h5``: config, episodes, updates, evaluations) and ``<out stem>.log.json``
    (the run summary, which checkpoint it is, and ``evaluation`` when given). Copies go through
    temporary files, so a cut-off export never leaves a half model. Existing files are
    replaced: callers that must not overwrite check :func:`export_paths` first.
    """
    run = Path(run)
    info = summarize_run(run)
    source = resolve_checkpoint(checkpoint if checkpoint is not None else run)
    ckpt = load_checkpoint(source)  # refuses damaged or foreign files before anything is written
    paths = export_paths(out)
    paths["model"].parent.mkdir(parents=True, exist_ok=True)
    log = {"source_run": str(run), "checkpoint": source.name, "step": ckpt.step, **info,
           "evaluation": evaluation}  # fmt: skip
    for target, copy_from in ((paths["model"], source), (paths["run"], run / RunStore.FILE)):
        tmp = target.with_name(target.name + ".tmp")
        shutil.copyfile(copy_from, tmp)
        tmp.replace(target)
    tmp = paths["log"].with_name(paths["log"].name + ".tmp")
    tmp.write_text(json.dumps(log, indent=2) + "\n")
    tmp.replace(paths["log"])
    return paths
