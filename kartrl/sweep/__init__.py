"""Sweeps: arms of config overrides x seeds, run as ordinary resumable training runs
(``kartrl sweep``; ``docs/sweeps.md``).

A sweep is a folder ``DIR``, a track, a preset, a *grid* (an ordered mapping from config key to
a list of values; several keys make the cross product), optionally *listed arms* (each a few
fields of its own, ``--arm``: one change at a time beside a control), seeds, and ``--set``
overrides common to all runs. Each listed arm (or the control alone) with each combination of
grid values is an *arm*, named by its values (``head=plain,lr=0.001``; ``base`` with no fields
of its own), and each arm x seed is one run folder ``DIR/<arm>/seed-<seed>``.

* :mod:`~kartrl.sweep.spec`: what to run, as given (options or a TOML file);
* :mod:`~kartrl.sweep.plan`: the checked plan: canonical keys and values, arms, runs, commands;
* :mod:`~kartrl.sweep.folder`: the folder on disk: ``sweep.json``, ``sweep.lock``, where each
  run stands;
* :mod:`~kartrl.sweep.runner`: the ``kartrl train`` children, K at a time.

Running the same plan on the same ``DIR`` again resumes every unfinished run and skips the
finished ones. A different plan on an existing ``DIR`` raises :class:`ValueError`, except a plan
that keeps every run of the recorded one (more seeds, more values): it is accepted, said so and
recorded. Two sweeps on one ``DIR`` at once are refused (``DIR/sweep.lock``), and so is a second
trainer on one run (each child holds its run's ``writer.lock``).

The config keys ``env.track``, ``run.seed`` and ``env.kind`` are set by ``kartrl train``'s own
options (``--track``, ``--seed``), so they cannot be grid or ``--set`` keys here.
"""

from kartrl.sweep.folder import (
    LOG_DIR,
    PLAN_FILE,
    RunStatus,
    SweepLock,
    inspect_run,
    read_plan,
    record_plan,
    run_state,
)
from kartrl.sweep.plan import Arm, PlannedRun, SweepPlan, canonical_key, plan_sweep
from kartrl.sweep.runner import RunOutcome, SweepResult, run_sweep
from kartrl.sweep.spec import (
    CONTROL,
    SweepSpec,
    build_spec,
    load_spec,
    parse_arm,
    parse_grid,
    parse_seeds,
    spec_of_plan,
)

__all__ = [
    "CONTROL",
    "LOG_DIR",
    "PLAN_FILE",
    "Arm",
    "PlannedRun",
    "RunOutcome",
    "RunStatus",
    "SweepLock",
    "SweepPlan",
    "SweepResult",
    "SweepSpec",
    "build_spec",
    "canonical_key",
    "inspect_run",
    "load_spec",
    "parse_arm",
    "parse_grid",
    "parse_seeds",
    "plan_sweep",
    "read_plan",
    "record_plan",
    "run_state",
    "run_sweep",
    "spec_of_plan",
]
