"""Train the supervised (NeuralKart-style, DAgger) baseline on one track, race it, export it.

What it does:

1. ``train_supervised`` with the preset (``cpu``) and ``env.track=<track>`` into ``--out``
   (default ``runs/supervised-<track>``, which must not hold a run yet);
2. races the kept model 10 times with :func:`kartrl.evaluate.protocol.race` (seeds 0..9, the
   race protocol's starts, which training never used);
3. copies the model to ``models/supervised-<track>.h5`` and writes
   ``models/supervised-<track>.log.json``: the command, config, every round's row, the kept
   round, training and racing wall times, the threads used and the 10 races.

``models/`` holds the shipped models: when those two files exist the script stops before it
trains, unless ``--force`` is given (or ``--models`` names another folder).

Usage (the models in ``models/`` were made exactly so, one at a time)::

    nice -n 10 python benchmarks/supervised.py --track farm --force
    python benchmarks/supervised.py --track mountain --out runs/sup-mountain dagger.rounds=6
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import platform
import shlex
import shutil
import subprocess
import sys
import time
from pathlib import Path

import torch

from kartrl import __version__
from kartrl.baselines.supervised.config import build_supervised_config
from kartrl.baselines.supervised.dagger import train_supervised
from kartrl.evaluate.agents import SupervisedAgent
from kartrl.evaluate.protocol import race
from kartrl.machine import describe_threads, threads_used
from kartrl.progress import Progress


class PrintProgress(Progress):
    """Prints one line per round and a dot-free summary of each phase."""

    def __init__(self) -> None:
        self.t0 = time.monotonic()

    def message(self, text: str) -> None:
        print(f"[{time.monotonic() - self.t0:6.1f} s] {text}", flush=True)


def _git_commit() -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True)
        return out.stdout.strip() or "unknown"
    except OSError:
        return "unknown"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--track", required=True, help="farm, raceway or mountain")
    parser.add_argument("--preset", default="cpu", help="supervised preset (cpu, tiny)")
    parser.add_argument("--out", default=None, help="run folder (default runs/supervised-TRACK)")
    parser.add_argument("--models", default="models", help="export folder (the shipped models)")
    parser.add_argument("--force", action="store_true", help="overwrite the exported files")
    parser.add_argument("--episodes", type=int, default=10, help="races of the final model")
    parser.add_argument("overrides", nargs="*", help="section.field=value")
    args = parser.parse_args()

    models = Path(args.models)
    target = models / f"supervised-{args.track}.h5"
    log_path = models / f"supervised-{args.track}.log.json"
    taken = [str(p) for p in (target, log_path) if p.exists()]
    if taken and not args.force:
        sys.exit(f"{', '.join(taken)} exist: pass --force to overwrite them, or --models DIR")
    cfg = build_supervised_config(args.preset, [f"env.track={args.track}", *args.overrides])
    run_dir = Path(args.out or f"runs/supervised-{args.track}")
    t0 = time.monotonic()
    result = train_supervised(cfg, run_dir, progress=PrintProgress())
    train_s = time.monotonic() - t0
    if result.model_path is None:
        sys.exit("no round completed: nothing to race")
    print(f"trained in {train_s:.0f} s; kept round {result.selected_round}", flush=True)
    print(describe_threads(), flush=True)

    t1 = time.monotonic()
    summary = race(SupervisedAgent(result.model_path), args.track, episodes=args.episodes)
    race_s = time.monotonic() - t1
    mean = summary.mean_time
    print(
        f"{args.track}: {args.episodes} races, mean time "
        f"{'-' if mean is None else f'{mean:.2f} s'} over finished, DNF {summary.dnf}",
        flush=True,
    )

    models.mkdir(parents=True, exist_ok=True)
    tmp = target.with_name(target.name + ".tmp")
    shutil.copyfile(result.model_path, tmp)
    os.replace(tmp, target)
    log = {
        "command": "python " + " ".join(shlex.quote(a) for a in sys.argv),
        "niceness": os.nice(0),
        "kartrl_version": __version__,
        "git_commit": _git_commit(),
        "python": platform.python_version(),
        "torch": torch.__version__,
        "torch_threads": torch.get_num_threads(),
        "threads": threads_used(),
        "config": cfg.to_dict(),
        "track_file_sha256": _track_hash(args.track),
        "run_dir": str(run_dir),
        "train_wall_s": round(train_s, 1),
        "selected_round": result.selected_round,
        "samples": result.samples,
        "rounds": [{k: _plain(v) for k, v in row.items()} for row in result.rounds],
        "race": {**summary.to_dict(), "episodes": args.episodes, "seeds": "0..9"},
        "race_wall_s": round(race_s, 1),
    }
    log_path.write_text(json.dumps(log, indent=2, allow_nan=False, default=str) + "\n")
    print(f"wrote {target} and {log_path}")


def _track_hash(track: str) -> str:
    """sha256 of the track's JSON (its colours change the screens the model learned from)."""
    from kartrl.envs.sim.track import track_path

    return hashlib.sha256(track_path(track).read_bytes()).hexdigest()


def _plain(value):
    """JSON-safe numbers (NaN becomes null)."""
    value = value.item() if hasattr(value, "item") else value
    if isinstance(value, float) and value != value:
        return None
    return value


if __name__ == "__main__":
    main()
