"""Env steps per second: salctl's environments against the raw upstream ones, and synchronous
against subprocess vectorisation. A measurement, printed; not a test.

    .venv/bin/python bench/envs.py [--steps 2000] [--json]

Target (issue "Package, CI, and the two real domains"): our wrappers cost at most 10% over the
raw environments.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np


def _rate(env, steps: int, action_dim: int, raw_limit: int | None = None) -> float:
    """Steps/s of random actions, resetting at truncation (or every ``raw_limit`` steps)."""
    rng = np.random.default_rng(0)
    acts = rng.uniform(-1, 1, (steps, action_dim)).astype(np.float32)
    env.reset(seed=0) if raw_limit is None else env.reset()
    t = 0
    start = time.perf_counter()
    for a in acts:
        _, _, term, trunc, _ = env.step(a)
        t += 1
        if term or trunc or (raw_limit is not None and t >= raw_limit):
            env.reset()
            t = 0
    return steps / (time.perf_counter() - start)


def raw_mw(task: str):
    import metaworld

    bench = metaworld.MT10(seed=0)
    env = bench.train_classes[task]()
    env.set_task(next(t for t in bench.train_tasks if t.env_name == task))
    env.seed(0)
    return env


def raw_fk():
    import gymnasium as gym

    from salctl.envs.fk import _kitchen_class

    _kitchen_class()  # imports gymnasium-robotics with its Adroit notice silenced
    # What a user of gymnasium-robotics gets, without the passive checker's per-step warnings.
    return gym.make("FrankaKitchen-v1", max_episode_steps=10**9, disable_env_checker=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=2000, help="steps per single-env measurement")
    ap.add_argument("--vec-steps", type=int, default=200, help="vector steps (all ten tasks)")
    ap.add_argument("--rounds", type=int, default=3, help="alternating rounds; the best of each is kept")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()

    from salctl.envs import DOMAINS, make_env
    from salctl.envs.vector import TaskVectorEnv

    rows = []
    for domain, tasks in (("mw", ["reach-v3", "pick-place-v3", "door-open-v3"]), ("fk", ["microwave", "kettle", "top-left-burner"])):
        dim = DOMAINS[domain].action_dim
        steps = args.steps if domain == "mw" else max(args.steps // 4, 100)
        for task in tasks:
            raw = raw_mw(task) if domain == "mw" else raw_fk()
            ours = make_env(domain, task, seed=0)
            raw_sps = our_sps = 0.0
            for _ in range(args.rounds):  # alternate, so background load hits both alike
                raw_sps = max(raw_sps, _rate(raw, steps, dim, raw_limit=500))
                our_sps = max(our_sps, _rate(ours, steps, dim))
            rows.append({
                "what": "single", "domain": domain, "task": task, "raw_sps": round(raw_sps, 1),
                "ours_sps": round(our_sps, 1), "overhead_pct": round(100 * (raw_sps / our_sps - 1), 1),
            })
        for mode in ("sync", "async"):
            vec = TaskVectorEnv(domain, DOMAINS[domain].tasks, seed=0, mode=mode)
            vec.reset(seed=0)
            acts = np.random.default_rng(0).uniform(-1, 1, (args.vec_steps, vec.num_envs, dim)).astype(np.float32)
            start = time.perf_counter()
            for a in acts:
                vec.step(a)
            sps = args.vec_steps * vec.num_envs / (time.perf_counter() - start)
            vec.close()
            rows.append({"what": f"vector-{mode}", "domain": domain, "task": "all ten", "ours_sps": round(sps, 1)})

    if args.json:
        print(json.dumps({"cores": os.cpu_count(), "rows": rows}, indent=2))
        return
    print(f"env steps/s on {os.cpu_count()} cores (random actions, resets at 500 steps)")
    print(f"{'what':<13} {'task':<20} {'raw':>9} {'salctl':>9} {'overhead':>9}")
    for r in rows:
        raw = f"{r['raw_sps']:9.0f}" if "raw_sps" in r else f"{'':>9}"
        over = f"{r['overhead_pct']:8.1f}%" if "overhead_pct" in r else f"{'':>9}"
        print(f"{r['what']:<13} {r['domain'] + '/' + r['task']:<20} {raw} {r['ours_sps']:9.0f} {over}")


if __name__ == "__main__":
    main()
