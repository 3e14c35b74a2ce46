"""Where an epoch's wall time goes: env stepping, acting, replay writes and samples, gradient
steps, evaluation, t-SNE latents, the results database and the checkpoint.

    .venv/bin/python bench/loop.py [--only mini|cpu|paper] [--collector NAME] [--epochs 3] [--repeat N] [--json]
    .venv/bin/python bench/loop.py --eval-projection [--cores 16]
    .venv/bin/python bench/loop.py --only paper --device cuda --collector decoupled --workers 16 \
        --paper-steps 500 --paper-episode-steps 100 --epochs 2 --json

Three setups, each a real run (real simulators, a real SQLite file, checkpoints on disk) through
`salctl.training.Trainer`, timed by its phase counters (`Trainer.epoch_timings`), each with
every collector, one after the other in the same process:

- ``mini``: the ``mini`` preset on all twenty tasks with ``--steps`` vector steps per epoch,
  where the simulators dominate;
- ``cpu``: the ``cpu`` preset (2 tasks, 2 x 256 networks, 128 per domain), epochs cut to
  ``--steps`` vector steps and 2 evaluation episodes;
- ``paper``: the paper preset's networks and batch (3 + 6 + 3 layers of 400, 1280 per domain,
  per-domain steps) on all twenty tasks, on short epochs (``--paper-steps`` vector steps, one
  500-step evaluation episode per task, a 10k replay capacity).

Every collector of ``train.collector`` is measured (``--collector`` picks some): ``inline``, the
old loop; ``parallel``, the simulators in workers while the learner acts and updates;
``decoupled``, the workers acting too. ``--loop collector`` compares the collectors alone;
``both`` (default) also moves the evaluation to worker processes in the non-inline rows
(``train.evaluator: parallel``, overlapped with the next epoch), so the rows are the old loop
and the new ones. A last table gives each row's speed-up over ``inline``. With the evaluation overlapped, its row is the time the loop
waited for it.

``--eval-projection`` measures, on the paper's networks and all twenty tasks, what one
evaluation step of one task costs in one worker process (a one-row forward pass and one
simulator step, per domain, no early success), and the same episodes evaluated inline and in
this machine's workers; then it projects the paper preset's schedule (40 evaluations of 100
episodes per task, up to 500 steps each) onto ``--cores`` worker processes, with the training
epoch taking ``--train-epoch-s`` (default: the 3-hour goal's share, 10,800 s / 40).

A measurement, printed; not a test. With three or more epochs (the default) the one before the
last is reported, a steady state: the first includes warm-up without gradient steps, and only
the last waits for its own overlapped evaluation with no epoch to hide it behind. An epoch's
time is its record's ``wall_time_s`` (training, the evaluation or the wait for it) plus the
database write and the checkpoint. Each row also gives that epoch's training rate alone
(``train_transitions_per_s``, ``train_updates_per_s``: the loop's own progress figures at the
epoch's last report, before its evaluation).

Options for short measurements on another machine (bench/gpu.sh): ``--workers N`` sets the
collector's and the evaluator's worker processes (``train.workers``, ``train.eval_workers``;
default 0, one per core as salctl counts them); ``--tasks`` runs the setups on some tasks only;
``--paper-episode-steps`` shortens the paper setup's episodes (``train.max_episode_steps``,
training and evaluation alike), so an evaluation of all twenty tasks fits a short budget.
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
from salctl.names import COLLECTORS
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
    if getattr(args, "paper_episode_steps", None):
        paper = dataclasses.replace(paper, train=dataclasses.replace(
            paper.train, max_episode_steps=args.paper_episode_steps,
            latent_states=min(8, args.paper_episode_steps)))
    out = {"mini": mini, "cpu": cpu, "paper": paper}
    if getattr(args, "tasks", None):
        from salctl.envs.registry import parse_task_keys

        keys = parse_task_keys(args.tasks)
        out = {k: dataclasses.replace(c, tasks=keys) for k, c in out.items()}
    return out


def measure(name: str, cfg, device: str, collector: str, loop: str = "both",
            workers: int = 0) -> dict:
    evaluator = "parallel" if collector != "inline" and loop == "both" else "inline"
    cfg = dataclasses.replace(cfg, train=dataclasses.replace(
        cfg.train, collector=collector, evaluator=evaluator))
    if workers > 0:
        cfg = dataclasses.replace(cfg, train=dataclasses.replace(
            cfg.train, workers=workers, eval_workers=workers))
    progress = {}  # epoch -> its last training progress report

    def on_progress(p) -> None:
        if p.phase == "train":
            progress[p.epoch] = p

    with tempfile.TemporaryDirectory() as tmp:
        plan = plan_run(cfg, device)
        with ResultsDB(str(Path(tmp) / "results.db")) as store:
            run_id = create_run(store, plan, Path(tmp) / "runs")
            trainer = Trainer(plan, Path(tmp) / "runs" / run_id)
            start = time.perf_counter()
            records = trainer.run(on_epoch=lambda rec: store.record_epoch(run_id, rec),
                                  on_progress=on_progress)
            total = time.perf_counter() - start
    k = -2 if len(records) >= 3 else -1  # a steady-state epoch (see the module docstring)
    last = trainer.epoch_timings[k]
    epoch_s = records[k].wall_time_s + last["database"] + last["checkpoint"]
    t = cfg.train
    rate = progress.get(records[k].epoch)
    return {
        "setup": name, "collector": collector, "evaluator": evaluator, "device": trainer.device,
        "tasks": len(plan.task_keys),
        "vector_steps_per_epoch": t.steps_per_epoch, "eval_episodes": t.eval_episodes,
        "max_episode_steps": t.max_episode_steps,
        "workers": trainer.collector_workers or t.workers, "eval_workers": t.eval_workers,
        "gradient_steps_last_epoch": records[k].gradient_steps - records[k - 1].gradient_steps
        if len(records) > 1 else records[k].gradient_steps,
        "epoch": records[k].epoch, "epoch_s": epoch_s, "phases_s": last, "run_s": total,
        "train_transitions_per_s": rate.env_steps_per_s if rate else None,
        "train_updates_per_s": rate.updates_per_s if rate else None,
        "transitions_per_s": t.steps_per_epoch * len(plan.task_keys) / epoch_s,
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
    steps = args.proj_steps
    specs = [dataclasses.replace(s, max_episode_steps=steps) for s in plan.domains]
    sched = EvalSchedule(seed=0, epoch=1, episodes=1, max_episode_steps=steps, goals="cycle",
                         deterministic=True, stop_at_success=False, keep_states=0)
    offsets = [sum(x.n_tasks for x in specs[:i]) for i in range(len(specs))]
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # as in a worker
    actor = Actor(tuple(specs), plan.num_ids, paper.arch, paper.net, torch.Generator().manual_seed(0))
    per_step = {}
    for i, s in enumerate(specs):
        units = [u for u in task_units(specs, 1) if u.domain_index == i]
        envs = open_envs(specs, units, 0)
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
    envs = open_envs(specs, units, 0)
    t0 = time.perf_counter()
    evaluate_units(actor, specs, units, envs, sched2, offsets)
    inline_s = time.perf_counter() - t0
    for env in envs.values():
        env.close()
    workers = os.cpu_count() or 1
    ev = ParallelEvaluator(ActorRecipe(tuple(specs), plan.num_ids, paper.arch, paper.net), 2, 0,
                           workers)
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


def print_repeats(runs: list[list[dict]]) -> None:
    """Mean and spread of each row's epoch time, and of its speed-up over ``inline`` within
    the same repetition, over the interleaved repetitions."""
    import statistics as st

    def spread(xs: list[float]) -> str:
        sd = st.stdev(xs) if len(xs) > 1 else 0.0
        return f"{st.mean(xs):.2f} ± {sd:.2f} (min {min(xs):.2f}, max {max(xs):.2f})"

    print(f"\n{len(runs)} repetitions, interleaved (mean ± standard deviation):")
    print("| setup | collector | evaluator | epoch s | speed-up over inline | each run |")
    print("|---|---|---|---:|---:|---|")
    for j, r in enumerate(runs[0]):
        secs = [run[j]["epoch_s"] for run in runs]
        base = [next((x["epoch_s"] for x in run if x["setup"] == r["setup"]
                      and x["collector"] == "inline"), float("nan")) for run in runs]
        ups = [b / s for b, s in zip(base, secs, strict=True)]
        each = ", ".join(f"{u:.2f}x" for u in ups)
        print(f"| {r['setup']} | {r['collector']} | {r['evaluator']} | {spread(secs)} | "
              f"{spread(ups)} | {each} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", choices=("mini", "cpu", "paper"))
    ap.add_argument("--collector", choices=COLLECTORS, action="append",
                    help="collectors to measure (default all three)")
    ap.add_argument("--epochs", type=int, default=3)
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
    ap.add_argument("--repeat", type=int, default=1,
                    help="measure every row this many times, interleaved; print mean and spread")
    ap.add_argument("--workers", type=int, default=0,
                    help="collector and evaluator worker processes (0: one per core)")
    ap.add_argument("--tasks", help="comma-separated task keys for every setup (default: its own)")
    ap.add_argument("--paper-episode-steps", type=int, default=0,
                    help="paper setup: episode length (0: the preset's 500)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    if args.eval_projection:
        p = eval_projection(args)
        print(json.dumps(p, indent=2)) if args.json else print_projection(p)
        return
    todo = [(n, c, k) for n, c in setups(args).items() if args.only in (None, n)
            for k in (args.collector or COLLECTORS)]
    runs = [[measure(n, c, args.device, k, args.loop, args.workers) for n, c, k in todo]
            for _ in range(args.repeat)]
    rows = runs[-1]
    if args.json:
        print(json.dumps(runs if args.repeat > 1 else rows, indent=2))
        return
    if args.repeat > 1:
        print_repeats(runs)
    for r in rows:
        print(f"\n{r['setup']} (collector {r['collector']}, evaluator {r['evaluator']}): {r['tasks']} tasks on {r['device']}, "
              f"{r['vector_steps_per_epoch']} "
              f"vector steps and {r['gradient_steps_last_epoch']} gradient steps, "
              f"{r['eval_episodes']} evaluation episode(s) per task; epoch {r['epoch']} {r['epoch_s']:.1f} s")
        if r["train_transitions_per_s"] is not None:
            print(f"training alone: {r['train_transitions_per_s']:.0f} transitions/s, "
                  f"{r['train_updates_per_s']:.1f} updates/s")
        print("| phase | s per epoch | share |")
        print("|---|---:|---:|")
        other = r["epoch_s"] - sum(r["phases_s"].values())
        for p in PHASES:
            v = r["phases_s"][p]
            print(f"| {p} | {v:.2f} | {v / r['epoch_s']:.0%} |")
        print(f"| other (bookkeeping, resets) | {other:.2f} | {other / r['epoch_s']:.0%} |")
    base = {r["setup"]: r["epoch_s"] for r in rows if r["collector"] == "inline"}
    if base:
        print("\n| setup | collector | evaluator | epoch s | speed-up over inline |")
        print("|---|---|---|---:|---:|")
        for r in rows:
            up = base[r["setup"]] / r["epoch_s"] if r["setup"] in base else float("nan")
            print(f"| {r['setup']} | {r['collector']} | {r['evaluator']} | {r['epoch_s']:.2f} | {up:.2f}x |")


if __name__ == "__main__":
    main()
