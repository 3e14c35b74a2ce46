"""Two toy domains whose tasks have known counterparts: the ground truth for alignment inference.

``toya`` and ``toyb`` are the *same* point-mass MDPs seen through different observation and
action coordinates, so nothing lines up column by column:

- ``toya``: obs = (x, y, t/limit, goal_x, goal_y), 5-d (the goal entries are 0 unless
  ``SHOW_GOAL``); action 3-d, the first two move it, the third is ignored.
- ``toyb``: obs = ``MIX @ (x, y, t/limit, goal_x, goal_y)`` (a fixed, seeded 7x5 mixing) followed
  by one constant entry and one noise entry, 9-d; action 2-d, scaled by ``SCALE_B`` and rotated by
  ``ROT_B`` before it moves the mass.

Both domains move the mass by ``0.1 * a`` with ``a`` norm-clipped to 1 (``toyb``: after its scale
and rotation), start it from a small disc and keep it in a disc of radius 1.2, so the dynamics are
rotation-invariant and task ``toya/x`` is isomorphic to task ``toyb/TRUE_PAIRS[x]``: reward
``-distance to the goal``, success within 0.1 of it, the same goal in the underlying plane.

Identifiability. A method that only sees each domain in its own coordinates can recover a
pairing only up to the symmetries of the goal set: with four goals on a square (left/right/up/
down at one radius) any of the square's 8 symmetries gives an equally valid pairing, and no
domain-agnostic method can tell them apart. The default ``GOALS`` therefore break every symmetry:
each goal has its own distance from the start (so first-order statistics such as the return
differ between tasks) and the goal set has no rotation or reflection symmetry (so relations
between tasks are informative too). ``GOAL_SETS`` holds other configurations for experiments;
the environments read ``GOALS`` when they are built, so assigning another set to
``toy_pair.GOALS`` before training changes both domains together.

``toyb``'s task names differ from ``toya``'s and come in a shuffled order, so a method cannot
pair tasks by name or position. `register` adds both domains to the registry for good
(idempotent); `install` does it for one test through pytest's ``monkeypatch``.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from salctl.envs.registry import DOMAINS, Domain, register_domain

MAX_STEPS = 40

TASKS_A = ("left", "up", "right", "down")
TASKS_B = ("north", "west", "south", "east")  # shuffled: position says nothing
TRUE_PAIRS = {"left": "west", "up": "north", "right": "east", "down": "south"}
"""toya task -> its counterpart in toyb (the ground truth)."""
TRUE_KEYS = {f"toya/{a}": f"toyb/{b}" for a, b in TRUE_PAIRS.items()}

GOAL_SETS = {
    # Default: distinct distances and no symmetry of the set (first- and second-order cues).
    "asym": {"left": (-0.3, 0.0), "up": (0.0, 0.5), "right": (0.7, 0.0), "down": (0.0, -0.9)},
    # One distance, irregular angles (0, 45, 125, 240 degrees): only relations between tasks
    # identify them.
    "ring": {a: (0.6 * np.cos(np.radians(d)), 0.6 * np.sin(np.radians(d)))
             for a, d in zip(("right", "up", "left", "down"), (0, 45, 125, 240), strict=True)},
    # A square: the pairing is identifiable only up to the square's 8 symmetries.
    "square": {"left": (-0.5, 0.0), "up": (0.0, 0.5), "right": (0.5, 0.0), "down": (0.0, -0.5)},
}
GOALS: dict[str, tuple[float, float]] = dict(GOAL_SETS["asym"])
"""Goal of each toya task in the underlying plane (toyb's counterpart has the same goal)."""
SHOW_GOAL = False
"""Whether the goal is part of the observation (read when an environment is built). Hidden (the
default), its entries are 0 and a task is known to the policy by its one-hot ID alone, so what
an ID does is what its task is; shown, the policy learns to follow the observed goal and to
ignore the ID, and ID-based signals (running task k with task i's ID) fade as training goes."""

_rng = np.random.default_rng(20240611)
MIX = _rng.normal(size=(7, 5)) / np.sqrt(5.0)
"""toyb's observation mixing, rows = its first 7 observation entries."""
ANGLE_B = np.radians(130.0)
ROT_B = np.array([[np.cos(ANGLE_B), -np.sin(ANGLE_B)], [np.sin(ANGLE_B), np.cos(ANGLE_B)]])
SCALE_B = 1.6
"""toyb's action is multiplied by this, rotated by ``ROT_B``, then norm-clipped to 1."""
CONST_B, NOISE_B = 0.5, 0.05

_B_TO_A = {b: a for a, b in TRUE_PAIRS.items()}
TASK_TABLE = {
    **{t: {"reward": "negative distance", "success": "within 0.1 of the goal"} for t in TASKS_A},
    **{t: {"reward": "negative distance", "success": "within 0.1 of the goal"} for t in TASKS_B},
}

DOMAIN_A = Domain(
    name="toya", title="Toy pair A (plain point mass)", tasks=TASKS_A, obs_dim=5, action_dim=3,
    goal_dim=2, module="toy_pair", max_episode_steps=MAX_STEPS, label="Toy A", short="TOYA",
    marker="D", colormap="Greens",
)
DOMAIN_B = Domain(
    name="toyb", title="Toy pair B (mixed observation, rotated action)", tasks=TASKS_B,
    obs_dim=9, action_dim=2, goal_dim=0, module="toy_pair", max_episode_steps=MAX_STEPS,
    label="Toy B", short="TOYB", marker="v", colormap="Purples",
)


def _clip_norm(v: np.ndarray, r: float) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v * (r / n) if n > r else v


class PairPointMass(gym.Env):
    """The point mass of either domain (``mixed``: toyb's coordinates)."""

    def __init__(self, goal, mixed: bool, seed: int, max_episode_steps: int):
        self.goal = np.asarray(goal, np.float64)
        self.show_goal = SHOW_GOAL
        self.mixed = mixed
        self.limit = max_episode_steps
        dim, act = (9, 2) if mixed else (5, 3)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (dim,), np.float64)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (act,), np.float32)
        self._np_random, _ = gym.utils.seeding.np_random(seed)

    def features(self) -> np.ndarray:
        """The underlying (x, y, t/limit, goal_x, goal_y), the same in both domains (the goal
        zeroed where it is hidden)."""
        goal = self.goal if self.show_goal else np.zeros(2)
        return np.concatenate([self.pos, [self.t / self.limit], goal])

    def _obs(self):
        f = self.features()
        if not self.mixed:
            return f
        return np.concatenate([MIX @ f, [CONST_B, self.np_random.normal(0.0, NOISE_B)]])

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        r, phi = 0.1 * np.sqrt(self.np_random.uniform()), self.np_random.uniform(0, 2 * np.pi)
        self.pos = np.array([r * np.cos(phi), r * np.sin(phi)])
        self.t = 0
        return self._obs(), {"success": 0.0}

    def step(self, action):
        a = np.asarray(action, np.float64)
        move = ROT_B @ (SCALE_B * a[:2]) if self.mixed else a[:2]
        self.pos = _clip_norm(self.pos + 0.1 * _clip_norm(move, 1.0), 1.2)
        self.t += 1
        dist = float(np.linalg.norm(self.pos - self.goal))
        return self._obs(), -dist, False, self.t >= self.limit, {"success": float(dist < 0.1)}


