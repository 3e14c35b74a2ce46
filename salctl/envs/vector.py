"""All tasks of one domain stepped together, synchronously or in subprocesses.

Gymnasium 1.x vector envs reset an ended sub-environment within the same step
(``AutoresetMode.SAME_STEP``): the observation they return is then the *new* episode's first
observation, and the true last observation of the ended episode is only in
``info["final_obs"]``. `TaskVectorEnv.step` hands both back, so a replay buffer stores the true
``next_obs`` and the loop continues from the reset one. Termination and truncation stay apart.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass

import gymnasium as gym
import numpy as np

from salctl.envs import check_task, make_env
from salctl.envs.registry import VECTOR_MODES
from salctl.errors import SalctlError


@dataclass(frozen=True)
class VecStep:
    """One step of every task; arrays have a leading task axis."""

    obs: np.ndarray
    """Observation to act on next (a reset observation where an episode just ended)."""
    next_obs: np.ndarray
    """The true next observation of this step's transition (the final one where it ended)."""
    reward: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    success: np.ndarray
    """``info["success"]`` of this step's transition (of the final step where it ended)."""


class TaskVectorEnv:
    """The tasks ``tasks`` of ``domain`` as one vector env, each built by `make_env`.

    Every sub-environment gets the same ``seed`` at construction and at `reset`, so task ``i``
    of the vector env behaves exactly as ``make_env(domain, tasks[i], seed)`` reset with that seed.
    """

    def __init__(
        self,
        domain: str,
        tasks: Sequence[str],
        seed: int = 0,
        max_episode_steps: int | None = None,
        mode: str = "sync",
        reward_version: str | None = None,
    ):
        for t in tasks:
            check_task(domain, t)
        if mode not in VECTOR_MODES:
            raise SalctlError(f"unknown vector mode {mode!r}; valid modes: {', '.join(VECTOR_MODES)}")
        self.domain = domain
        self.tasks = tuple(tasks)
        self.num_envs = len(self.tasks)
        fns = [
            functools.partial(make_env, domain, t, seed, max_episode_steps, reward_version)
            for t in self.tasks
        ]
        # Tasks of one domain share the observation shape but not its bounds (goal ranges).
        mode_kw = gym.vector.AutoresetMode.SAME_STEP
        if mode == "sync":
            self._env = gym.vector.SyncVectorEnv(
                fns, autoreset_mode=mode_kw, observation_mode="different"
            )
        else:
            # forkserver: subprocesses must not inherit the parent's torch threads.
            from salctl.workers import context

            context()  # its server imports the simulators once (salctl.workers)
            self._env = gym.vector.AsyncVectorEnv(
                fns, autoreset_mode=mode_kw, observation_mode="different", context="forkserver"
            )
        self.single_observation_space = self._env.single_observation_space
        self.single_action_space = self._env.single_action_space

    def reset(self, seed: int | None = None, options: dict | None = None) -> np.ndarray:
        """Reset every task (all with ``seed`` and ``options`` when given) and return their
        observations."""
        seeds = None if seed is None else [seed] * self.num_envs
        obs, _ = self._env.reset(seed=seeds, options=options)
        return obs

    def step(self, actions: np.ndarray) -> VecStep:
        obs, reward, terminated, truncated, info = self._env.step(actions)
        success = np.asarray(info["success"], dtype=np.float64).copy()
        next_obs = obs
        ended = np.logical_or(terminated, truncated)
        if ended.any():
            next_obs = obs.copy()
            final_obs, final_info = info["final_obs"], info["final_info"]
            for i in np.flatnonzero(ended):
                next_obs[i] = final_obs[i]
                success[i] = final_info["success"][i]
        return VecStep(obs, next_obs, reward, terminated, truncated, success)

    def close(self) -> None:
        self._env.close()

    def __enter__(self) -> TaskVectorEnv:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
