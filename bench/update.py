"""SAC update throughput at batch 1280 with 3 x 400 networks: salctl's multi-task SAC beside
stable-baselines3's SAC update, in one run on this machine's CPU (or --device cuda).

    .venv/bin/pip install -e '.[bench]'   # the peer, stable-baselines3
    .venv/bin/python bench/update.py [--updates 60] [--device cpu]
    .venv/bin/python bench/update.py --compile [--updates 20] [--device cpu|cuda] [--threads 2]

Both: actor and critic of three 400-unit layers, twin Q, learned temperature, Adam, batch 1280
of a 49-d input (MT10's 39-d observation with a 10-task one-hot) and 4-d actions. salctl's actor
has per-task output slices and per-task temperatures (MT-SAC), SB3's a single head.
Target: at least 1.0x stable-baselines3's updates per second.

``--compile``: salctl alone at the paper's size instead (the ``paper`` preset: ``sal`` with
translation 3, trunk 6 and head 3 layers of 400, critics 3 x 400, per-domain steps of 1280
samples per domain, Meta-World and the kitchen with 10 tasks each), eager (``sac.compile: off``)
beside compiled (``on``) updates per second, with the compiled learner's warm-up (compilation)
time. The batches are fixed random ones, so only the gradient steps are timed.
"""

from __future__ import annotations

import argparse
import dataclasses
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


def paper_learner(device: str, compile: str):
    """The paper preset's learner on all twenty tasks, and fixed batches of its size per domain."""
    from salctl.buffers import Batch
    from salctl.plan import plan_run
    from salctl.presets import PRESETS, make_config
    from salctl.sac import MultiTaskSAC

    plan = plan_run(make_config(PRESETS["paper"]), "cpu")
    cfg = plan.config
    sac = dataclasses.replace(cfg.sac, compile=compile)
    learner = MultiTaskSAC(plan.domains, plan.num_ids, cfg.arch, cfg.net, sac, device, seed=0)
    rng = np.random.default_rng(0)
    batches = []
    for _ in range(4):
        one = {}
        for d in plan.domains:
            n = cfg.sac.batch_size
            one[d.name] = Batch(
                obs=rng.standard_normal((n, d.obs_dim)).astype(np.float32),
                action=rng.uniform(-1, 1, (n, d.action_dim)).astype(np.float32),
                reward=rng.standard_normal(n).astype(np.float32),
                next_obs=rng.standard_normal((n, d.obs_dim)).astype(np.float32),
                terminated=np.zeros(n, np.float32),
                task_idx=np.repeat(np.arange(d.n_tasks), n // d.n_tasks),  # grouped by task
            )
        batches.append(one)
    return learner, batches


def bench_paper(updates: int, device: str, setup: tuple) -> float:
    """Updates per second of a `paper_learner` ``setup`` (learner, batches)."""
    agent, batches = setup
    _sync(device)
    start = time.perf_counter()
    for i in range(updates):
        agent.update(batches[i % len(batches)])
    _sync(device)
    return updates / (time.perf_counter() - start)


def main_compile(args) -> None:
    setups, warm = {}, {}
    for mode in ("off", "on"):  # warm-up: compiles each domain's losses, forward and backward
        setups[mode] = paper_learner(args.device, mode)
        _sync(args.device)
        start = time.perf_counter()
        for b in setups[mode][1][:3]:
            setups[mode][0].update(b)
        _sync(args.device)
        warm[mode] = time.perf_counter() - start
    best = {"off": 0.0, "on": 0.0}
    for _ in range(args.rounds):  # alternate, so background load hits both alike
        for mode in ("off", "on"):
            best[mode] = max(best[mode], bench_paper(args.updates, args.device, setups[mode]))
    from salctl.presets import PRESETS

    res = {"device": args.device, "threads": torch.get_num_threads(), "preset": "paper",
           "batch_per_domain": PRESETS["paper"].sac.batch_size, "eager_updates_per_s": round(best["off"], 3),
           "compiled_updates_per_s": round(best["on"], 3),
           "speedup": round(best["on"] / best["off"], 3),
           "compiled_warmup_s": round(warm["on"], 1), "eager_warmup_s": round(warm["off"], 1)}
    if args.json:
        print(json.dumps(res, indent=2))
        return
    print(f"salctl updates/s at the paper's size (sal, 3 + 6 + 3 x 400, critics 3 x 400, "
          f"2 domains x 10 tasks, {res['batch_per_domain']} per domain, per-domain steps), {args.device}, "
          f"{res['threads']} threads (best of {args.rounds} alternating rounds of {args.updates}):")
    print(f"  eager      {res['eager_updates_per_s']:8.3f}")
    print(f"  compiled   {res['compiled_updates_per_s']:8.3f}   "
          f"(first 3 updates, compiling: {res['compiled_warmup_s']} s)")
    print(f"  speedup    {res['speedup']:8.3f}x")


def _sync(device: str) -> None:
    if device.startswith("cuda"):
        torch.cuda.synchronize()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--updates", type=int, default=60)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--rounds", type=int, default=3, help="alternating rounds; the best of each is kept")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--compile", action="store_true",
                    help="eager beside compiled salctl updates at the paper's size (no peer)")
    ap.add_argument("--threads", type=int, default=0, help="torch CPU threads (0: torch's default)")
    args = ap.parse_args()
    if args.threads > 0:
        torch.set_num_threads(args.threads)
    if args.compile:
        main_compile(args)
        return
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
