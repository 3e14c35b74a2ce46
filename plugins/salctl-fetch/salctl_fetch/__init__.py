"""salctl-fetch: gymnasium-robotics' Fetch arm as a third salctl domain.

The package registers `DOMAIN` in salctl's ``salctl.domains`` entry-point group
(salctl/envs/registry.py), so once it is installed ``salctl envs``, ``salctl train --tasks
fetch/push,...``, the reports, t-SNE, ``salctl render`` (with `VIEW`) and
`salctl.envs.scripted_policy` (with `scripted_policy`) work with the four Fetch tasks. This
module holds what salctl reads: the record, `TASK_TABLE`, `make_task_env`, `VIEW` and
`scripted_policy`. It imports only salctl's registry and render modules; gymnasium-robotics
and MuJoCo are imported when the first environment is built (`salctl_fetch.env`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

# salctl loads the entry point "salctl_fetch:DOMAIN" the first time its registry is read, so
# this module may be imported before or after salctl.
from salctl.envs.registry import Domain
from salctl.render import View

if TYPE_CHECKING:
    import gymnasium as gym

__all__ = ["DOMAIN", "TASKS", "TASK_TABLE", "VIEW", "make_task_env", "scripted_policy"]

TASKS = ("reach", "push", "slide", "pick-and-place")
"""The tasks, in the domain's fixed order (`salctl_fetch.env.TASKS` is the same tuple)."""

DOMAIN = Domain(
    name="fetch",
    title="Fetch (gymnasium-robotics)",
    tasks=TASKS,
    obs_dim=31,
    action_dim=4,
    goal_dim=3,
    module="salctl_fetch",
    max_episode_steps=50,
    label="Fetch",
    short="FE",
    marker="P",
    colormap="Purples",
    step_cost=2.5,  # bench/solvers.py --step-cost: 2.3 (reach) to 3.0 (slide) Meta-World steps
)
"""The Fetch domain: 31-d observations ending with the 3-d goal, 4-d actions, 50-step episodes
(gymnasium-robotics' own limit). ``step_cost`` is the cost of a step relative to a Meta-World
step (a Fetch step is 20 MuJoCo substeps of 2 ms)."""

_SOLVED = ("scripted solver (salctl_fetch.solvers) solves it from reset through actions on "
           "every measured seed (plugins/salctl-fetch: tests, bench/solvers.py)")
TASK_TABLE: dict[str, dict[str, str]] = {
    "reach": {
        "reward": "dense: minus the distance from the gripper to the goal (gymnasium-robotics)",
        "success": "gripper (grip site) within 5 cm of the goal",
        "proof": _SOLVED,
    },
    "push": {
        "reward": "dense: minus the distance from the block to the goal (gymnasium-robotics)",
        "success": "block within 5 cm of the goal on the table (fingers kept closed)",
        "proof": _SOLVED,
    },
    "slide": {
        "reward": "dense: minus the distance from the puck to the goal (gymnasium-robotics)",
        "success": "puck within 5 cm of the goal, which may lie beyond the arm's reach "
                   "(fingers kept closed)",
        "proof": "scripted strike (salctl_fetch.solvers) solves 76 of seeds 0-99; the rest lie "
                 "farther than a strike sends the puck (plugins/salctl-fetch/README.md)",
    },
    "pick-and-place": {
        "reward": "dense: minus the distance from the block to the goal (gymnasium-robotics)",
        "success": "block within 5 cm of the goal, on the table or up to 45 cm above it",
        "proof": _SOLVED,
    },
}
"""Each task's reward, success rule and how it is shown solvable (what ``salctl envs``
prints)."""

VIEW = View(lookat=(1.25, 0.75, 0.45), distance=1.9, azimuth=150.0, elevation=-28.0)
"""The camera of ``salctl render``: a free camera from the robot's right rear, looking down
at the table, so the arm, the object, the goal marker and the far end of the slide table
(goals up to x = 1.69 m) are in the picture."""


def make_task_env(task: str, seed: int, max_episode_steps: int) -> gym.Env:
    """Fetch task ``task`` as a salctl environment; its first ``reset()`` without a seed uses
    ``seed`` (`salctl_fetch.env.FetchTask`)."""
    from salctl_fetch.env import FetchTask, check_task

    return FetchTask(check_task(task), seed=seed, max_episode_steps=max_episode_steps)


def scripted_policy(task: str):
    """The scripted solver of ``task``: an object with ``get_action(obs)``
    (`salctl_fetch.solvers`)."""
    from salctl_fetch.solvers import scripted_policy as build

    return build(task)
