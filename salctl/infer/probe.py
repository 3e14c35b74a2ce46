"""Probing a run's trained policy: deterministic episodes of every task, with its own ID or with
another task's, from the newest checkpoint of the run's directory.

Each domain's episodes start from resets of its own (seeded by the run's seed, the domain's
index and the episode), never shared with another domain: a shared start would be a hidden
correspondence between the domains that a real pair of domains does not have.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path

import numpy as np
import torch

from salctl.acting import action
from salctl.config import RunConfig
from salctl.errors import SalctlError
from salctl.evaluation import open_envs, task_units
from salctl.plan import plan_run
from salctl.seeds import seed_of
from salctl.specs import DomainSpec


def load_actor(run_dir: Path, cfg: RunConfig, alignment_ids: Mapping[str, int],
               notice: Callable[[str], None] | None = None):
    """The actor of the run's newest usable checkpoint (`salctl.checkpoints.CheckpointManager`'s
    fallback policy) on the CPU, the run's domains, and the checkpoint's file name."""
    from salctl.checkpoints import CheckpointManager
    from salctl.networks import actor_from_state

    plan = plan_run(cfg, "cpu", alignment_ids)
    found = CheckpointManager(Path(run_dir)).newest(
        lambda path, state: actor_from_state(plan, state, f"checkpoint {path.name}"), notice=notice)
    if found is None:
        raise SalctlError(f"{run_dir}: the run has no readable checkpoint to probe (train at least one epoch)")
    path, actor = found
    return actor, list(plan.domains), path.name


def rollouts(actor, specs: list[DomainSpec], d: int, ids: np.ndarray, episodes: int, seed: int,
             envs: dict, keep_trunk: bool) -> tuple[np.ndarray, np.ndarray | None]:
    """Deterministic episodes of every task of domain ``d`` (of its episode length, ``steps``),
    task k acting with local ID ``ids[k]``: mean returns ``[n_tasks]`` and, with
    ``keep_trunk``, the trunk outputs ``[n_tasks, episodes * steps, width]`` (rows: episode,
    then step)."""
    spec = specs[d]
    steps = spec.max_episode_steps
    n = spec.n_tasks
    ret = np.zeros(n)
    trunk = []
    ids_t = torch.as_tensor(np.asarray(ids, np.int64))
    for e in range(episodes):
        obs = np.stack([envs[(d, k)].reset(seed=seed_of(seed, 9, d, e))[0] for k in range(n)])
        for _ in range(steps):
            with torch.no_grad():
                (out,), _, hs = actor.forward_with_latents(
                    [(spec.name, torch.as_tensor(obs, dtype=torch.float32), ids_t)])
            if keep_trunk:
                trunk.append(hs[0].numpy())
            act = action(*out).numpy()
            for k in range(n):
                o, r, term, trunc, _ = envs[(d, k)].step(act[k])
                ret[k] += r
                obs[k] = o
    return ret / episodes, (np.stack(trunk, 1) if keep_trunk else None)


def probe(run_dir: Path, cfg: RunConfig, alignment_ids: Mapping[str, int], *, trunk: bool,
          transfer: bool, episodes: int) -> dict:
    """What the latent and transfer methods need: per domain, the trunk outputs of each task's
    own episodes (``trunk``), and the ID-swap return matrix ``T[i, k]`` = mean return in task
    k's environment acting with task i's ID (``transfer``)."""
    actor, specs, name = load_actor(run_dir, cfg, alignment_ids)
    envs = open_envs(specs, task_units(specs, 1), cfg.seed)
    before = torch.get_num_threads()
    torch.set_num_threads(1)  # small passes: see salctl.evaluation
    try:
        out = {"checkpoint": name, "specs": specs, "trunk": {}, "transfer": {}}
        for d, spec in enumerate(specs):
            n = spec.n_tasks
            own = np.arange(n)
            if trunk:
                _, h = rollouts(actor, specs, d, own, episodes, cfg.seed, envs, True)
                out["trunk"][spec.name] = h
            if transfer:
                t = np.zeros((n, n))
                for shift in range(n):  # task k acts with ID (k + shift) mod n
                    ids = (own + shift) % n
                    ret, _ = rollouts(actor, specs, d, ids, episodes, cfg.seed, envs, False)
                    t[ids, own] = ret
                out["transfer"][spec.name] = t
        return out
    finally:
        torch.set_num_threads(before)
        for env in envs.values():
            env.close()
