"""Every task stepped *and acted* in worker processes: ``train.collector: decoupled``.

`ParallelCollector` (``parallel``) leaves the acting to the learner, so every vector step is a
round trip: all workers hand their observations back, the learner computes every action, and
only then can any worker step again; a worker that finishes early, or the one the operating
system gave less of a core, makes the others wait. Here each worker holds CPU copies of the
actor and acts for its own tasks, and the two sides meet only through shared memory and two
semaphores per worker:

- the learner *publishes* the policy for step t+1 (its actor's weights after step t's gradient
  steps) into one of two weight slots and releases every worker's ``weights`` semaphore;
- a worker acts and steps its tasks for step t with the policy published for it, writes the
  transitions into one of two data slots and releases its ``data`` semaphore;
- the learner's gradient steps for step t use the transitions up to step t-1, as with
  ``parallel``; so a worker steps while the learner updates, and a fast worker runs a step
  ahead of a slow one instead of waiting for it.

Two slots of each kind are enough: the learner overwrites the weights of step t-1 only after
every worker has handed in step t-1, and a worker overwrites the data of step t-2 only after the
learner has published the policy of step t, which it does after storing step t-2.

The run is the same for any number of workers: each action is a one-row forward pass of its
task's observation (`salctl.evaluation`'s `_act_row`), with noise, or during warm-up a uniform
draw, from a generator of its own per (epoch, task), seeded from the run's seed. Each epoch
starts from reset environments (as with the other collectors) and ends with every step handed
in, so a checkpoint after an epoch resumes exactly.
"""

from __future__ import annotations

from collections.abc import Mapping
from multiprocessing import shared_memory

import numpy as np
import torch

from salctl.envs.collector import TRANSITION_FIELDS, deal_tasks
from salctl.errors import SalctlError
from salctl.workers import WorkerPool, context, report_failure, serve

__all__ = ["DecoupledCollector"]

SLOTS = 2
"""Weight and data slots (see the module docstring for why two suffice)."""
POLL_S = 0.5
"""How long either side waits on a semaphore before it looks whether the other is still there."""
STALL_S = 600.0
"""A living worker that hands in no step for this long (counted in ``POLL_S`` waits, so a
suspended machine does not count) is taken as hung: the run fails naming it, its finished
epochs kept, and resumes from its last checkpoint. The default of ``stall_s``; a run's comes
from its settings (`salctl.settings.Settings.stall_s`, ``$SALCTL_STALL_S`` at the command
line)."""


class _Gone(Exception):
    """The learner closed the pipe, or sent a command, while a worker waited mid-epoch."""


def _shape(field_shape, obs_dim: int, action_dim: int, n: int) -> tuple[int, ...]:
    return (SLOTS, n, *field_shape(obs_dim, action_dim))


def _blocks(specs, owner: bool, names: dict | None = None):
    """Shared-memory blocks of every domain's data fields (created, or attached by name)."""
    out = []
    for i, s in enumerate(specs):
        blocks = {}
        for field, dtype, shape in TRANSITION_FIELDS:
            if owner:
                size = int(np.prod(_shape(shape, s.obs_dim, s.action_dim, s.n_tasks))) * np.dtype(dtype).itemsize
                blocks[field] = shared_memory.SharedMemory(create=True, size=max(1, size))
            else:
                blocks[field] = shared_memory.SharedMemory(name=names[i][field])
        out.append(blocks)
    return out


def _data_views(specs, blocks) -> list[dict[str, np.ndarray]]:
    return [{field: np.ndarray(_shape(shape, s.obs_dim, s.action_dim, s.n_tasks), dtype,
                               buffer=b[field].buf)
             for field, dtype, shape in TRANSITION_FIELDS}
            for s, b in zip(specs, blocks, strict=True)]


def _weight_view(block, n_params: int) -> np.ndarray:
    return np.ndarray((SLOTS, n_params), np.float32, buffer=block.buf)


def layout(actor: torch.nn.Module) -> list[tuple[str, tuple[int, ...]]]:
    """Each parameter's name and shape, in the order weights are published (`publish`)."""
    return [(name, tuple(p.shape)) for name, p in actor.named_parameters()]


