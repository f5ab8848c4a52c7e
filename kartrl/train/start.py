"""Starting and resuming a training run in its folder: everything the CLI checks before any
step is taken, so that bad input fails before a folder exists and a run always stays whole.

:func:`new_run` builds and checks the config (every range, the env kind and its adapter, the
device, a warm start's fit), takes the run's writer lock and creates the folder.
:func:`resume_run` reopens a run, applies the few changes a resume may make, refuses a step
count below the run's progress, and says when there is nothing left to do. Both return a
:class:`RunStart` holding the lock: one trainer per run folder, for as long as it trains.
"""

from __future__ import annotations

import importlib.util
import re
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

from kartrl.config import Config, apply_overrides, build_config, default_preset
from kartrl.envs.adapters import parse_env_kwargs
from kartrl.envs.factory import make_env_factory
from kartrl.envs.registry import env_label, parse_env
from kartrl.errors import KartrlError
from kartrl.machine import available_memory, bytes_text, resolve_device
from kartrl.replay.buffer import replay_bytes
from kartrl.runs import RunStore, resolve_checkpoint
from kartrl.runs.errors import RunError
from kartrl.runs.lock import RunLock
from kartrl.runs.store import ResumePoint
from kartrl.train.warm_start import load_warm_start

__all__ = ["RunStart", "check_memory", "new_run", "resume_run", "run_label"]


@dataclass
class RunStart:
    """A run ready to train: its config, store and folder, and the writer lock it holds
    (release it with :meth:`close`). A resumed run carries the point it resumes from, read
    once (``train(..., resume=start.point)``)."""

    cfg: Config
    store: RunStore
    folder: Path
    lock: RunLock
    point: ResumePoint | None = None

    @property
    def resume(self) -> ResumePoint | bool:
        """What :func:`kartrl.train.train` takes as ``resume``."""
        return self.point if self.point is not None else False

    def close(self) -> None:
        """Flush the tables and let go of the run."""
        try:
            self.store.close()
        finally:
            self.lock.release()


def run_label(cfg: Config) -> str:
    """What a run is called in tables and folder names: its track, or its env."""
    return env_label(cfg.env.kind, cfg.env.track)


def _changes(**given) -> list[str]:
    """``--set`` texts for the options a user gave (``None``: not given)."""
    keys = {"steps": "run.total_steps", "checkpoint_every": "run.checkpoint_every",
            "device": "run.device", "threads": "run.torch_threads", "envs": "run.num_envs",
            "actors": "run.actors"}  # fmt: skip
    return [f"{keys[name]}={value}" for name, value in given.items() if value is not None]


RAY_HINT = "pip install 'kartrl[ray]'"


def check_memory(cfg: Config, available: int | None = None) -> None:
    """The replay must fit in the memory this machine has free (``available`` bytes, default
    :func:`kartrl.machine.available_memory`; not checked where that is unknown). Its arrays are
    zeros the system hands out as they are written, so a replay too large would not fail here
    but hours later, when it fills; refused now, in one line."""
    available = available_memory() if available is None else available
    need = replay_bytes(cfg.replay, cfg.obs_shape, cfg.model.lstm_hidden)
    if available is not None and need > available:
        h, w = cfg.obs_shape
        raise KartrlError(
            f"replay.capacity={cfg.replay.capacity:,} frames of {h}x{w} need "
            f"{bytes_text(need)} and this machine has {bytes_text(available)} available: "
            "free memory, or give a smaller replay (--set replay.capacity=N)"
        )


def check_ray(cfg: Config) -> None:
    """With actor processes, Ray must be installed (a one-line error naming the install)."""
    if cfg.run.actors > 0 and importlib.util.find_spec("ray") is None:
        raise KartrlError(f"--actors {cfg.run.actors} runs actors on Ray, which is not "
                          f"installed: {RAY_HINT}")  # fmt: skip


