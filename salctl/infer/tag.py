"""Inter-task gradient affinity (TAG: Fifty et al., NeurIPS 2021, "Efficiently Identifying
Task Groupings for Multi-Task Learning"), measured on the learner's shared parameters.

At a gradient step with batches X, for every pair of run tasks (i, j)::

    Z[i, j] = (L_j(X, theta) - L_j(X, theta - lr * grad_theta L_i(X, theta))) / |L_j(X, theta)|

where theta are the parameters every domain shares (the actor's trunk, and its shared head where
the architecture has one), L_k is task k's actor loss (``alpha_k * log pi - min Q``, the SAC
policy objective) on its rows of X through the just-updated critics, and the lookahead is a plain
gradient step. TAG's ``1 - L'/L``, divided by ``|L|`` because a SAC actor loss is negative
whenever Q is positive. Z > 0: a step on task i lowers task j's loss. The training loop takes
the measurement every ``train.affinity_every`` gradient steps, before the update, on that
update's own batches, and keeps the running sum (`salctl.training`).

The measurement touches nothing of the learner: it works on float64 copies, with its own noise
generator, so a run with it trains exactly as one without.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping

import numpy as np
import torch

from salctl.buffers import Batch

F64 = torch.float64


def shared_parameters(actor) -> list[torch.nn.Parameter]:
    """The actor parameters every domain's loss reaches: the trunk, and a shared head."""
    params = list(actor.trunk.parameters())
    if actor.shared_head is not None:
        params += list(actor.shared_head.parameters())
    return params


def lookahead_affinity(learner, batches: Mapping[str, Batch], lr: float, seed: int) -> np.ndarray:
    """``Z`` ``[n_tasks, n_tasks]`` (the learner's global task order) on ``batches``; rows and
    columns of tasks without rows in the batches are NaN."""
    from salctl.sac import _squash

    actor = copy.deepcopy(learner.actor).to(dtype=F64, device="cpu")
    critics = copy.deepcopy(learner.critics).to(dtype=F64, device="cpu").requires_grad_(False)
    alpha = torch.stack(list(learner.log_alpha)).detach().to("cpu", F64).exp()
    shared = shared_parameters(actor)
    gen = torch.Generator().manual_seed(int(seed))
    items = []  # (domain, obs, task, critic input, noise, global index)
    for name, spec in learner.domains.items():
        b = batches.get(name)
        if b is None or len(b) == 0:
            continue
        obs = torch.as_tensor(np.asarray(b.obs), dtype=F64)
        task = torch.as_tensor(np.asarray(b.task_idx, dtype=np.int64).reshape(-1))
        onehot = actor.one_hot(name, task)
        for k in range(spec.n_tasks):
            m = task == k
            if not bool(m.any()):
                continue
            eps = torch.randn((int(m.sum()), spec.action_dim), generator=gen, dtype=F64)
            items.append((name, obs[m], task[m], torch.cat([obs[m], onehot[m]], 1), eps,
                          learner.offsets[name] + k))

    def loss(item) -> torch.Tensor:
        name, o, tk, x, e, gi = item
        ((mean, log_std),) = actor([(name, o, tk)])
        a, logp = _squash(mean, log_std, e)
        q = critics[name](torch.cat([x, a], 1), tk).amin(0)
        return (alpha[gi] * logp - q).mean()

    base, grads = [], []
    for item in items:
        value = loss(item)
        grads.append([g.detach() for g in torch.autograd.grad(value, shared, allow_unused=True)])
        base.append(float(value.detach()))
    base = np.asarray(base)
    saved = [p.detach().clone() for p in shared]
    after = np.zeros((len(items), len(items)))
    with torch.no_grad():
        for i, g in enumerate(grads):
            for p, p0, gi in zip(shared, saved, g, strict=True):
                p.copy_(p0 if gi is None else p0 - lr * gi)
            after[i] = [float(loss(item)) for item in items]
        for p, p0 in zip(shared, saved, strict=True):
            p.copy_(p0)
    z = (base[None, :] - after) / np.maximum(np.abs(base), 1e-12)[None, :]
    n = len(learner.task_keys)
    out = np.full((n, n), np.nan)
    idx = [item[5] for item in items]
    out[np.ix_(idx, idx)] = z
    return out