def make_task_env(task: str, seed: int, max_episode_steps: int) -> gym.Env:
    """Either domain's task (the two domains' task names are distinct)."""
    if task in GOALS:
        return PairPointMass(GOALS[task], False, seed, max_episode_steps)
    return PairPointMass(GOALS[_B_TO_A[task]], True, seed, max_episode_steps)


def register() -> tuple[Domain, Domain]:
    """Register ``toya`` and ``toyb`` (again: no-op). ``toy_pair`` must be importable (the tests
    folder on ``sys.path``, as under pytest)."""
    for d in (DOMAIN_A, DOMAIN_B):
        if DOMAINS.get(d.name) is not d:
            if d.name in DOMAINS:
                del DOMAINS[d.name]
            register_domain(d)
    return DOMAIN_A, DOMAIN_B


def install(monkeypatch) -> tuple[Domain, Domain]:
    """Put both domains in the registry for one test only (pytest's ``monkeypatch``), as
    tests/test_training.py does with the toy domain: nothing stays registered afterwards."""
    for d in (DOMAIN_A, DOMAIN_B):
        monkeypatch.setitem(DOMAINS, d.name, d)
    return DOMAIN_A, DOMAIN_B


def unique_ids() -> dict[str, int]:
    """Every toya and toyb task its own ID (the ``unique`` alignment of this pair)."""
    keys = [*DOMAIN_A.task_keys(), *DOMAIN_B.task_keys()]
    return {k: i for i, k in enumerate(keys)}
