"""Does a task's reward lead to its object? The reward along a scripted approach.

A learner finds success only where the reward rises on the way to it. `trace` runs a task's
scripted solver (`salctl.envs.scripted_policy`) from ``reset(seed)`` and keeps the reward of
every step; `approach_rise` reads from it how much the reward rises while the gripper
approaches, before it first stands 0.5 above its value after the first step (where contact
terms switch on). Rewards with a grab term (Meta-World's door-open, push, pick-place and dial-turn,
and the kitchen's ports of them) pay the approach only while the gripper is commanded closed,
so the rise is the best of the solve with the solver's own fingers and with the fingers
commanded closed throughout, the arm acting as the solver says. docs/domains.md ("Does a kitchen
reward lead?") gives the measured table; ``bench/rewards.py --rise`` prints it.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence

import numpy as np

SOURCES: dict[str, str] = {
    "fk/microwave": "mw/door-open-v3", "fk/right-hinge-cabinet": "mw/door-open-v3",
    "fk/light-switch": "sweep", "fk/top-right-burner": "dial-turn",
    "fk/top-left-burner": "dial-turn", "fk/bottom-right-burner": "dial-turn",
    "fk/bottom-left-burner": "dial-turn", "fk/slide-cabinet": "mw/push-v3",
    "fk/kettle": "mw/pick-place-v3",
}
"""The nine kitchen tasks a scripted solver solves, each with the Meta-World reward it is ported
from (the paper's Table 2); sweep and dial-turn are not MT10 tasks, so their key is bare."""

RISE_SHARE = 0.8
"""A kitchen reward must rise along its approach by at least this share of its source's rise."""
RISE_FLOOR = 0.3
"""The rise a kitchen reward must reach where its source is not an MT10 task."""

_CLOSE: dict[str, Callable[[np.ndarray], None]] = {
    "fk": lambda a: a.__setitem__(slice(7, 9), -1.0),  # both finger velocities close the hand
    "mw": lambda a: a.__setitem__(3, 1.0),  # Meta-World's gripper effort, +1 closes
}
"""How each domain's action commands its gripper closed."""


def trace(key: str, steps: int, seed: int, close_fingers: int = 0,
          reward_version: str | None = None, random_too: bool = True) -> dict:
    """The rewards of the scripted solve of ``key`` (the gripper commanded closed for its first
    ``close_fingers`` steps) and, with ``random_too``, of as many uniform random actions, under
    the domain's ``reward_version`` (None: the current one)."""
    from salctl.envs import make_env, scripted_policy

    domain, task = key.split("/", 1)
    kw = {} if reward_version is None else {"reward_version": reward_version}
    env = make_env(domain, task, seed=seed, max_episode_steps=steps, **kw)
    policy = scripted_policy(domain, task, reward_version)
    obs, _ = env.reset(seed=seed)
    rewards, first = [], None
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", "Constant\\(s\\) may be too high")  # metaworld's policies
        for t in range(steps):
            act = np.array(policy.get_action(obs), np.float32, copy=True)
            if t < close_fingers:
                _CLOSE[domain](act)
            obs, r, _, _, info = env.step(act)
            rewards.append(float(r))
            if first is None and float(info["success"]) > 0:
                first = t + 1
    env.close()
    random = [np.nan]
    if random_too:
        rnd = make_env(domain, task, seed=seed, max_episode_steps=steps, **kw)
        rnd.reset(seed=seed)
        rng = np.random.default_rng(seed)
        random = [float(rnd.step(rng.uniform(-1, 1, rnd.action_space.shape).astype(np.float32))[1])
                  for _ in range(steps)]
        rnd.close()
    moved = next((i for i, r in enumerate(rewards) if r > rewards[0] + 0.5), None)
    return {"task": key, "rewards": rewards, "first_success": first,
            "first_step_half_a_point_above_reset": moved,
            "rise_before_that": (max(rewards[:moved]) - rewards[0]) if moved else None,
            "random_mean": float(np.mean(random)), "random_max": float(np.max(random))}


def approach_rise(key: str, seeds: Sequence[int] = (0, 1, 2), steps: int = 400,
                  reward_version: str | None = None) -> dict:
    """On each seed: ``rise``, the approach rise of ``key`` (the module docstring), the best of
    the solver's own fingers and fingers commanded closed; ``approach``, the highest reward of
    that approach; and ``random_mean``, the mean reward of uniform random actions."""
    out: dict = {"task": key, "reward_version": reward_version, "rise": [], "approach": [],
                 "random_mean": []}
    for seed in seeds:
        runs = [trace(key, steps, seed, close, reward_version, random_too=close == 0)
                for close in (0, steps)]
        best = max(runs, key=lambda r: r["rise_before_that"] or 0.0)
        moved = best["first_step_half_a_point_above_reset"]
        out["rise"].append(best["rise_before_that"] or 0.0)
        out["approach"].append(max(best["rewards"][:moved]) if moved else None)
        out["random_mean"].append(runs[0]["random_mean"])
    return out


def required_rise(key: str, source_rise: float | None) -> float:
    """The rise the kitchen task ``key`` must reach: `RISE_SHARE` of its source's measured
    rise, or `RISE_FLOOR` where the source is not an MT10 task (``source_rise`` None)."""
    if SOURCES[key].startswith("mw/"):
        if source_rise is None:
            raise ValueError(f"{key}: its source {SOURCES[key]} needs a measured rise")
        return RISE_SHARE * source_rise
    return RISE_FLOOR


def rise_table(seeds: Sequence[int] = (0, 1, 2), steps: int = 400) -> list[dict]:
    """`approach_rise` of every kitchen task of `SOURCES` under the current reward version, and
    under each earlier one that rewarded it differently (`salctl.envs.fk.CHANGED_IN`), then of
    the Meta-World sources."""
    from salctl.envs.fk import CHANGED_IN, REWARD_VERSION, REWARD_VERSIONS, TASKS

    versions = list(REWARD_VERSIONS)
    rows = []
    for key in SOURCES:
        family = TASKS[key.split("/", 1)[1]].reward
        for i, v in enumerate(versions):
            later = versions[i + 1:]
            if v == REWARD_VERSION or any(family in CHANGED_IN.get(w, ()) for w in later):
                rows.append(approach_rise(key, seeds, steps, v))
    sources = sorted({s for s in SOURCES.values() if s.startswith("mw/")})
    return rows + [approach_rise(k, seeds, steps) for k in sources]
