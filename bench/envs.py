"""Env steps per second: salctl's environments against the raw upstream ones, and synchronous
against subprocess vectorisation. A measurement, printed; not a test.

    .venv/bin/python bench/envs.py [--steps 2000] [--json]

Target: our wrappers cost at most 10% over the raw environments.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np


class _Stepper:
    """Random-action steps of one env, resetting at truncation (or every ``raw_limit`` steps)."""

    def __init__(self, env, action_dim: int, raw_limit: int | None = None):
        self.env, self.raw_limit, self.t = env, raw_limit, 0
        self.rng = np.random.default_rng(0)
        self.dim = action_dim
        env.reset(seed=0) if raw_limit is None else env.reset()

    def seconds(self, steps: int) -> float:
        acts = self.rng.uniform(-1, 1, (steps, self.dim)).astype(np.float32)
        start = time.perf_counter()
        for a in acts:
            _, _, term, trunc, _ = self.env.step(a)
            self.t += 1
            if term or trunc or (self.raw_limit is not None and self.t >= self.raw_limit):
                self.env.reset()
                self.t = 0
        return time.perf_counter() - start


def _compare(raw: _Stepper, ours: _Stepper, steps: int, chunks: int) -> tuple[float, float]:
    """Steps/s of both, measured in interleaved chunks so that the machine's drifting load
    falls on both alike."""
    t_raw = t_ours = 0.0
    for _ in range(chunks):
        t_raw += raw.seconds(steps)
        t_ours += ours.seconds(steps)
    n = steps * chunks
    return n / t_raw, n / t_ours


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
    ap.add_argument("--steps", type=int, default=6000, help="MW steps per single-env measurement (FK: a quarter)")
    ap.add_argument("--vec-steps", type=int, default=200, help="vector steps (all ten tasks)")
    ap.add_argument("--chunks", type=int, default=12, help="interleaved raw/ours chunks per task")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()

    from salctl.envs import DOMAINS, make_env
    from salctl.envs.vector import TaskVectorEnv

    rows = []
    for domain, tasks in (("mw", ["reach-v3", "pick-place-v3", "door-open-v3"]), ("fk", ["microwave", "kettle", "top-left-burner"])):
        dim = DOMAINS[domain].action_dim
        steps = args.steps if domain == "mw" else max(args.steps // 4, 100)
        for task in tasks:
            raw = _Stepper(raw_mw(task) if domain == "mw" else raw_fk(), dim, raw_limit=500)
            ours = _Stepper(make_env(domain, task, seed=0), dim)
            raw_sps, our_sps = _compare(raw, ours, max(steps // args.chunks, 1), args.chunks)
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
