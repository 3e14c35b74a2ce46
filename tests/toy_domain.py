"""A fake third domain for fast loop tests: a point mass that must reach a goal.

It plugs into the registry like the real domains (``make_task_env`` and ``TASK_TABLE``), which
also shows that a new domain needs no change in the learner or the loop. It is also a
third-party plugin: ``tests/plugin_site/`` holds the installed metadata of a package that
registers ``toy_domain:DOMAIN`` in the ``salctl.domains`` entry-point group (tests/test_plugins.py).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from salctl.envs.registry import Domain

TASKS = ("left", "right", "up")
GOALS = {"left": (-0.5, 0.0), "right": (0.5, 0.0), "up": (0.0, 0.5)}
TASK_TABLE = {t: {"reward": "negative distance", "success": "within 0.1 of the goal"} for t in TASKS}
DOMAIN = Domain(
    name="toy", title="Toy point mass", tasks=TASKS, obs_dim=5, action_dim=3, goal_dim=2,
    module="toy_domain", label="Toy point mass", short="TOY", marker="D", colormap="Greens",
)


class PointMass(gym.Env):
    """obs = (x, y, steps/limit, goal_x, goal_y); the action's first two entries move it."""

    def __init__(self, task: str, seed: int, max_episode_steps: int):
        self.goal = np.array(GOALS[task])
        self.limit = max_episode_steps
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (5,), np.float64)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (3,), np.float32)
        self._np_random, _ = gym.utils.seeding.np_random(seed)

    def _obs(self):
        return np.concatenate([self.pos, [self.t / self.limit], self.goal])

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.pos = self.np_random.uniform(-0.1, 0.1, 2)
        self.t = 0
        return self._obs(), {"success": 0.0}

    def step(self, action):
        self.pos = np.clip(self.pos + 0.1 * np.asarray(action[:2], np.float64), -1, 1)
        self.t += 1
        dist = float(np.linalg.norm(self.pos - self.goal))
        return self._obs(), -dist, False, self.t >= self.limit, {"success": float(dist < 0.1)}


def make_task_env(task: str, seed: int, max_episode_steps: int) -> gym.Env:
    return PointMass(task, seed, max_episode_steps)


class _Straight:
    """The toy's scripted solver: head straight for the goal read from the observation."""

    def get_action(self, obs: np.ndarray) -> np.ndarray:
        step = np.clip((obs[3:5] - obs[:2]) / 0.1, -1.0, 1.0)
        return np.array([step[0], step[1], 0.0], np.float32)


def scripted_policy(task: str) -> _Straight:
    return _Straight()
