"""The thread rule (`salctl.threads`) against torch's default and one thread, on this machine now:
a gradient step of the multi-task SAC learner at the ``mini`` preset's sizes (Meta-World and the
kitchen, one task each, its batch) and a t-SNE fit of 256 points of 64 dimensions (the report's
embedding, `salctl.reports.tsne.embed`), each timed at every thread count in alternating rounds
so background load hits them alike; with the 1-minute load average before and after.

    .venv/bin/python bench/threads.py [--updates 30] [--rounds 3] [--points 256] [--json]

The rule's choice is what a run's learner alone takes (no simulator workers beside it): the free
cores, from the load average. Where those are all the cores it equals torch's default.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np
import torch


def mini_learner():
    """The mini preset's learner on two tasks and fixed random batches of its batch size."""
    from salctl.estimate import random_batches
    from salctl.plan import plan_run
    from salctl.presets import PRESETS, make_config
    from salctl.sac import MultiTaskSAC

    plan = plan_run(make_config(PRESETS["mini"], tasks=("mw/reach-v3", "fk/microwave")), "cpu")
    cfg = plan.config
    learner = MultiTaskSAC(plan.domains, plan.num_ids, cfg.arch, cfg.net, cfg.sac, "cpu", 0)
    return learner, random_batches(plan, np.random.default_rng(0))


def time_updates(learner, batches, n: int, threads: int) -> float:
    """Milliseconds per gradient step with ``threads`` torch threads (best of two halves)."""
    torch.set_num_threads(threads)
    learner.update(batches)  # warm
    best = float("inf")
    for _ in range(2):
        start = time.perf_counter()
        for _ in range(max(1, n // 2)):
            learner.update(batches)
        best = min(best, (time.perf_counter() - start) / max(1, n // 2))
    return best * 1e3


def time_tsne(x: np.ndarray, threads: int) -> tuple[float, np.ndarray]:
    """Milliseconds of one t-SNE fit with ``threads`` threads, and its embedding."""
    from salctl.reports.tsne import TsneParams, embed

    start = time.perf_counter()
    xy = embed(x, TsneParams(perplexity=30.0, max_iter=500), threads)
    return (time.perf_counter() - start) * 1e3, xy


def main() -> None:
    from salctl import threads as rule

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--updates", type=int, default=30, help="gradient steps per timing")
    ap.add_argument("--rounds", type=int, default=3, help="alternating rounds; the best is kept")
    ap.add_argument("--points", type=int, default=256, help="t-SNE points")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()

    default = torch.get_num_threads()
    load_before = rule.load_1min()
    chosen = rule.pick()
    counts = {"torch default": default, "rule": chosen, "one": 1}
    learner, batches = mini_learner()
    x = np.random.default_rng(0).standard_normal((args.points, 64))
    update_ms = dict.fromkeys(counts, float("inf"))
    tsne_ms = dict.fromkeys(counts, float("inf"))
    embeddings = {}
    for _ in range(args.rounds):
        for name, n in counts.items():
            update_ms[name] = min(update_ms[name], time_updates(learner, batches, args.updates, n))
            ms, embeddings[name] = time_tsne(x, n)
            tsne_ms[name] = min(tsne_ms[name], ms)
    torch.set_num_threads(default)
    same = all(np.array_equal(embeddings["one"], e) for e in embeddings.values())
    res = {"cores": rule.cores(), "cpu_count": os.cpu_count(), "load_1min_before": load_before,
           "load_1min_after": rule.load_1min(), "threads": counts,
           "update_ms": {k: round(v, 2) for k, v in update_ms.items()},
           "tsne_ms": {k: round(v, 1) for k, v in tsne_ms.items()},
           "tsne_same_at_every_count": same}
    if args.json:
        print(json.dumps(res, indent=2))
        return
    print(f"{res['cores']} cores; load average (1 min) {load_before} before, "
          f"{res['load_1min_after']} after; best of {args.rounds} alternating rounds")
    print(f"{'threads':<22}{'mini gradient step':>20}{'t-SNE fit':>14}")
    for name, n in counts.items():
        print(f"{f'{name} ({n})':<22}{update_ms[name]:>17.2f} ms{tsne_ms[name]:>11.1f} ms")
    print("t-SNE embeddings " + ("identical" if same else "differ") + " across the thread counts")


if __name__ == "__main__":
    main()
