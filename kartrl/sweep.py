"""Sweeps: a grid of config overrides x seeds, run as ordinary resumable training runs
(``kartrl sweep``).

A sweep is a folder ``DIR``, a track, a preset, a *grid* (an ordered mapping from config key to
a list of values; several keys make the cross product), seeds, and ``--set`` overrides common to
all runs. Each combination of grid values is an *arm*, named by its values
(``head=plain,lr=0.001``; ``base`` with no grid), and each arm x seed is one run folder::

    DIR/sweep.json                  the plan (kind "kartrl.sweep"): track, preset, grid, seeds,
                                    overrides, arms and runs in order
    DIR/<arm>/seed-<seed>/          an ordinary run folder (run.h5, checkpoints/, snapshots/)
    DIR/logs/<arm>/seed-<seed>.log  that run's ``kartrl train`` output, appended on each start

Running a sweep (:func:`run_sweep`) starts one ``python -m kartrl train`` child per run, K at a
time (a :class:`concurrent.futures.ThreadPoolExecutor` whose threads each wait on one
subprocess), with ``OMP_NUM_THREADS=1``:

* no ``run.h5`` yet: a new run, ``kartrl train --track T --preset P --seed S --run-dir RUN
  --set k=v ...`` (the common overrides, then the arm's);
* a ``run.h5`` but no checkpoint (cut off before its first one): the folder is removed and the
  run started anew;
* a checkpoint short of ``train.total_steps``: ``kartrl train --resume RUN``;
* its latest checkpoint at ``train.total_steps``: finished, skipped.

So running the same plan on the same ``DIR`` again resumes every unfinished run and skips the
finished ones. A different plan on an existing ``DIR`` raises :class:`ValueError`, except a plan
that keeps every run of the recorded one (more seeds, more values): it is accepted, said so and
recorded. Two sweeps on one ``DIR`` at once are refused (a lock file, ``DIR/sweep.lock``).

Stopping: Ctrl-C in the terminal reaches the children too (they are in the sweep's process
group), and each saves a checkpoint and exits as ``kartrl train`` does; the sweep starts no more
runs, waits for them and returns. A ``stop`` flag does the same from code and sends the running
children the SIGINT itself. A rerun resumes.

The config keys ``env.track``, ``train.seed`` and ``env.kind`` are set by ``kartrl train``'s own
options (``--track``, ``--seed``), so they cannot be grid or ``--set`` keys here.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import os
import queue
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from kartrl.config import Config, build_config
from kartrl.progress import Progress, StopFlag, should_stop
from kartrl.runs.compare import SEED_KEY, TOTAL_STEPS_KEY, config_value
from kartrl.runs.errors import RunError
from kartrl.runs.store import RunStore

__all__ = [
    "PLAN_FILE",
    "Arm",
    "PlannedRun",
    "RunOutcome",
    "SweepPlan",
    "SweepResult",
    "SweepSpec",
    "build_spec",
    "load_spec",
    "parse_grid",
    "parse_seeds",
    "plan_sweep",
    "read_plan",
    "run_state",
    "run_sweep",
]

PLAN_FILE = "sweep.json"
PLAN_KIND = "kartrl.sweep"
PLAN_VERSION = 1
LOCK_FILE = "sweep.lock"
LOG_DIR = "logs"

# Keys ``kartrl train`` sets from its own options after the --set overrides (see cli.train).
_TRAIN_OWNED = {
    "env.track": "the sweep's track (--track)",
    SEED_KEY: "the sweep's seeds (--seeds)",
    "env.kind": "kartrl train (a sweep runs the built-in simulator)",
}

# Run states (see :func:`run_state`).
NEW, EMPTY, PARTIAL, COMPLETE, UNREADABLE = "new", "empty", "partial", "complete", "unreadable"


# --- the spec -----------------------------------------------------------------------------------
@dataclass
class SweepSpec:
    """What to run: the content of ``kartrl sweep``'s options or of a TOML spec file.

    Attributes:
        track: the track of every run (``--track``).
        preset: the preset of every run (``--preset``).
        grid: config key -> values, in order; the cross product of the values makes the arms.
        seeds: seeds of every arm.
        overrides: ``key=value`` overrides common to all runs (``--set``), before the arm's.
    """

    track: str = "farm"
    preset: str = "cpu"
    grid: dict[str, list[Any]] = field(default_factory=dict)
    seeds: list[int] = field(default_factory=lambda: [0])
    overrides: list[str] = field(default_factory=list)


def parse_grid(items: Iterable[str]) -> dict[str, list[str]]:
    """``["model.head=paper,plain", "train.lr=1e-3,3e-4"]`` -> ``{key: [values]}``, in order.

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


