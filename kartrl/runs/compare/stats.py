"""The mean of a metric over an arm's runs, with its percentile bootstrap interval."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.stats import bootstrap

__all__ = ["CONFIDENCE", "N_RESAMPLES", "Estimate", "bootstrap_ci", "estimate"]

CONFIDENCE = 0.95
"""The intervals' confidence level."""
N_RESAMPLES = 10_000
"""Bootstrap resamples per interval."""


def bootstrap_ci(
    values: Sequence[float],
    confidence: float = CONFIDENCE,
    n_resamples: int = N_RESAMPLES,
    seed: int = 0,
) -> tuple[float, float] | None:
    """Percentile bootstrap confidence interval of the mean of ``values``.

    :func:`scipy.stats.bootstrap` with ``method="percentile"`` and a generator seeded with
    ``seed``, so the numbers repeat. Fewer than two values: ``None`` (no interval); all values
    equal: ``(v, v)``.
    """
    x = np.asarray(values, np.float64)
    if x.size < 2:
        return None
    if np.all(x == x[0]):
        return float(x[0]), float(x[0])
    result = bootstrap(
        (x,),
        np.mean,
        confidence_level=confidence,
        n_resamples=n_resamples,
        method="percentile",
        rng=np.random.default_rng(seed),
    )
    low, high = result.confidence_interval
    return float(low), float(high)


@dataclass(frozen=True)
class Estimate:
    """The mean of one metric over an arm's runs and its bootstrap interval.

    Attributes:
        mean: mean over the ``n`` values (``None`` when ``n`` is 0).
        low: lower end of the confidence interval (``None`` when ``n`` < 2).
        high: upper end of the confidence interval (``None`` when ``n`` < 2).
        n: values the mean is over.
        censored: how many of them are censored lower bounds (a run that never finished a
            race); when above 0 the mean and interval are lower bounds too.
    """

    mean: float | None
    low: float | None
    high: float | None
    n: int
    censored: int = 0


def estimate(
    values: Sequence[float],
    censored: int = 0,
    confidence: float = CONFIDENCE,
    n_resamples: int = N_RESAMPLES,
    seed: int = 0,
) -> Estimate:
    """:class:`Estimate` of ``values`` (``censored`` of which are lower bounds)."""
    x = [float(v) for v in values]
    if not x:
        return Estimate(None, None, None, 0, censored)
    ci = bootstrap_ci(x, confidence, n_resamples, seed)
    low, high = ci if ci is not None else (None, None)
    return Estimate(float(np.mean(x)), low, high, len(x), censored)
