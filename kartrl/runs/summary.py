"""What is in a run folder, at a glance: for ``kartrl runs`` and scripts.

Reads only: safe on a run that is training (``run.h5`` is replaced atomically by the writer).
Both kinds of run are summarised: a DRQN run (``kind = "kartrl.run"``) and a supervised run
(``kartrl train --algo supervised``, ``kind = "kartrl.supervised_run"``), told apart by their
``run.h5``'s ``kind``.
"""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path
from typing import Any

import numpy as np

from kartrl.baselines.supervised.config import SupervisedConfig
from kartrl.baselines.supervised.files import MODEL_KIND as SUPERVISED_MODEL_KIND
from kartrl.baselines.supervised.files import RUN_KIND as SUPERVISED_RUN_KIND
from kartrl.baselines.supervised.files import SCHEMA_VERSION as SUPERVISED_SCHEMA
from kartrl.envs.registry import env_label
from kartrl.machine import describe_platform
from kartrl.runs.checkpoint import average_checkpoints, load_checkpoint, resolve_checkpoint
from kartrl.runs.errors import RunError
from kartrl.runs.h5safe import file_kind, members, open_kartrl_file, read_array
from kartrl.runs.platforms import read_platforms
from kartrl.runs.store import RunStore
from kartrl.train.validation import best_evaluated


def folders_below(folder: str | Path) -> list[Path]:
    """Every folder at any depth below ``folder`` that holds a ``run.h5``, sorted (a sweep's
    runs are two down: ``ARM/seed-N``)."""
    return sorted(p.parent for p in Path(folder).rglob(RunStore.FILE))


def find_runs(folder: str | Path, nested: bool = False) -> list[Path]:
    """Run folders directly in ``folder`` (or ``folder`` itself if it is one), sorted; with
    ``nested``, at any depth below it (:func:`folders_below`)."""
    folder = Path(folder)
    if (folder / RunStore.FILE).is_file():
        return [folder]
    if not folder.is_dir():
        raise RunError(f"{folder} is not a folder")
    if not nested:
        return sorted(p for p in folder.iterdir() if (p / RunStore.FILE).is_file())
    return folders_below(folder)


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


def _number(x) -> float | None:
    return None if x is None or math.isnan(float(x)) else round(float(x), 4)


def summarize_run(path: str | Path, recent: int = 100) -> dict[str, Any]:
    """Steps, episodes, rewards, finish rate and checkpoints of one run folder (a supervised
    run: see :func:`summarize_supervised_run`)."""
    run_file = Path(path) / RunStore.FILE
    if run_file.is_file() and file_kind(run_file) == SUPERVISED_RUN_KIND:
        return summarize_supervised_run(path)
    store = RunStore.open(path)
    cfg = store.config
    episodes = store.read_table("episodes")
    updates = store.read_table("updates")
    checkpoints = store.checkpoints()
    latest = store.latest_checkpoint()
    best = store.best_checkpoint()  # the run's model: the best evaluated, or its end model
    evaluated = best_evaluated(store)
    snapshots = sorted(store.snapshot_dir.glob("replay_*.h5"))
    rewards = episodes["reward"]
    finished = episodes["finished"].astype(bool)
    first = int(np.argmax(finished)) + 1 if finished.any() else None
    number = _number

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
        "best_checkpoint": evaluated.name if evaluated else None,
        "model": best.name if best else None,
        "replay_snapshot": snapshots[-1].name if snapshots else None,
        **_throughput(store.read_table("throughput"), cfg),
        "platforms": [describe_platform(p) for p in read_platforms(store.path)],
        "config": cfg.to_dict(),
    }


def _throughput(table: dict[str, np.ndarray], cfg) -> dict[str, Any]:
    """Actors, envs, and the run's speed from its ``throughput`` rows: env steps/s and
    updates/s (medians over the rows) and the replay ratio it had (the last row's)."""
    rows = len(table.get("step", ()))
    return {
        "actors": cfg.run.actors,
        "envs": cfg.run.num_envs * max(1, cfg.run.actors),
        "env_steps_per_s": _number(np.median(table["env_steps_per_s"])) if rows else None,
        "updates_per_s": _number(np.median(table["updates_per_s"])) if rows else None,
        "replay_ratio": _number(table["replay_ratio"][-1]) if rows else None,
    }


