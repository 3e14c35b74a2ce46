"""The four Fetch tasks of gymnasium-robotics as salctl environments.

Each environment is one of gymnasium-robotics' MuJoCo Fetch environments (``FetchReach``,
``FetchPush``, ``FetchSlide``, ``FetchPickAndPlace``, version 4, built directly from their
classes with the dense reward), flattened to salctl's form:

- Observation: Box(-inf, inf, (31,), float64), the layout of `OBS_LAYOUT`: the 25 entries of
  gymnasium-robotics' ``observation`` (reach has only 10 of them, its object entries are 0),
  then ``achieved_goal`` and ``desired_goal``, so the last 3 entries are the goal. Every
  observation is a fresh array.
- Action: Box(-1, 1, (4,), float32), the end effector's x, y, z displacement (0.05 m per unit)
  and the gripper (+1 opens, -1 closes; push and slide keep their fingers closed, as upstream).
- Reward: gymnasium-robotics' dense reward, minus the distance from the achieved to the desired
  goal (the gripper for reach, the object otherwise).
- ``info["success"]`` is ``float(info["is_success"])`` (distance under 5 cm) on every step and
  at reset; upstream's ``is_success`` is passed on beside it. ``terminated`` is always False and
  ``truncated`` becomes True after ``max_episode_steps`` steps (upstream's own 50 by default).
- Seeding: the construction seed seeds the first ``reset()`` when it is given none, and the
  action space; ``reset(seed=s)`` gives the same initial state and goal for the same ``s``.

Rendering: the goal marker (the model's ``target0`` site) is moved to the goal at every reset,
so a renderer that reads the model and data (`salctl.render`) shows it; upstream moves it only
inside its own ``render``.

Importing gymnasium-robotics prints a notice about Adroit environments to stderr; that line
alone is held back when this module builds its first environment (`_fetch_classes`), as
salctl/envs/fk.py does for the kitchen.
"""

from __future__ import annotations

import contextlib
import io
import sys
from typing import Any

import gymnasium as gym
import numpy as np
from salctl.errors import SalctlError

TASKS = ("reach", "push", "slide", "pick-and-place")
"""The domain's tasks in their fixed order."""

UPSTREAM = {
    "reach": ("gymnasium_robotics.envs.fetch.reach", "MujocoFetchReachEnv", "FetchReachDense-v4"),
    "push": ("gymnasium_robotics.envs.fetch.push", "MujocoFetchPushEnv", "FetchPushDense-v4"),
    "slide": ("gymnasium_robotics.envs.fetch.slide", "MujocoFetchSlideEnv", "FetchSlideDense-v4"),
    "pick-and-place": ("gymnasium_robotics.envs.fetch.pick_and_place",
                       "MujocoFetchPickAndPlaceEnv", "FetchPickAndPlaceDense-v4"),
}
"""Each task's gymnasium-robotics module, class and registered id (the same environment)."""

OBS_LAYOUT: tuple[tuple[str, int, int], ...] = (
    ("grip_pos", 0, 3),            # the gripper's grip site, world frame (m)
    ("object_pos", 3, 6),          # the object's site, world frame (m); reach: 0
    ("object_rel_pos", 6, 9),      # object_pos - grip_pos; reach: 0
    ("gripper_state", 9, 11),      # the two finger joints (m, 0 closed, 0.05 open)
    ("object_rot", 11, 14),        # the object's Euler angles (rad); reach: 0
    ("object_velp", 14, 17),       # object velocity minus gripper velocity, x dt (m per step)
    ("object_velr", 17, 20),       # object angular velocity x dt (rad per step); reach: 0
    ("grip_velp", 20, 23),         # gripper velocity x dt (m per step)
    ("gripper_vel", 23, 25),       # finger joint velocities x dt
    ("achieved_goal", 25, 28),     # the object (reach: the gripper), world frame (m)
    ("desired_goal", 28, 31),      # the goal, world frame (m)
)
"""Name, start and end of each part of the 31-d observation. The first 25 entries are
gymnasium-robotics' ``observation`` in its own order (fetch_env.py, ``_get_obs``)."""
OBS = {name: slice(a, b) for name, a, b in OBS_LAYOUT}
OBS_DIM = OBS_LAYOUT[-1][2]
REACH_PARTS = ("grip_pos", "gripper_state", "grip_velp", "gripper_vel")
"""The parts of reach's 10-d ``observation``, in its order (it has no object)."""
DT = 0.04
"""Seconds per environment step (20 substeps of 2 ms): velocities in the observation are
multiplied by it."""

_ADROIT_NOTICE = "AdroitHandRelocateDense-v1, AdroitHandHammerDense-v1, AdroitHandDoorDense-v1"