_SPEC_KEYS = {"track", "preset", "grid", "seeds", "set"}


def load_spec(path: str | Path) -> SweepSpec:
    """Read a TOML spec file::

        track = "farm"
        preset = "cpu"
        seeds = [0, 1, 2]
        set = ["train.total_steps=200000"]      # common overrides (optional)

        [grid]
        "model.head" = ["paper", "plain", "dueling"]
        "train.lr" = [2.5e-4, 1e-4]

    Missing entries take :class:`SweepSpec`'s defaults; unknown ones raise :class:`ValueError`.
    """
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        import tomli as tomllib  # type: ignore[no-redef]

    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except OSError as exc:
        raise ValueError(f"cannot read the spec file {path}: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path}: not valid TOML: {exc}") from None
    unknown = set(data) - _SPEC_KEYS
    if unknown:
        raise ValueError(
            f"{path}: unknown entries {sorted(unknown)}; expected {sorted(_SPEC_KEYS)}"
        )
    grid = data.get("grid", {})
    if not isinstance(grid, dict) or not all(isinstance(v, list) for v in grid.values()):
        raise ValueError(f"{path}: [grid] maps each key to a list of values")
    sets = data.get("set", [])
    if not isinstance(sets, list) or not all(isinstance(s, str) for s in sets):
        raise ValueError(f'{path}: set is a list of "key=value" strings')
    spec = SweepSpec(grid={k: list(v) for k, v in grid.items()}, overrides=list(sets))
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
) -> SweepSpec:
    """The spec of ``kartrl sweep``: the spec file's (or the defaults), with the options given.

    ``track``, ``preset`` and ``seeds`` replace the file's; ``grid`` (``"k=v1,v2"`` strings or
    a mapping) adds keys to the file's grid or replaces a key's values; ``overrides`` come after
    the file's ``set``.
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
    return spec


# --- the plan -----------------------------------------------------------------------------------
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
        """The config ``kartrl train`` builds for ``run`` (its options after the overrides)."""
        sets = [*self.overrides, *run.sets, f"env.track={self.track}", f"{SEED_KEY}={run.seed}",
                "env.kind=kart"]  # fmt: skip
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


def _canonical_key(key: str) -> str:
    """``section.field`` for a config key (a bare field name that is unique is accepted)."""
    from kartrl.config import _resolve_key  # the rule apply_overrides uses for --set keys

    section, name = _resolve_key(key.strip())
    return f"{section}.{name}"


def _text(value: Any) -> str:
    """A typed config value as ``--set`` text that reads back as the same value."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if value is None:
        return "none"
    if isinstance(value, list | tuple):
        return ",".join(_text(v) for v in value)
    return str(value)


def _folder_text(key: str, value: str) -> str:
    """``field=value`` with characters that do not belong in a folder name replaced."""
    text = f"{key}={value.replace(',', '-')}"
    return re.sub(r"[^A-Za-z0-9._+=-]", "_", text)


