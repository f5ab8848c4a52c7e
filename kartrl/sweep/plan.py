"""A checked sweep: canonical keys and values, its arms and its runs, and each run's command.

:func:`plan_sweep` turns a :class:`~kartrl.sweep.spec.SweepSpec` into a :class:`SweepPlan`.
Keys are made canonical with :meth:`kartrl.config.Config.resolve_key` (``head`` ->
``model.head``, the old ``train.lr`` -> ``learner.lr``), and each value is read as the config
reads it, so ``1e-3`` and ``0.001`` are the same arm (``lr=0.001``).
"""

from __future__ import annotations

import itertools
import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from kartrl.config import Config, build_config, short_keys, value_text
from kartrl.envs import TRACKS
from kartrl.sweep.spec import CONTROL, SweepSpec, parse_seeds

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
    """One listed arm (or the control) x one combination of grid values: its folder name and
    its ``key=value`` overrides."""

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
    """A checked spec: canonical keys and values, the arms and the runs, in order.

    ``listed`` holds the spec's listed arms (``--arm``), each as canonical key -> value text;
    empty when the grid alone makes the arms.
    """

    track: str
    preset: str
    grid: dict[str, list[str]]
    seeds: list[int]
    overrides: list[str]
    arms: list[Arm]
    runs: list[PlannedRun]
    listed: list[dict[str, str]] = field(default_factory=list)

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
        """The content of ``sweep.json`` (``listed_arms`` only where arms were listed)."""
        out = {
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
        if self.listed:
            out["listed_arms"] = [dict(a) for a in self.listed]
        return out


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


def _listed_arms(spec: SweepSpec, grid_keys: list[str]) -> list[dict[str, Any]]:
    """The spec's listed arms with canonical keys (``[{}]``, the control alone, when none are
    listed); a key given twice in one arm, or also in the grid, raises :class:`ValueError`."""
    listed = []
    for given in spec.arms or [{}]:
        arm: dict[str, Any] = {}
        for key, value in given.items():
            canon = canonical_key(key)
            if canon in arm:
                raise ValueError(f"an arm names {canon} twice ({list(given)})")
            if canon in grid_keys:
                raise ValueError(f"{canon} is both in an arm and in the grid: give it in one")
            arm[canon] = value
        listed.append(arm)
    return listed


def plan_sweep(spec: SweepSpec) -> SweepPlan:
    """Check ``spec`` and make its arms and runs (see the module docstring).

    The arms are each listed arm (or the control alone, when none is listed) crossed with every
    combination of grid values, in that order, each named by its own fields (``base`` where it
    has none). Every run's config is built once here, so a bad key, value or combination fails
    before anything runs.

    Raises:
        ValueError: unknown track, preset, key or value; a key ``kartrl train`` sets itself; a
            value given twice; two arms with the same folder name or the same config.
    """
    _check_track(spec.track)
    seeds = parse_seeds(spec.seeds)
    overrides = [canonical_item(item) for item in spec.overrides]
    keys = [canonical_key(k) for k in spec.grid]
    if len(set(keys)) != len(keys):
        raise ValueError(f"grid keys {list(spec.grid)} name the same field twice")
    listed = _listed_arms(spec, keys)
    arm_keys = list(dict.fromkeys(k for arm in listed for k in arm))
    for key in [*arm_keys, *keys, *(o.partition("=")[0] for o in overrides)]:
        if key in TRAIN_OWNED:
            raise ValueError(f"{key} cannot be swept or --set here: {TRAIN_OWNED[key]} sets it")
    values = [list(v) for v in spec.grid.values()]
    for key, vs in zip(keys, values, strict=True):
        if not vs:
            raise ValueError(f"grid key {key} has no values")
    all_keys = [*arm_keys, *keys]
    short = dict(zip(all_keys, short_keys(all_keys), strict=True))

    arms: list[Arm] = []
    grid: dict[str, list[str]] = {k: [] for k in keys}
    named: list[dict[str, str]] = []  # each listed arm's own fields, as the config reads them
    configs: dict[str, str] = {}  # config JSON -> the first arm that has it
    for row in listed:
        for i, combo in enumerate(itertools.product(*values)):
            own = {**row, **dict(zip(keys, combo, strict=True))}
            raw = [f"{k}={value_text(v)}" for k, v in own.items()]
            cfg = build_config(spec.preset, [*overrides, *raw])
            texts = {k: value_text(_value(cfg, k)) for k in own}
            name = ",".join(_folder_text(short[k], t) for k, t in texts.items()) or CONTROL
            same = configs.setdefault(json.dumps(cfg.to_dict(), sort_keys=True), name)
            if same != name:
                raise ValueError(
                    f"arms {same} and {name} make the same config (a value the preset or "
                    "--set already has): drop one"
                )
            arms.append(Arm(name, tuple(f"{k}={t}" for k, t in texts.items())))
            if i == 0:
                named.append({k: texts[k] for k in row})
            for key in keys:
                if texts[key] not in grid[key]:
                    grid[key].append(texts[key])
    names = [a.name for a in arms]
    clash = sorted({n for n in names if names.count(n) > 1})
    if clash:
        raise ValueError(f"the arms or grid values give the same arm twice: {', '.join(clash)}")
    runs = [PlannedRun(f"{a.name}/seed-{s}", a.name, s, a.sets) for a in arms for s in seeds]
    plan = SweepPlan(spec.track, spec.preset, grid, seeds, overrides, arms, runs,
                     named if spec.arms else [])  # fmt: skip
    for run in plan.runs:
        plan.config(run)  # every run's config is valid
    return plan
