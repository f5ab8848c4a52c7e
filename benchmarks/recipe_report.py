"""How a training recipe did, run by run: time to a driver, and best against final.

For each run folder given (e.g. every seed of a recipe on every track):

* the first finished training race: its episode, env step, and wall minutes at the run's own
  median speed (``run.h5/throughput``; the runs of one report then compare whatever else the
  machine was doing);
* the first checkpoint whose greedy evaluation (the loop's own, seeds 1000+) finished every
  race: its step and wall minutes;
* the best checkpoint (``checkpoints/best``; in a run with ``run.end_average``, whose pointer
  names the mean of its last checkpoints, the best evaluated checkpoint the pointer named
  before) and the final one, each raced ``--races`` times
  from seeds 0-9 (the paper's protocol; no choice ever saw these seeds): races finished and
  mean race time, and how far the final is from the best (``final/best - 1`` of the race time);
* the first checkpoint that finishes all ``--races`` races from seeds 0-9 (each checkpoint
  raced in order until one does): its env step, the episodes run by then, and wall minutes.
  It is a measurement of when a driver appeared, not a choice: nothing is picked by it.
  ``--no-scan`` leaves it out (``null`` in the JSON), since for a run that never drives the
  scan races every checkpoint.
* the run's model: the file ``checkpoints/best`` names when the report is made (in a run that
  ended on the mean of its last checkpoints, ``mean_last_K.h5``), raced the same way;
* with ``--average K``, the mean of the run's last K checkpoints' weights
  (``kartrl runs export RUN --average K``), raced the same way as the best and the final.
* with ``--last K``, each of the run's last K checkpoints raced the same way: how many of them
  hold (finish at least 9 in 10 of their races, the issue's bar for a final) and how many races
  they finish in all. A final is one draw from checkpoints like these, so the share that holds
  is what one more seed's final would hold at.
* with ``--steps A-B`` (e.g. ``1.7M-2.4M``, ``400k-800k`` or ``1700000-2400000``), the same for
  each checkpoint from env step A to env step B, both included: the middle of a run, to compare
  with the same stretch of another recipe.

It prints a table and, with ``--json FILE``, writes every figure to FILE (the raw figures that
``docs/training.md`` quotes).

    python benchmarks/recipe_report.py /work/runs/c1-farm-s* --races 10 --json farm.json
    python benchmarks/recipe_report.py RUNS --races 10 --no-scan --average 4 --last 8
    python benchmarks/recipe_report.py RUNS --races 10 --no-scan --steps 1.7M-2.4M
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
from pathlib import Path

import numpy as np

from kartrl.evaluate.agents import DRQNAgent
from kartrl.evaluate.protocol import race
from kartrl.machine import threads_used, use_threads
from kartrl.runs import RunError, RunStore, load_checkpoint
from kartrl.runs.compare import RunMetrics, run_metrics
from kartrl.runs.summary import tail_average
from kartrl.train.validation import best_evaluated


def _minutes(step: float | None, speed: float | None) -> float | None:
    if step is None or not speed:
        return None
    return round(step / speed / 60, 1)


def first_clean_checkpoint(metrics: RunMetrics) -> int | None:
    """The step of the first checkpoint whose loop evaluation finished every race."""
    clean = np.flatnonzero(metrics.eval_finish_rate == 1.0)
    return int(metrics.eval_steps[clean[0]]) if clean.size else None


def race_checkpoint(path: Path, track: str, races: int) -> dict:
    summary = race(DRQNAgent.load(path), track, episodes=races, seed=0)
    return {
        "checkpoint": path.name,
        "step": load_checkpoint(path).step,
        "finished": len(summary.finished_times),
        "mean_race_time": None if summary.mean_time is None else round(summary.mean_time, 2),
    }


def race_once(path: Path, track: str, races: int, known: dict) -> dict:
    """:func:`race_checkpoint`, once per checkpoint file: ``known`` maps file names to the
    results raced so far in this report (the best is often the final too)."""
    if path.name not in known:
        known[path.name] = race_checkpoint(path, track, races)
    return known[path.name]


def first_full_checkpoint(store: RunStore, track: str, races: int, known: dict) -> dict | None:
    """The oldest checkpoint that finishes every one of ``races`` races from seeds 0-9
    (``known``: :func:`race_once`'s results)."""
    for path in store.checkpoints():
        result = race_once(path, track, races, known)
        if result["finished"] == races:
            return result
    return None


def race_tail_average(folder: Path, track: str, races: int, last: int) -> dict:
    """The mean of the run's last ``last`` checkpoints, raced like one checkpoint."""
    with tempfile.TemporaryDirectory(prefix="kartrl-average-") as tmp:
        mean, names = tail_average(folder, last, Path(tmp) / f"mean_of_last_{last}.h5")
        return {**race_checkpoint(mean, track, races), "checkpoint": f"mean of {last}",
                "averaged_from": names}  # fmt: skip


def holds(result: dict, races: int) -> bool:
    """Whether a raced checkpoint finishes at least 9 in 10 of its races."""
    return result["finished"] >= math.ceil(0.9 * races)


def within(result: dict | None, best: dict | None, races: int, gap: float = 0.05) -> bool:
    """Whether a raced model holds (:func:`holds`) in at most ``1 + gap`` times the mean race
    time of its run's best (the issue's second bar); ``False`` where the best finished none."""
    t, b = (result or {}).get("mean_race_time"), (best or {}).get("mean_race_time")
    return bool(result) and holds(result, races) and None not in (t, b) and t <= (1 + gap) * b


def race_each(paths: list[Path], track: str, races: int, known: dict) -> dict:
    """Each checkpoint of ``paths`` raced (``known``: :func:`race_once`'s results): how many
    hold and how many races they finish in all."""
    results = [race_once(p, track, races, known) for p in paths]
    return {
        "checkpoints": results,
        "holding": sum(holds(r, races) for r in results),
        "finished": sum(r["finished"] for r in results),
        "races": races * len(results),
    }


def race_last(store: RunStore, track: str, races: int, last: int, known: dict) -> dict:
    """Each of the last ``last`` checkpoints raced (:func:`race_each`)."""
    return race_each(store.checkpoints()[-last:], track, races, known)


_SUFFIX = {"k": 1_000, "m": 1_000_000}


def parse_step_range(text: str) -> tuple[int, int]:
    """``"1.7M-2.4M"``, ``"400k-800k"`` or ``"1700000-2400000"`` as ``(first, last)`` env steps.

    Raises:
        ValueError: not two env step counts, the first no larger than the second, apart by "-".
    """
    parts = text.strip().lower().split("-")
    if len(parts) != 2:
        raise ValueError(f"--steps {text!r}: need FIRST-LAST, e.g. 1.7M-2.4M")
    steps = []
    for part in parts:
        scale = _SUFFIX.get(part[-1:], 1)
        number = part[:-1] if scale > 1 else part
        try:
            value = float(number) * scale
        except ValueError:
            raise ValueError(f"--steps {text!r}: {part!r} is not an env step count") from None
        if not math.isfinite(value) or value < 0 or value != round(value):
            raise ValueError(f"--steps {text!r}: {part!r} is not an env step count")
        steps.append(int(round(value)))
    if steps[0] > steps[1]:
        raise ValueError(f"--steps {text!r}: the first step is after the last")
    return steps[0], steps[1]


def checkpoint_step(path: Path) -> int:
    """The env step in a checkpoint's file name (``step_01700000.h5``: 1,700,000)."""
    return int(path.stem.removeprefix("step_"))


def race_steps(store: RunStore, track: str, races: int, steps: tuple[int, int], known: dict):
    """Each checkpoint from env step ``steps[0]`` to ``steps[1]`` raced (:func:`race_each`)."""
    first, last = steps
    paths = [p for p in store.checkpoints() if first <= checkpoint_step(p) <= last]
    return {"from_step": first, "to_step": last, **race_each(paths, track, races, known)}


def report(
    folder: Path,
    races: int,
    scan: bool = True,
    average: int = 0,
    last: int = 0,
    steps: tuple[int, int] | None = None,
) -> dict:
    store = RunStore.open(folder)
    cfg = store.config
    throughput = store.read_table("throughput")
    speed = float(np.median(throughput["env_steps_per_s"])) if len(throughput["step"]) else None
    # the first finish and the loop's evaluations, as kartrl runs compare reads them
    metrics = run_metrics(folder)
    clean = first_clean_checkpoint(metrics)
    out = {
        "run": str(folder),
        "track": cfg.env.track,
        "seed": cfg.run.seed,
        "steps": store.progress(),
        "env_steps_per_s": None if speed is None else round(speed, 1),
        "first_finish_episode": metrics.first_finish_episode,
        "first_finish_step": metrics.first_finish_step,
        "first_finish_minutes": _minutes(metrics.first_finish_step, speed),
        "first_clean_checkpoint_step": clean,
        "first_clean_checkpoint_minutes": _minutes(clean, speed),
        "clean_races": cfg.run.eval_episodes,
    }
    known: dict = {}  # checkpoint file name -> its races, so that none is raced twice
    best, final = best_evaluated(store), store.latest_checkpoint()
    out["best"] = race_once(best, cfg.env.track, races, known) if best else None
    out["final"] = race_once(final, cfg.env.track, races, known) if final else None
    b, f = out["best"], out["final"]
    gap = None
    if b and f and b["mean_race_time"] and f["mean_race_time"]:
        gap = round(f["mean_race_time"] / b["mean_race_time"] - 1, 4)
    out["final_vs_best_time"] = gap
    model = store.best_checkpoint()
    out["model"] = race_once(model, cfg.env.track, races, known) if model else None
    out["tail_average"] = race_tail_average(folder, cfg.env.track, races, average) if average \
        else None  # fmt: skip
    out["last"] = race_last(store, cfg.env.track, races, last, known) if last else None
    out["steps_range"] = race_steps(store, cfg.env.track, races, steps, known) if steps \
        else None  # fmt: skip
    full = first_full_checkpoint(store, cfg.env.track, races, known) if scan else None
    if full is not None:
        episodes = store.read_table("episodes")["step"]
        full = {**full, "episodes": int(np.count_nonzero(episodes <= full["step"])),
                "minutes": _minutes(full["step"], speed)}  # fmt: skip
    out["first_full_checkpoint"] = full
    out["scanned"] = scan
    return out


def _cell(value) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "—"
    return f"{value:,}" if isinstance(value, int) else str(value)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--races", type=int, default=10)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--json", type=Path, default=None, help="write every figure here")
    parser.add_argument(
        "--scan",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="race the checkpoints in order for the first that finishes all",
    )
    parser.add_argument(
        "--average", type=int, default=0, metavar="K", help="race the mean of the last K too"
    )
    parser.add_argument(
        "--last", type=int, default=0, metavar="K", help="race each of the last K checkpoints too"
    )
    parser.add_argument(
        "--steps",
        default=None,
        metavar="A-B",
        help="race each checkpoint from env step A to B too (e.g. 1.7M-2.4M)",
    )
    args = parser.parse_args()
    if args.average < 0 or args.last < 0:
        parser.error("--average and --last take a number of checkpoints, 0 or more")
    try:
        steps = parse_step_range(args.steps) if args.steps else None
    except ValueError as err:
        parser.error(str(err))
    use_threads(args.threads)
    for folder in args.runs:  # before any racing: a glob that caught a log file fails at once
        try:
            RunStore.open(folder)
        except RunError as err:
            raise SystemExit(f"recipe_report.py: {err}") from None
    rows = [report(folder, args.races, args.scan, args.average, args.last, steps)
            for folder in args.runs]  # fmt: skip
    head = ("run", "1st finish ep", "step", "min", f"1st {rows[0]['clean_races']}/.. step", "min",
            "best", "final", "final/best-1", "run's model",
            f"1st {args.races}/{args.races} ckpt step", "ep", "min") \
        + ((f"mean of last {args.average}",) if args.average else ()) \
        + ((f"last {args.last}: holding, races finished",) if args.last else ()) \
        + ((f"{args.steps}: holding, races finished",) if steps else ())  # fmt: skip
    print(" | ".join(head))
    for r in rows:
        b, f, m = r["best"] or {}, r["final"] or {}, r["model"] or {}
        full = r["first_full_checkpoint"] or {}
        cells = (Path(r["run"]).name, r["first_finish_episode"], r["first_finish_step"],
                 r["first_finish_minutes"], r["first_clean_checkpoint_step"],
                 r["first_clean_checkpoint_minutes"],
                 f"{b.get('finished', '—')}/{args.races} {_cell(b.get('mean_race_time'))} s",
                 f"{f.get('finished', '—')}/{args.races} {_cell(f.get('mean_race_time'))} s",
                 r["final_vs_best_time"],
                 f"{m.get('checkpoint', '—')} {m.get('finished', '—')}/{args.races} "
                 f"{_cell(m.get('mean_race_time'))} s",
                 full.get("step", "—" if r["scanned"] else "not scanned"),
                 full.get("episodes"),
                 full.get("minutes"))  # fmt: skip
        if r["tail_average"]:
            a = r["tail_average"]
            cells += (f"{a['finished']}/{args.races} {_cell(a['mean_race_time'])} s",)
        for t in (r["last"], r["steps_range"]):
            if t:
                cells += (f"{t['holding']}/{len(t['checkpoints'])}, {t['finished']}/{t['races']}",)
        print(" | ".join(_cell(c) for c in cells))
    print(f"threads: {threads_used()}")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(rows, indent=2) + "\n")
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
