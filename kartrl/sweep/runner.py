"""Running a sweep: one ``python -m kartrl train`` child per unfinished run, K at a time.

The calling thread starts the children, polls them and reports; nothing else runs in
parallel with it. Each child gets ``OMP_NUM_THREADS=1``, its output goes to its log, and what it
does follows from where its folder stands (:func:`kartrl.sweep.folder.inspect_run`):

* ``new``: ``kartrl train --track T --preset P --seed S --run-dir RUN --set k=v ...`` (the
  common overrides, then the arm's);
* ``empty`` or ``partial``: ``kartrl train --resume RUN`` (a run without a checkpoint starts
  again from step 0);
* ``complete``: skipped; ``unreadable``: failed, without a child.

Stopping. A Ctrl-C in the terminal reaches the children as well as the sweep (they share its
process group), and each saves a checkpoint and exits as ``kartrl train`` does. The sweep sends
them nothing: it starts no more runs, waits for those running and returns. (In the main thread
it holds SIGINT for that time with a handler that only notes it, so that a Ctrl-C cannot cut a
child's start in two; a child that was being started as the Ctrl-C came, and so may have missed
it, is killed at once, before it has done anything, and its run counts as not started.) A
``stop`` flag does the same from code and sends the running children one SIGINT itself.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import kartrl
from kartrl.machine import available_memory, bytes_text
from kartrl.progress import Progress, StopFlag, should_stop
from kartrl.replay.buffer import replay_bytes
from kartrl.runs.errors import RunError
from kartrl.runs.store import RunStore
from kartrl.sweep.folder import (
    COMPLETE,
    EMPTY,
    NEW,
    UNREADABLE,
    SweepLock,
    inspect_run,
    log_path,
    record_plan,
)
from kartrl.sweep.plan import PlannedRun, SweepPlan, plan_sweep
from kartrl.sweep.spec import SweepSpec

__all__ = ["RunOutcome", "SweepResult", "run_sweep"]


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
        steps: env steps of its newest checkpoint now.
        total_steps: its budget (``run.total_steps``).
        log: the child's output (``None`` for skipped and pending runs).
        returncode: the child's exit status (``None``: no child ran).
        note: a line on anything unusual (started again from step 0, stopped, why it failed).
    """

    name: str
    arm: str
    seed: int
    path: Path
    action: str
    complete: bool
    steps: int = 0
    total_steps: int = 0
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
    ``message()`` for each run started, resumed, finished or failed, and
    ``status(runs=, running=, done=, failed=, waiting=)`` about every ``poll`` seconds (runs in
    the plan, children running, children ended, runs failed so far, runs not started yet).

    A Ctrl-C (or a :class:`KeyboardInterrupt` from ``progress``) while it runs: no new run
    starts, the running children (which got the terminal's SIGINT) are waited for, and the
    result comes back with ``stopped=True``. ``stop`` (a ``threading.Event`` or a callable) does
    the same and also sends each running child one SIGINT, so it must not be set by a terminal
    Ctrl-C the children got already: a second SIGINT makes ``kartrl train`` quit unsaved. Only
    the main thread sees a Ctrl-C: called from another thread, pass ``stop``.

    Args:
        spec: the sweep (a :class:`SweepSpec` is planned with :func:`plan_sweep`).
        folder: the sweep folder, created when missing.
        parallel: runs at a time (at least 1).
        progress: where to report (default: nowhere).
        stop: asks the sweep to stop.
        python: the interpreter of the children (default: this one, ``sys.executable``).
        poll: seconds between checks of the children, of ``stop`` and status reports.

    Raises:
        ValueError: a bad spec, another sweep recorded in ``folder`` (only one that extends it
            is accepted, and said so), another sweep running there now, or replays that do not
            fit in the memory available ``parallel`` at a time (nothing starts).
    """
    if parallel < 1:
        raise ValueError(f"parallel={parallel}: run at least one at a time")
    plan = spec if isinstance(spec, SweepPlan) else plan_sweep(spec)
    progress = progress or Progress()
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    with SweepLock(folder):
        note = record_plan(folder, plan)
        if note:
            progress.message(note)
        sweep = _Sweep(plan, folder, parallel, progress, stop, python or sys.executable, poll)
        sweep.check_memory()
        return sweep.run()


def child_env() -> dict[str, str]:
    """The children's environment: ours, ``OMP_NUM_THREADS=1``, and this kartrl first on the
    path when it is a source checkout (so ``-m kartrl`` runs the same code as the sweep)."""
    env = dict(os.environ)
    env["OMP_NUM_THREADS"] = "1"
    root = Path(kartrl.__file__).resolve().parent.parent
    if root.name not in ("site-packages", "dist-packages"):
        parts = [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]
        if str(root) not in parts:
            env["PYTHONPATH"] = os.pathsep.join([str(root), *parts])
    return env


@dataclass
class _Job:
    run: PlannedRun
    outcome: RunOutcome
    command: list[str]
    action: str  # started | resumed
    note: str = ""


@dataclass
class _Child:
    job: _Job
    proc: subprocess.Popen
    log: IO[str]


def _last_line(path: Path) -> str:
    """The last non-empty line of a log (``""`` when there is none)."""
    try:
        with open(path, "rb") as fh:
            fh.seek(max(0, os.path.getsize(path) - 4096))
            lines = fh.read().decode(errors="replace").splitlines()
    except OSError:
        return ""
    return next((ln.strip() for ln in reversed(lines) if ln.strip()), "")


class _Sweep:
    """One pass over the plan; see :func:`run_sweep`."""

    def __init__(self, plan, folder, parallel, progress, stop, python, poll):
        self.plan, self.folder, self.parallel = plan, folder, parallel
        self.progress, self.stop, self.poll = progress, stop, poll
        self.env = child_env()
        self.outcomes: list[RunOutcome] = []
        self.queue: deque[_Job] = deque()
        self.running: dict[str, _Child] = {}
        self.ended = 0
        self.sigints = 0  # Ctrl-Cs noted (by the handler, or as KeyboardInterrupt)
        self.said = 0  # Ctrl-Cs acted on: the first stops new runs
        self.forwarded = False  # the stop flag was acted on: the children were sent SIGINT
        for run in plan.runs:
            self._prepare(run, python)

    @property
    def interrupted(self) -> bool:
        return self.said > 0

    @property
    def halted(self) -> bool:
        return self.interrupted or self.forwarded

    def _prepare(self, run: PlannedRun, python: str) -> None:
        path = self.folder / run.name
        status = inspect_run(path)
        total = status.total_steps or self.plan.config(run).run.total_steps
        outcome = RunOutcome(run.name, run.arm, run.seed, path, "pending",
                             status.state == COMPLETE, status.steps, total)  # fmt: skip
        self.outcomes.append(outcome)
        if status.state == COMPLETE:
            outcome.action = "skipped"
        elif status.state == UNREADABLE:
            outcome.action, outcome.note = "failed", f"{path / RunStore.FILE} is not a kartrl run"
            self.progress.message(f"{run.name}: failed: {outcome.note}")
        elif status.state == NEW:
            command = self.plan.new_command(run, self.folder, python)
            self.queue.append(_Job(run, outcome, command, "started"))
        else:
            note = "it had no checkpoint yet: it starts again from step 0" if (
                status.state == EMPTY) else ""  # fmt: skip
            command = [python, "-m", "kartrl", "train", "--resume", str(path)]
            self.queue.append(_Job(run, outcome, command, "resumed", note))

    def check_memory(self) -> None:
        """The replays of the runs that will train at once (the ``parallel`` largest of those
        to run) must fit together in the memory the machine has available; each child checks
        only its own, and all of them start at the same time. A run to resume counts with its
        recorded config, a new one with the plan's."""
        available = available_memory()
        if available is None or not self.queue:
            return
        needs = []
        for job in self.queue:
            try:
                cfg = (self.plan.config(job.run) if job.action == "started"
                       else RunStore.open(job.outcome.path).config)  # fmt: skip
            except RunError:
                continue  # its child says what is wrong with it
            needs.append(replay_bytes(cfg.replay, cfg.obs_shape, cfg.model.lstm_hidden))
        at_once = sorted(needs, reverse=True)[: self.parallel]
        if sum(at_once) > available:
            raise ValueError(
                f"{len(at_once)} run(s) at a time need {bytes_text(sum(at_once))} of replay and "
                f"this machine has {bytes_text(available)} available: run fewer at a time "
                "(--parallel N) or give a smaller replay (--set replay.capacity=N)"
            )

    # --- the loop -----------------------------------------------------------------------
    def run(self) -> SweepResult:
        skipped = sum(o.action == "skipped" for o in self.outcomes)
        self.progress.message(
            f"sweep {self.folder}: {len(self.outcomes)} runs, {skipped} finished already, "
            f"{len(self.queue)} to run, {self.parallel} at a time"
        )
        main = threading.current_thread() is threading.main_thread()
        previous = signal.getsignal(signal.SIGINT)
        if main:
            signal.signal(signal.SIGINT, self._on_sigint)
        try:
            while self.running or (self.queue and not self.halted):
                try:
                    self._tick()
                except KeyboardInterrupt:  # from a progress receiver, or no handler here
                    self.sigints += 1
        finally:
            if main:
                signal.signal(signal.SIGINT, previous or signal.default_int_handler)
            for child in self.running.values():  # only after an unexpected error
                child.log.close()
        for outcome in self.outcomes:
            status = inspect_run(outcome.path)
            outcome.complete, outcome.steps = status.state == COMPLETE, status.steps
        return SweepResult(self.folder, self.outcomes, self.halted)

    def _on_sigint(self, signum: int, frame: Any) -> None:
        """Note a Ctrl-C; the children got it from the terminal (nothing is sent on)."""
        self.sigints += 1

    def _tick(self) -> None:
        self._check_stops()
        while self.queue and len(self.running) < self.parallel and not self.halted:
            self._start(self.queue.popleft())
            self._check_stops()
        time.sleep(self.poll)
        self._reap()
        self._check_stops()
        failed = sum(o.action == "failed" for o in self.outcomes)
        self.progress.status(runs=len(self.outcomes), running=len(self.running),
                             done=self.ended, failed=failed,
                             waiting=0 if self.halted else len(self.queue))  # fmt: skip

    def _check_stops(self) -> None:
        if self.sigints and self.said == 0:
            self.said = 1
            self.progress.message(f"Ctrl-C: no new runs; waiting for {len(self.running)} "
                                  "run(s) to save and exit")  # fmt: skip
        elif self.sigints > 1 and self.said == 1:
            self.said = 2
            self.progress.message("Ctrl-C again: the runs stop at once, without saving")
        if not self.halted and should_stop(self.stop):
            self.forwarded = True
            for child in self.running.values():
                child.proc.send_signal(signal.SIGINT)
            self.progress.message(f"stop requested: waiting for {len(self.running)} run(s) to "
                                  "save and exit")  # fmt: skip

    def _start(self, job: _Job) -> None:
        outcome = job.outcome
        log = log_path(self.folder, job.run)
        log.parent.mkdir(parents=True, exist_ok=True)
        fh = open(log, "a")  # noqa: SIM115 - open while the child runs
        fh.write(f"\n=== kartrl sweep {time.strftime('%Y-%m-%d %H:%M:%S')}: "
                 f"{' '.join(job.command)}\n")  # fmt: skip
        fh.flush()
        try:
            proc = subprocess.Popen(job.command, stdout=fh, stderr=subprocess.STDOUT,
                                    stdin=subprocess.DEVNULL, env=self.env)  # fmt: skip
        except OSError as exc:
            fh.close()
            outcome.action, outcome.log, outcome.note = "failed", log, f"cannot start: {exc}"
            self.progress.message(f"{job.run.name}: failed to start: {exc}")
            return
        if self._sigint_came():  # it may have been forked after the Ctrl-C: it may not know
            proc.kill()
            proc.wait()
            fh.write("=== stopped by the sweep's Ctrl-C as it started\n")
            fh.close()
            return  # pending
        self.running[job.run.name] = _Child(job, proc, fh)
        outcome.log = log
        note = f" ({job.note})" if job.note else ""
        self.progress.message(f"{job.run.name}: {job.action}{note} (log {log})")

    def _sigint_came(self) -> bool:
        # a call: a SIGINT that came during Popen has had its handler run by now
        return self.sigints > 0

    def _reap(self) -> None:
        for name, child in list(self.running.items()):
            rc = child.proc.poll()
            if rc is None:
                continue
            child.log.close()
            del self.running[name]
            self.ended += 1
            self._ended(child.job, rc)

    def _ended(self, job: _Job, rc: int) -> None:
        outcome, name = job.outcome, job.run.name
        status = inspect_run(outcome.path)
        outcome.returncode, outcome.action = rc, job.action
        outcome.complete, outcome.steps = status.state == COMPLETE, status.steps
        notes = [job.note] if job.note else []
        if outcome.complete:
            line = f"finished ({status.steps:,} steps)"
        elif self.halted or rc == 0:  # kartrl train exits 0 when a SIGINT stopped it: it saved
            notes.append(f"stopped at {status.steps:,} steps (exit status {rc}); a rerun "
                         "resumes it")  # fmt: skip
            line = notes[-1]
        else:
            outcome.action = "failed"
            why = _last_line(outcome.log) if outcome.log else ""
            notes.append(f"exit status {rc} before its last step" + (f": {why}" if why else ""))
            line = f"failed: {notes[-1]} (log {outcome.log})"
        outcome.note = "; ".join(notes)
        self.progress.message(f"{name}: {line}")
