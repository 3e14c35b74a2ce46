"""Where an epoch's wall time goes: env stepping, acting, replay writes and samples, gradient
steps, evaluation, t-SNE latents, the results database and the checkpoint.

    .venv/bin/python bench/loop.py [--only mini|cpu|paper] [--epochs 2] [--json]
    .venv/bin/python bench/loop.py --eval-projection [--cores 16]

Three setups, each a real run (real simulators, a real SQLite file, checkpoints on disk) through
`salctl.training.Trainer`, timed by its phase counters (`Trainer.epoch_timings`), each with
the ``inline`` and the ``parallel`` collector, one after the other in the same process:

- ``mini``: the ``mini`` preset on all twenty tasks with ``--steps`` vector steps per epoch,
  where the simulators dominate;
- ``cpu``: the ``cpu`` preset (2 tasks, 2 x 256 networks, 128 per domain), epochs cut to
  ``--steps`` vector steps and 2 evaluation episodes;
- ``paper``: the paper preset's networks and batch (3 + 6 + 3 layers of 400, 640 per domain,
  per-domain steps) on all twenty tasks, on short epochs (``--paper-steps`` vector steps, one
  500-step evaluation episode per task, a 10k replay capacity).

``--loop old|new|both`` picks what "inline" and "parallel" mean: ``collector`` compares the
collectors alone; ``both`` (default) also moves the evaluation to worker processes in the
parallel row (``train.evaluator: parallel``, overlapped with the next epoch), so the rows are
the old loop and the new one. With the evaluation overlapped, its row is the time the loop
waited for it.

``--eval-projection`` measures, on the paper's networks and all twenty tasks, what one
evaluation step of one task costs in one worker process (a one-row forward pass and one
simulator step, per domain, no early success), and the same episodes evaluated inline and in
this machine's workers; then it projects the paper preset's schedule (40 evaluations of 100
episodes per task, up to 500 steps each) onto ``--cores`` worker processes, with the training
epoch taking ``--train-epoch-s`` (default: the 3-hour goal's share, 10,800 s / 40).

A measurement, printed; not a test. The last epoch of each setup is reported (the first
includes warm-up without gradient steps).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import tempfile
import time
from pathlib import Path

from salctl.db import ResultsDB
from salctl.launch import create_run
from salctl.plan import plan_run
from salctl.presets import PRESETS, make_config
from salctl.training import PHASES, Trainer


def setups(args) -> dict:
    mini = make_config(PRESETS["mini"])
    mini = dataclasses.replace(mini, train=dataclasses.replace(
        mini.train, epochs=args.epochs, steps_per_epoch=args.steps, warmup_steps=20))
    cpu = make_config(PRESETS["cpu"])
    cpu = dataclasses.replace(cpu, train=dataclasses.replace(
        cpu.train, epochs=args.epochs, steps_per_epoch=args.steps, warmup_steps=100,
        eval_episodes=2))
    paper = make_config(PRESETS["paper"])
    paper = dataclasses.replace(paper, train=dataclasses.replace(
        paper.train, epochs=args.epochs, steps_per_epoch=args.paper_steps, warmup_steps=5,
        eval_episodes=1, buffer_capacity=10_000, latent_states=8))
    return {"mini": mini, "cpu": cpu, "paper": paper}


def measure(name: str, cfg, device: str, collector: str, loop: str = "both") -> dict:
    evaluator = "parallel" if collector == "parallel" and loop == "both" else "inline"
    cfg = dataclasses.replace(cfg, train=dataclasses.replace(
        cfg.train, collector=collector, evaluator=evaluator))
    with tempfile.TemporaryDirectory() as tmp:
        plan = plan_run(cfg, device)
        with ResultsDB(str(Path(tmp) / "results.db")) as store:
            run_id = create_run(store, plan, Path(tmp) / "runs")
            trainer = Trainer(plan, Path(tmp) / "runs" / run_id)
            start = time.perf_counter()
            records = trainer.run(on_epoch=lambda rec: store.record_epoch(run_id, rec))
            total = time.perf_counter() - start
    last = trainer.epoch_timings[-1]
    epoch_s = records[-1].wall_time_s + last["database"] + last["checkpoint"]
    t = cfg.train
    return {
        "setup": name, "collector": collector, "evaluator": evaluator, "device": trainer.device,
        "tasks": len(plan.task_keys),
        "vector_steps_per_epoch": t.steps_per_epoch, "eval_episodes": t.eval_episodes,
        "gradient_steps_last_epoch": records[-1].gradient_steps - records[-2].gradient_steps
        if len(records) > 1 else records[-1].gradient_steps,
        "epoch_s": epoch_s, "phases_s": last, "run_s": total,
    }


def eval_projection(args) -> dict:
    """Cost of evaluation steps in one worker, inline vs this machine's workers, and the paper
    schedule projected onto ``args.cores`` workers (see the module docstring)."""
    import os

    import torch

    from salctl.evaluation import (
        ActorRecipe,
        EvalSchedule,
        ParallelEvaluator,
        evaluate_units,
        open_envs,
        task_units,
    )
    from salctl.networks import Actor

    paper = make_config(PRESETS["paper"])
    plan = plan_run(paper, "cpu")
    specs = list(plan.domains)
    steps = args.proj_steps
    sched = EvalSchedule(seed=0, epoch=1, episodes=1, max_episode_steps=steps, goals="cycle",
                         deterministic=True, stop_at_success=False, keep_states=0)
    offsets = [sum(x.n_tasks for x in specs[:i]) for i in range(len(specs))]
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # as in a worker
    actor = Actor(tuple(specs), plan.num_ids, paper.arch, paper.net, torch.Generator().manual_seed(0))
    per_step = {}
    for i, s in enumerate(specs):
        units = [u for u in task_units(specs, 1) if u.domain_index == i]
        envs = open_envs(specs, units, 0, steps)
        evaluate_units(actor, specs, units[:1], envs, dataclasses.replace(sched, max_episode_steps=5), offsets)
        t0 = time.perf_counter()
        evaluate_units(actor, specs, units, envs, sched, offsets)
        per_step[s.name] = (time.perf_counter() - t0) / (len(units) * steps)
        for env in envs.values():
            env.close()
    torch.set_num_threads(threads)
    # The same episodes (2 per task) inline and in this machine's workers.
    sched2 = dataclasses.replace(sched, episodes=2)
    units = task_units(specs, 2)
    envs = open_envs(specs, units, 0, steps)
    t0 = time.perf_counter()
    evaluate_units(actor, specs, units, envs, sched2, offsets)
    inline_s = time.perf_counter() - t0
    for env in envs.values():
        env.close()
    workers = os.cpu_count() or 1
    ev = ParallelEvaluator(ActorRecipe(tuple(specs), plan.num_ids, paper.arch, paper.net), 2, 0,
                           steps, workers)
    try:
        t0 = time.perf_counter()
        ev.submit(actor.state_dict(), sched2)
        ev.collect()
        parallel_s = time.perf_counter() - t0
    finally:
        ev.close()
    t = paper.train
    task_step_s = sum(per_step[s.name] * s.n_tasks for s in specs)  # one step of every task
    eval_core_s = t.eval_episodes * t.max_episode_steps * task_step_s
    eval_wall_s = eval_core_s / args.cores
    train_s = args.train_epoch_s
    n = t.epochs
    serial = n * eval_core_s / (n * train_s + n * eval_core_s)
    no_overlap = n * eval_wall_s / (n * train_s + n * eval_wall_s)
    # Overlapped: an evaluation shorter than the next epoch's training is hidden; the last
    # one, and any excess, are waited for.
    wait = (n - 1) * max(0.0, eval_wall_s - train_s) + eval_wall_s
    overlap = wait / (n * train_s + wait)
    return {
        "per_task_step_s": per_step, "steps": steps, "this_machine_workers": workers,
        "inline_s": inline_s, "parallel_s": parallel_s, "cores": args.cores,
        "eval_core_s": eval_core_s, "eval_wall_s": eval_wall_s, "train_epoch_s": train_s,
        "evaluations": n, "share_serial": serial, "share_parallel": no_overlap,
        "share_parallel_overlapped": overlap,
    }


def print_projection(p: dict) -> None:
    steps = ", ".join(f"{d} {v * 1e3:.2f} ms" for d, v in p["per_task_step_s"].items())
    print(f"one evaluation step of one task in a worker (act + simulate): {steps}")
    print(f"40 tasks-episodes of {p['steps']} steps on this machine: inline {p['inline_s']:.1f} s, "
          f"{p['this_machine_workers']} workers {p['parallel_s']:.1f} s "
          f"({p['inline_s'] / p['parallel_s']:.2f}x)")
    print(f"paper schedule: one evaluation {p['eval_core_s']:.0f} core-s, "
          f"{p['eval_wall_s']:.0f} s on {p['cores']} workers; training epoch {p['train_epoch_s']:.0f} s")
    print("| evaluation | share of the run's wall time |")
    print("|---|---:|")
    print(f"| inline, in the training process | {p['share_serial']:.1%} |")
    print(f"| {p['cores']} workers, after each epoch | {p['share_parallel']:.1%} |")
    print(f"| {p['cores']} workers, overlapped with the next epoch | {p['share_parallel_overlapped']:.1%} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", choices=("mini", "cpu", "paper"))
    ap.add_argument("--collector", choices=("inline", "parallel"), action="append",
                    help="collectors to measure (default both)")
    ap.add_argument("--epochs", type=int, default=2)
    ap.add_argument("--steps", type=int, default=300, help="mini and cpu setups: vector steps per epoch")
    ap.add_argument("--paper-steps", type=int, default=20, help="paper setup: vector steps")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--loop", choices=("collector", "both"), default="both",
                    help="parallel row: the collector alone, or collector and evaluator")
    ap.add_argument("--eval-projection", action="store_true")
    ap.add_argument("--cores", type=int, default=16, help="projection: evaluation workers")
    ap.add_argument("--train-epoch-s", type=float, default=10_800 / 40,
                    help="projection: wall time of one paper epoch's training")
    ap.add_argument("--proj-steps", type=int, default=100, help="projection: steps measured per task")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    if args.eval_projection:
        p = eval_projection(args)
        print(json.dumps(p, indent=2)) if args.json else print_projection(p)
        return
    rows = [measure(n, c, args.device, k, args.loop) for n, c in setups(args).items()
            if args.only in (None, n) for k in (args.collector or ("inline", "parallel"))]
    if args.json:
        print(json.dumps(rows, indent=2))
        return
    for r in rows:
        print(f"\n{r['setup']} (collector {r['collector']}, evaluator {r['evaluator']}): {r['tasks']} tasks on {r['device']}, "
              f"{r['vector_steps_per_epoch']} "
              f"vector steps and {r['gradient_steps_last_epoch']} gradient steps, "
              f"{r['eval_episodes']} evaluation episode(s) per task; last epoch {r['epoch_s']:.1f} s")
        print("| phase | s per epoch | share |")
        print("|---|---:|---:|")
        other = r["epoch_s"] - sum(r["phases_s"].values())
        for p in PHASES:
            v = r["phases_s"][p]
            print(f"| {p} | {v:.2f} | {v / r['epoch_s']:.0%} |")
        print(f"| other (bookkeeping, resets) | {other:.2f} | {other / r['epoch_s']:.0%} |")


if __name__ == "__main__":
    main()
