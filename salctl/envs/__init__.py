"""Environments of the two domains, behind one public function.

>>> env = make_env("mw", "reach-v3", seed=0)
>>> env = make_env("fk", "microwave", seed=0)

Every environment has the domain's raw observation (mw 39-d, fk 62-d), a Box(-1, 1) action
space (mw 4-d, fk 9-d), ``info["success"]`` on every step, and truncation at
``max_episode_steps`` (500 by default). The same seed gives the same trajectory.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from salctl.envs.registry import (
    DOMAINS,
    Domain,
    all_task_keys,
    check_task,
    describe_tasks,
    get_domain,
    parse_task_keys,
    register_domain,
    split_key,
)

if TYPE_CHECKING:
    import gymnasium as gym

__all__ = [
    "DOMAINS",
    "Domain",
    "all_task_keys",
    "check_task",
    "describe_tasks",
    "get_domain",
    "make_env",
    "parse_task_keys",
    "register_domain",
    "scripted_policy",
    "split_key",
]


def make_env(
    domain: str, task: str, seed: int = 0, max_episode_steps: int | None = None,
    reward_version: str | None = None,
) -> gym.Env:
    """A gymnasium environment for ``domain``/``task``, seeded with ``seed``.

    ``reward_version``: one of the domain's `Domain.reward_versions` (None: its current one);
    a domain with a single, unversioned reward takes none.
    """
    d = check_task(domain, task)
    kw = {}
    if d.reward_versions:
        kw["reward_version"] = d.check_reward_version(reward_version or d.reward_version)
    elif reward_version:
        d.check_reward_version(reward_version)
    return d.load().make_task_env(
        task, seed=seed, max_episode_steps=max_episode_steps or d.max_episode_steps, **kw
    )


def scripted_policy(domain: str, task: str, reward_version: str | None = None):
    """The scripted solver of ``domain``/``task``: an object with ``get_action(obs)``; for a
    versioned domain, the solver of its ``reward_version`` (None: the current one).

    ``mw``: Meta-World's own scripted policy; ``fk``: `salctl.envs.scripted.KitchenSolver`.
    See `salctl.envs.scripted`.
    """
    from salctl.envs.scripted import scripted_policy as build

    return build(domain, task, reward_version)
