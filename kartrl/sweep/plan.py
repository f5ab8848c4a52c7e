"""A checked sweep: canonical keys and values, its arms and its runs, and each run's command.

:func:`plan_sweep` turns a :class:`~kartrl.sweep.spec.SweepSpec` into a :class:`SweepPlan`.
Keys are made canonical with :meth:`kartrl.config.Config.resolve_key` (``head`` ->
``model.head``, the old ``train.lr`` -> ``learner.lr``), and each value is read as the config
reads it, so ``1e-3`` and ``0.001`` are the same arm (``lr=0.001``).
"""

from __future__ import annotations

import itertools
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from kartrl.config import Config, build_config, short_keys, value_text
from kartrl.envs import TRACKS
from kartrl.sweep.spec import SweepSpec, parse_seeds

__all__ = ["TRAIN_OWNED", "Arm", "PlannedRun", "SweepPlan", "canonical_key", "plan_sweep"]

PLAN_KIND = "kartrl.sweep"
PLAN_VERSION = 1

TRAIN_OWNED = {
    "env.track": "the sweep's track (--track)",
    "run.seed": "the sweep's seeds (--seeds)",
    "env.kind": "kartrl train (a sweep runs the built-in simulator)",
}
"""Keys ``kartrl train`` sets from its own options (``--track``, ``--seed``): no grid or
``--set`` key may name them."""


@dataclass(frozen=True)
class Arm:
    """One combination of grid values: its folder name and its ``key=value`` overrides."""

    name: str
    sets: tuple[str, ...]


@dataclass(frozen=True)
class PlannedRun:
    """One arm x seed: ``name`` is its folder below the sweep folder (``head=plain/seed-1``)."""

    name: str
    arm: str
    seed: int
    sets: tuple[str, ...]


@dataclass
class SweepPlan:
    """A checked spec: canonical keys and values, the arms and the runs, in order."""

    track: str
    preset: str
    grid: dict[str, list[str]]
    seeds: list[int]
    overrides: list[str]
    arms: list[Arm]
    runs: list[PlannedRun]

    def config(self, run: PlannedRun) -> Config:
        """The config ``kartrl train`` builds for ``run`` (its options, then the overrides)."""
        sets = [f"env.track={self.track}", f"run.seed={run.seed}", "env.kind=kart",
                *self.overrides, *run.sets]  # fmt: skip
        return build_config(self.preset, sets)

    def new_command(self, run: PlannedRun, folder: Path, python: str) -> list[str]:
        """``python -m kartrl train --track T --preset P --seed S --run-dir RUN --set ...``."""
        cmd = [python, "-m", "kartrl", "train", "--track", self.track, "--preset", self.preset,
               "--seed", str(run.seed), "--run-dir", str(folder / run.name)]  # fmt: skip
        for item in (*self.overrides, *run.sets):
            cmd += ["--set", item]
        return cmd

    def to_json(self) -> dict[str, Any]:
        """The content of ``sweep.json``."""
        return {
            "kind": PLAN_KIND,
            "version": PLAN_VERSION,
            "track": self.track,
            "preset": self.preset,
            "grid": self.grid,
            "seeds": self.seeds,
            "overrides": self.overrides,
            "arms": [{"name": a.name, "sets": list(a.sets)} for a in self.arms],
            "runs": [{"name": r.name, "arm": r.arm, "seed": r.seed} for r in self.runs],
        }


def canonical_key(key: str) -> str:
    """``section.field`` for a config key: an alias or a unique bare field name is accepted
    (:meth:`Config.resolve_key`; an unknown one raises :class:`ValueError`)."""
    section, name = Config.resolve_key(key.strip())
    return f"{section}.{name}"


def canonical_item(item: str) -> str:
    """``key=value`` with the key made canonical; :class:`ValueError` for no ``=``."""
    key, sep, value = item.partition("=")
    if not sep:
        raise ValueError(f"override {item!r} is not of the form key=value")
    return f"{canonical_key(key)}={value.strip()}"


def _value(cfg: Config, key: str) -> Any:
    section, _, name = key.partition(".")
    return getattr(getattr(cfg, section), name)


def _folder_text(key: str, value: str) -> str:
    """``field=value`` with characters that do not belong in a folder name replaced."""
    text = f"{key}={value.replace(',', '-')}"
    return re.sub(r"[^A-Za-z0-9._+=-]", "_", text)


def _check_track(track: str) -> None:
    if track not in TRACKS and not track.endswith(".json"):
        raise ValueError(
            f"unknown track {track!r}: choose one of {', '.join(TRACKS)} or a track .json"
        )


def plan_sweep(spec: SweepSpec) -> SweepPlan:
    """Check ``spec`` and make its arms and runs (see the module docstring).

    Every run's config is built once here, so a bad key, value or combination fails before
    anything runs.

    Raises:
        ValueError: unknown track, preset, key or value; a key ``kartrl train`` sets itself; a
            value given twice; two arms with the same folder name.
    """
    _check_track(spec.track)
    seeds = parse_seeds(spec.seeds)
    overrides = [canonical_item(item) for item in spec.overrides]
    keys = [canonical_key(k) for k in spec.grid]
    if len(set(keys)) != len(keys):
        raise ValueError(f"grid keys {list(spec.grid)} name the same field twice")
    for key in [*keys, *(o.partition("=")[0] for o in overrides)]:
        if key in TRAIN_OWNED:
            raise ValueError(f"{key} cannot be swept or --set here: {TRAIN_OWNED[key]} sets it")
    values = [list(v) for v in spec.grid.values()]
    for key, vs in zip(keys, values, strict=True):
        if not vs:
            raise ValueError(f"grid key {key} has no values")
    short = short_keys(keys)

    arms: list[Arm] = []
    for combo in itertools.product(*values):
        raw = [f"{k}={value_text(v)}" for k, v in zip(keys, combo, strict=True)]
        cfg = build_config(spec.preset, [*overrides, *raw])
        texts = [value_text(_value(cfg, k)) for k in keys]
        name = ",".join(_folder_text(s, t) for s, t in zip(short, texts, strict=True)) or "base"
        arms.append(Arm(name, tuple(f"{k}={t}" for k, t in zip(keys, texts, strict=True))))
    names = [a.name for a in arms]
    clash = sorted({n for n in names if names.count(n) > 1})
    if clash:
        raise ValueError(f"grid values give the same arm twice: {', '.join(clash)}")
    grid: dict[str, list[str]] = {k: [] for k in keys}
    for arm in arms:
        for item in arm.sets:
            key, _, text = item.partition("=")
            if text not in grid[key]:
                grid[key].append(text)
    runs = [PlannedRun(f"{a.name}/seed-{s}", a.name, s, a.sets) for a in arms for s in seeds]
    plan = SweepPlan(spec.track, spec.preset, grid, seeds, overrides, arms, runs)
    for run in plan.runs:
        plan.config(run)  # every run's config is valid
    return plan
