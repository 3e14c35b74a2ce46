"""What a policy that does nothing scores on a run's own evaluation episodes, beside what the run
recorded: successes that a do-nothing policy also gets are the start states', not learning.

    .venv/bin/python bench/null_policy.py --db docs/studies/three-domains/results.db [--task fetch/push]

For every completed run (and each of its tasks, or only ``--task``), each recorded evaluation is
replayed with the zero action from the same reset seeds (`salctl.evaluation.episode_seed`, the
domain's place among the run's domains included), for the domain's episode length, stopping at
the first success as evaluation does. Prints, per run, the recorded and the do-nothing success
counts per evaluation, and whether they are the same.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def null_successes(spec, domain_index: int, task: str, cfg, epochs: list[int]) -> list[int]:
    """Successes of the zero action in each of ``epochs``' evaluations of ``task``."""
    from salctl.envs import make_env
    from salctl.evaluation import episode_seed

    domain, name = task.split("/", 1)
    env = make_env(domain, name, seed=cfg.seed, reward_version=cfg.reward_versions.get(domain))
    t = cfg.train
    steps = spec.max_episode_steps  # the run's episode length of the domain (salctl.plan)
    zero = np.zeros(env.action_space.shape, np.float32)
    out = []
    for epoch in epochs:
        n = 0
        for ep in range(t.eval_episodes):
            options = {"goal_index": ep} if t.eval_goals == "cycle" else None
            env.reset(seed=episode_seed(cfg.seed, epoch, domain_index, ep), options=options)
            for _ in range(steps):
                _, _, terminated, truncated, info = env.step(zero)
                if float(info["success"]) > 0:
                    n += 1
                    break
                if terminated or truncated:
                    break
        out.append(n)
    env.close()
    return out


def main(argv: list[str] | None = None) -> int:
    from salctl.config import RunConfig
    from salctl.db import ResultsDB
    from salctl.plan import plan_run

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--db", required=True)
    ap.add_argument("--task", help="only this task (domain/name)")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    rows = []
    with ResultsDB(a.db, read_only=True) as store:
        runs = [r for r in store.list_runs() if r["status"] == "completed"]
        for r in runs:
            run = store.get_run(r["run_id"])
            epochs = store.run_epochs(r["run_id"])
            cfg = RunConfig.from_dict(run["config"])
            plan = plan_run(cfg, "cpu", run["alignment_ids"])
            for d, spec in enumerate(plan.domains):
                for task in spec.task_keys:
                    if a.task and task != a.task:
                        continue
                    recorded = [e["tasks"][task]["successes"] for e in epochs]
                    null = null_successes(spec, d, task, cfg, [e["epoch"] for e in epochs])
                    rows.append({"run_id": r["run_id"], "arch": r["arch"], "seed": r["seed"],
                                 "task": task, "recorded": recorded, "do_nothing": null,
                                 "same": recorded == null})
    if a.json:
        print(json.dumps(rows, indent=1))
        return 0
    for row in rows:
        print(f"{row['run_id']} {row['arch']:>6} seed {row['seed']} {row['task']}: recorded "
              f"{row['recorded']}, do-nothing {row['do_nothing']}"
              + ("  (the same)" if row["same"] else ""))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
