"""Every task of every domain stepped in worker processes, through shared memory.

`ParallelCollector` is the ``train.collector: parallel`` counterpart of one `TaskVectorEnv` per
domain: the same environments (`salctl.envs.make_env`, each task seeded as the vector env seeds
it), the same same-step autoreset (the observation after an ended episode is the new episode's
first, the ended one's last is ``next_obs``), the same results for the same actions, but the
tasks are spread over ``workers`` processes and the stepping runs in the background:
`step_async` hands the actions over and returns at once, `step_wait` collects the step. The
arrays live in shared memory, written in place, so nothing is pickled per step; each worker
gets one small command per step through a pipe.

Tasks are dealt to the workers by `deal_tasks`, so that the simulator work of a step is
balanced (the kitchen's steps cost about five Meta-World ones).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from multiprocessing import shared_memory

import numpy as np

from salctl.envs.vector import VecStep
from salctl.workers import WorkerPool, serve

__all__ = ["ParallelCollector", "deal_tasks"]


def deal_tasks(domains: Sequence[str], counts: Sequence[int], workers: int) -> list[list[tuple[int, int]]]:
    """``(domain index, task index)`` pairs for each of at most ``workers`` workers, the
    slowest one's step as short as this greedy deal makes it: the costliest tasks first
    (``Domain.step_cost``; run order among equals), each to the least loaded worker (the
    lowest-numbered among equals). Deterministic; each list in run order."""
    from salctl.envs.registry import DOMAINS

    cost = [DOMAINS[d].step_cost if d in DOMAINS else 1.0 for d in domains]
    pairs = [(d, i) for d in range(len(domains)) for i in range(counts[d])]
    n = max(1, min(int(workers), len(pairs)))
    load, out = [0.0] * n, [[] for _ in range(n)]
    for d, i in sorted(pairs, key=lambda p: (-cost[p[0]], p)):
        w = min(range(n), key=lambda k: (load[k], k))
        load[w] += cost[d]
        out[w].append((d, i))
    return [sorted(x) for x in out]

TRANSITION_FIELDS = (
    # name, dtype, per-task shape given (obs_dim, action_dim)
    ("obs", np.float64, lambda o, a: (o,)),
    ("next_obs", np.float64, lambda o, a: (o,)),
    ("action", np.float32, lambda o, a: (a,)),
    ("reward", np.float64, lambda o, a: ()),
    ("terminated", np.bool_, lambda o, a: ()),
    ("truncated", np.bool_, lambda o, a: ()),
    ("success", np.float64, lambda o, a: ()),
)


@dataclass(frozen=True)
class _Layout:
    """Where each domain's arrays are: shared-memory block names and shapes."""

    domain: str
    tasks: tuple[str, ...]
    obs_dim: int
    action_dim: int
    blocks: dict[str, str]
    reward_version: str | None = None
    max_episode_steps: int | None = None


def _views(layout: _Layout, shms: dict[str, shared_memory.SharedMemory]) -> dict[str, np.ndarray]:
    n = len(layout.tasks)
    return {
        name: np.ndarray((n, *shape(layout.obs_dim, layout.action_dim)), dtype,
                         buffer=shms[name].buf)
        for name, dtype, shape in TRANSITION_FIELDS
    }