def summarize_supervised_run(path: str | Path) -> dict[str, Any]:
    """A supervised run in the same keys as a DRQN run, where a round is its step.

    ``steps`` and ``total_steps`` are the rounds done and planned (``dagger.rounds + 1``);
    ``episodes`` the collection episodes of the rounds done (the expert's, then
    ``dagger.episodes`` per DAgger round); ``finish_rate_recent`` and ``best_race_time`` come
    from the races that score each round; ``latest_checkpoint`` is the kept model
    (``model.h5``) and ``kept_round`` the round it is. Every dataset is checked before it is
    read (:mod:`kartrl.runs.h5safe`).
    """
    root = Path(path)
    run_file = root / RunStore.FILE
    versions = (1, SUPERVISED_SCHEMA)
    with open_kartrl_file(run_file, SUPERVISED_RUN_KIND, versions, "supervised run") as f:
        version = int(f.attrs["schema_version"])
        try:
            cfg = SupervisedConfig.from_dict(json.loads(f.attrs["config"]))
        except (KeyError, ValueError, TypeError) as exc:
            raise RunError(f"{run_file}: unreadable config: {exc}") from None
        rounds = {}
        if "rounds" in f:
            rounds = {n: read_array(ds, run_file) for n, ds in members(f["rounds"], run_file)}
    done = len(rounds.get("round", ()))
    finished = rounds.get("race_finished", np.zeros(0, np.int64))
    dnf = rounds.get("race_dnf", np.zeros(0, np.int64))
    times = rounds.get("race_mean_time", np.zeros(0))
    raced = finished >= 0
    model = root / "model.h5"
    kept = None
    if model.is_file():
        with open_kartrl_file(model, SUPERVISED_MODEL_KIND, versions, "supervised model") as f:
            kept = int(f.attrs.get("round", -1))
    rate = None
    if kept is not None and kept in list(rounds.get("round", [])):
        i = list(rounds["round"]).index(kept)
        if raced[i] and finished[i] + dnf[i] > 0:
            rate = _number(finished[i] / (finished[i] + dnf[i]))
    timed = times[raced & np.isfinite(times)] if len(times) else times
    episodes = cfg.data.expert_episodes + max(done - 1, 0) * cfg.dagger.episodes if done else 0
    return {
        "run": str(path),
        "kind": "supervised",
        "track": cfg.env.track,
        "preset": cfg.preset,
        "schema_version": version,
        "total_steps": cfg.dagger.rounds + 1,
        "steps": done,
        "rounds": done,
        "episodes": int(episodes),
        "samples": int(rounds["samples"][-1]) if done else 0,
        "updates": None,
        "best_reward": None,
        "mean_reward_recent": None,
        "finish_rate_recent": rate,
        "finished": int(finished[raced].sum()),
        "first_finish_episode": None,
        "best_race_time": _number(timed.min()) if len(timed) else None,
        "checkpoints": sorted(p.name for p in (root / "checkpoints").glob("round_*.h5")),
        "latest_checkpoint": model.name if kept is not None else None,
        "best_checkpoint": model.name if kept is not None else None,
        "model": model.name if kept is not None else None,
        "kept_round": kept,
        "replay_snapshot": None,
        "config": cfg.to_dict(),
    }


def export_paths(out: str | Path) -> dict[str, Path]:
    """The files :func:`export_model` writes for ``out``: the model, its run tables, its log."""
    out = Path(out)
    stem = out.with_suffix("")
    return {"model": out, "run": Path(f"{stem}.run.h5"), "log": Path(f"{stem}.log.json")}


def tail_average(run: str | Path, last: int, out: str | Path) -> tuple[Path, list[str]]:
    """Write to ``out`` the mean of the run's last ``last`` checkpoints' networks (see
    :func:`kartrl.runs.checkpoint.average_checkpoints`); returns it and the files averaged.

    Raises:
        RunError: not a run, or fewer than ``last`` checkpoints in it.
    """
    if last < 1:
        raise ValueError(f"the checkpoints to average must be at least 1, got {last}")
    kept = RunStore.open(run).checkpoints()
    if len(kept) < last:
        raise RunError(f"{run} holds {len(kept)} checkpoint(s), fewer than the {last} to average")
    chosen = kept[-last:]
    return average_checkpoints(chosen, out), [p.name for p in chosen]


def export_model(
    run: str | Path,
    out: str | Path,
    checkpoint: str | Path | None = None,
    evaluation: dict[str, Any] | None = None,
    averaged_from: list[str] | None = None,
) -> dict[str, Path]:
    """Ship a run's model: the checkpoint, the run's tables and a JSON log beside it.

    Writes ``out`` (a copy of the checkpoint: the run's latest unless given), ``<out stem>.run.h5``
    (a copy of ``run.h5``: config, episodes, updates, evaluations) and ``<out stem>.log.json``
    (the run summary, which checkpoint it is, and ``evaluation`` when given). Copies go through
    temporary files, so a cut-off export never leaves a half model. Existing files are
    replaced: callers that must not overwrite check :func:`export_paths` first.
    ``averaged_from`` names the run's checkpoints that ``checkpoint`` is the mean of
    (:func:`tail_average`): the log, and the evaluation in it, name them instead of that file.
    """
    run = Path(run)
    info = summarize_run(run)
    source = resolve_checkpoint(checkpoint if checkpoint is not None else run)
    ckpt = load_checkpoint(source)  # refuses damaged or foreign files before anything is written
    paths = export_paths(out)
    paths["model"].parent.mkdir(parents=True, exist_ok=True)
    name = source.name
    if averaged_from:
        name = f"mean of {', '.join(averaged_from)}"
        if evaluation is not None:  # it raced a temporary file: name what it is the mean of
            evaluation = {**evaluation, "checkpoint": name}
    log = {"source_run": str(run), "checkpoint": name, "step": ckpt.step, **info,
           "evaluation": evaluation}  # fmt: skip
    if averaged_from:
        log["averaged_from"] = list(averaged_from)
    for target, copy_from in ((paths["model"], source), (paths["run"], run / RunStore.FILE)):
        tmp = target.with_name(target.name + ".tmp")
        shutil.copyfile(copy_from, tmp)
        tmp.replace(target)
    tmp = paths["log"].with_name(paths["log"].name + ".tmp")
    tmp.write_text(json.dumps(log, indent=2) + "\n")
    tmp.replace(paths["log"])
    return paths
