"""How each task is proven solvable: the scripted solver's episodes beside zero and random actions.

    .venv/bin/python bench/scripted.py [--seeds 0,1,2,3,4] [--domain fk] [--json]

For every task of the domain and every seed: the scripted solver (`salctl.envs.scripted_policy`)
runs one whole episode through `make_env` and actions only; zero actions and uniform random
actions run the same episode length. Printed per task: steps to the first success (mean and max
over the seeds), how many seeds succeeded, and the mean return of each of the three.
A measurement, printed; the pass/fail checks are in tests/test_scripted.py.
"""

from __future__ import annotations

import argparse
import json
import statistics

import numpy as np

from salctl.envs import get_domain, make_env
from salctl.envs.scripted import run_episode, scripted_policy
from salctl.errors import SalctlError


def _uniform(dim: int, seed: int):
    rng = np.random.default_rng(seed)
    return lambda _obs: rng.uniform(-1, 1, dim).astype(np.float32)


def measure(domain: str, task: str, seeds: list[int]) -> dict:
    row: dict = {"task": f"{domain}/{task}", "seeds": seeds}
    try:
        policy = scripted_policy(domain, task)
    except SalctlError as e:
        return {**row, "solver": None, "reason": str(e)}
    env = make_env(domain, task, seed=seeds[0])
    dim = env.action_space.shape[0]
    scripted, zero, rand = [], [], []
    for seed in seeds:
        scripted.append(run_episode(env, policy.get_action, seed))
        zero.append(run_episode(env, lambda _o: np.zeros(dim, np.float32), seed))
        rand.append(run_episode(env, _uniform(dim, seed), seed))
    env.close()
    steps = [e.first_success for e in scripted if e.first_success is not None]
    return {
        **row,
        "solver": type(policy).__name__,
        "solved": len(steps),
        "steps_mean": statistics.mean(steps) if steps else None,
        "steps_max": max(steps) if steps else None,
        "return_scripted": statistics.mean(e.episode_return for e in scripted),
        "return_zero": statistics.mean(e.episode_return for e in zero),
        "return_random": statistics.mean(e.episode_return for e in rand),
        "zero_or_random_succeeded": sum(e.first_success is not None for e in zero + rand),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0,1,2,3,4")
    ap.add_argument("--domain", default="fk")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    rows = [measure(args.domain, t, seeds) for t in get_domain(args.domain).tasks]
    if args.json:
        print(json.dumps(rows, indent=2))
        return
    print("| task | solved | steps to success (mean / max) | return scripted | zero | random |")
    print("|---|---:|---:|---:|---:|---:|")
    for r in rows:
        if r["solver"] is None:
            print(f"| {r['task']} | no solver: {r['reason']} | | | | |")
            continue
        steps = "-" if r["steps_mean"] is None else f"{r['steps_mean']:.0f} / {r['steps_max']}"
        print(f"| {r['task']} | {r['solved']}/{len(r['seeds'])} | {steps} | "
              f"{r['return_scripted']:.0f} | {r['return_zero']:.0f} | {r['return_random']:.0f} |")


if __name__ == "__main__":
    main()
