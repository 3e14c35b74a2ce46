"""What the training loop reports after each epoch.

Plain frozen dataclasses with no dependencies: the loop builds them, the callback it was given
(the results database, a test's list) consumes `EpochRecord`, its epoch observers
(`salctl.observers`) `EpochEnd`. The learner never sees these.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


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


@dataclass(frozen=True)
class EpochEnd:
    """A finished epoch as its observers see it."""

    epoch: int
    plan: Any
    """The run's `salctl.plan.RunPlan`."""
    run_dir: Path
    policy: Any | None
    """A CPU copy of the evaluated actor, when an observer asked for it (`wants_policy`)."""
    states: dict[str, Any] | None
    """Task key -> the evaluation states kept (a capture epoch; else None)."""
    affinity: dict[str, Any] | None
    """The TAG sums up to this epoch (``train.affinity_every``; else None)."""
    eval_by_place: bool = False
    """The run's evaluation seeds are keyed on the domains' places (a run recorded before they
    were keyed on names, `salctl.seeds.eval_by_place`): what a filmed evaluation episode uses."""


@dataclass(frozen=True)
class Progress:
    """What the progress display shows, sent every few vector steps and at each epoch's end."""

    epoch: int
    epochs: int
    step: int
    steps: int
    env_steps_per_s: float
    updates_per_s: float
    mean_success: float | None
    phase: str

    @classmethod
    def of_step(cls, epoch: int, epochs: int, step: int, steps: int, tasks: int,
                updates: int, elapsed_s: float) -> Progress | None:
        """The progress after vector step ``step`` (from 0) of ``steps``, ``tasks`` env steps
        each, ``updates`` gradient steps and ``elapsed_s`` into the epoch: about 50 an epoch,
        None between them."""
        if (step + 1) % max(1, steps // 50):
            return None
        return cls(epoch, epochs, step + 1, steps, (step + 1) * tasks / elapsed_s,
                   updates / elapsed_s, None, "train")

    @classmethod
    def of_end(cls, epoch: int, epochs: int, steps: int, phase: str,
               mean_success: float | None = None) -> Progress:
        """The progress of epoch ``epoch``'s end: its evaluation (``eval``), or done."""
        return cls(epoch, epochs, steps, steps, 0.0, 0.0, mean_success, phase)
