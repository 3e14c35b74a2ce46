"""How well the Fetch domain's scripted solvers solve their tasks. A measurement, printed; not a
test (the pass/fail checks are in plugins/salctl-fetch/tests).

    .venv/bin/python plugins/salctl-fetch/bench/solvers.py [--seeds 20] [--tasks push,slide]
        [--json] [--step-cost]

For every task and every seed 0..N-1: the solver of `salctl.envs.scripted_policy("fetch",
task)` runs one whole episode (50 steps) of `salctl.envs.make_env("fetch", task)` through
`salctl.envs.scripted.run_episode`, which resets with the seed and acts through actions only.
Printed per task: the share of seeds solved (``info["success"]`` 1 at some step, as salctl's
evaluation counts an episode), the share still solved at the episode's last step, and the steps
to the first success (mean and max over the solved seeds), with the seeds that failed.

``--step-cost`` also times random-action steps of each Fetch task against Meta-World's
reach-v3 (both through `salctl.envs.make_env`, in interleaved chunks so that the machine's load
falls on both alike): the ratio is the domain's ``step_cost`` (salctl/envs/registry.py).

Needs the plugin installed (``pip install -e plugins/salctl-fetch`` from the repository root).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time

import numpy as np


def measure(task: str, seeds: list[int]) -> dict:
    """The solver's episodes of ``task`` on ``seeds``: one row of the table."""
    from salctl.envs import make_env, scripted_policy
    from salctl.envs.scripted import run_episode

    policy = scripted_policy("fetch", task)
    env = make_env("fetch", task, seed=seeds[0])
    start = time.perf_counter()
    episodes = [run_episode(env, policy.get_action, seed) for seed in seeds]
    seconds = time.perf_counter() - start
    env.close()
    steps = [e.first_success for e in episodes if e.first_success is not None]
    return {
        "task": f"fetch/{task}",
        "solver": type(policy).__name__,
        "seeds": len(seeds),
        "solved": len(steps),
        "success_rate": len(steps) / len(seeds),
        "final_success_rate": sum(e.final_success for e in episodes) / len(seeds),
        "steps_mean": statistics.mean(steps) if steps else None,
        "steps_max": max(steps) if steps else None,
        "failed_seeds": [s for s, e in zip(seeds, episodes, strict=True)
                         if e.first_success is None],
        "seconds": round(seconds, 2),
    }


def _seconds(env, steps: int, rng: np.random.Generator) -> float:
    """Seconds for ``steps`` random-action steps of ``env``, resetting when it truncates."""
    actions = rng.uniform(-1, 1, (steps, env.action_space.shape[0])).astype(np.float32)
    start = time.perf_counter()
    for a in actions:
        _, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            env.reset()
    return time.perf_counter() - start


def step_cost(tasks: list[str], steps: int = 500, chunks: int = 8) -> dict[str, float]:
    """Seconds per step of each Fetch task over seconds per step of Meta-World's reach-v3."""
    from salctl.envs import make_env

    rng = np.random.default_rng(0)
    mw = make_env("mw", "reach-v3", seed=0)
    mw.reset(seed=0)
    out = {}
    for task in tasks:
        env = make_env("fetch", task, seed=0)
        env.reset(seed=0)
        t_mw = t_fetch = 0.0
        for _ in range(chunks):
            t_mw += _seconds(mw, steps, rng)
            t_fetch += _seconds(env, steps, rng)
        env.close()
        out[f"fetch/{task}"] = round(t_fetch / t_mw, 2)
    mw.close()
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20, help="seeds 0..N-1 per task (default 20)")
    ap.add_argument("--tasks", default=None, help="comma-separated Fetch tasks (default: all)")
    ap.add_argument("--json", action="store_true", help="print one JSON document")
    ap.add_argument("--step-cost", action="store_true",
                    help="also time a step of each task against a Meta-World step")
    args = ap.parse_args()

    from salctl.envs import get_domain
    from salctl.errors import SalctlError

    try:
        domain = get_domain("fetch")
    except SalctlError as e:
        sys.exit(f"{e} (install the plugin: pip install -e plugins/salctl-fetch)")
    tasks = args.tasks.split(",") if args.tasks else list(domain.tasks)
    for t in tasks:
        if t not in domain.tasks:
            sys.exit(f"unknown Fetch task {t!r}; valid tasks: {', '.join(domain.tasks)}")
    seeds = list(range(args.seeds))
    rows = []
    for t in tasks:
        rows.append(measure(t, seeds))
        if not args.json:
            print(f"measured fetch/{t}", file=sys.stderr)
    costs = step_cost(tasks) if args.step_cost else None
    if args.json:
        print(json.dumps({"rows": rows, "step_cost": costs}, indent=2))
        return
    print("| task | seeds | success rate | final success | steps to success (mean / max) |")
    print("|---|---:|---:|---:|---:|")
    for r in rows:
        steps = ("" if r["steps_mean"] is None
                 else f"{r['steps_mean']:.1f} / {r['steps_max']}")
        print(f"| {r['task']} | {r['seeds']} | {r['success_rate']:.0%} | "
              f"{r['final_success_rate']:.0%} | {steps} |")
    for r in rows:
        if r["failed_seeds"]:
            print(f"{r['task']}: not solved on seeds {r['failed_seeds']}")
    if costs:
        print("step cost (a Meta-World reach-v3 step = 1): "
              + ", ".join(f"{k} {v}" for k, v in costs.items()))


if __name__ == "__main__":
    main()
