"""Does a learner's arm reach its object? A kitchen run's policy, measured along its episodes.

    .venv/bin/python bench/reach.py RUN_ID --db docs/studies/kitchen/results.db [--episodes 5]
                                    [--score-as VERSION] [--json]

Where a kitchen task is not learned, this says how far the learner got: it loads the run's
newest checkpoint, acts deterministically as evaluation does, and for each
kitchen task of the run reports over ``episodes`` episodes: the closest the gripper came to the
task's handle, switch or knob (the reward's reach site, m), how long it stayed within 5 cm, the
furthest the task's joint moved (progress, 1 = goal), whether the kitchen's own laxer rule ever
held, the mean reward per step and the mean of each reward term. A policy that parks its hand at
the handle without moving it shows a small distance and no progress; one that never finds the
handle shows neither.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def measure(run_id: str, db: str, episodes: int = 5, score_as: str | None = None) -> list[dict]:
    """The rows the module docstring describes; with ``score_as`` the same episodes (the reward
    does not change what happens) scored by that kitchen reward version."""
    import torch

    from salctl.config import RunConfig
    from salctl.db import ResultsDB
    from salctl.evaluation import episode_seed, open_envs, task_units
    from salctl.infer.probe import load_actor

    with ResultsDB(db, read_only=True) as store:  # a measurement: the database stays as it is
        row = store.get_run(run_id)
        run_dir = store.resolve_run_dir(row["run_dir"], run_id)
    cfg = RunConfig.from_dict(row["config"])
    actor, specs, name = load_actor(run_dir, cfg, row["alignment_ids"])
    if score_as is not None:
        import dataclasses

        specs = [dataclasses.replace(s, reward_version=score_as) if s.name == "fk" else s
                 for s in specs]
    envs = open_envs(specs, task_units(specs, 1), cfg.seed)
    out = []
    torch.set_num_threads(1)
    try:
        for d, spec in enumerate(specs):
            if spec.name != "fk":
                continue
            for k, key in enumerate(spec.task_keys):
                env = envs[(d, k)]
                fk = env.unwrapped
                dists, near, progress, completed, rewards = [], [], [], [], []
                terms = {"grasp_reward": [], "in_place_reward": []}
                for e in range(episodes):
                    obs, _ = env.reset(seed=episode_seed(cfg.seed, 10_000, spec.name, e, place=d))
                    dmin, close, pmax, comp = np.inf, 0, 0.0, False
                    for _ in range(spec.max_episode_steps):
                        x = torch.as_tensor(np.asarray(obs, np.float32)[None])
                        with torch.no_grad():
                            ((mean, _),) = actor([(spec.name, x, torch.tensor([k]))])
                        obs, r, term, trunc, info = env.step(torch.tanh(mean)[0].numpy())
                        gap = float(np.linalg.norm(fk.data.site_xpos[fk._ee]
                                                   - fk.data.site_xpos[fk._reach]))
                        dmin, close = min(dmin, gap), close + (gap < 0.05)
                        pmax = max(pmax, float(info["progress"]))
                        comp |= info.get("kitchen_completed", 0.0) > 0
                        rewards.append(float(r))
                        for t in terms:
                            terms[t].append(float(info[t]))
                        if term or trunc:
                            break
                    dists.append(dmin)
                    near.append(close)
                    progress.append(pmax)
                    completed.append(comp)
                out.append({
                    "run_id": run_id, "checkpoint": name, "task": key, "episodes": episodes,
                    "closest_m": dists, "steps_within_5cm": near, "max_progress": progress,
                    "kitchen_completed": [bool(c) for c in completed],
                    "mean_reward": float(np.mean(rewards)),
                    **{f"mean_{t}": float(np.mean(v)) for t, v in terms.items()},
                })
    finally:
        for env in envs.values():
            env.close()
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run_id")
    ap.add_argument("--db", default="results.db")
    ap.add_argument("--episodes", type=int, default=5)
    ap.add_argument("--score-as", metavar="VERSION",
                    help="score the same episodes by this kitchen reward version")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    rows = measure(args.run_id, args.db, args.episodes, args.score_as)
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    for r in rows:
        f = lambda xs: ", ".join(f"{x:.3f}" for x in xs)  # noqa: E731
        print(f"{r['task']} ({r['checkpoint']}): closest {f(r['closest_m'])} m; steps within 5 cm "
              f"{r['steps_within_5cm']}; furthest progress {f(r['max_progress'])}; kitchen rule "
              f"{r['kitchen_completed']}; reward per step {r['mean_reward']:.3f} (grasp term "
              f"{r['mean_grasp_reward']:.3f}, in-place term {r['mean_in_place_reward']:.3f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
