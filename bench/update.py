"""SAC update throughput at batch 1280 with 3 x 400 networks: salctl's multi-task SAC beside
stable-baselines3's SAC update, in one run on this machine's CPU (or --device cuda).

    .venv/bin/pip install -e '.[bench]'   # the peer, stable-baselines3
    .venv/bin/python bench/update.py [--updates 60] [--device cpu]

Both: actor and critic of three 400-unit layers, twin Q, learned temperature, Adam, batch 1280
of a 49-d input (MT10's 39-d observation with a 10-task one-hot) and 4-d actions. salctl's actor
has per-task output slices and per-task temperatures (MT-SAC), SB3's a single head.
Target: at least 1.0x stable-baselines3's updates per second.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch

BATCH, TASKS, OBS, ACT = 1280, 10, 39, 4


def bench_salctl(updates: int, device: str) -> float:
    from salctl.buffers import ReplayBuffer
    from salctl.config import NetConfig, SACConfig
    from salctl.networks import DomainSpec
    from salctl.sac import MultiTaskSAC

    spec = DomainSpec("mw", OBS, ACT, 3, tuple(f"mw/t{i}" for i in range(TASKS)), tuple(range(TASKS)))
    net = NetConfig(translation_hidden=(), latent_dim=400, trunk_hidden=(400, 400), head_hidden=(), critic_hidden=(400,) * 3)
    learner = MultiTaskSAC([spec], TASKS, "single", net, SACConfig(batch_size=BATCH), device, seed=0)
    buf = ReplayBuffer(TASKS, OBS, ACT, 2000, seed=0)
    rng = np.random.default_rng(0)
    for _ in range(2000):
        buf.add(rng.normal(size=(TASKS, OBS)), rng.uniform(-1, 1, (TASKS, ACT)), rng.normal(size=TASKS),
                rng.normal(size=(TASKS, OBS)), np.zeros(TASKS))
    counts = np.full(TASKS, BATCH // TASKS)
    for _ in range(5):
        learner.update({"mw": buf.sample(counts)})
    _sync(device)
    start = time.perf_counter()
    for _ in range(updates):
        learner.update({"mw": buf.sample(counts)})
    _sync(device)
    return updates / (time.perf_counter() - start)


def bench_sb3(updates: int, device: str) -> float:
    import gymnasium as gym
    from stable_baselines3 import SAC

    class Dummy(gym.Env):
        observation_space = gym.spaces.Box(-np.inf, np.inf, (OBS + TASKS,), np.float32)
        action_space = gym.spaces.Box(-1, 1, (ACT,), np.float32)

        def reset(self, *, seed=None, options=None):
            return np.zeros(OBS + TASKS, np.float32), {}

        def step(self, action):
            return np.zeros(OBS + TASKS, np.float32), 0.0, False, False, {}

    model = SAC("MlpPolicy", Dummy(), batch_size=BATCH, buffer_size=20_000, device=device,
                policy_kwargs={"net_arch": [400, 400, 400]}, seed=0, verbose=0)
    rng = np.random.default_rng(0)
    for _ in range(20_000):
        model.replay_buffer.add(
            rng.normal(size=(1, OBS + TASKS)), rng.normal(size=(1, OBS + TASKS)),
            rng.uniform(-1, 1, (1, ACT)), rng.normal(size=1), np.zeros(1), [{}],
        )
    from stable_baselines3.common.logger import configure

    model.set_logger(configure(None, []))
    model.train(gradient_steps=5, batch_size=BATCH)
    _sync(device)
    start = time.perf_counter()
    model.train(gradient_steps=updates, batch_size=BATCH)
    _sync(device)
    return updates / (time.perf_counter() - start)


def _sync(device: str) -> None:
    if device.startswith("cuda"):
        torch.cuda.synchronize()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--updates", type=int, default=60)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--rounds", type=int, default=3, help="alternating rounds; the best of each is kept")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    ours, peer = [], []
    for _ in range(args.rounds):  # alternate, so background load hits both alike
        ours.append(bench_salctl(args.updates, args.device))
        peer.append(bench_sb3(args.updates, args.device))
    res = {"device": args.device, "threads": torch.get_num_threads(), "batch": BATCH,
           "salctl_updates_per_s": round(max(ours), 2), "sb3_updates_per_s": round(max(peer), 2),
           "ratio": round(max(ours) / max(peer), 2)}
    if args.json:
        print(json.dumps(res, indent=2))
        return
    print(f"SAC updates/s at batch {BATCH}, 3 x 400 networks, {args.device}, {res['threads']} threads "
          f"(best of {args.rounds} alternating rounds of {args.updates}):")
    print(f"  salctl             {res['salctl_updates_per_s']:8.2f}")
    print(f"  stable-baselines3  {res['sb3_updates_per_s']:8.2f}")
    print(f"  ratio              {res['ratio']:8.2f}x")


if __name__ == "__main__":
    main()
