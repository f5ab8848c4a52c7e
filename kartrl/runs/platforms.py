"""Where a run computed: the ``platforms`` attr of ``run.h5``.

A JSON list of :func:`kartrl.machine.compute_platform` entries, each with the env step it took
over at (``from_step``). A run writes the first at step 0; a resume adds one only when its
platform differs from the one the run had at the resume point, since only then does the run
stop being the bit-for-bit run of its seed (``docs/runs.md``, "Reproducing a run"). Runs made
before kartrl recorded it have none.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from kartrl.runs.h5safe import open_kartrl_file
from kartrl.runs.schema import RUN_KIND, SCHEMA_VERSION

__all__ = ["read_platforms", "record_platform", "resumed_platforms"]


def read_platforms(run_file: str | Path) -> list[dict[str, Any]]:
    """The platforms a ``run.h5`` (or a model's ``*.run.h5``) recorded, oldest first."""
    with open_kartrl_file(Path(run_file), RUN_KIND, (1, SCHEMA_VERSION), "run") as f:
        return json.loads(f.attrs.get("platforms", "[]"))


def resumed_platforms(
    recorded: list[dict[str, Any]], entry: dict[str, Any], step: int
) -> tuple[list[dict[str, Any]] | None, bool]:
    """``(the list to write, or None when it stays as it is; whether the platform changed)``
    for a run that goes on from env step ``step`` on ``entry``. Entries after ``step`` are
    dropped, as the rows after the resume point are."""
    known = [p for p in recorded if p.get("from_step", 0) <= step]
    same = bool(known) and {k: v for k, v in known[-1].items() if k != "from_step"} == entry
    if same:
        return (None if len(known) == len(recorded) else known), False
    return [*known, {"from_step": int(step), **entry}], bool(known)


def record_platform(store, entry: dict[str, Any], step: int) -> bool:
    """Note in a :class:`~kartrl.runs.RunStore` that it computes on ``entry`` from ``step`` on;
    returns whether that is a change of platform."""
    platforms, changed = resumed_platforms(read_platforms(store.path), entry, step)
    if platforms is not None:
        store.set_attrs(platforms=json.dumps(platforms))
    return changed
