"""What a policy that does nothing scores on a run's own evaluation episodes, beside what the run
recorded: successes that a do-nothing policy also gets are the start states', not learning.

    .venv/bin/python bench/null_policy.py --db docs/studies/three-domains/results.db [--task fetch/push]

For every completed run (and each of its tasks, or only ``--task``), each recorded evaluation is
replayed by the evaluation itself (`salctl.evaluation.evaluate_units`, on the run's schedule and
reset seeds: keyed on the domain's place among the run's domains for a run recorded before they
were keyed on its name) with an actor whose action is always zero. Prints, per run, the recorded and the do-nothing success
counts per evaluation, and whether they are the same.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


class DoNothing(torch.nn.Module):
    """An actor (`salctl.networks.Actor`'s call) whose mean action is zero for every observation:
    ``tanh(0)``, the zero action, acting deterministically."""

    def __init__(self, specs):
        super().__init__()
        self.dims = {s.name: s.action_dim for s in specs}
        self.anchor = torch.nn.Parameter(torch.zeros(()))  # where evaluation finds the device

    def forward(self, batches):
        return [(torch.zeros(len(obs), self.dims[name]), torch.zeros(len(obs), self.dims[name]))
                for name, obs, _task in batches]


def null_successes(specs, domain_index: int, task: str, cfg, epochs: list[int],
                   by_place: bool) -> list[int]:
    """Successes of the zero action in each of ``epochs``' evaluations of ``task``, by the
    evaluation itself (`salctl.evaluation.evaluate_units`) on the run's schedule."""
    import dataclasses

    from salctl.evaluation import EvalSchedule, evaluate_units, open_envs, task_units

    units = [u for u in task_units(specs, cfg.train.eval_episodes)
             if (u.domain_index, specs[u.domain_index].task_keys[u.task_index])
             == (domain_index, task)]
    envs = open_envs(specs, units, cfg.seed)
    actor = DoNothing(specs)
    out = []
    try:
        for epoch in epochs:
            sched = dataclasses.replace(EvalSchedule.of_epoch(cfg, specs, epoch, by_place),
                                        deterministic=True, keep_states=0)
            out.append(evaluate_units(actor, specs, units, envs, sched).successes[task])
    finally:
        for env in envs.values():
            env.close()
    return out


def main(argv: list[str] | None = None) -> int:
    from salctl.config import RunConfig
    from salctl.db import ResultsDB
    from salctl.plan import plan_run
    from salctl.seeds import eval_by_place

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
                    null = null_successes(list(plan.domains), d, task, cfg,
                                          [e["epoch"] for e in epochs],
                                          eval_by_place(run["versions"]))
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