def _fetch_classes() -> dict[str, type]:
    """gymnasium-robotics' Fetch environment classes by task, imported without its Adroit
    notice: that one line is held back from stderr, every other line is passed on."""
    import importlib

    if "gymnasium_robotics" not in sys.modules:
        buf = io.StringIO()
        with contextlib.redirect_stderr(buf):
            import gymnasium_robotics  # noqa: F401
        rest = [ln for ln in buf.getvalue().splitlines(True) if not ln.startswith(_ADROIT_NOTICE)]
        sys.stderr.write("".join(rest))
    return {t: getattr(importlib.import_module(mod), cls) for t, (mod, cls, _) in UPSTREAM.items()}


def check_task(task: str) -> str:
    """``task`` if it is a Fetch task, else one `SalctlError` line naming the valid ones."""
    if task not in TASKS:
        raise SalctlError(f"unknown Fetch task {task!r}; valid tasks: {', '.join(TASKS)}")
    return task


def flatten(raw: dict[str, np.ndarray]) -> np.ndarray:
    """gymnasium-robotics' observation dict as the 31-d observation of `OBS_LAYOUT` (a new
    float64 array; reach's 10-d ``observation`` is spread over its four parts)."""
    out = np.zeros(OBS_DIM, np.float64)
    body = np.asarray(raw["observation"], np.float64)
    if body.shape == (25,):
        out[:25] = body
    elif body.shape == (10,):
        i = 0
        for part in REACH_PARTS:
            s = OBS[part]
            n = s.stop - s.start
            out[s] = body[i:i + n]
            i += n
    else:
        raise ValueError(f"unexpected Fetch observation of shape {body.shape}")
    out[OBS["achieved_goal"]] = raw["achieved_goal"]
    out[OBS["desired_goal"]] = raw["desired_goal"]
    return out


class FetchTask(gym.Env):
    """One Fetch task in salctl's form (see the module docstring)."""

    metadata = {"render_modes": [], "render_fps": 25}

    def __init__(self, task: str, seed: int = 0, max_episode_steps: int = 50):
        check_task(task)
        if max_episode_steps < 1:
            raise SalctlError(f"max_episode_steps must be >= 1, got {max_episode_steps}")
        self.task = task
        self.max_episode_steps = int(max_episode_steps)
        self._fetch = _fetch_classes()[task](reward_type="dense")
        self.model = self._fetch.model
        self.data = self._fetch.data
        self.action_space = gym.spaces.Box(-1.0, 1.0, (4,), np.float32)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float64)
        self._pending_seed: int | None = int(seed)
        self.action_space.seed(int(seed))
        self._steps = 0
        import mujoco

        self._target = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, "target0")

    @property
    def raw(self):
        """gymnasium-robotics' environment underneath (for tests)."""
        return self._fetch

    @property
    def goal(self) -> np.ndarray:
        """The episode's goal position (a copy)."""
        return np.array(self._fetch.goal, np.float64)

    def _show_goal(self) -> None:
        """Put the ``target0`` marker at the goal, in the model (for later steps) and in the
        data (for a frame drawn now). It has no mass and no collision: the dynamics ignore it."""
        m, d, i = self.model, self.data, self._target
        body = m.site_bodyid[i]
        rot = d.xmat[body].reshape(3, 3)
        m.site_pos[i] = rot.T @ (self._fetch.goal - d.xpos[body])
        d.site_xpos[i] = self._fetch.goal

    def _success(self, raw_obs: dict[str, np.ndarray]) -> float:
        return float(self._fetch._is_success(raw_obs["achieved_goal"], raw_obs["desired_goal"]))

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        if seed is None and self._pending_seed is not None:
            seed = self._pending_seed  # the construction seed, on the first reset
        self._pending_seed = None
        super().reset(seed=seed)
        raw_obs, _ = self._fetch.reset(seed=seed)
        self._steps = 0
        self._show_goal()
        success = self._success(raw_obs)
        return flatten(raw_obs), {"success": success, "is_success": success}

    def step(self, action):
        action = np.asarray(action, dtype=np.float32)
        if action.shape != (4,):
            raise ValueError(f"action must have shape (4,), got {action.shape}")
        raw_obs, reward, _, _, raw_info = self._fetch.step(action)
        self._steps += 1
        is_success = float(raw_info["is_success"])
        info = {"success": is_success, "is_success": is_success}
        # The Fetch tasks have no terminal state: episodes end only by the time limit.
        return (flatten(raw_obs), float(reward), False, self._steps >= self.max_episode_steps,
                info)

    def close(self) -> None:
        self._fetch.close()
