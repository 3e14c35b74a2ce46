"""Meta-World MT10 (metaworld 3.1.1, v3 tasks) as single-task gymnasium environments.

Each environment is one MT10 task with the benchmark's 50 goal variations; every episode draws one
of them with the environment's seeded generator, as Meta-World's MT10 task-select wrapper does.

Two upstream behaviours are fixed here:
- a directly built Meta-World env declares its observation space before ``set_task`` makes the
  goal observable, so the goal's bounds are ``[0, 0]`` and every real goal lies outside them
  (`gymnasium.utils.env_checker.check_env` fails). We declare the space that Meta-World itself
  clips to after ``set_task`` (``sawyer_observation_space``);
- ``reset(seed=...)`` is ignored by Meta-World (it must be seeded through ``env.seed``); ours
  honours gymnasium's seeding semantics by re-seeding the simulator and the goal choice.
"""

from __future__ import annotations

import contextlib
import functools
import os
import pickle
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

# Meta-World's own success rule for each task (metaworld/envs/sawyer_*_v3.py, evaluate_state).
TASK_TABLE: dict[str, dict[str, str]] = {
    "reach-v3": {"reward": "reach-v3 (Meta-World v2 reward)", "success": "hand within 5 cm of the goal"},
    "push-v3": {"reward": "push-v3 (Meta-World v2 reward)", "success": "puck within 5 cm of the goal"},
    "pick-place-v3": {"reward": "pick-place-v3 (Meta-World v2 reward)", "success": "object within 7 cm of the goal"},
    "door-open-v3": {"reward": "door-open-v3 (Meta-World v2 reward)", "success": "door handle within 8 cm of the goal along x"},
    "drawer-open-v3": {"reward": "drawer-open-v3 (Meta-World v2 reward)", "success": "drawer handle within 3 cm of the open position"},
    "drawer-close-v3": {"reward": "drawer-close-v3 (Meta-World v2 reward)", "success": "drawer within 5.5 cm of the closed position"},
    "button-press-topdown-v3": {"reward": "button-press-topdown-v3 (Meta-World v2 reward)", "success": "button within 2.4 cm of fully pressed"},
    "peg-insert-side-v3": {"reward": "peg-insert-side-v3 (Meta-World v2 reward)", "success": "peg within 7 cm of the goal in the hole"},
    "window-open-v3": {"reward": "window-open-v3 (Meta-World v2 reward)", "success": "window handle within 5 cm of the open position"},
    "window-close-v3": {"reward": "window-close-v3 (Meta-World v2 reward)", "success": "window handle within 5 cm of the closed position"},
}


for _row in TASK_TABLE.values():
    _row["proof"] = ("Meta-World's scripted policy solves it through make_env "
                     "(tests/test_scripted.py)")

GOALS_FORMAT = 1
"""The goal cache's file format (`goal_cache_file`); a file of another is built again."""


def goal_cache_file(seed: int, root: Path | None = None) -> Path:
    """Where the MT10 goals of ``seed`` are cached: ``~/.cache/salctl/metaworld`` (``root``
    in tests), one file per metaworld version and seed."""
    from importlib.metadata import version

    root = root or Path.home() / ".cache" / "salctl" / "metaworld"
    return root / f"mt10-{version('metaworld')}-f{GOALS_FORMAT}-seed{seed}.pkl"


@dataclass(frozen=True)
class Benchmark:
    """What salctl needs of ``metaworld.MT10(seed)``: its task classes and the 50 goal
    variations of each task (``metaworld.Task`` records, pure data)."""

    train_classes: dict
    train_tasks: list


@functools.lru_cache(maxsize=4)
def _benchmark(seed: int, root: Path | None = None) -> Benchmark:
    """The MT10 benchmark for ``seed``. Building it costs seconds (``metaworld.MT10`` makes all
    ten environments and resets each 50 times to draw its goals) and every process that makes a
    Meta-World environment needs it: evaluation and collector workers, sweep workers, every
    command. Its goals are pure data, so they are kept in `goal_cache_file` once built and read
    back in a millisecond; a file that is missing, damaged or not writable means building them
    (the same goals: ``tests/test_mw.py`` checks it)."""
    import metaworld
    import metaworld.env_dict

    classes = metaworld.env_dict.MT10_V3
    path = goal_cache_file(seed, root)
    with contextlib.suppress(OSError, pickle.UnpicklingError, EOFError, AttributeError,
                             ValueError, TypeError):
        tasks = pickle.loads(path.read_bytes())
        if isinstance(tasks, list) and {t.env_name for t in tasks} == set(classes) \
                and len(tasks) == 50 * len(classes):
            return Benchmark(classes, tasks)
    tasks = list(metaworld.MT10(seed=seed).train_tasks)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with contextlib.suppress(OSError):
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp.write_bytes(pickle.dumps(tasks))
            os.replace(tmp, path)  # whole or not at all: processes race to write the same bytes
        finally:
            tmp.unlink(missing_ok=True)  # a write cut short (a full disk) leaves nothing behind
    return Benchmark(classes, tasks)


class MetaWorldTask(gym.Env):
    """One MT10 task; each episode samples one of its 50 goal variations, or takes goal
    ``k mod 50`` when reset with ``options={"goal_index": k}`` (evaluation).

    Observation: 39-d float64 (hand/object features of two frames, then the 3-d goal).
    Action: Box(-1, 1, (4,)). ``info["success"]`` is Meta-World's own 0/1 flag on every step.
    """

    metadata = {"render_modes": []}

    def __init__(self, task: str, seed: int, max_episode_steps: int):
        bench = _benchmark(seed)
        self.task = task
        self._goals = [t for t in bench.train_tasks if t.env_name == task]
        self._env = bench.train_classes[task]()
        # Meta-World raises past its own max_path_length; we truncate at ours.
        self._env.max_path_length = max_episode_steps
        self.max_episode_steps = max_episode_steps
        self._env.set_task(self._goals[0])
        self.action_space = gym.spaces.Box(-1.0, 1.0, (4,), np.float32)
        space = self._env.sawyer_observation_space
        self.observation_space = gym.spaces.Box(space.low, space.high, dtype=np.float64)
        self._seed(seed)
        self._steps = 0

    def _seed(self, seed: int) -> None:
        self._env.seed(seed)
        self._np_random, _ = gym.utils.seeding.np_random(seed)
        self.action_space.seed(seed)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self._seed(seed)
        if options and "goal_index" in options:
            goal = self._goals[int(options["goal_index"]) % len(self._goals)]
        else:
            goal = self._goals[int(self._np_random.integers(len(self._goals)))]
        self._env.set_task(goal)
        obs, _ = self._env.reset()
        self._steps = 0
        return obs, {"success": 0.0}

    def step(self, action):
        obs, reward, _, _, info = self._env.step(np.asarray(action, dtype=np.float32))
        self._steps += 1
        # Meta-World tasks have no terminal state: episodes end only by the time limit.
        truncated = self._steps >= self.max_episode_steps
        return obs, float(reward), False, truncated, {"success": float(info["success"])}

    @property
    def raw(self):
        """The underlying metaworld SawyerXYZEnv (for scripted policies and tests)."""
        return self._env

    def close(self) -> None:
        self._env.close()


def make_task_env(task: str, seed: int, max_episode_steps: int) -> gym.Env:
    """The MT10 task ``task`` seeded with ``seed`` (goal set and simulator)."""
    return MetaWorldTask(task, seed=seed, max_episode_steps=max_episode_steps)
