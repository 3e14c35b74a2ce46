"""Two procedures compared over few seeds: an exact permutation test and an exact bootstrap.

A study compares a treated procedure's seeds with a baseline's (unpaired: seed s of one is not
seed s of the other). With 3 seeds each, a percentile bootstrap interval read as "differs when
it excludes 0" is wrong about one time in five when there is no effect at all (measured in
tests/test_exact.py). The verdict here rests on the exact permutation test instead:

- `permutation_p`: the two-sided p-value of the difference of means, over every split of the
  pooled scores into groups of the two sizes (3 against 3: 20 splits; 5 against 5: 252). Under
  no effect (the seeds' scores exchangeable) the chance of p <= alpha is at most alpha.
- `smallest_p`: the least p a split can give (2 / C(2n, n) for n against n): 0.10 for 3
  against 3, so no result of 3 against 3 seeds can be significant at 0.05, and the verdict says
  so (`verdict`) rather than implying one from an interval.
- `bootstrap_interval`: the percentile interval of the difference of means, with every
  resample enumerated (each side's multisets with their multinomial weights) when there are few
  seeds, else a seeded Monte Carlo draw. It describes the spread; it does not decide.
"""

from __future__ import annotations

import itertools
import math
from collections import Counter
from dataclasses import dataclass

import numpy as np

ALPHA = 0.05
"""The test's level: "differs" means p <= ALPHA."""
EXACT_LIMIT = 2_000_000
"""Enumerate resamples (bootstrap) or splits (permutation) when there are at most this many."""
MC_REPS = 20_000
"""Monte Carlo resamples or splits beyond `EXACT_LIMIT`."""


def _multisets(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Every bootstrap resample of ``values`` as (its mean, its probability): the multisets of
    size n drawn with replacement, each with its multinomial weight n! / prod(k_i!) / n^n."""
    n = values.size
    means, weights = [], []
    log_total = n * math.log(n)
    for combo in itertools.combinations_with_replacement(range(n), n):
        counts = Counter(combo).values()
        log_w = math.lgamma(n + 1) - sum(math.lgamma(k + 1) for k in counts) - log_total
        means.append(values[list(combo)].mean())
        weights.append(math.exp(log_w))
    return np.asarray(means), np.asarray(weights)


def _n_multisets(n: int) -> int:
    return math.comb(2 * n - 1, n)


def bootstrap_interval(t, c, level: float = 0.95, seed: int = 0) -> tuple[float, float, bool]:
    """The percentile bootstrap interval of mean(t) - mean(c), each side resampled with
    replacement apart; and whether it is exact (every resample enumerated, weighted)."""
    t, c = np.asarray(t, float), np.asarray(c, float)
    lo_q, hi_q = (1 - level) / 2, 1 - (1 - level) / 2
    if _n_multisets(t.size) * _n_multisets(c.size) <= EXACT_LIMIT:
        mt, wt = _multisets(t)
        mc, wc = _multisets(c)
        diff = (mt[:, None] - mc[None, :]).ravel()
        w = (wt[:, None] * wc[None, :]).ravel()
        order = np.argsort(diff, kind="stable")
        diff, cum = diff[order], np.cumsum(w[order])
        cum /= cum[-1]
        low = diff[min(np.searchsorted(cum, lo_q, side="left"), diff.size - 1)]
        high = diff[min(np.searchsorted(cum, hi_q, side="left"), diff.size - 1)]
        return float(low), float(high), True
    rng = np.random.default_rng(seed)
    bt = t[rng.integers(0, t.size, size=(MC_REPS, t.size))].mean(axis=1)
    bc = c[rng.integers(0, c.size, size=(MC_REPS, c.size))].mean(axis=1)
    low, high = np.quantile(bt - bc, [lo_q, hi_q])
    return float(low), float(high), False


def permutation_p(t, c, seed: int = 0) -> tuple[float, bool]:
    """The two-sided p-value of mean(t) - mean(c) under relabelling: the share of splits of the
    pooled scores into groups of ``len(t)`` and ``len(c)`` whose absolute difference of means is
    at least the observed one (the observed split counts); and whether every split was counted
    (else a seeded Monte Carlo estimate, which counts the observed split once more)."""
    t, c = np.asarray(t, float), np.asarray(c, float)
    pooled = np.concatenate([t, c])
    n, total = t.size, pooled.size
    observed = abs(t.mean() - c.mean())
    tol = 1e-12 * max(1.0, float(np.abs(pooled).max()))
    s = pooled.sum()
    if math.comb(total, n) <= EXACT_LIMIT:
        hits = count = 0
        for idx in itertools.combinations(range(total), n):
            a = pooled[list(idx)].sum()
            d = abs(a / n - (s - a) / (total - n))
            hits += d >= observed - tol
            count += 1
        return float(hits / count), True
    rng = np.random.default_rng(seed)
    hits = 0
    for _ in range(MC_REPS):
        perm = rng.permutation(pooled)
        hits += abs(perm[:n].mean() - perm[n:].mean()) >= observed - tol
    return float((hits + 1) / (MC_REPS + 1)), False


def smallest_p(n: int, m: int) -> float:
    """The least two-sided p-value `permutation_p` can give for ``n`` against ``m`` scores:
    1 / C(n + m, n) for the most extreme split alone, 2 / C(n + m, n) when n == m (its mirror,
    the sides swapped, is as extreme): 0.10 for 3 against 3, 0.0079 for 5 against 5."""
    return min(1.0, (2 if n == m else 1) / math.comb(n + m, n))


def percentile_rule(t, c, rng: np.random.Generator, reps: int = 2000) -> bool:
    """The rule the reports used before this module: "differs" when a Monte Carlo 95%
    percentile bootstrap interval of mean(t) - mean(c) excludes 0. Kept to measure how often it
    is wrong (tests/test_exact.py, bench/verdicts.py); no report decides by it."""
    t, c = np.asarray(t, float), np.asarray(c, float)
    bt = t[rng.integers(0, t.size, (reps, t.size))].mean(1)
    bc = c[rng.integers(0, c.size, (reps, c.size))].mean(1)
    low, high = np.percentile(bt - bc, [2.5, 97.5])
    return bool(low > 0 or high < 0)


@dataclass(frozen=True)
class Test:
    """One comparison of treated against baseline seeds."""

    difference: float
    low: float
    high: float
    exact_interval: bool
    p: float
    exact_p: bool
    smallest_p: float
    side: int
    """+1: treated above baseline at p <= ALPHA; -1: below; 0: no verdict."""


def compare_seeds(t, c, alpha: float = ALPHA) -> Test:
    """The difference of means, its exact bootstrap interval, the exact permutation p-value and
    the side it comes down on (0 unless p <= ``alpha``)."""
    t, c = np.asarray(t, float), np.asarray(c, float)
    low, high, exact_ci = bootstrap_interval(t, c)
    p, exact_p = permutation_p(t, c)
    diff = float(t.mean() - c.mean())
    side = (1 if diff > 0 else -1) if p <= alpha and diff != 0 else 0
    return Test(diff, low, high, exact_ci, p, exact_p, smallest_p(t.size, c.size), side)


def no_verdict(test: Test, n: int, m: int, alpha: float = ALPHA) -> str:
    """Why ``test`` reached no verdict, in words: the seed counts cannot reach ``alpha``, or
    the p-value is above it."""
    if test.smallest_p > alpha:
        return (f"no verdict possible: {n} against {m} seeds cannot reach p <= {alpha:g} "
                f"(the smallest exact p is {test.smallest_p:.2f}; p = {test.p:.2f})")
    return f"inconclusive: p = {test.p:.2f} > {alpha:g}"
