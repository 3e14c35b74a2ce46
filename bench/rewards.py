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
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from salctl.envs.approach import SOURCES, rise_table, trace  # noqa: E402

DEFAULT = "mw/door-open-v3,fk/microwave,mw/drawer-close-v3,fk/slide-cabinet"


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
        print("| task | source | reward version | approach rise, seeds 0-2 | highest approach "
              "reward | random actions' mean reward |")
        print("|---|---|---|---|---|---|")
        for r in rows:
            rise = " / ".join(f"{x:.2f}" for x in r["rise"])
            top = " / ".join("-" if x is None else f"{x:.2f}" for x in r["approach"])
            rnd = " / ".join(f"{x:.2f}" for x in r["random_mean"])
            print(f"| {r['task']} | {SOURCES.get(r['task'], '')} | {r['reward_version'] or ''} "
                  f"| {rise} | {top} | {rnd} |")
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
