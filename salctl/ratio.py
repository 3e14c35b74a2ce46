"""Data-ratio schedules (paper section 4.5): each gradient step's share of every domain.

``50-50`` keeps equal shares (with N domains, 1/N each). ``high-<domain>`` starts with 90% of the
batch from that domain (the rest split evenly over the others) and moves linearly to equal shares
over the first ``ramp`` fraction of the run, then stays there. There is one ``high-*`` schedule
per registered domain.
Shares are split into per-task sample counts by `split_batch`; `batch_counts` does both for one
gradient step, with the batch size counted per domain (``SACConfig.batch_size``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from salctl.envs.registry import DOMAINS
from salctl.errors import SalctlError

HIGH_START = 0.9
"""Share of the favoured domain at the start of a ``high-*`` schedule (paper 4.5: 90/10)."""

EQUAL = "50-50"
"""Equal shares of every domain of the run."""


def ratios() -> tuple[str, ...]:
    """Every ratio name: ``50-50`` and one ``high-<domain>`` per registered domain."""
    return (EQUAL, *(f"high-{d}" for d in DOMAINS))


def check_ratio(ratio: str, domains: Sequence[str]) -> None:
    """Refuse an unknown ratio, or a ``high-*`` ratio for a domain the run does not have."""
    if ratio not in ratios():
        raise SalctlError(f"unknown ratio {ratio!r}; valid ratios: {', '.join(ratios())}")
    if ratio != EQUAL:
        favoured = ratio.removeprefix("high-")
        if len(domains) < 2 or favoured not in domains:
            raise SalctlError(
                f"ratio {ratio!r} needs a run with tasks of {favoured!r} and another domain; "
                f"this run has {', '.join(domains) or 'no domains'}"
            )


def shares(ratio: str, domains: Sequence[str], progress: float, ramp: float = 1.0) -> dict[str, float]:
    """Share of each domain's samples in a batch at ``progress`` in [0, 1] of the run."""
    n = len(domains)
    even = 1.0 / n
    if ratio == EQUAL or n == 1:
        return {d: even for d in domains}
    favoured = ratio.removeprefix("high-")
    frac = 1.0 if ramp <= 0 else min(1.0, max(0.0, progress) / ramp)
    hi = HIGH_START + (even - HIGH_START) * frac
    lo = (1.0 - hi) / (n - 1)
    return {d: (hi if d == favoured else lo) for d in domains}


def ramp_progress(ramp_steps: int, gradient_steps: int, run_progress: float,
                  ramp: float = 1.0) -> float:
    """How far a ``high-*`` schedule has moved towards equal shares, in [0, 1]: with
    ``ramp_steps`` > 0 the gradient steps taken over ``ramp_steps`` (the paper's schedule in
    absolute steps, `salctl.config.TrainConfig.ratio_ramp_steps`), else ``run_progress`` (the
    fraction of the run done) over ``ramp``."""
    if ramp_steps > 0:
        return min(1.0, max(0.0, gradient_steps / ramp_steps))
    return 1.0 if ramp <= 0 else min(1.0, max(0.0, run_progress) / ramp)


def split_batch(
    batch_size: int, share: Mapping[str, float], tasks_per_domain: Mapping[str, int], step: int = 0
) -> dict[str, np.ndarray]:
    """Per-task sample counts of one batch: domains by ``share``, tasks evenly within a domain.

    Domain counts use largest remainders so they sum to ``batch_size``; a domain's remainder over
    its tasks rotates with ``step`` so no task is favoured over a run.
    """
    names = list(tasks_per_domain)
    raw = np.array([share[d] * batch_size for d in names])
    counts = np.floor(raw).astype(np.int64)
    left = batch_size - int(counts.sum())
    if left > 0:
        order = np.argsort(-(raw - counts), kind="stable")[:left]
        counts[order] += 1
    out = {}
    for d, c in zip(names, counts, strict=True):
        k = tasks_per_domain[d]
        per = np.full(k, c // k, dtype=np.int64)
        extra = int(c % k)
        if extra:
            per[(step + np.arange(extra)) % k] += 1
        out[d] = per
    return out


def batch_counts(
    batch_per_domain: int,
    ratio: str,
    tasks_per_domain: Mapping[str, int],
    progress: float,
    ramp: float = 1.0,
    step: int = 0,
) -> dict[str, np.ndarray]:
    """Per-task sample counts of one gradient step.

    The step draws ``batch_per_domain`` x the number of domains samples in all, split between
    the domains by the ratio's shares at ``progress`` and evenly over each domain's tasks: at
    50-50 every domain gets ``batch_per_domain``, so a task gets as many samples in a
    single-domain run as in a two-domain run of the same tasks (paper appendix D's BS); at the
    start of ``high-fk`` with 640 per domain, the kitchen gets 1152 and Meta-World 128.
    """
    domains = list(tasks_per_domain)
    share = shares(ratio, domains, progress, ramp)
    return split_batch(batch_per_domain * len(domains), share, tasks_per_domain, step)
