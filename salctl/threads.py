"""How many threads salctl's own heavy computations take: one rule, wherever salctl sets them
(the training loop's learner, the dry run's calibration of it, the t-SNE of reports).

The rule (`choose`): one thread when simulators share the machine (collector workers,
evaluation workers: they take a core each, and a learner with more threads beside them makes
both wait at every barrier; on 2 cores, 2 learner threads beside 2 workers quadrupled a CPU
update), otherwise the free cores: the cores this process may run on
(``os.sched_getaffinity``) less the ones other work keeps busy, estimated from the 1-minute
load average, at least one and never more than the cores. The callers cap it at what the
process was given (``OMP_NUM_THREADS``, a sweep's share of the cores, `salctl.sweep`).

Simulator processes themselves (`salctl.evaluation`, `salctl.decoupled`) and one-row passes
always take one thread.

The thread count changes the order in which some products are summed, so a run's records
depend on it in their last digits: the training loop keeps the count it started with in its
checkpoints, and a resumed run takes it again.
"""

from __future__ import annotations

import contextlib
import math
import os
from collections.abc import Iterator

__all__ = ["choose", "cores", "limited", "load_1min", "pick", "simulator_pools"]


def cores() -> int:
    """The cores this process may run on (its CPU affinity; the machine's count where the
    platform has none)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def load_1min() -> float | None:
    """The 1-minute load average, or None where the platform has none."""
    try:
        return float(os.getloadavg()[0])
    except (AttributeError, OSError):
        return None


def choose(cores: int, load: float | None, simulators: int = 0) -> int:
    """The rule: threads for a heavy computation on ``cores`` cores at 1-minute load average
    ``load`` (None: unknown, taken as idle) with ``simulators`` simulator processes of its own
    beside it. One when there are simulators; else the cores less the busy ones (the load
    rounded to the nearest whole core), at least 1 and at most ``cores``."""
    cores = max(1, int(cores))
    if simulators > 0:
        return 1
    busy = 0 if load is None or not math.isfinite(load) else math.floor(max(0.0, load) + 0.5)
    return max(1, min(cores, cores - busy))


def simulator_pools(train) -> int:
    """The simulator pools a run of ``train`` (`salctl.config.TrainConfig`) keeps beside its
    learner: its collector's workers unless ``inline``, its evaluator's with ``parallel``."""
    return int(train.collector != "inline") + int(train.evaluator == "parallel")


def pick(simulators: int = 0, ceiling: int | None = None) -> int:
    """`choose` on this machine now, at most ``ceiling`` (the threads the process has)."""
    n = choose(cores(), load_1min(), simulators)
    return n if ceiling is None else max(1, min(n, int(ceiling)))


@contextlib.contextmanager
def limited(n: int) -> Iterator[int]:
    """At most ``n`` threads in the native thread pools (OpenMP, BLAS) and in torch, restored
    on exit; yields ``n``. For libraries that read the pools' size themselves (scikit-learn's
    t-SNE: its gradient's OpenMP loops, its PCA's BLAS)."""
    import sys

    from threadpoolctl import threadpool_limits

    torch = sys.modules.get("torch")  # only where it is loaded already: no import for it
    before = torch.get_num_threads() if torch is not None else None
    with threadpool_limits(limits=n):
        if torch is not None:
            torch.set_num_threads(n)
        try:
            yield n
        finally:
            if torch is not None:
                torch.set_num_threads(before)
