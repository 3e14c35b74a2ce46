"""The domain registry: everything that differs between domains lives here.

A domain is a fixed, ordered list of tasks with one observation and action size. Task keys are
written ``domain/task`` (``mw/reach-v3``, ``fk/microwave``). Adding a third domain means adding one
`Domain` entry and one module with a ``make_task_env(task, seed, max_episode_steps)`` function and a
``TASK_TABLE`` dict; nothing in the learner changes.

This module imports nothing heavy: the environment modules are imported only when an environment
is built or described.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from types import ModuleType

from salctl.errors import SalctlError


@dataclass(frozen=True)
class Domain:
    """A set of tasks that share one state and action space."""

    name: str
    """Short name used in task keys, e.g. ``mw``."""
    title: str
    """Human name, e.g. ``Meta-World MT10``."""
    tasks: tuple[str, ...]
    """Task names in the domain's fixed order."""
    obs_dim: int
    """Size of the raw observation (including the goal)."""
    action_dim: int
    """Size of the action; every action space is Box(-1, 1)."""
    goal_dim: int
    """The last ``goal_dim`` observation entries are the goal position (for padded layouts)."""
    module: str
    """Module holding ``make_task_env`` and ``TASK_TABLE``; imported lazily."""
    max_episode_steps: int = 500
    """Default episode length (truncation), both domains 500 as in the prototype."""

    def task_keys(self) -> tuple[str, ...]:
        return tuple(f"{self.name}/{t}" for t in self.tasks)

    def load(self) -> ModuleType:
        return importlib.import_module(self.module)


MW_TASKS = (
    "reach-v3",
    "push-v3",
    "pick-place-v3",
    "door-open-v3",
    "drawer-open-v3",
    "drawer-close-v3",
    "button-press-topdown-v3",
    "peg-insert-side-v3",
    "window-open-v3",
    "window-close-v3",
)

FK_TASKS = (
    "microwave",
    "right-hinge-cabinet",
    "left-hinge-cabinet",
    "light-switch",
    "top-right-burner",
    "top-left-burner",
    "bottom-right-burner",
    "bottom-left-burner",
    "slide-cabinet",
    "kettle",
)

DOMAINS: dict[str, Domain] = {
    "mw": Domain(
        name="mw",
        title="Meta-World MT10",
        tasks=MW_TASKS,
        obs_dim=39,
        action_dim=4,
        goal_dim=3,
        module="salctl.envs.mw",
    ),
    "fk": Domain(
        name="fk",
        title="Franka Kitchen (ten single-task environments)",
        tasks=FK_TASKS,
        obs_dim=62,
        action_dim=9,
        goal_dim=3,
        module="salctl.envs.fk",
    ),
}

ALL_TASK_KEYS: tuple[str, ...] = tuple(k for d in DOMAINS.values() for k in d.task_keys())


def get_domain(name: str) -> Domain:
    """The domain called ``name``, or a one-line error listing the valid names."""
    try:
        return DOMAINS[name]
    except KeyError:
        raise SalctlError(
            f"unknown domain {name!r}; valid domains: {', '.join(DOMAINS)}"
        ) from None


def check_task(domain: str, task: str) -> Domain:
    """Validate ``domain``/``task`` and return the domain."""
    d = get_domain(domain)
    if task not in d.tasks:
        raise SalctlError(
            f"unknown task {task!r} in domain {domain!r}; valid tasks: {', '.join(d.tasks)}"
        )
    return d


def split_key(key: str) -> tuple[str, str]:
    """``'mw/reach-v3'`` -> ``('mw', 'reach-v3')``, validated."""
    domain, sep, task = key.partition("/")
    if not sep:
        raise SalctlError(
            f"task key {key!r} must be written domain/task, e.g. mw/reach-v3 or fk/microwave"
        )
    check_task(domain, task)
    return domain, task


def parse_task_keys(text: str | None) -> tuple[str, ...]:
    """A comma-separated list of task keys, validated and in registry order; None means all."""
    if text is None or not text.strip():
        return ALL_TASK_KEYS
    keys = [k.strip() for k in text.split(",") if k.strip()]
    for k in keys:
        split_key(k)
    dup = sorted({k for k in keys if keys.count(k) > 1})
    if dup:
        raise SalctlError(f"task keys given twice: {', '.join(dup)}")
    wanted = set(keys)
    return tuple(k for k in ALL_TASK_KEYS if k in wanted)


def describe_tasks() -> list[dict]:
    """One row per task of every domain: what ``salctl envs`` prints."""
    rows = []
    for d in DOMAINS.values():
        table = d.load().TASK_TABLE
        for t in d.tasks:
            rows.append(
                {
                    "key": f"{d.name}/{t}",
                    "domain": d.name,
                    "task": t,
                    "obs_dim": d.obs_dim,
                    "action_dim": d.action_dim,
                    "max_episode_steps": d.max_episode_steps,
                    "reward": table[t]["reward"],
                    "success": table[t]["success"],
                    "proof": table[t]["proof"],
                }
            )
    return rows