def check_layout(actor: torch.nn.Module, expected: list[tuple[str, tuple[int, ...]]]) -> None:
    """Refuse to load published weights into an actor whose parameters differ from the
    learner's in name, shape or order: the flat weights would land in the wrong places."""
    got = layout(actor)
    if got != [(n, tuple(s)) for n, s in expected]:
        diff = next((f"{a} against the learner's {b}" for a, b in zip(got, expected, strict=False)
                     if a != tuple(b)), f"{len(got)} parameters against {len(expected)}")
        raise SalctlError(f"a worker's actor differs from the learner's: {diff}")


def _worker(conn, recipe, names, weight_name: str, n_params: int, expected: list,
            mine: list[tuple[int, int]], seed: int, weights_ready, data_ready) -> None:
    """Act and step this worker's tasks (``(domain index, task index)`` pairs) each epoch."""
    torch.set_num_threads(1)
    from salctl.acting import action
    from salctl.evaluation import Unit, open_envs
    from salctl.networks import Actor
    from salctl.seeds import seed_of
    from salctl.specs import task_offsets

    specs = recipe.specs
    envs, blocks, wblock = {}, [], None
    try:
        blocks = _blocks(specs, owner=False, names=names)
        views = _data_views(specs, blocks)
        wblock = shared_memory.SharedMemory(name=weight_name)
        slots = torch.from_numpy(_weight_view(wblock, n_params))
        # One actor per weight slot, its parameters views of the slot: publishing is loading.
        actors = []
        for r in range(SLOTS):
            actor = Actor(specs, recipe.num_ids, recipe.arch, recipe.net,
                          torch.Generator().manual_seed(0)).eval().requires_grad_(False)
            check_layout(actor, expected)
            at = 0
            for p in actor.parameters():
                p.data = slots[r, at:at + p.numel()].view_as(p)
                at += p.numel()
            actors.append(actor)
        offsets = task_offsets(specs)
        envs = open_envs(specs, [Unit(d, i, 0, 1) for d, i in sorted(mine)], seed)
    except Exception as e:
        report_failure(conn, e)
        for env in envs.values():
            env.close()
        return
    def wait() -> None:
        while not weights_ready.acquire(timeout=POLL_S):
            if conn.poll():
                raise _Gone("the learner stopped the epoch")

    # This worker's tasks by domain: one forward pass per domain and step acts for them all.
    groups = {}
    for d, i in mine:
        groups.setdefault(d, []).append(i)
    tasks = {d: torch.tensor(idx) for d, idx in groups.items()}

    def act(actor, d: int, obs: dict, noise: dict) -> np.ndarray:
        spec, idx = specs[d], groups[d]
        x = torch.as_tensor(np.stack([obs[(d, i)] for i in idx]), dtype=torch.float32)
        eps = torch.cat([torch.randn((1, spec.action_dim), generator=noise[(d, i)]) for i in idx])
        with torch.no_grad():
            ((mean, log_std),) = actor([(spec.name, x, tasks[d])])
            return action(mean, log_std, eps).numpy()

    def epoch(arg) -> None:
        ep, steps, warm, seeds = arg
        obs, noise, uniform = {}, {}, {}
        for (d, i), env in envs.items():
            obs[(d, i)], _ = env.reset(seed=seeds[d])
            g = offsets[d] + i
            noise[(d, i)] = torch.Generator().manual_seed(seed_of(seed, 6, ep, g))
            uniform[(d, i)] = np.random.default_rng(seed_of(seed, 7, ep, g))
        for t in range(steps):
            wait()
            actor, s = actors[t % SLOTS], t % SLOTS
            for d, idx in groups.items():
                spec, v = specs[d], views[d]
                if t < warm:
                    acts = np.stack([uniform[(d, i)].uniform(-1.0, 1.0, spec.action_dim)
                                     for i in idx]).astype(np.float32)
                else:
                    acts = act(actor, d, obs, noise)
                for i, a in zip(idx, acts, strict=True):
                    nxt, r, term, trunc, info = envs[(d, i)].step(a)
                    v["obs"][s, i] = obs[(d, i)]
                    v["action"][s, i] = a
                    v["reward"][s, i], v["terminated"][s, i], v["truncated"][s, i] = r, term, trunc
                    v["success"][s, i] = info["success"]
                    v["next_obs"][s, i] = nxt
                    if term or trunc:
                        nxt, _ = envs[(d, i)].reset()
                    obs[(d, i)] = nxt
            data_ready.release()

    try:
        serve(conn, lambda cmd, arg: epoch(arg))
    finally:
        for env in envs.values():
            env.close()
        views = slots = actors = None  # the arrays must go before their blocks can close
        for b in [*(x for bl in blocks for x in bl.values()), wblock]:
            if b is not None:
                b.close()