def plan_sweep(spec: SweepSpec) -> SweepPlan:
    """Check ``spec`` and make its arms and runs.

    Keys are made canonical (``head`` -> ``model.head``) and each value is read as the config
    reads it, so ``1e-3`` and ``0.001`` are the same arm (``lr=0.001``). Every run's config is
    built once here, so a bad key, value or combination fails before anything runs.

    Raises:
        ValueError: unknown track, preset, key or value; a key ``kartrl train`` sets itself; a
            value given twice; two arms with the same folder name.
    """
    from kartrl.envs import TRACKS

    if spec.track not in TRACKS and not spec.track.endswith(".json"):
        raise ValueError(
            f"unknown track {spec.track!r}: choose one of {', '.join(TRACKS)} or a track .json"
        )
    seeds = parse_seeds(spec.seeds)
    overrides = []
    for item in spec.overrides:
        key, sep, value = item.partition("=")
        if not sep:
            raise ValueError(f"override {item!r} is not of the form key=value")
        overrides.append(f"{_canonical_key(key)}={value.strip()}")
    keys = [_canonical_key(k) for k in spec.grid]
    if len(set(keys)) != len(keys):
        raise ValueError(f"grid keys {list(spec.grid)} name the same field twice")
    for key in [*keys, *(o.partition("=")[0] for o in overrides)]:
        if key in _TRAIN_OWNED:
            raise ValueError(f"{key} cannot be swept or --set here: {_TRAIN_OWNED[key]} sets it")
    values = [list(v) for v in spec.grid.values()]
    for key, vs in zip(keys, values, strict=True):
        if not vs:
            raise ValueError(f"grid key {key} has no values")
    fields = [k.partition(".")[2] for k in keys]
    short = [f if fields.count(f) == 1 else k for f, k in zip(fields, keys, strict=True)]

    arms: list[Arm] = []
    for combo in itertools.product(*values):
        raw = [f"{k}={_text(v)}" for k, v in zip(keys, combo, strict=True)]
        cfg = build_config(spec.preset, [*overrides, *raw]).to_dict()
        texts = [_text(config_value(cfg, k)) for k in keys]
        name = ",".join(_folder_text(s, t) for s, t in zip(short, texts, strict=True)) or "base"
        arms.append(Arm(name, tuple(f"{k}={t}" for k, t in zip(keys, texts, strict=True))))
    names = [a.name for a in arms]
    clash = sorted({n for n in names if names.count(n) > 1})
    if clash:
        raise ValueError(f"grid values give the same arm twice: {', '.join(clash)}")
    grid = {k: [] for k in keys}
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


def _record_plan(folder: Path, plan: SweepPlan) -> str | None:
    """Write ``sweep.json``, or check it against the recorded plan; a note when extended."""
    new = plan.to_json()
    old = read_plan(folder)
    if old == new:
        return None
    if old is not None:
        same = {k: old.get(k) == new[k] for k in ("track", "preset", "overrides")}
        old_runs = {(r["name"], r["seed"]) for r in old.get("runs", [])}
        old_arms = {a["name"]: a["sets"] for a in old.get("arms", [])}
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
        return f"the plan lists the recorded runs in another order; {PLAN_FILE} updated"
    return f"the plan extends the recorded sweep by {added} run(s); {PLAN_FILE} updated"


@contextlib.contextmanager
def _locked(folder: Path):
    """Hold ``DIR/sweep.lock`` for the sweep (another sweep on the folder is refused)."""
    try:
        import fcntl
    except ModuleNotFoundError:  # pragma: no cover - not POSIX: no lock
        yield
        return
    with open(folder / LOCK_FILE, "w") as fh:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise ValueError(f"another sweep is running in {folder}") from None
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


# --- run folders --------------------------------------------------------------------------------
def _checkpoint_step(store: RunStore) -> int | None:
    """Step of the run's latest complete checkpoint (``checkpoints/latest``), ``None`` if none."""
    latest = store.latest_checkpoint()
    return int(latest.stem.split("_")[1]) if latest is not None else None


