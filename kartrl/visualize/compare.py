"""Learning curves of arms across seeds (``kartrl runs compare --plot``).

:func:`plot_comparison` draws, against env steps, one line per arm of a
:class:`kartrl.runs.compare.Comparison`:

1. the greedy-evaluation finish rate of the loop's own evaluations: the mean over the arm's
   seeds (line and dots) and its bootstrap confidence interval (band, where at least two seeds
   were evaluated at that step);
2. the mean race time of those evaluations, over the seeds whose evaluation finished a race at
   that step (a step where none did has no point: a race time over no finished race is no
   value), with its band likewise;
3. the mean landmarks those evaluations' races reached, with its band: progress that shows
   before any race is finished (left out when no run recorded landmarks).

The legend gives each arm's number of seeds and how many of them finished a training race.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from kartrl.errors import KartrlError
from kartrl.runs.compare import Comparison

__all__ = ["plot_comparison"]


def plot_comparison(comparison: Comparison, path: str | Path) -> Path:
    """Draw the arms' evaluation curves (see the module docstring) into the PNG ``path``.

    Raises:
        KartrlError: no run of any arm has a greedy evaluation (``run.eval_episodes=0``).
    """
    if not any(len(r.eval_steps) for r in comparison.runs):
        raise KartrlError("no run has greedy evaluations (run.eval_episodes > 0): no curves")
    marks = any(np.isfinite(r.eval_landmarks).any() for r in comparison.runs)
    fig = Figure(figsize=(10, 10 if marks else 7), layout="constrained")
    axes = fig.subplots(3 if marks else 2, 1, sharex=True, squeeze=True)
    ax_rate, ax_time = axes[:2]
    panels = [(ax_rate, "finish_rate", 100.0), (ax_time, "race_time", 1.0)]
    if marks:
        panels.append((axes[2], "landmarks", 1.0))
    pct = f"{100 * comparison.confidence:g} %"
    for i, arm in enumerate(comparison.arms):
        color = f"C{i % 10}"
        seeds = f"{arm.n} seed{'s' if arm.n != 1 else ''}"
        label = f"{arm.name} ({seeds}, {arm.reached}/{arm.n} finished a training race)"
        for ax, what, scale in panels:
            curve = arm.curve(what, confidence=comparison.confidence)
            ok = np.isfinite(curve.mean)
            if not ok.any():
                continue
            ax.plot(curve.steps[ok], scale * curve.mean[ok], color=color, lw=2, marker="o",
                    ms=3, label=label)  # fmt: skip
            band = np.isfinite(curve.low)
            if band.any():
                ax.fill_between(curve.steps, scale * curve.low, scale * curve.high, where=band,
                                color=color, alpha=0.2, lw=0)  # fmt: skip
    ax_rate.set_title(f"Greedy evaluation: finish rate, mean over seeds with its {pct} band")
    ax_rate.set_ylabel("races finished (%)")
    ax_rate.set_ylim(-3, 103)
    ax_rate.legend(loc="upper left", fontsize=8)
    ax_time.set_title(
        f"Greedy evaluation: mean race time over the seeds that finished, with its {pct} band"
    )
    ax_time.set_ylabel("race time (s)")
    if marks:
        axes[2].set_title(f"Greedy evaluation: landmarks reached per race, with its {pct} band")
        axes[2].set_ylabel("landmarks")
    axes[-1].set_xlabel("env steps")
    for ax in axes:
        ax.grid(alpha=0.3)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    return path
