"""The exact tests of `salctl.reports.exact`: enumerated bootstrap and permutation distributions,
and, by simulation with no true effect, a verdict rule that says "differs" at most 5% of the time
at the seed counts studies use, where a percentile-bootstrap rule does not."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from salctl.reports.exact import (
    ALPHA,
    bootstrap_interval,
    compare_seeds,
    no_verdict,
    percentile_rule,
    permutation_p,
    smallest_p,
)


def test_the_exact_bootstrap_is_every_resample_weighted_alike():
    t, c = np.array([0.1, 0.5, 0.6]), np.array([0.0, 0.2, 0.25])
    diffs = sorted(t[list(a)].mean() - c[list(b)].mean()
                   for a in itertools.product(range(3), repeat=3)
                   for b in itertools.product(range(3), repeat=3))  # 27 x 27, equally likely
    low, high, exact = bootstrap_interval(t, c)
    assert exact
    cum = np.arange(1, len(diffs) + 1) / len(diffs)
    assert low == pytest.approx(diffs[int(np.searchsorted(cum, 0.025))])
    assert high == pytest.approx(diffs[int(np.searchsorted(cum, 0.975))])


def test_the_permutation_p_counts_every_split():
    assert permutation_p([1, 2, 3], [4, 5, 6]) == (pytest.approx(0.1), True)  # 2 of 20 splits
    assert permutation_p([1, 2, 3], [1, 2, 3])[0] == 1.0
    # 4 against 4: 70 splits; the most extreme two.
    assert permutation_p([5, 6, 7, 8], [1, 2, 3, 4])[0] == pytest.approx(2 / 70)
    assert smallest_p(3, 3) == pytest.approx(0.1) and smallest_p(5, 5) == pytest.approx(2 / 252)
    assert smallest_p(3, 2) == pytest.approx(0.1)
    assert compare_seeds([5, 6, 7, 8, 9], [1, 2, 3, 4, 4.5]).side == 1
    assert compare_seeds([1, 2, 3, 4, 4.5], [5, 6, 7, 8, 9]).side == -1


@pytest.mark.slow
@pytest.mark.parametrize("seeds", [3, 5])
def test_with_no_true_effect_the_verdict_says_differs_at_most_five_percent_of_the_time(seeds):
    rng = np.random.default_rng(7)
    trials = 600
    ours = old = 0
    for _ in range(trials):
        # Both procedures' seeds from one skewed distribution, as success areas are.
        t, c = rng.beta(2, 5, seeds), rng.beta(2, 5, seeds)
        ours += compare_seeds(t, c).side != 0
        old += percentile_rule(t, c, rng)
    rate = ours / trials
    # The exact test's rate is at most ALPHA in expectation; 600 trials: sd about 0.009.
    assert rate <= ALPHA + 3 * math.sqrt(ALPHA * (1 - ALPHA) / trials)
    if seeds == 3:
        assert ours == 0  # 3 against 3 cannot reach p <= 0.05 at all
    # The percentile rule is wrong far more often at these seed counts (about 19% at 3).
    assert old / trials > 2 * ALPHA


def test_no_verdict_says_why():
    three = compare_seeds([1, 2, 3], [4, 5, 6])
    assert no_verdict(three, 3, 3).startswith("no verdict possible: 3 against 3 seeds cannot reach")
    five = compare_seeds([1, 3, 5, 7, 9], [2, 4, 6, 8, 10])
    assert five.side == 0 and no_verdict(five, 5, 5) == f"inconclusive: p = {five.p:.2f} > 0.05"