def run_state(path: str | Path) -> str:
    """Where a run folder stands: ``"new"`` (no ``run.h5``), ``"empty"`` (a ``run.h5`` but no
    checkpoint), ``"partial"`` (a checkpoint short of the config's ``train.total_steps``),
    ``"complete"`` (its latest checkpoint reached them) or ``"unreadable"`` (a ``run.h5`` that is
    not a kartrl run this version reads).

    The latest checkpoint, not the tables, decides: rows written after the last checkpoint are
    dropped on resume.
    """
    path = Path(path)
    if not (path / RunStore.FILE).is_file():
        return NEW
    try:
        store = RunStore.open(path)
    except RunError:
        return UNREADABLE
    step = _checkpoint_step(store)
    if step is None:
        return PARTIAL if store.checkpoints() else EMPTY
    total = int(config_value(store.config.to_dict(), TOTAL_STEPS_KEY))
    return COMPLETE if step >= total else PARTIAL


# --- running ------------------------------------------------------------------------------------
@dataclass
class RunOutcome:
    """What the sweep did with one run.

    Attributes:
        name: the run's folder below the sweep folder (``head=plain/seed-1``).
        arm: its arm's name.
        seed: its seed.
        path: its run folder.
        action: ``started`` (a new run), ``resumed``, ``skipped`` (already finished),
            ``failed`` (see ``log`` and ``note``) or ``pending`` (not started: the sweep was
            stopped first).
        complete: whether the run has reached its total steps now.
        log: the child's output (``None`` for skipped and pending runs).
        returncode: the child's exit status (``None``: no child ran).
        note: a line on anything unusual (removed and started anew, stopped, why it failed).
    """

    name: str
    arm: str
    seed: int
    path: Path
    action: str
    complete: bool
    log: Path | None = None
    returncode: int | None = None
    note: str = ""


@dataclass
class SweepResult:
    """Every run of the plan, in order, and whether the sweep was stopped."""

    folder: Path
    runs: list[RunOutcome]
    stopped: bool = False

    @property
    def failed(self) -> list[RunOutcome]:
        return [r for r in self.runs if r.action == "failed"]

    @property
    def complete(self) -> bool:
        """Whether every run has reached its total steps."""
        return all(r.complete for r in self.runs)

    def counts(self) -> dict[str, int]:
        """Runs per action, plus ``complete``."""
        out: dict[str, int] = {}
        for r in self.runs:
            out[r.action] = out.get(r.action, 0) + 1
        out["complete"] = sum(r.complete for r in self.runs)
        return out


@dataclass
class _Job:
    run: PlannedRun
    path: Path
    log: Path
    command: list[str]
    action: str  # started | resumed
    note: str = ""


def _child_env() -> dict[str, str]:
    """The children's environment: ours, ``OMP_NUM_THREADS=1``, and this kartrl first on the
    path when it is a source checkout (so ``-m kartrl`` runs the same code as the sweep)."""
    import kartrl

    env = dict(os.environ)
    env["OMP_NUM_THREADS"] = "1"
    root = Path(kartrl.__file__).resolve().parent.parent
    if root.name not in ("site-packages", "dist-packages"):
        parts = [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]
        if str(root) not in parts:
            env["PYTHONPATH"] = os.pathsep.join([str(root), *parts])
    return env