class DecoupledCollector:
    """The run's tasks (``recipe.specs``) acted and stepped in ``workers`` processes; see the
    module docstring. Per epoch: `start`, then per step `publish` and `take`, then `finish`.
    A worker that hands in no step for ``stall_s`` seconds (default `STALL_S`) fails the epoch."""

    def __init__(self, recipe, actor: torch.nn.Module, seed: int, workers: int,
                 stall_s: float | None = None):
        self.stall_s = STALL_S if stall_s is None else float(stall_s)

        self.specs = list(recipe.specs)
        shares = deal_tasks([s.name for s in self.specs], [s.n_tasks for s in self.specs], workers)
        self.workers = len(shares)
        self._params = list(actor.parameters())
        n_params = sum(p.numel() for p in self._params)
        self._blocks, self._views, self._wblock, self._weights, self._pool = [], [], None, None, None
        try:  # a failure part-way (a worker that cannot start) leaves no shared memory behind
            self._blocks = _blocks(self.specs, owner=True)
            self._views = _data_views(self.specs, self._blocks)
            self._wblock = shared_memory.SharedMemory(create=True, size=SLOTS * n_params * 4)
            self._weights = _weight_view(self._wblock, n_params)
            self._slot_of = [None] * SLOTS  # what each weight slot holds (see `publish`)
            ctx = context()
            self._wsem = [ctx.Semaphore(0) for _ in range(self.workers)]
            self._dsem = [ctx.Semaphore(0) for _ in range(self.workers)]
            names = [{k: b.name for k, b in bl.items()} for bl in self._blocks]
            self._pool = WorkerPool(_worker, [
                (recipe, names, self._wblock.name, n_params, layout(actor), mine, seed,
                 self._wsem[w], self._dsem[w])
                for w, mine in enumerate(shares)], "collector")
            self._pool.replies()
        except BaseException:
            self.close()
            raise

    def start(self, epoch: int, steps: int, warm: int, seeds: Mapping[str, int], tag) -> None:
        """Begin an epoch of ``steps`` vector steps, the first ``warm`` of them with uniform
        random actions, each domain reset with its seed; publish the policy of step 0."""
        self.publish(0, tag)
        self._pool.send("epoch", (int(epoch), int(steps), int(warm),
                                  [int(seeds[s.name]) for s in self.specs]))

    def publish(self, step: int, tag) -> None:
        """The actor's current weights are the policy of ``step``; ``tag`` names them (the
        learner's update count), so a slot already holding them is not rewritten."""
        slot = step % SLOTS
        if self._slot_of[slot] != tag:
            with torch.no_grad():
                flat = torch.cat([p.detach().reshape(-1) for p in self._params])
            self._weights[slot] = flat.to("cpu", torch.float32).numpy()
            self._slot_of[slot] = tag
        for s in self._wsem:
            s.release()

    def take(self, step: int) -> dict[str, tuple[np.ndarray, ...]]:
        """Wait for every worker's transitions of ``step``; by domain, fresh arrays of what a
        replay buffer's ``add`` takes: ``(obs, action, reward, next_obs, terminated)``."""
        for w, s in enumerate(self._dsem):
            waited = 0.0
            while not s.acquire(timeout=POLL_S):
                self._pool.check()
                waited += POLL_S
                if waited >= self.stall_s:
                    self._pool.fail(f"collector worker {w} (pid {self._pool.pid(w)}) handed in "
                                    f"no transition of step {step} for {waited:.0f} s")
        slot = step % SLOTS
        out = {}
        for spec, v in zip(self.specs, self._views, strict=True):
            out[spec.name] = tuple(v[f][slot].copy() for f in
                                   ("obs", "action", "reward", "next_obs", "terminated"))
        return out

    def finish(self) -> None:
        """End the epoch (every step taken): the workers' replies."""
        self._pool.replies()

    def close(self) -> None:
        if self._pool is not None:
            self._pool.close()
        self._views = []
        self._weights = None
        for b in [*(x for bl in self._blocks for x in bl.values()), self._wblock]:
            if b is not None:
                b.close()
                b.unlink()
        self._blocks, self._wblock = [], None

