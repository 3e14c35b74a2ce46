"""The reward along a scripted solve, step by step: does a task's reward lead to its success?

    .venv/bin/python bench/rewards.py [--tasks mw/door-open-v3,fk/microwave] [--steps 120]
                                      [--every 6] [--seed 0] [--json]
    .venv/bin/python bench/rewards.py --rise [--json]   # the approach-rise table

A learner finds success only where the reward rises on the way to it. For each task this runs
its scripted solver (`salctl.envs.scripted_policy`) from ``reset(seed)`` and prints the reward
every ``every`` steps, the step of first success, and, for comparison, the mean and largest
reward of the same number of uniform random actions. A reward that stays flat while the solver
approaches the object (before the first step at which it grows) gives a learner nothing to
follow until it touches the object by chance. Rewards with a grab term (Meta-World's door-open,
push, pick-place, and the kitchen's ports of them) pay the approach only while the gripper is
commanded closed: ``--close-fingers N`` commands it closed for the first N steps of the solve
(the kitchen's finger actions, or Meta-World's ``action[3]``), the arm acting as the solver says.
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

DEFAULT = "mw/door-open-v3,fk/microwave,mw/drawer-close-v3,fk/slide-cabinet"


def _closed(domain: str, action: np.ndarray) -> np.ndarray:
    """``action`` with the gripper commanded closed (kitchen: both finger velocities -1, which
    close the hand; Meta-World: ``action[3]`` +1)."""
    out = np.array(action, np.float32, copy=True)
    if domain == "fk":
        out[7:9] = -1.0
    else:
        out[3] = 1.0
    return out


def trace(key: str, steps: int, seed: int, close_fingers: int = 0,
          reward_version: str | None = None) -> dict:
    """Rewards of the scripted solve (the gripper commanded closed for its first
    ``close_fingers`` steps) and of random actions on task ``key``, under the domain's
    ``reward_version`` (None: the current one)."""
    from salctl.envs import make_env, scripted_policy

    domain, task = key.split("/", 1)
    kw = {} if reward_version is None else {"reward_version": reward_version}
    env = make_env(domain, task, seed=seed, max_episode_steps=steps, **kw)
    policy = scripted_policy(domain, task)
    obs, _ = env.reset(seed=seed)
    rewards, first = [], None
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", "Constant\\(s\\) may be too high")  # metaworld's policies
        for t in range(steps):
            act = policy.get_action(obs)
            obs, r, _, _, info = env.step(_closed(domain, act) if t < close_fingers else act)
            rewards.append(float(r))
            if first is None and float(info["success"]) > 0:
                first = t + 1
    env.close()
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


SOURCES = {  # each kitchen task's Meta-World source reward (the paper's Table 2)
    "fk/microwave": "mw/door-open-v3", "fk/right-hinge-cabinet": "mw/door-open-v3",
    "fk/light-switch": "sweep", "fk/top-right-burner": "dial-turn",
    "fk/top-left-burner": "dial-turn", "fk/bottom-right-burner": "dial-turn",
    "fk/bottom-left-burner": "dial-turn", "fk/slide-cabinet": "mw/push-v3",
    "fk/kettle": "mw/pick-place-v3",
}
"""The nine reachable kitchen tasks and their sources; sweep and dial-turn are not MT10 tasks."""


def approach_rise(key: str, seeds=(0, 1, 2), steps: int = 120,
                  reward_version: str | None = None) -> dict:
    """The approach rise of ``key`` on each seed: the rise of the reward before it first
    stands 0.5 above its value after the first step (where contact terms switch on), the best
    of the solve with the solver's own fingers and with the fingers commanded closed
    throughout (a grab term pays the approach only while closing), and the mean reward of
    uniform random actions."""
    out = {"task": key, "reward_version": reward_version, "rise": [], "random_mean": []}
    for seed in seeds:
        runs = [trace(key, steps, seed, close, reward_version) for close in (0, steps)]
        out["rise"].append(max(r["rise_before_that"] or 0.0 for r in runs))
        out["random_mean"].append(runs[0]["random_mean"])
    return out


def rise_table(versions=("1", "2"), seeds=(0, 1, 2)) -> list[dict]:
    """`approach_rise` of every reachable kitchen task under each reward version, and of the
    Meta-World sources."""
    rows = [approach_rise(k, seeds, reward_version=v) for k in SOURCES for v in versions]
    sources = sorted({s for s in SOURCES.values() if s.startswith("mw/")})
    return rows + [approach_rise(k, seeds) for k in sources]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tasks", default=DEFAULT)
    ap.add_argument("--steps", type=int, default=120)
    ap.add_argument("--every", type=int, default=6)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--close-fingers", type=int, default=0, metavar="N",
                    help="command the gripper closed for the solve's first N steps")
    ap.add_argument("--rise", action="store_true",
                    help="the approach-rise table: every reachable kitchen task under each reward "
                         "version beside its Meta-World source, seeds 0-2")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    if args.rise:
        rows = rise_table()
        if args.json:
            print(json.dumps(rows, indent=2))
            return 0
        print("| task | source | version | rise, seeds 0-2 | random mean |")
        print("|---|---|---|---|---|")
        for r in rows:
            rise = " / ".join(f"{x:.2f}" for x in r["rise"])
            print(f"| {r['task']} | {SOURCES.get(r['task'], '')} | {r['reward_version'] or ''} "
                  f"| {rise} | {max(r['random_mean']):.3f} |")
        return 0
    rows = [trace(k.strip(), args.steps, args.seed, args.close_fingers)
            for k in args.tasks.split(",") if k.strip()]
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    for r in rows:
        shown = " ".join(f"{i}:{r['rewards'][i]:.2f}" for i in range(0, args.steps, args.every))
        print(f"{r['task']}: first success at step {r['first_success']}; the reward first stands "
              f"0.5 above its reset value at step {r['first_step_half_a_point_above_reset']}, and "
              f"rises {r['rise_before_that'] or 0:.2f} before that; random actions: mean "
              f"{r['random_mean']:.2f}, max {r['random_max']:.2f}\n  {shown}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
