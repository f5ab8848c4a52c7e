"""The sweep folder on disk: the recorded plan, the sweep's lock, and where each run stands.

::

    DIR/sweep.json                  the plan (kind "kartrl.sweep"): track, preset, grid, seeds,
                                    overrides, arms and runs in order
    DIR/sweep.lock                  held by the sweep running in DIR (a RunLock: flock, pid)
    DIR/<arm>/seed-<seed>/          an ordinary run folder (run.h5, checkpoints/, snapshots/)
    DIR/logs/<arm>/seed-<seed>.log  that run's ``kartrl train`` output, appended on each start
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from kartrl.runs.errors import RunError
from kartrl.runs.lock import RunLock
from kartrl.runs.store import RunStore
from kartrl.sweep.plan import PLAN_KIND, PLAN_VERSION, PlannedRun, SweepPlan, canonical_item

__all__ = [
    "COMPLETE",
    "EMPTY",
    "LOG_DIR",
    "NEW",
    "PARTIAL",
    "PLAN_FILE",
    "UNREADABLE",
    "RunStatus",
    "SweepLock",
    "inspect_run",
    "log_path",
    "read_plan",
    "record_plan",
    "run_state",
]

PLAN_FILE = "sweep.json"
LOG_DIR = "logs"

NEW, EMPTY, PARTIAL, COMPLETE, UNREADABLE = "new", "empty", "partial", "complete", "unreadable"
"""Where a run folder stands (see :func:`inspect_run`)."""


def log_path(folder: Path, run: PlannedRun) -> Path:
    """``DIR/logs/<arm>/seed-<seed>.log``."""
    return folder / LOG_DIR / f"{run.name}.log"


# --- the plan -----------------------------------------------------------------------------------
def read_plan(folder: str | Path) -> dict[str, Any] | None:
    """The ``sweep.json`` of ``folder`` as a dict, or ``None`` when there is none.

    Raises:
        ValueError: the file is there but is not a kartrl sweep plan.
    """
    path = Path(folder) / PLAN_FILE
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path}: not a readable sweep plan: {exc}") from None
    if not isinstance(data, dict) or data.get("kind") != PLAN_KIND:
        raise ValueError(f"{path} is not a kartrl sweep plan")
    if int(data.get("version", 0)) > PLAN_VERSION:
        raise ValueError(f"{path}: sweep plan version {data['version']} is newer than this kartrl")
    return data


def _canonical(items: list[str]) -> list[str]:
    """Items in today's key names (a plan recorded with ``train.*`` names reads the same)."""
    out = []
    for item in items:
        try:
            out.append(canonical_item(item))
        except ValueError:  # a key this kartrl does not know: compared as written
            out.append(item)
    return out


def record_plan(folder: Path, plan: SweepPlan) -> str | None:
    """Write ``sweep.json``, or check it against the recorded plan; a note when it changed.

    The recorded plan may be extended (more seeds, more values: every recorded run is kept with
    the same overrides); anything else raises :class:`ValueError`.
    """
    new = plan.to_json()
    old = read_plan(folder)
    if old == new:
        return None
    if old is not None:
        same = {
            "track": old.get("track") == new["track"],
            "preset": old.get("preset") == new["preset"],
            "overrides": _canonical(old.get("overrides", [])) == new["overrides"],
        }
        old_runs = {(r["name"], r["seed"]) for r in old.get("runs", [])}
        old_arms = {a["name"]: _canonical(a["sets"]) for a in old.get("arms", [])}
        new_arms = {a["name"]: a["sets"] for a in new["arms"]}
        kept = old_runs <= {(r["name"], r["seed"]) for r in new["runs"]} and all(
            new_arms.get(name) == sets for name, sets in old_arms.items()
        )
        if not (all(same.values()) and kept):
            differ = [k for k, ok in same.items() if not ok]
            if not kept:
                differ.append("arms or seeds (runs of the recorded plan are missing)")
            raise ValueError(
                f"{folder} holds another sweep ({'; '.join(differ)} differ from "
                f"{folder / PLAN_FILE}): run the same plan to resume it, a plan that only adds "
                "seeds or values to extend it, or choose another folder"
            )
    tmp = folder / f"{PLAN_FILE}.tmp"
    tmp.write_text(json.dumps(new, indent=2) + "\n")
    os.replace(tmp, folder / PLAN_FILE)
    if old is None:
        return None
    added = len(new["runs"]) - len(old.get("runs", []))
    if not added:
        return f"the plan lists the recorded runs in another order or names; {PLAN_FILE} updated"
    return f"the plan extends the recorded sweep by {added} run(s); {PLAN_FILE} updated"


# --- the lock -----------------------------------------------------------------------------------
class SweepLock(RunLock):
    """``DIR/sweep.lock``: one sweep per folder, by the run store's writer-lock mechanism.

    Raises:
        ValueError: on :meth:`acquire`, when another live sweep holds it.
    """

    FILE = "sweep.lock"

    def acquire(self) -> SweepLock:
        try:
            super().acquire()
        except RunError:
            held = self.holder()
            since = time.strftime("%Y-%m-%d %H:%M", time.localtime(held.get("since", 0)))
            raise ValueError(
                f"another sweep is running in {self.path.parent} (pid {held.get('pid', '?')} on "
                f"{held.get('host', '?')} since {since}): wait for it or stop it first"
            ) from None
        return self


# --- run folders --------------------------------------------------------------------------------
@dataclass(frozen=True)
class RunStatus:
    """Where a run folder stands.

    Attributes:
        state: ``"new"`` (no ``run.h5``), ``"empty"`` (a ``run.h5`` but no checkpoint),
            ``"partial"`` (its newest checkpoint is short of the run's ``run.total_steps``),
            ``"complete"`` (its newest checkpoint reached them) or ``"unreadable"`` (a
            ``run.h5`` that is not a kartrl run this version reads).
        steps: env steps of its newest checkpoint (:meth:`RunStore.progress`; 0: none).
        total_steps: the run's budget from its own config (``None``: no readable run).
    """

    state: str
    steps: int = 0
    total_steps: int | None = None


def inspect_run(path: str | Path) -> RunStatus:
    """Where the run folder ``path`` stands. The newest checkpoint decides, as it does for
    ``kartrl train --resume`` (which calls a run at its budget finished and does nothing):
    rows written after the last checkpoint are dropped on resume."""
    path = Path(path)
    if not (path / RunStore.FILE).is_file():
        return RunStatus(NEW)
    try:
        store = RunStore.open(path)
    except RunError:
        return RunStatus(UNREADABLE)
    total = store.config.run.total_steps
    if not store.checkpoints():
        return RunStatus(EMPTY, 0, total)
    steps = store.progress()
    return RunStatus(COMPLETE if steps >= total else PARTIAL, steps, total)


def run_state(path: str | Path) -> str:
    """:attr:`RunStatus.state` of the run folder ``path``."""
    return inspect_run(path).state
