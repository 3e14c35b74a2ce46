"""Where an epoch's wall time goes: env stepping, acting, replay writes and samples, gradient
steps, evaluation, t-SNE latents, the results database and the checkpoint.

    .venv/bin/python bench/loop.py [--only mini|cpu|paper] [--epochs 2] [--json]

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


def measure(name: str, cfg, device: str, collector: str) -> dict:
    cfg = dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, collector=collector))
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
        "setup": name, "collector": collector, "device": trainer.device,
        "tasks": len(plan.task_keys),
        "vector_steps_per_epoch": t.steps_per_epoch, "eval_episodes": t.eval_episodes,
        "gradient_steps_last_epoch": records[-1].gradient_steps - records[-2].gradient_steps
        if len(records) > 1 else records[-1].gradient_steps,
        "epoch_s": epoch_s, "phases_s": last, "run_s": total,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", choices=("mini", "cpu", "paper"))
    ap.add_argument("--collector", choices=("inline", "parallel"), action="append",
                    help="collectors to measure (default both)")
    ap.add_argument("--epochs", type=int, default=2)
    ap.add_argument("--steps", type=int, default=300, help="mini and cpu setups: vector steps per epoch")
    ap.add_argument("--paper-steps", type=int, default=20, help="paper setup: vector steps")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    rows = [measure(n, c, args.device, k) for n, c in setups(args).items()
            if args.only in (None, n) for k in (args.collector or ("inline", "parallel"))]
    if args.json:
        print(json.dumps(rows, indent=2))
        return
    for r in rows:
        print(f"\n{r['setup']} ({r['collector']}): {r['tasks']} tasks on {r['device']}, "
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
