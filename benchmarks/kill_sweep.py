"""kill -9 sweep: SIGKILL a tiny `kartrl train` at random times, resume it, compare bit for bit.

For each of ``--kills`` trials (default 20):

1. start ``kartrl train --preset tiny --steps N --checkpoint-every E --seed S --run-dir RUN`` as
   a child process;
2. kill it with SIGKILL once it is at a random env step of the run (drawn uniformly over the
   run): half the trials a few milliseconds after it reached that step ("random"), half inside
   the first write of a given kind after it ("window", in turn: a ``run.h5`` flush, a replay
   snapshot, a checkpoint), while its ``*.tmp`` file exists. A kill that came after the run had
   finished does not count, and the trial is drawn again;
3. resume it to the end with ``kartrl train --resume RUN`` (a child process, no changes);
4. compare it with a straight run of the same seed and length: the ``episodes`` and
   ``updates`` tables (every column but ``wall_time``) and every dataset of the final checkpoint
   (networks, optimiser, random states, the episode in progress) must be bit-identical.

Reported per trial: the env step the trainer was on when it was killed, the files being written
(``*.tmp`` left behind), the step resumed from, the steps lost (the first minus the second), and
whether the resumed run is exact. The summary gives resumed/tried, steps lost (mean, max) and
exact/tried.

The child runs kartrl's own entry point (``runpy`` of ``kartrl``, what ``python -m kartrl``
runs) after a few lines (:data:`CHILD`) that share a memory-mapped file with this script:
``Actor.step`` writes the env step it is on there, which gives the step at the kill; and, for a
window kill, the write asked for holds still once it is under way (a checkpoint or snapshot
after its first few datasets, a ``run.h5`` flush after its rows are appended, before the sync
and the rename) and says so, so that the SIGKILL from this script lands inside it however
busy the machine is. Nothing of kartrl is changed.

Usage (the figures in docs/runs.md were made so)::

    nice -n 10 python benchmarks/kill_sweep.py --kills 20 --json > kill_sweep.json
    python benchmarks/kill_sweep.py --kills 4 --steps 400      # a quick look
"""

from __future__ import annotations

import argparse
import json
import mmap
import os
import random
import re
import shlex
import shutil
import signal
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import h5py
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from kartrl.machine import describe_threads, threads_used  # noqa: E402
from kartrl.runs import RunStore  # noqa: E402

STEP_FILE = "KILL_SWEEP_STEP_FILE"
WINDOWS = ("run.h5", "snapshots", "checkpoints")
"""Where the window kills aim, in turn: a flush of the tables, a snapshot, a checkpoint."""
# the shared file: step (int64), target step (int64), window kind (1 + index in WINDOWS, 0: no
# window), datasets to write before holding, and a flag the child sets once it holds
CHILD = f"""
import mmap, os, runpy, struct, time
import kartrl.runs.atomic as atomic, kartrl.runs.checkpoint as checkpoint
import kartrl.runs.snapshot as snapshot
from kartrl.train.actor import Actor
with open(os.environ[{STEP_FILE!r}], "r+b") as f:
    shared = mmap.mmap(f.fileno(), 24)
def hold(kind):
    step, target = struct.unpack("<qq", shared[:16])
    if shared[16] == kind and step >= target:
        shared[16], shared[18] = 0, 1
        time.sleep(60)
original_step = Actor.step
def step(self, epsilon, step=0):
    shared[:8] = struct.pack("<q", step)
    return original_step(self, epsilon, step=step)
Actor.step = step
original_sync = atomic._sync
def sync(f):
    if f.filename.endswith("run.h5.tmp"):
        hold(1)
    return original_sync(f)
atomic._sync = sync
written = {{}}
for module, kind in ((snapshot, 2), (checkpoint, 3)):
    def write_array(group, name, value, _write=module.write_array, _kind=kind, **options):
        ds = _write(group, name, value, **options)
        written[group.file.filename] = written.get(group.file.filename, 0) + 1
        if written[group.file.filename] >= shared[17]:
            hold(_kind)
        return ds
    module.write_array = write_array
runpy.run_module("kartrl", run_name="__main__", alter_sys=True)
"""
RESUMED = re.compile(r"resumed from step_\d+\.h5 at step ([\d,]+)")


def child_env() -> dict[str, str]:
    env = dict(os.environ, OMP_NUM_THREADS="1")
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), env.get("PYTHONPATH")) if p)
    return env


def train_args(args, seed: int, run: Path) -> list[str]:
    return ["train", "--preset", "tiny", "--steps", str(args.steps), "--checkpoint-every",
            str(args.checkpoint_every), "--seed", str(seed), "--run-dir", str(run)]  # fmt: skip