def new_run(
    *,
    preset: str | None = None,
    track: str = "farm",
    env: str = "kart",
    env_kwargs: str | None = None,
    seed: int = 0,
    overrides: list[str] | tuple[str, ...] = (),
    init_from: str | None = None,
    run_dir: str | Path | None = None,
    steps: int | None = None,
    checkpoint_every: int | None = None,
    device: str | None = None,
    threads: int | None = None,
    envs: int | None = None,
    actors: int | None = None,
) -> RunStart:
    """Check everything, then create the run folder (default ``runs/<label>-<preset>-<time>``).
    No ``preset``: the env kind's default (:func:`kartrl.config.default_preset`).

    Raises:
        ValueError, KartrlError, RunError: bad input, said in one line; nothing is created.
    """
    kind, _ = parse_env(env)
    preset = preset or default_preset(kind.name)
    sets = [f"env.track={track}", f"run.seed={seed}", f"env.kind={env}",
            *_changes(steps=steps, checkpoint_every=checkpoint_every, device=device,
                      threads=threads, envs=envs, actors=actors), *overrides]  # fmt: skip
    if env_kwargs:
        parse_env_kwargs(env_kwargs)
        sets.append(f"env.kwargs={env_kwargs}")
    if init_from is not None:  # record the file itself, not a pointer that moves on
        sets.append(f"run.init_from={resolve_checkpoint(init_from)}")
    cfg = build_config(preset, sets)
    check_ray(cfg)
    check_memory(cfg)
    probe = make_env_factory(cfg)()  # a missing adapter or bad kwargs fail here, not later
    n_actions = getattr(probe.action_space, "n", None)
    probe.close()
    if cfg.run.init_from and n_actions is not None:
        load_warm_start(cfg, int(n_actions))  # so does a checkpoint that does not fit
    resolve_device(cfg.run.device)
    name = re.sub(r"[^A-Za-z0-9_.-]+", "-", run_label(cfg))
    folder = Path(run_dir or f"runs/{name}-{preset}-{time.strftime('%Y%m%d-%H%M%S')}")
    if (folder / RunStore.FILE).exists():
        raise RunError(f"{folder / RunStore.FILE} already exists: resume it with --resume "
                       f"{folder}, or choose another --run-dir")  # fmt: skip
    existed = folder.exists()
    lock = RunLock(folder)
    try:
        lock.acquire()
    except OSError as exc:
        raise RunError(f"cannot create {folder}: {exc.strerror or exc}") from None
    try:
        store = RunStore.create(folder, cfg)
    except BaseException:
        lock.release()
        if not existed:
            shutil.rmtree(folder, ignore_errors=True)
        raise
    return RunStart(cfg, store, folder, lock)


def resume_run(
    folder: str | Path,
    *,
    steps: int | None = None,
    checkpoint_every: int | None = None,
    device: str | None = None,
    threads: int | None = None,
) -> RunStart | None:
    """Reopen a run to continue it; ``None`` when it already ran all its steps.

    Only the run's length, its checkpoint interval, the device and the threads may change; a
    length below the run's progress is refused.

    Raises:
        RunError: not a run, held by a live trainer, or nothing to resume from.
        ValueError: a bad change.
        KartrlError: its replay does not fit in the memory available.
    """
    folder = Path(folder)
    store = RunStore.open(folder)
    cfg = apply_overrides(store.config, _changes(steps=steps, checkpoint_every=checkpoint_every,
                                                 device=device, threads=threads))  # fmt: skip
    resolve_device(cfg.run.device)
    check_ray(cfg)
    lock = RunLock(folder).acquire()
    try:
        done = store.progress()
        if steps is not None and steps < done:
            raise ValueError(f"--steps {steps:,} is below the run's progress ({done:,} steps)")
        if done >= cfg.run.total_steps:
            lock.release()
            return None
        check_memory(cfg)  # a finished run needs no replay
        point = store.resume_point()  # read once: a damaged run fails here, unchanged
        if cfg != store.config:
            store.update_config(cfg)
    except BaseException:
        lock.release()
        raise
    return RunStart(cfg, store, folder, lock, point)
