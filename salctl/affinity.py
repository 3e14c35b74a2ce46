"""Inter-task gradient affinity (TAG: Fifty et al., NeurIPS 2021, "Efficiently Identifying
Task Groupings for Multi-Task Learning"): how a gradient step on task i's loss changes task j's
loss, ``Z[i, j] = 1 - L_j(after the step on L_i) / L_j(before)``, measured by the learner during
training on the update's own batches (`salctl.training`, every ``train.affinity_every`` gradient
steps). ``train.affinity_space`` says what the step moves:

- ``action`` (default, `action_affinity`): the action itself. Within each domain, at every row
  ``(s, a)`` of the domain's batch (``a`` the action the row's transition took), every task's
  loss is ``L_k(s, a) = -min Q_k(s, a)``, the part of SAC's policy objective that depends on the
  action, and the step is ``a - lr * grad_a L_i`` (clipped to the action box)::

      Z[i, j] = (mean L_j(s, a) - mean L_j(s, a - lr * grad_a L_i(s, a))) / mean |L_j(s, a)|

  All tasks of a domain are judged at the same rows, TAG's setting of one shared input. The
  entries between domains are left NaN: two domains share no action space, and the inference
  matches their blocks by graph matching (`salctl.infer.methods`).
- ``parameters`` (`lookahead_affinity`): TAG as published, the step on the weights every domain
  shares (the actor's trunk, and its shared head where the architecture has one), each task's
  actor loss on its own rows; every pair of tasks, across domains too.

Why the action: a step on shared weights moves task j's action by ``K_ji`` times task i's action
gradient, where ``K_ji`` is the network's tangent kernel between task i's and task j's inputs.
With the task ID an input of the translation layer, that kernel differs from pair to pair and
drowns the relation between the tasks' gradients; on the toy pair of tests/toy_pair.py the
parameter-space affinity is at chance while the critics' action gradients follow the goals'
geometry (docs/alignment-inference.md has the figures). The action step is the same lookahead
with the kernel taken as the identity.

Neither measurement touches the learner: the action one only differentiates the critics with
respect to the batch's actions; the parameter one works on float64 copies with its own noise
generator. A run with either trains exactly as one without.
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


def action_affinity(learner, batches: Mapping[str, Batch], lr: float) -> np.ndarray:
    """``Z`` ``[n_tasks, n_tasks]`` (the learner's global task order) with the step on the
    action: each domain's block from its batch's rows; entries between domains, and the rows and
    columns of domains without a batch, are NaN."""
    n = len(learner.task_keys)
    out = np.full((n, n), np.nan)
    for name, spec in learner.domains.items():
        b = batches.get(name)
        if b is None or len(b) == 0:
            continue
        o = learner.offsets[name]
        out[o:o + spec.n_tasks, o:o + spec.n_tasks] = _action_block(learner, name, spec.n_tasks,
                                                                    b, lr)
    return out


def _action_block(learner, name: str, k: int, b: Batch, lr: float) -> np.ndarray:
    """One domain's ``[k, k]`` block of `action_affinity`."""
    dev = learner.device
    obs = torch.as_tensor(np.asarray(b.obs), dtype=torch.float32, device=dev)
    act = torch.as_tensor(np.asarray(b.action), dtype=torch.float32, device=dev)
    critic = learner.critics[name]
    tasks = [torch.full((len(obs),), t, dtype=torch.long, device=dev) for t in range(k)]
    inputs = [torch.cat([obs, learner.actor.one_hot(name, tk)], 1) for tk in tasks]

    def loss(task: int, a: torch.Tensor) -> torch.Tensor:
        return -critic(torch.cat([inputs[task], a], 1), tasks[task]).amin(0)

    grads = []
    for i in range(k):
        a = act.detach().requires_grad_(True)
        (g,) = torch.autograd.grad(loss(i, a).sum(), a)
        grads.append(g)
    z = torch.zeros((k, k), device=dev)
    with torch.no_grad():
        for j in range(k):
            base = loss(j, act)
            for i in range(k):
                z[i, j] = (base - loss(j, (act - lr * grads[i]).clamp(-1.0, 1.0))).mean()
            z[:, j] /= base.abs().mean().clamp_min(1e-12)
    return z.double().cpu().numpy()  # one device sync per domain


def lookahead_affinity(learner, batches: Mapping[str, Batch], lr: float, seed: int) -> np.ndarray:
    """``Z`` ``[n_tasks, n_tasks]`` (the learner's global task order) with the step on the shared
    weights, on ``batches``; rows and columns of tasks without rows in the batches are NaN."""
    from salctl.acting import squash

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
        a, logp = squash(mean, log_std, e)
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
