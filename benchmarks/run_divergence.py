"""Where do two runs of the same config and seed part? The first update, and the first race.

A kartrl run is deterministic: on one platform (the same torch build, CPU kernels and thread
count) a run and its rerun, or a run and its resumed copy, write the same rows bit for bit.
On another platform the first updates differ in their last bits, and the difference grows until
a greedy action flips; from there the two runs are different draws of the same recipe.

    python benchmarks/run_divergence.py models/drqn-raceway.run.h5 runs/avg-raceway/base/seed-1

Each argument is a run folder or its ``run.h5``. It prints the config fields that differ (a
different config or seed is a different run, not a divergence), the platform each run recorded,
the first update whose loss, mean Q, TD error or gradient norm differ (with the largest relative
difference there, and how it grows), and the first training race that differs.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from kartrl.machine import describe_platform
from kartrl.runs import RunError, RunStore
from kartrl.runs.platforms import read_platforms
from kartrl.runs.tensorboard_export import read_run_tables

UPDATE_COLUMNS = ("loss", "mean_q", "td_error", "grad_norm")
EPISODE_COLUMNS = ("env", "step", "length", "reward", "landmarks")


def read_run(path: str) -> tuple[dict, list[dict], dict[str, dict[str, np.ndarray]]]:
    """``(config dict, platforms, tables)`` of a run folder or a ``run.h5`` file."""
    config, tables = read_run_tables(path)
    run_file = Path(path) / RunStore.FILE if Path(path).is_dir() else Path(path)
    return config.to_dict(), read_platforms(run_file), tables


def config_differences(a: dict, b: dict, prefix: str = "") -> list[str]:
    """``section.field: A != B`` for every field where two config dicts differ."""
    out = []
    for key in sorted(set(a) | set(b)):
        x, y = a.get(key), b.get(key)
        if isinstance(x, dict) and isinstance(y, dict):
            out += config_differences(x, y, f"{prefix}{key}.")
        elif x != y:
            out.append(f"{prefix}{key}: {x!r} != {y!r}")
    return out


def first_difference(a: dict[str, np.ndarray], b: dict[str, np.ndarray],
                     columns: tuple[str, ...]) -> tuple[int, int | None]:  # fmt: skip
    """``(rows compared, index of the first row where any column differs or None)``; two
    NaNs are the same."""
    n = min(len(a["step"]), len(b["step"]))
    differs = np.zeros(n, bool)
    for column in columns:
        x, y = a[column][:n], b[column][:n]
        same = x == y
        if x.dtype.kind == "f":
            same |= np.isnan(x) & np.isnan(y)
        differs |= ~same
    where = np.flatnonzero(differs)
    return n, (int(where[0]) if len(where) else None)


def relative_gap(a: dict[str, np.ndarray], b: dict[str, np.ndarray], rows: int) -> np.ndarray:
    """Per update row, the largest relative difference over :data:`UPDATE_COLUMNS` (run A's
    value is the scale)."""
    gaps = [np.abs(a[c][:rows] - b[c][:rows]) / np.maximum(np.abs(a[c][:rows]), 1e-12)
            for c in UPDATE_COLUMNS]  # fmt: skip
    return np.max(gaps, axis=0)


def report(path_a: str, path_b: str) -> dict:
    """The comparison as a dict (what :func:`main` prints)."""
    (config_a, platforms_a, tables_a), (config_b, platforms_b, tables_b) = map(
        read_run, (path_a, path_b)
    )
    out: dict = {"runs": [path_a, path_b],
                 "config_differences": config_differences(config_a, config_b),
                 "platforms": [[describe_platform(p) for p in platforms]
                               for platforms in (platforms_a, platforms_b)]}  # fmt: skip
    updates = [tables_a["updates"], tables_b["updates"]]
    rows, first = first_difference(*updates, UPDATE_COLUMNS)
    out["updates_compared"] = rows
    out["first_update_differing"] = None
    if first is not None:
        gap = relative_gap(*updates, rows)
        windows = []
        for lo, hi in ((0, 10), (10, 100), (100, 1000), (1000, 10_000), (10_000, rows)):
            lo, hi = first + lo, min(first + hi, rows)
            if lo < hi:
                steps = [int(updates[0]["step"][lo]), int(updates[0]["step"][hi - 1])]
                windows.append({"steps": steps, "largest_relative_gap": float(gap[lo:hi].max())})
        out["first_update_differing"] = {"index": first, "step": int(updates[0]["step"][first]),
                                         "gap_by_window": windows}  # fmt: skip
    episodes = [tables_a["episodes"], tables_b["episodes"]]
    rows, first = first_difference(*episodes, EPISODE_COLUMNS)
    out["episodes_compared"] = rows
    out["first_episode_differing"] = None
    if first is not None:
        out["first_episode_differing"] = {
            "index": first,
            "steps": [int(e["step"][first]) for e in episodes],
            "landmarks": [int(e["landmarks"][first]) for e in episodes],
        }
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_a", help="a run folder or run.h5")
    parser.add_argument("run_b", help="another run of the same config and seed")
    parser.add_argument("--json", dest="json_out", help="also write the comparison here")
    args = parser.parse_args()
    try:
        out = report(args.run_a, args.run_b)
    except RunError as exc:
        raise SystemExit(f"error: {exc}") from None

    for label, path, platforms in zip("AB", out["runs"], out["platforms"], strict=True):
        print(f"{label}: {path}")
        for line in platforms or ["platform not recorded (the run is older than the record)"]:
            print(f"   {line}")
    if out["config_differences"]:
        print("configs differ (different runs, not a divergence):")
        for line in out["config_differences"]:
            print(f"   {line}")
    first = out["first_update_differing"]
    if first is None:
        print(f"updates: the same, bit for bit, over {out['updates_compared']:,} updates")
    else:
        where = f"update {first['index']:,} (env step {first['step']:,})"
        print(f"updates: {where} is the first of {out['updates_compared']:,} that differs; "
              "the largest relative difference from there:")  # fmt: skip
        for window in first["gap_by_window"]:
            lo, hi = window["steps"]
            print(f"   env steps {lo:>9,} to {hi:>9,}: {window['largest_relative_gap']:.3g}")
    ep, ep_rows = out["first_episode_differing"], out["episodes_compared"]
    if ep is None:
        print(f"training races: the same over {ep_rows:,} races")
    else:
        print(f"training races: race {ep['index']:,} is the first of {ep_rows:,} that differs; "
              f"it ended at env steps {ep['steps'][0]:,} and {ep['steps'][1]:,}, "
              f"with {ep['landmarks'][0]} and {ep['landmarks'][1]} landmarks")  # fmt: skip
    if args.json_out:
        Path(args.json_out).write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
