"""Which run folders to compare, and the sweep arm each belongs to."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

from kartrl.runs.errors import RunError
from kartrl.runs.store import RunStore
from kartrl.runs.summary import folders_below
from kartrl.sweep.folder import read_plan

__all__ = ["find_compare_runs"]


def _sweep_arms(folder: Path) -> dict[Path, str]:
    """Run folder -> arm name for the runs a ``sweep.json`` in ``folder`` lists. A sweep
    with neither a grid nor listed arms names none: its one arm (``base``) is told from other
    runs by its ``--set`` overrides, as runs outside a sweep are."""
    try:
        plan = read_plan(folder)
    except ValueError:  # a sweep.json that is no kartrl plan names no arms
        return {}
    if plan is None or not (plan.get("grid") or plan.get("listed_arms")):
        return {}
    return {(folder / run["name"]).resolve(): run["arm"] for run in plan["runs"]}


def find_compare_runs(paths: Iterable[str | Path]) -> tuple[list[tuple[Path, str | None]], list]:
    """Run folders to compare, with their sweep arm names, and notes on what was left out.

    Each path may be a run folder, a sweep folder (its ``sweep.json`` lists the runs, in plan
    order; runs not started yet are noted) or any folder (the run folders below it, sorted). A
    run inside a sweep folder takes its arm's name from that sweep's ``sweep.json``.

    Raises:
        RunError: a path does not exist.
        ValueError: a ``sweep.json`` given is not a readable kartrl sweep plan.
    """
    found: dict[Path, tuple[Path, str | None]] = {}
    notes: list[str] = []
    for given in map(Path, paths):
        if not given.exists():
            raise RunError(f"{given} does not exist")
        plan = read_plan(given) if given.is_dir() else None
        if plan is not None:
            candidates = []
            for run in plan["runs"]:
                path = given / run["name"]
                if (path / RunStore.FILE).is_file():
                    candidates.append(path)
                else:
                    notes.append(f"{path}: not started yet")
        elif (given / RunStore.FILE).is_file():
            candidates = [given]
        else:
            candidates = folders_below(given)
            if not candidates:
                notes.append(f"{given}: no run folders in it")
        for path in candidates:
            key = path.resolve()
            if key in found:
                continue
            arm = None
            for parent in key.parents[:3]:
                arm = _sweep_arms(parent).get(key)
                if arm is not None:
                    break
            found[key] = (path, arm)
    return list(found.values()), notes
