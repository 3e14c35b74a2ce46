"""A run's domains as the learner, the environments and the evaluation see them: `DomainSpec`,
and where each domain's tasks start in the run's global task order (`task_offsets`).

No salctl imports: the run planner (`salctl.plan`) builds these, the networks, the collectors
and the evaluation read them, and none of those has to import the planner for it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

__all__ = ["DomainSpec", "task_offsets"]


@dataclass(frozen=True)
class DomainSpec:
    """One domain of a run: its sizes and its tasks in the run, in order."""

    name: str
    """Short domain name, e.g. ``mw``."""
    obs_dim: int
    """Size of the raw observation (goal included)."""
    action_dim: int
    """Size of the action; actions lie in [-1, 1]."""
    goal_dim: int
    """The last ``goal_dim`` observation entries are the goal."""
    task_keys: tuple[str, ...]
    """This domain's tasks in the run, e.g. ``("mw/reach-v3", ...)``; local task index = position."""
    task_ids: tuple[int, ...]
    """One-hot slot of each task; tasks of different domains may share one (alignment)."""
    reward_version: str | None = None
    """The domain's reward version (`salctl.config.RunConfig.reward_versions`); None for a
    domain whose reward is not versioned."""
    max_episode_steps: int = 500
    """The episode length of the domain's tasks in the run (`salctl.plan.episode_length`)."""

    def __post_init__(self) -> None:
        if len(self.task_keys) != len(self.task_ids):
            raise ValueError(
                f"domain {self.name!r}: {len(self.task_keys)} task keys but "
                f"{len(self.task_ids)} task IDs"
            )
        if not self.task_keys:
            raise ValueError(f"domain {self.name!r} has no tasks")
        if not 0 <= self.goal_dim <= self.obs_dim:
            raise ValueError(
                f"domain {self.name!r}: goal_dim {self.goal_dim} outside [0, obs_dim={self.obs_dim}]"
            )
        if self.action_dim < 1:
            raise ValueError(f"domain {self.name!r}: action_dim must be positive")

    @property
    def n_tasks(self) -> int:
        return len(self.task_keys)

    @property
    def tasks(self) -> tuple[str, ...]:
        """Task names without the domain prefix."""
        return tuple(k.split("/", 1)[1] for k in self.task_keys)


def task_offsets(specs: Sequence[DomainSpec]) -> list[int]:
    """The global index of each domain's first task: the run's tasks are numbered domain by
    domain, in ``specs`` order (task ``i`` of domain ``d`` is ``task_offsets(specs)[d] + i``)."""
    out, total = [], 0
    for s in specs:
        out.append(total)
        total += s.n_tasks
    return out
