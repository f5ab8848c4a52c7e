"""What a sweep runs, as it is given: ``kartrl sweep``'s options or a TOML spec file.

A :class:`SweepSpec` is not checked yet; :func:`kartrl.sweep.plan.plan_sweep` checks it.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from kartrl.config.presets import DEFAULT_PRESET

try:
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - Python 3.10
    import tomli as tomllib  # type: ignore[no-redef]

__all__ = [
    "CONTROL",
    "SweepSpec",
    "build_spec",
    "load_spec",
    "parse_arm",
    "parse_grid",
    "parse_seeds",
    "spec_of_plan",
]

SPEC_KEYS = ("track", "preset", "seeds", "set", "grid", "arm")
"""The entries a spec file may have."""

CONTROL = "base"
"""The name of an arm without overrides of its own (``--arm base``; a sweep without a grid)."""

_NEXT_ITEM = re.compile(r",(?=\s*[A-Za-z_][A-Za-z0-9_.]*\s*=)")
"""A comma that starts another ``key=value`` (not one inside a value such as ``8,16,16,32``)."""


@dataclass
class SweepSpec:
    """What to run.

    Attributes:
        track: the track of every run (``--track``).
        preset: the preset of every run (``--preset``).
        grid: config key -> values, in order; the cross product of the values makes the arms.
        seeds: seeds of every arm.
        overrides: ``key=value`` overrides common to all runs (``--set``), before the arm's.
        arms: listed arms, each a mapping config key -> value (``{}`` is the control,
            :data:`CONTROL`), crossed with the grid; none listed: the grid alone. One field
            changed per arm beside a control is the usual ablation.
    """

    track: str = "farm"
    preset: str = DEFAULT_PRESET
    grid: dict[str, list[Any]] = field(default_factory=dict)
    seeds: list[int] = field(default_factory=lambda: [0])
    overrides: list[str] = field(default_factory=list)
    arms: list[dict[str, Any]] = field(default_factory=list)


def parse_grid(items: Iterable[str]) -> dict[str, list[str]]:
    """``["model.head=paper,plain", "learner.lr=1e-3,3e-4"]`` -> ``{key: [values]}``, in order.

    Values are split at commas (a tuple-valued key such as ``model.channels`` needs a spec
    file). A key given twice or without values raises :class:`ValueError`.
    """
    grid: dict[str, list[str]] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        key = key.strip()
        values = [v.strip() for v in raw.split(",") if v.strip()]
        if not sep or not key or not values:
            raise ValueError(f"grid {item!r} is not of the form key=value1,value2,...")
        if key in grid:
            raise ValueError(f"grid key {key!r} is given twice")
        grid[key] = values
    return grid


def parse_arm(text: str) -> dict[str, str]:
    """One listed arm as ``--arm`` takes it: ``"model.batch_norm=true"``,
    ``"recurrent=false,frame_stack=4"`` (several fields), ``"base"`` (no overrides: the
    control).

    A comma starts another field only where ``key=`` follows it, so a tuple value may keep its
    commas (``channels=8,16,16,32,lstm_hidden=64``). A field given twice, or an item without
    ``=``, raises :class:`ValueError`.
    """
    text = text.strip()
    if text == CONTROL:
        return {}
    arm: dict[str, str] = {}
    for item in _NEXT_ITEM.split(text):
        key, sep, value = item.partition("=")
        key, value = key.strip(), value.strip()
        if not sep or not key or not value:
            raise ValueError(
                f"arm {text!r} is not of the form key=value[,key=value...] (or {CONTROL!r})"
            )
        if key in arm:
            raise ValueError(f"arm {text!r} gives {key!r} twice")
        arm[key] = value
    return arm


def parse_seeds(text: str | Iterable[int]) -> list[int]:
    """``"0,1,2"`` (or a list of ints) -> ``[0, 1, 2]``; duplicates raise :class:`ValueError`."""
    if isinstance(text, str):
        try:
            seeds = [int(s) for s in text.split(",") if s.strip()]
        except ValueError:
            raise ValueError(f"seeds {text!r}: expected integers like 0,1,2") from None
    else:
        seeds = [int(s) for s in text]
    if not seeds:
        raise ValueError("no seeds given")
    if len(set(seeds)) != len(seeds):
        raise ValueError(f"seeds {seeds}: each seed once")
    return seeds


def load_spec(path: str | Path) -> SweepSpec:
    """Read a TOML spec file::

        track = "farm"
        preset = "cpu"
        seeds = [0, 1, 2]
        set = ["run.total_steps=200000"]      # common overrides (optional)

        [grid]
        "model.head" = ["paper", "plain", "dueling"]
        "learner.lr" = [2.5e-4, 1e-4]

    or, for arms listed one by one (here a control and two ablations), ``[[arm]]`` tables in
    place of (or beside) the grid::

        [[arm]]                               # no fields: the control, named "base"
        [[arm]]
        "model.batch_norm" = true
        [[arm]]
        "model.recurrent" = false
        "model.frame_stack" = 4

    Missing entries take :class:`SweepSpec`'s defaults; unknown ones raise :class:`ValueError`.
    """
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except OSError as exc:
        raise ValueError(f"cannot read the spec file {path}: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path}: not valid TOML: {exc}") from None
    unknown = set(data) - set(SPEC_KEYS)
    if unknown:
        raise ValueError(f"{path}: unknown entries {sorted(unknown)}; expected {list(SPEC_KEYS)}")
    grid = data.get("grid", {})
    if not isinstance(grid, dict) or not all(isinstance(v, list) for v in grid.values()):
        raise ValueError(f"{path}: [grid] maps each key to a list of values")
    sets = data.get("set", [])
    if not isinstance(sets, list) or not all(isinstance(s, str) for s in sets):
        raise ValueError(f'{path}: set is a list of "key=value" strings')
    arms = data.get("arm", [])
    if not isinstance(arms, list) or not all(isinstance(a, dict) for a in arms):
        raise ValueError(f"{path}: each [[arm]] table maps config keys to one value each")
    spec = SweepSpec(grid={k: list(v) for k, v in grid.items()}, overrides=list(sets),
                     arms=[dict(a) for a in arms])  # fmt: skip
    if "track" in data:
        spec.track = str(data["track"])
    if "preset" in data:
        spec.preset = str(data["preset"])
    if "seeds" in data:
        spec.seeds = parse_seeds(data["seeds"])
    return spec


def build_spec(
    spec_file: str | Path | None = None,
    track: str | None = None,
    preset: str | None = None,
    grid: Sequence[str] | Mapping[str, list[Any]] | None = None,
    seeds: str | Sequence[int] | None = None,
    overrides: Sequence[str] | None = None,
    arms: Sequence[str | Mapping[str, Any]] | None = None,
) -> SweepSpec:
    """The spec of ``kartrl sweep``: the spec file's (or the defaults), with the options given.

    ``track``, ``preset`` and ``seeds`` replace the file's; ``grid`` (``"k=v1,v2"`` strings or
    a mapping) adds keys to the file's grid or replaces a key's values; ``overrides`` come after
    the file's ``set``; ``arms`` (``--arm`` strings, :func:`parse_arm`, or mappings) come after
    the file's ``[[arm]]`` tables.
    """
    spec = load_spec(spec_file) if spec_file is not None else SweepSpec()
    if track is not None:
        spec.track = track
    if preset is not None:
        spec.preset = preset
    if grid:
        extra = dict(grid) if isinstance(grid, Mapping) else parse_grid(grid)
        spec.grid = {**spec.grid, **{k: list(v) for k, v in extra.items()}}
    if seeds is not None:
        spec.seeds = parse_seeds(seeds)
    if overrides:
        spec.overrides = [*spec.overrides, *overrides]
    if arms:
        spec.arms = [*spec.arms, *(parse_arm(a) if isinstance(a, str) else dict(a) for a in arms)]
    return spec


def spec_of_plan(plan: Mapping[str, Any]) -> SweepSpec:
    """The spec a recorded plan (a ``sweep.json``'s content) was made from, to run it again."""
    return SweepSpec(
        track=str(plan["track"]),
        preset=str(plan["preset"]),
        grid={k: list(v) for k, v in plan.get("grid", {}).items()},
        arms=[dict(a) for a in plan.get("listed_arms", [])],
        seeds=parse_seeds(plan["seeds"]),
        overrides=list(plan.get("overrides", [])),
    )
