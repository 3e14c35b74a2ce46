"""Single-task SAC on mw/reach-v3: salctl beside stable-baselines3, same networks, batch and
steps, one process after the other. Prints success at equal env steps and wall time.

    .venv/bin/pip install -e '.[bench]'   # the peer, stable-baselines3
    .venv/bin/python bench/peer.py [--steps 20000] [--every 5000] [--episodes 10]

Both use 2 x 256 actor and critic layers, batch 256, Adam 3e-4, gamma 0.99, tau 0.005, one
gradient step per env step after 1,000 random steps, 200-step episodes, a learned temperature
(target entropy -|A|), and the same evaluation protocol: deterministic actions, an episode
ends at its first success, fixed-seed evaluation episodes (each tool its own seeds).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import tempfile
import time
from pathlib import Path

TASK = "reach-v3"
HIDDEN = (256, 256)


def evaluate(policy, episodes: int, limit: int, seed: int) -> float:
    """Fraction of episodes reaching success (episode ends at first success)."""
    from salctl.envs import make_env

    env = make_env("mw", TASK, seed=seed, max_episode_steps=limit)
    wins = 0
    for ep in range(episodes):
        obs, _ = env.reset(seed=seed + ep)
        for _ in range(limit):
            obs, _, _, truncated, info = env.step(policy(obs))
            if info["success"]:
                wins += 1
                break
            if truncated:
                break
    return wins / episodes


def run_salctl(args) -> dict:
    from salctl.config import NetConfig, RunConfig, SACConfig, TrainConfig
    from salctl.plan import plan_run
    from salctl.training import Trainer

    cfg = RunConfig(
        arch="single", alignment="unique", ratio="50-50", tasks=(f"mw/{TASK}",), seed=args.seed,
        preset="bench",
        net=NetConfig(translation_hidden=(), latent_dim=HIDDEN[0], trunk_hidden=HIDDEN[1:], head_hidden=(), critic_hidden=HIDDEN),
        sac=SACConfig(batch_size=256),
        train=TrainConfig(
            epochs=args.steps // args.every, steps_per_epoch=args.every, warmup_steps=1000,
            buffer_capacity=args.steps, eval_episodes=args.episodes, max_episode_steps=args.limit,
        ),
    )
    curve = []
    start = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        trainer = Trainer(plan_run(cfg, "cpu"), Path(tmp))
        for rec in trainer.run():
            curve.append({"env_steps": rec.env_steps, "success": rec.tasks[0].success_rate})
    return {"who": "salctl", "wall_s": round(time.perf_counter() - start, 1), "curve": curve,
            "config": dataclasses.asdict(cfg.net)}


def run_sb3(args) -> dict:
    import torch
    from stable_baselines3 import SAC
    from stable_baselines3.common.callbacks import BaseCallback

    from salctl.envs import make_env

    torch.manual_seed(args.seed)
    env = make_env("mw", TASK, seed=args.seed, max_episode_steps=args.limit)
    model = SAC(
        "MlpPolicy", env, learning_rate=3e-4, buffer_size=args.steps, learning_starts=1000,
        batch_size=256, tau=0.005, gamma=0.99, train_freq=1, gradient_steps=1,
        policy_kwargs={"net_arch": list(HIDDEN)}, seed=args.seed, device="cpu", verbose=0,
    )
    curve = []

    class Every(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps % args.every == 0:
                act = lambda o: model.predict(o, deterministic=True)[0]  # noqa: E731
                curve.append({"env_steps": self.num_timesteps, "success": evaluate(act, args.episodes, args.limit, 10_000)})
            return True

    start = time.perf_counter()
    model.learn(total_timesteps=args.steps, callback=Every())
    return {"who": "stable-baselines3", "wall_s": round(time.perf_counter() - start, 1), "curve": curve}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20_000)
    ap.add_argument("--every", type=int, default=5_000)
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--limit", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    results = [run_salctl(args), run_sb3(args)]
    if args.json:
        print(json.dumps(results, indent=2))
        return
    print(f"single-task SAC on mw/{TASK}: success (deterministic, {args.episodes} episodes) at env steps")
    steps = [c["env_steps"] for c in results[1]["curve"]]
    print(f"{'who':<18} " + " ".join(f"{s:>8}" for s in steps) + f" {'wall s':>8}")
    for r in results:
        vals = {c["env_steps"]: c["success"] for c in r["curve"]}
        print(f"{r['who']:<18} " + " ".join(f"{vals.get(s, float('nan')):8.2f}" for s in steps) + f" {r['wall_s']:8.1f}")


if __name__ == "__main__":
    main()