def run_sweep(
    spec: SweepSpec | SweepPlan,
    folder: str | Path,
    parallel: int = 1,
    progress: Progress | None = None,
    stop: StopFlag = None,
    python: str | None = None,
    poll: float = 0.25,
) -> SweepResult:
    """Run (or resume) the sweep ``spec`` in ``folder``, ``parallel`` runs at a time.

    See the module docstring for what happens to each run. Reports through ``progress``:
    ``message()`` for each run started, resumed, removed, finished or failed, and
    ``status(runs=, running=, done=, failed=, waiting=)`` about every ``poll`` seconds (runs in
    the plan, children running, children ended, runs failed so far, runs not started yet). All
    calls come from the calling thread.

    Ctrl-C (:class:`KeyboardInterrupt`) while it runs: no new run starts, the running children
    (which got the same SIGINT from the terminal) are waited for, and the result comes back with
    ``stopped=True``. ``stop`` (a ``threading.Event`` or a callable; it may be called from the
    worker threads) does the same and also sends each running child one SIGINT, so a ``stop``
    must not be set by a terminal Ctrl-C the children got already: a second SIGINT makes
    ``kartrl train`` quit without saving.

    Args:
        spec: the sweep (a :class:`SweepSpec` is planned with :func:`plan_sweep`).
        folder: the sweep folder, created when missing.
        parallel: runs at a time (at least 1).
        progress: where to report (default: nowhere).
        stop: asks the sweep to stop.
        python: the interpreter of the children (default: this one, ``sys.executable``).
        poll: seconds between checks of ``stop`` and status reports.

    Raises:
        ValueError: a bad spec, another sweep recorded in ``folder`` (see the module docstring),
            or another sweep running there now.
    """
    if parallel < 1:
        raise ValueError(f"parallel={parallel}: run at least one at a time")
    plan = spec if isinstance(spec, SweepPlan) else plan_sweep(spec)
    progress = progress or Progress()
    python = python or sys.executable
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    with _locked(folder):
        note = _record_plan(folder, plan)
        if note:
            progress.message(note)
        return _execute(plan, folder, parallel, progress, stop, python, poll)


def _prepare(plan: SweepPlan, folder: Path, progress: Progress, python: str):
    """Each run's outcome so far (skipped, failed, pending) and the children to run."""
    outcomes: dict[str, RunOutcome] = {}
    jobs: list[_Job] = []
    for run in plan.runs:
        path, log = folder / run.name, folder / LOG_DIR / f"{run.name}.log"
        state = run_state(path)
        outcome = RunOutcome(run.name, run.arm, run.seed, path, "pending", state == COMPLETE)
        outcomes[run.name] = outcome
        if state == COMPLETE:
            outcome.action = "skipped"
        elif state == UNREADABLE:
            outcome.action, outcome.note = "failed", f"{path / RunStore.FILE} is not a kartrl run"
            progress.message(f"{run.name}: failed: {outcome.note}")
        elif state == PARTIAL:
            command = [python, "-m", "kartrl", "train", "--resume", str(path)]
            jobs.append(_Job(run, path, log, command, "resumed"))
        else:
            why = ""
            if state == EMPTY:
                shutil.rmtree(path)
                why = "it had a run.h5 but no checkpoint: removed, started anew"
                progress.message(f"{run.name}: {why}")
            jobs.append(_Job(run, path, log, plan.new_command(run, folder, python), "started", why))
    return outcomes, jobs


# A child started this shortly before a Ctrl-C may have missed the terminal's SIGINT (it was
# spawned between the signal and the KeyboardInterrupt), or is still importing torch with
# Python's default handler, where a second SIGINT changes nothing: the sweep sends it one.
_STARTUP_GRACE = 1.0


