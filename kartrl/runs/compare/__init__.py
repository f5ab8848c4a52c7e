"""Per-arm statistics over seeds, with 95 % bootstrap confidence intervals (``kartrl runs
compare``).

Arms
----
An *arm* is the set of runs whose configs differ only in the seed (``run.seed``). Runs of a
sweep (:mod:`kartrl.sweep`) take their arm's name from the sweep's ``sweep.json``
(``head=plain``); other arms are named by the config fields in which they differ from the other
arms (``model.head=plain,learner.lr=0.001``), or by track and preset when there is one arm.

What is measured per run (from its ``run.h5``)
---------------------------------------------
``steps_to_first_finish``
    Env steps at the end of the first *training* episode that finished the race (the
    ``episodes`` table's ``finished`` and ``step``). ``episodes_to_first_finish`` counts that
    episode (1-based).
``auc``
    Area under the greedy-evaluation curve: the finish rate of the loop's own evaluations
    (``run.eval_episodes`` greedy races at every checkpoint, selected as
    :func:`kartrl.train.validation.is_loop_row` selects them; ``kartrl eval`` rows in the same table
    are left out) against env steps, integrated with the trapezoid rule from a finish rate of 0
    at step 0 (the untrained network is taken to finish no race) to the last evaluation, and
    divided by the run's budget ``run.total_steps``. It lies in [0, 1]: 1 is every race
    finished from the first step on. A run whose evaluations stop before its budget (it is not
    complete) is integrated only as far as they go.
``landmark_auc``
    The same area for the evaluations' mean landmarks reached per race (``landmarks_mean``),
    over the budget, in landmarks: the landmarks an average greedy race reached over the run. It
    tells arms apart before any of their races is finished (a hard track at a short budget).
    ``None`` where the evaluations recorded no landmarks (an adapter without them).
``final_finish_rate`` and ``final_race_time``
    Those of the loop's evaluation at the run's last evaluated step. The race time is the mean
    over that evaluation's finished races; with none finished it has no value (``None``), never 0.

A run that never finished a training race
-----------------------------------------
It is *censored*, never counted as zero: its steps (and episodes) to the first finish are only
known to be more than what it trained, so the value used is its budget: the env steps it
covered (``run.total_steps`` for a complete run) and the episodes it ran. The per-arm mean and
interval over such values are lower bounds, shown with ``≥`` in the table and counted in
``*_censored`` in the rows, and every arm reports ``reached`` (runs that finished a race) out of
``n``. The race time of an arm is the mean over the runs whose final evaluation finished a race
(``final_race_time_n`` of them), and has no value when there are none.
A run counts as complete when its newest checkpoint (:meth:`kartrl.runs.RunStore.progress`)
reached its budget, as ``kartrl train --resume`` counts it.

A common budget
---------------
``compare_runs(..., budget=N)`` (``kartrl runs compare --steps N``) reads every run as if N
had been its ``run.total_steps``: what a longer run recorded after step N is left out, and runs
that differ only in their length form one arm.

Intervals
---------
The mean of each metric over an arm's runs, with a percentile bootstrap confidence interval
(:func:`scipy.stats.bootstrap`, 10 000 resamples, a fixed generator seed so the numbers repeat).
With a handful of seeds the percentile interval is narrow and lies within the observed values:
read it as "what these seeds show", not as a guarantee. One run gives a mean and no interval
(``None``); equal values give the interval ``[v, v]``.

Modules: :mod:`~kartrl.runs.compare.stats` (the bootstrap), :mod:`~kartrl.runs.compare.metrics`
(per run), :mod:`~kartrl.runs.compare.find` (which folders), :mod:`~kartrl.runs.compare.arms`
(grouping, names, curves) and :mod:`~kartrl.runs.compare.comparison` (rows, CSV, the table).
"""

from kartrl.runs.compare.arms import ArmStats, Curve, group_arms
from kartrl.runs.compare.comparison import (
    Comparison,
    compare_runs,
    markdown,
    markdown_table,
)
from kartrl.runs.compare.find import find_compare_runs
from kartrl.runs.compare.metrics import CENSORED, METRICS, SEED_KEY, RunMetrics, run_metrics
from kartrl.runs.compare.stats import CONFIDENCE, N_RESAMPLES, Estimate, bootstrap_ci, estimate

__all__ = [
    "CENSORED",
    "CONFIDENCE",
    "METRICS",
    "N_RESAMPLES",
    "SEED_KEY",
    "ArmStats",
    "Comparison",
    "Curve",
    "Estimate",
    "RunMetrics",
    "bootstrap_ci",
    "compare_runs",
    "estimate",
    "find_compare_runs",
    "group_arms",
    "markdown",
    "markdown_table",
    "run_metrics",
]
