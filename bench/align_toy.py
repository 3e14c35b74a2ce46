"""How often each alignment-inference method recovers the toy pair's true pairing, over seeds.

    .venv/bin/python bench/align_toy.py [--seeds 0-4] [--epochs 5] [--steps 400] [--goals asym]
                                        [--space action|parameters]

Each seed trains SAL with unique IDs on tests/toy_pair.py (toya: 5-d observations, 3-d
actions; toyb: 9-d mixed observations, rotated 2-d actions; four tasks each with known
counterparts) through the real trainer, measuring TAG every 10 gradient steps (``--space``:
the lookahead step on the action, or on the shared weights), then asks
`salctl.infer.methods.evidence` for each method's matrix and matches it (two domains: the
Hungarian method, no threshold). A seed counts as recovered when all four pairs are right (1 in
24 by chance). A measurement, printed; not a test.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
import toy_pair  # noqa: E402

from salctl.config import NetConfig, RunConfig, SACConfig, TrainConfig  # noqa: E402
from salctl.infer.matching import match  # noqa: E402
from salctl.infer.methods import METHODS, evidence  # noqa: E402
from salctl.observers import run_observers  # noqa: E402
from salctl.plan import plan_run  # noqa: E402
from salctl.training import Trainer  # noqa: E402


def config(seed: int, epochs: int, steps: int, space: str = "action") -> RunConfig:
    keys = (*toy_pair.DOMAIN_A.task_keys(), *toy_pair.DOMAIN_B.task_keys())
    w = 64
    return RunConfig(
        arch="sal", alignment="unique", ratio="50-50", tasks=keys, seed=seed, preset="mini",
        net=NetConfig(translation_hidden=(w,), latent_dim=w, trunk_hidden=(w, w),
                      head_hidden=(w,), critic_hidden=(w, w)),
        sac=SACConfig(batch_size=64, init_alpha=0.1),
        train=TrainConfig(epochs=epochs, steps_per_epoch=steps, warmup_steps=200,
                          buffer_capacity=20_000, eval_episodes=2,
                          max_episode_steps=toy_pair.MAX_STEPS, latent_states=8,
                          affinity_every=10, affinity_space=space),
    )


def seeds(text: str) -> list[int]:
    if "-" in text:
        a, b = text.split("-")
        return list(range(int(a), int(b) + 1))
    return [int(s) for s in text.split(",")]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0-4")
    ap.add_argument("--epochs", type=int, default=5)
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--goals", default="asym", choices=sorted(toy_pair.GOAL_SETS))
    ap.add_argument("--space", default="action", choices=["action", "parameters"])
    args = ap.parse_args()
    toy_pair.register()
    toy_pair.GOALS.clear()
    toy_pair.GOALS.update(toy_pair.GOAL_SETS[args.goals])
    torch.set_num_threads(1)
    truth = set(toy_pair.TRUE_KEYS.items())
    # The affinity twice: over the newest epoch's measurements (the default) and the whole run's.
    rows = [(m, "epoch") for m in METHODS] + [("affinity", "run")]
    label = {r: r[0] if r[1] == "epoch" else "affinity, whole run" for r in rows}
    hits = dict.fromkeys(rows, 0)
    right: dict[tuple, list[int]] = {r: [] for r in rows}
    todo = seeds(args.seeds)
    for seed in todo:
        cfg = config(seed, args.epochs, args.steps, args.space)
        with tempfile.TemporaryDirectory() as tmp:
            plan = plan_run(cfg, "cpu")
            t0 = time.perf_counter()
            Trainer(plan, Path(tmp)).run(observers=run_observers())
            train_s = time.perf_counter() - t0
            arts = [{"kind": "affinity", "epoch": args.epochs,
                     "path": str(Path(tmp) / f"affinity-{args.epochs:04d}.npz")}]
            line = []
            for r in rows:
                ev = evidence(r[0], artifacts=arts, run_dir=Path(tmp), config=cfg,
                              alignment_ids=dict(plan.alignment_ids), window=r[1])
                got = {tuple(g) for g in match(ev.tasks, ev.matrix, float("-inf"))}
                hits[r] += got == truth
                right[r].append(len(got & truth))
                line.append(f"{label[r]} {len(got & truth)}/4")
        print(f"seed {seed}: trained {train_s:.0f} s | " + " | ".join(line), flush=True)
    print(f"\n{args.goals} goals, {args.epochs} x {args.steps} steps, TAG step on the "
          f"{args.space}, seeds {args.seeds}:")
    print("| method | seeds with all four pairs right | pairs right per seed |")
    print("|---|---:|---|")
    for r in rows:
        print(f"| {label[r]} | {hits[r]}/{len(todo)} | {', '.join(map(str, right[r]))} |")


if __name__ == "__main__":
    main()