def _execute(plan, folder, parallel, progress, stop, python, poll) -> SweepResult:
    """Run the children ``parallel`` at a time; see :func:`run_sweep`."""
    outcomes, jobs = _prepare(plan, folder, progress, python)
    skipped = sum(o.action == "skipped" for o in outcomes.values())
    progress.message(
        f"sweep {folder}: {len(plan.runs)} runs, {skipped} finished already, "
        f"{len(jobs)} to run, {parallel} at a time"
    )
    env = _child_env()
    halt = threading.Event()
    lock = threading.Lock()
    procs: dict[str, tuple[subprocess.Popen, float]] = {}  # running children, started when
    # what the workers tell the calling thread, in order: ("started" | "ended" | "error", job, x)
    events: queue.Queue[tuple[str, _Job, Any]] = queue.Queue()

    def work(job: _Job) -> int | None:
        """Run one child; its exit status, or ``None`` when it was not started."""
        if halt.is_set() or should_stop(stop):
            return None
        job.log.parent.mkdir(parents=True, exist_ok=True)
        with open(job.log, "a") as fh:
            fh.write(f"\n=== kartrl sweep {time.strftime('%Y-%m-%d %H:%M:%S')}: "
                     f"{' '.join(job.command)}\n")  # fmt: skip
            fh.flush()
            with lock:
                if halt.is_set():
                    return None
                try:
                    proc = subprocess.Popen(job.command, stdout=fh, stderr=subprocess.STDOUT,
                                            stdin=subprocess.DEVNULL, env=env)  # fmt: skip
                except OSError as exc:
                    events.put(("error", job, exc))
                    raise
                procs[job.run.name] = proc, time.monotonic()
            events.put(("started", job, None))
            try:
                rc = proc.wait()
            finally:
                with lock:
                    procs.pop(job.run.name, None)
            events.put(("ended", job, rc))
            return rc

    counts = {
        "started": 0,
        "ended": 0,
        "failed": sum(o.action == "failed" for o in outcomes.values()),
    }

    def report(kind: str, job: _Job, value: Any) -> None:
        name = job.run.name
        if kind == "started":
            counts["started"] += 1
            progress.message(f"{name}: {job.action} (log {job.log})")
        elif kind == "error":
            counts["failed"] += 1
            progress.message(f"{name}: failed to start: {value}")
        elif run_state(job.path) == COMPLETE:
            counts["ended"] += 1
            progress.message(f"{name}: finished")
        else:
            counts["ended"] += 1
            counts["failed"] += not halt.is_set()
            progress.message(f"{name}: exit status {value} before its last step (log {job.log})")

    executor = ThreadPoolExecutor(max_workers=parallel, thread_name_prefix="kartrl-sweep")
    futures = {executor.submit(work, job): job for job in jobs}
    pending, interrupted, forwarded = set(futures), False, False
    while pending or not events.empty():
        try:
            _, pending = wait(pending, timeout=poll)
            if not forwarded and should_stop(stop):
                forwarded = True
                halt.set()
                with lock:
                    for proc, _ in procs.values():
                        proc.send_signal(signal.SIGINT)
                    running = len(procs)
                progress.message(f"stop requested: waiting for {running} run(s) to save and exit")
            while not events.empty():
                report(*events.get_nowait())
            with lock:
                running = len(procs)
            waiting = 0 if halt.is_set() else len(jobs) - counts["started"]
            progress.status(runs=len(plan.runs), running=running, done=counts["ended"],
                            failed=counts["failed"], waiting=waiting)  # fmt: skip
        except KeyboardInterrupt:
            if not interrupted:
                now = time.monotonic()
                interrupted = True
                halt.set()
                with lock:  # no child starts once this is held (see work)
                    for proc, started in procs.values():
                        if started > now - _STARTUP_GRACE:
                            proc.send_signal(signal.SIGINT)
                    running = len(procs)
                with contextlib.suppress(KeyboardInterrupt):
                    progress.message(
                        f"Ctrl-C: no new runs; waiting for {running} run(s) to save and exit"
                    )
    executor.shutdown(wait=True)

    for f, job in futures.items():
        outcome = outcomes[job.run.name]
        try:
            rc = f.result()
        except OSError as exc:  # the child could not be started
            outcome.action, outcome.log, outcome.note = "failed", job.log, str(exc)
            continue
        if rc is None:
            continue  # pending
        outcome.log, outcome.returncode = job.log, rc
        outcome.complete = run_state(job.path) == COMPLETE
        notes = [job.note] if job.note else []
        if outcome.complete:
            outcome.action = job.action
        elif interrupted or forwarded:
            outcome.action = job.action
            notes.append(f"stopped before its last step (exit status {rc}); a rerun resumes it")
        else:
            outcome.action = "failed"
            notes.append(f"exit status {rc} before its last step; see {job.log}")
        outcome.note = "; ".join(notes)
    return SweepResult(folder, [outcomes[r.name] for r in plan.runs], interrupted or forwarded)
