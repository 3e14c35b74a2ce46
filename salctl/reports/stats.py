"""Aggregates over tasks with uncertainty: the IQM and stratified-bootstrap intervals.

The same estimators as rliable (Agarwal et al. 2021, ``rliable/library.py`` and
``rliable/metrics.py``): the IQM is the 25% trimmed mean of every (run, task) score pooled, as
``scipy.stats.trim_mean(scores, 0.25, axis=None)``; the interval is the percentile interval of
the statistic over bootstrap replicates that resample runs with replacement within each task
(stratified by task, tasks kept fixed). rliable itself is only a test dependency: rliable 1.2.0
fails to import with pandas 3 (its dependency arch 7.2 breaks on it; docs/protocol.md,
"Aggregates over tasks"). ``tests/test_reports.py`` compares these functions with it when it is
installed.

Scores come either as a ``(runs, tasks)`` matrix, rliable's layout, or as one 1-D array of run
scores per task, for tasks that were run a different number of times.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ["Interval", "iqm", "mean", "stratified_bootstrap"]

DEFAULT_REPS = 2000
"""Bootstrap replicates: enough for a stable 95% percentile interval on a few seeds x tasks."""


@dataclass(frozen=True)
class Interval:
    """A point estimate with its bootstrap interval (same units as the scores)."""

    point: float
    low: float
    high: float


def _columns(scores: np.ndarray | Sequence[Sequence[float]]) -> list[np.ndarray]:
    """Per-task 1-D arrays of run scores, from a (runs, tasks) matrix or a ragged list."""
    if isinstance(scores, np.ndarray):
        if scores.ndim != 2:
            raise ValueError(f"scores must be a (runs, tasks) matrix, got shape {scores.shape}")
        cols = [scores[:, j].astype(float) for j in range(scores.shape[1])]
    else:
        cols = [np.asarray(c, dtype=float).ravel() for c in scores]
    cols = [c for c in cols if c.size]
    if not cols:
        raise ValueError("no scores")
    return cols


def iqm(values: np.ndarray, axis: int = -1) -> np.ndarray:
    """Interquartile mean along ``axis``: the mean of the middle half after sorting, dropping
    ``int(0.25 * n)`` values at each end (scipy's ``trim_mean`` with 0.25)."""
    values = np.sort(np.asarray(values, dtype=float), axis=axis)
    n = values.shape[axis]
    cut = int(0.25 * n)
    return np.take(values, np.arange(cut, n - cut), axis=axis).mean(axis=axis)


def mean(values: np.ndarray, axis: int = -1) -> np.ndarray:
    """Plain mean along ``axis`` (the statistic of the success curves' ``ci`` band)."""
    return np.asarray(values, dtype=float).mean(axis=axis)


Statistic = Callable[..., np.ndarray]


def stratified_bootstrap(
    scores: np.ndarray | Sequence[Sequence[float]],
    statistic: Statistic = iqm,
    *,
    reps: int = DEFAULT_REPS,
    confidence: float = 0.95,
    seed: int = 0,
) -> Interval:
    """``statistic`` of the pooled scores and its stratified-bootstrap percentile interval.

    ``scores``: a ``(runs, tasks)`` matrix or one sequence of run scores per task. Each replicate
    draws, for every task independently, as many runs as it has with replacement; ``statistic``
    maps a ``(reps, pooled)`` array to ``(reps,)`` along the last axis (`iqm`, `mean`). The
    interval is the ``(1 - confidence) / 2`` and ``(1 + confidence) / 2`` percentiles of the
    replicates. Reproducible: the generator is ``numpy.random.default_rng(seed)``.
    """
    cols = _columns(scores)
    rng = np.random.default_rng(seed)
    pooled = np.concatenate(cols)
    point = float(statistic(pooled[None, :])[0])
    # (reps, n_task) resamples per task, side by side: one row per replicate.
    resampled = np.concatenate(
        [c[rng.integers(0, c.size, size=(reps, c.size))] for c in cols], axis=1
    )
    boot = statistic(resampled)
    tail = (1.0 - confidence) / 2.0 * 100.0
    low, high = np.percentile(boot, [tail, 100.0 - tail])
    return Interval(point=point, low=float(low), high=float(high))
