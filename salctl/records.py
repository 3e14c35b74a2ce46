"""What the training loop reports after each epoch.

Plain frozen dataclasses with no dependencies: the loop builds them, the callback it was given
(the results database, a test's list) consumes them. The learner never sees these.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class TaskEpoch:
    """One task's evaluation and counters at the end of one epoch."""

    task: str
    """Task key, ``domain/task``."""
    successes: int
    """Evaluation episodes that reached success."""
    episodes: int
    """Evaluation episodes run."""
    mean_return: float
    """Mean undiscounted return of the evaluation episodes."""
    env_steps: int
    """Cumulative training env steps taken in this task."""
    samples_updated: int
    """Cumulative number of this task's samples consumed by gradient updates (the paper's
    C x GS x BS in its general form: counted, not multiplied, so it stays exact when a ratio
    schedule changes BS every step; docs/protocol.md, "Evaluation cadence and the tables'
    C x GS x BS")."""

    @property
    def success_rate(self) -> float:
        return self.successes / self.episodes if self.episodes else 0.0


@dataclass(frozen=True)
class EpochRecord:
    """Everything written for one finished epoch, in one transaction."""

    epoch: int
    """1-based epoch number."""
    env_steps: int
    """Cumulative training env steps over all tasks."""
    gradient_steps: int
    """Cumulative gradient steps."""
    wall_time_s: float
    """Seconds this epoch took (training and evaluation)."""
    shares: dict[str, float]
    """Domain -> share of each batch drawn from it during this epoch (mean over the epoch)."""
    tasks: tuple[TaskEpoch, ...]
    """One entry per task of the run, in run order."""
    stats: dict[str, float] = field(default_factory=dict)
    """Learner statistics, means over the epoch's updates (losses, temperatures, ...)."""