def temporaries(run: Path) -> list[str]:
    """The ``*.tmp`` files in the run folder and its checkpoint and snapshot folders."""
    found = []
    for folder in (run, run / "checkpoints", run / "snapshots"):
        try:
            with os.scandir(folder) as entries:
                found += [f"{folder.name}/{e.name}" if folder != run else e.name
                          for e in entries if e.name.endswith(".tmp")]  # fmt: skip
        except FileNotFoundError:
            pass
    return found


def straight_run(args, seed: int, folder: Path) -> tuple[Path, float]:
    """The reference run of ``seed``; returns its folder and how long it trained (seconds from
    its run.h5 to its end)."""
    run = folder / f"straight-{seed}"
    proc = subprocess.Popen([sys.executable, "-m", "kartrl", *train_args(args, seed, run)],
                            env=child_env(), stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)  # fmt: skip
    while not (run / "run.h5").exists() and proc.poll() is None:
        time.sleep(0.01)
    began = time.monotonic()
    if proc.wait() != 0:
        sys.exit(f"the straight run of seed {seed} failed: {proc.stderr.read().decode()}")
    return run, time.monotonic() - began


def kill_once(args, seed: int, run: Path, mode: str, target: int, rng) -> dict | None:
    """Start a trainer and SIGKILL it as ``mode`` says once it reached env step ``target``:
    ``random`` (a few milliseconds later) or ``window:<where>`` (inside the first write there,
    ``<where>`` one of :data:`WINDOWS`); ``None`` when it finished first."""
    shared_file = run.parent / f"{run.name}.shared"
    kind = 0 if mode == "random" else 1 + WINDOWS.index(mode.split(":")[1])
    shared_file.write_bytes(struct.pack("<qqBBB", 0, target, kind, rng.randint(1, 6), 0) + bytes(5))
    with open(shared_file, "r+b") as f:
        shared = mmap.mmap(f.fileno(), 24)
    env = dict(child_env(), **{STEP_FILE: str(shared_file)})
    proc = subprocess.Popen([sys.executable, "-c", CHILD, *train_args(args, seed, run)], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)  # fmt: skip

    def step() -> int:
        return struct.unpack("<q", shared[:8])[0]

    if mode == "random":
        while step() < target and proc.poll() is None:
            time.sleep(0.0005)
        time.sleep(rng.uniform(0.0, 0.005))
    else:  # until the child holds inside the write
        while shared[18] == 0 and proc.poll() is None:
            time.sleep(0.001)
    finished = proc.poll() is not None
    if not finished:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    kill_step = step()
    shared.close()
    shared_file.unlink()
    if finished:
        return None
    return {"seed": seed, "mode": mode, "kill_step": kill_step, "writing": temporaries(run)}


def resume(run: Path, steps: int) -> tuple[int | None, str]:
    """``kartrl train --resume RUN``: the step it resumed from (``None``: it failed; ``steps``
    when the kill came after the final checkpoint and there was nothing left to do)."""
    done = subprocess.run([sys.executable, "-m", "kartrl", "train", "--resume", str(run)],
                          env=child_env(), capture_output=True, text=True)  # fmt: skip
    if done.returncode != 0:
        lines = (done.stderr or done.stdout).strip().splitlines()
        return None, lines[-1] if lines else f"exit code {done.returncode}"
    if "no checkpoint yet: starting again from step 0" in done.stdout:
        return 0, ""
    if "already ran all its steps: nothing to do" in done.stdout:
        return steps, ""
    found = RESUMED.search(done.stdout)
    return (int(found.group(1).replace(",", "")), "") if found else (None, "no resume line")


def tables(run: Path) -> dict:
    store = RunStore.open(run)
    return {(t, c): np.ascontiguousarray(v).tobytes()
            for t in ("episodes", "updates") for c, v in store.read_table(t).items()
            if c != "wall_time"}  # fmt: skip


def datasets(path: Path) -> dict:
    out = {}
    with h5py.File(path, "r", locking=False) as f:
        f.visititems(lambda n, o: out.__setitem__(n, o[()].tobytes())
                     if isinstance(o, h5py.Dataset) else None)  # fmt: skip
    return out


def differences(straight: Path, run: Path, steps: int) -> list[str]:
    """What differs between the two runs (empty: bit-identical)."""
    a, b = tables(straight), tables(run)
    out = [f"{t}/{c}" for t, c in a if a[(t, c)] != b.get((t, c))]
    name = f"checkpoints/step_{steps:08d}.h5"
    if not (run / name).is_file():
        return [*out, f"no {name}"]
    ca, cb = datasets(straight / name), datasets(run / name)
    out += [f"{name}:{k}" for k in ca if ca[k] != cb.get(k)]
    out += [f"left behind: {t}" for t in temporaries(run)]
    return out