def _worker(conn, layouts: list[_Layout], mine: list[tuple[int, int]], seed: int) -> None:
    """Step this worker's tasks (``(domain index, task index)`` pairs) on command."""
    from salctl.envs import make_env

    # Attaching registers a block with the resource tracker that the forkserver shares with
    # the parent: the registration is the parent's, which unlinks the blocks at `close`.
    shms = [{k: shared_memory.SharedMemory(name=v) for k, v in lay.blocks.items()}
            for lay in layouts]
    views = [_views(lay, s) for lay, s in zip(layouts, shms, strict=True)]
    envs = {(d, i): make_env(layouts[d].domain, layouts[d].tasks[i], seed,
                             layouts[d].max_episode_steps, layouts[d].reward_version)
            for d, i in mine}
    def handle(cmd, arg) -> None:
        if cmd == "reset":
            seeds, options = arg
            for (d, i), env in envs.items():
                obs, _ = env.reset(seed=seeds[d], options=options)
                views[d]["obs"][i] = obs
        elif cmd == "step":
            for (d, i), env in envs.items():
                v = views[d]
                obs, r, term, trunc, info = env.step(v["action"][i])
                v["reward"][i], v["terminated"][i], v["truncated"][i] = r, term, trunc
                v["success"][i] = info["success"]
                v["next_obs"][i] = obs
                if term or trunc:
                    obs, _ = env.reset()
                v["obs"][i] = obs

    try:
        serve(conn, handle)
    finally:
        for env in envs.values():
            env.close()
        views.clear()  # the arrays must go before their blocks can close
        for s in shms:
            for block in s.values():
                block.close()


class ParallelCollector:
    """The tasks of ``domains`` (``{domain: task names}``, registry order) in ``workers``
    processes; see the module docstring."""

    def __init__(
        self,
        domains: Mapping[str, Sequence[str]],
        dims: Mapping[str, tuple[int, int]],
        seed: int,
        workers: int,
        episode_steps: Mapping[str, int] | None = None,
        reward_versions: Mapping[str, str | None] | None = None,
    ):
        """``episode_steps`` and ``reward_versions``: domain -> its episode length and reward
        version (`salctl.envs.make_env`; missing: the domain's own)."""
        self.domains = list(domains)
        shares = deal_tasks(self.domains, [len(domains[d]) for d in self.domains], workers)
        self.workers = len(shares)
        self._shms: list[dict[str, shared_memory.SharedMemory]] = []
        self._layouts: list[_Layout] = []
        for name in self.domains:
            obs_dim, action_dim = dims[name]
            n = len(domains[name])
            blocks = {}
            for field, dtype, shape in TRANSITION_FIELDS:
                size = max(1, n * int(np.prod(shape(obs_dim, action_dim), dtype=np.int64))
                           * np.dtype(dtype).itemsize)
                blocks[field] = shared_memory.SharedMemory(create=True, size=int(size))
            self._shms.append(blocks)
            self._layouts.append(_Layout(name, tuple(domains[name]), obs_dim, action_dim,
                                         {k: b.name for k, b in blocks.items()},
                                         (reward_versions or {}).get(name),
                                         (episode_steps or {}).get(name)))
        self._views = [_views(lay, s) for lay, s in zip(self._layouts, self._shms, strict=True)]
        self._pool = WorkerPool(
            _worker, [(self._layouts, mine, seed) for mine in shares],
            "collector")
        self._pending = False
        self._pool.replies()

    def reset(self, seeds: Mapping[str, int], options: dict | None = None) -> dict[str, np.ndarray]:
        """Reset every task of each domain with that domain's seed; observations by domain."""
        self._pool.send("reset", ([int(seeds[d]) for d in self.domains], options))
        self._pool.replies()
        return {d: v["obs"].copy() for d, v in zip(self.domains, self._views, strict=True)}

    def step_async(self, actions: Mapping[str, np.ndarray]) -> None:
        """Start one step of every task with ``actions`` (by domain); returns at once."""
        if self._pending:
            raise RuntimeError("step_async called twice without step_wait")
        for d, v in zip(self.domains, self._views, strict=True):
            v["action"][:] = actions[d]
        self._pool.send("step")
        self._pending = True

    def step_wait(self) -> dict[str, VecStep]:
        """The step started by `step_async`, by domain (fresh arrays)."""
        self._pool.replies()
        self._pending = False
        return {
            d: VecStep(v["obs"].copy(), v["next_obs"].copy(), v["reward"].copy(),
                       v["terminated"].copy(), v["truncated"].copy(), v["success"].copy())
            for d, v in zip(self.domains, self._views, strict=True)
        }

    def close(self) -> None:
        self._pool.close()
        self._views = []
        for blocks in self._shms:
            for b in blocks.values():
                b.close()
                b.unlink()
        self._shms = []