def sweep(args) -> dict:
    rng = random.Random(args.seed)
    folder = Path(args.out or tempfile.mkdtemp(prefix="kill-sweep-"))
    folder.mkdir(parents=True, exist_ok=True)
    seeds = list(range(args.seeds))
    straight = {s: straight_run(args, s, folder) for s in seeds}
    trials, attempts = [], 0
    while len(trials) < args.kills and attempts < 3 * args.kills:
        attempts += 1
        i = len(trials)
        seed = seeds[i % len(seeds)]
        mode = f"window:{WINDOWS[(i // 2) % len(WINDOWS)]}" if i % 2 else "random"
        run = folder / f"kill-{i:02d}"
        shutil.rmtree(run, ignore_errors=True)
        target = rng.randrange(0, args.steps)
        trial = kill_once(args, seed, run, mode, target, rng)
        if trial is None:  # it finished before the kill: draw again
            continue
        resumed_from, error = resume(run, args.steps)
        trial.update(trial=i, target_step=target, resumed_from=resumed_from, error=error)
        if resumed_from is not None:
            trial["steps_lost"] = trial["kill_step"] - resumed_from
            trial["differences"] = differences(straight[seed][0], run, args.steps)
            trial["exact"] = not trial["differences"]
        else:
            trial.update(steps_lost=None, differences=[], exact=False)
        trials.append(trial)
        print(_row(trial), file=sys.stderr, flush=True)
    lost = [t["steps_lost"] for t in trials if t["steps_lost"] is not None]
    summary = {
        "tried": len(trials),
        "resumed": sum(t["resumed_from"] is not None for t in trials),
        "exact": sum(t["exact"] for t in trials),
        "in_a_write_window": sum(bool(t["writing"]) for t in trials),
        "steps_lost_mean": round(float(np.mean(lost)), 1) if lost else None,
        "steps_lost_max": max(lost) if lost else None,
        "straight_train_s": {s: round(d, 2) for s, (_, d) in straight.items()},
    }
    if not args.keep and not args.out:
        shutil.rmtree(folder, ignore_errors=True)
    return {
        "command": "python " + " ".join(shlex.quote(a) for a in sys.argv),
        "run": {
            "preset": "tiny",
            "steps": args.steps,
            "checkpoint_every": args.checkpoint_every,
            "seeds": seeds,
        },  # fmt: skip
        "threads": threads_used(),
        "niceness": os.nice(0),
        "summary": summary,
        "trials": trials,
    }


HEADER = (f"{'#':>2} {'seed':>4} {'mode':<18} {'kill step':>9}  {'writing':<34} "
          f"{'resumed from':>12} {'lost':>5}  exact")  # fmt: skip


def _row(t: dict) -> str:
    writing = ", ".join(t["writing"]) or "—"
    resumed = "failed" if t["resumed_from"] is None else f"{t['resumed_from']:,}"
    verdict = "yes" if t["exact"] else f"NO {t['error'] or t['differences'][:2]}"
    lost = "—" if t["steps_lost"] is None else f"{t['steps_lost']:,}"
    return (f"{t['trial']:>2} {t['seed']:>4} {t['mode']:<18} {t['kill_step']:>9,}  "
            f"{writing:<34.34} {resumed:>12} {lost:>5}  {verdict}")  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--kills", type=int, default=20, help="SIGKILLs to deliver")
    parser.add_argument("--steps", type=int, default=1000, help="env steps of each run")
    parser.add_argument("--checkpoint-every", type=int, default=100)
    parser.add_argument("--seeds", type=int, default=4, help="run seeds, used in turn")
    parser.add_argument("--seed", type=int, default=0, help="seed of the kill times")
    parser.add_argument("--out", default=None, help="keep the run folders here")
    parser.add_argument("--keep", action="store_true", help="keep the temporary folder")
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")
    args = parser.parse_args()
    print(HEADER, file=sys.stderr, flush=True)
    result = sweep(args)
    if args.json:
        print(json.dumps(result, indent=2))
        return
    s = result["summary"]
    print(HEADER)
    for trial in result["trials"]:
        print(_row(trial))
    print(f"resumed {s['resumed']}/{s['tried']}, exact {s['exact']}/{s['tried']}, "
          f"{s['in_a_write_window']} killed while a file was being written; steps lost: mean "
          f"{s['steps_lost_mean']}, max {s['steps_lost_max']}")  # fmt: skip
    print(describe_threads() + " (each trainer: --threads 1, OMP_NUM_THREADS 1)")


if __name__ == "__main__":
    main()
