"""Multi-task, multi-domain Soft Actor-Critic with one actor over all domains (paper appendix B.1).

`MultiTaskSAC` couples one `salctl.networks.Actor` (any of `ARCHS`) with one twin multi-head
critic per domain and a learned log-temperature per run task (MTMHSAC). Run tasks are indexed
globally in the order of ``domains`` and then of each domain's ``task_keys``; `act`, `latents`
and the `Batch` rows take a task's *local* index within its domain.

One `update` is one gradient step, in one of two modes (``SACConfig.actor_update``):

- ``per-domain`` (the default; paper section 3.3, "The optimizer for each domain i is operating
  on the translation layer f_theta_i, the action head g_phi_i, and the shared policy parameters
  pi_eta", and the prototype): the domains are updated one after another in the order given
  (registry order), each on its own batch: its critic step, then its actor step with an Adam
  optimizer of its own over its translation layer, its head and the shared trunk, then its
  tasks' temperatures. Each loss is the mean over that domain's batch, so a data ratio acts
  through each domain's batch size (how many of its samples a step consumes), not through a
  weight;
- ``joint``: one Adam step each of the critics, the actor and the temperatures on the union of
  the given domains' samples. Every loss is the mean over all samples of the union, so a domain
  weighs in proportion to its share of the batch: the data ratio is the split of rows.

Per sample, with ``alpha`` the sample's task temperature (its value before the step, detached):

- critic: ``(Q1(s, a) - y)^2 + (Q2(s, a) - y)^2`` with
  ``y = r + gamma * (1 - terminated) * (min Q_targ(s', a') - alpha * log pi(a'|s'))``,
  ``a' ~ pi(.|s')``; ``terminated`` is the true-termination flag, so truncations bootstrap;
- actor: ``alpha * log pi(a|s) - min Q(s, a)``, ``a ~ pi(.|s)`` reparameterised (paper eq. 1);
- temperature: ``-log_alpha * (log pi(a|s) + target_entropy)`` with the actor step's ``log pi``
  and ``target_entropy = -target_entropy_scale * action_dim`` of the task's domain (paper eq. 2).

Each critic and actor optimizer step clips its gradients to a global norm of ``grad_clip``; the
temperatures are not clipped (the prototype did not). A domain without rows
in a step is left exactly as it was: its translation layer, head and critic are not in the graph,
their gradients stay ``None``, so Adam (which skips ``None`` gradients) does not move them with
its momentum, and its target critic is not averaged. The same holds for the temperature of any
task without rows. The shared trunk (and a shared ``*-max`` head) moves from every domain present.

All randomness comes from generators seeded from ``seed``: parameter initialisation (a CPU
generator, so CPU and CUDA runs start from the same weights), exploration noise in `act` and the
policy samples of `update` (two generators on the device, so acting does not shift the update's
noise). `state_dict` holds them all for an exact resume.

Compilation (``SACConfig.compile``; on by default on CUDA only). The hot paths are pure tensor
functions of the modules and their inputs: the acting forward pass (`_act_pure`), and the
critic, actor and temperature losses of a step with their forward passes (`_critic_loss`,
`_actor_loss`, `_alpha_loss`), whose backward passes compile with them. With compilation on,
each goes through ``torch.compile`` (``max-autotune-no-cudagraphs`` on CUDA, the default mode on
the CPU); off, the very same functions run eagerly. The Python-side bookkeeping, the gradient
routing of `_step`, the clipping, the optimizer steps and the Polyak averaging stay outside. So
does every random draw: the Gaussian noise of a step is drawn from the learner's generators
before the losses, in the order the eager learner draws it, and passed in, so a compiled and an
eager learner of one seed see the same noise and keep the same generator states. They agree to
float tolerance (compiled kernels may sum in another order; tests/test_compile.py), and their
`state_dict` is the same in content, so either resumes the other's state.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import math
from collections.abc import Mapping, Sequence

import numpy as np
import torch
from torch import nn

from salctl.acting import action, squash
from salctl.archs import ACTOR_UPDATES, COMPILE_SETTINGS
from salctl.buffers import Batch
from salctl.config import NetConfig, SACConfig
from salctl.networks import Actor, TwinQ
from salctl.specs import DomainSpec

__all__ = ["ACTOR_UPDATES", "COMPILE_SETTINGS", "MultiTaskSAC", "compile_mode"]

_TENSORS = ("task", "gidx", "obs", "nobs", "x", "nx", "act", "rew", "term")
"""The keys of a `MultiTaskSAC._groups` entry that the loss functions read."""


def compile_mode(setting: str, device: torch.device) -> str | None:
    """The ``torch.compile`` mode of ``SACConfig.compile`` ``setting`` on ``device``, ``None``
    where the learner runs eagerly. CUDA: inductor with autotuned kernels but no CUDA graphs
    (the batch sizes of a ratio schedule change over a run; a graph is recorded per size);
    CPU: inductor's default mode."""
    if setting not in COMPILE_SETTINGS:
        raise ValueError(f"unknown compile {setting!r}; valid: {', '.join(COMPILE_SETTINGS)}")
    if setting == "off" or (setting == "auto" and device.type != "cuda"):
        return None
    return "max-autotune-no-cudagraphs" if device.type == "cuda" else "default"


class MultiTaskSAC:
    """The learner: actor, per-domain twin critics and targets, per-task temperatures."""

    def __init__(
        self,
        domains: Sequence[DomainSpec],
        num_ids: int,
        arch: str,
        net: NetConfig,
        sac: SACConfig,
        device: str | torch.device,
        seed: int,
    ):
        self.domains: dict[str, DomainSpec] = {d.name: d for d in domains}
        self.num_ids = num_ids
        self.arch = arch
        self.net = net
        self.cfg = sac
        self.device = torch.device(device)

        init_seed, act_seed, update_seed = np.random.SeedSequence(seed).generate_state(3)
        init_gen = torch.Generator().manual_seed(int(init_seed))
        self.actor = Actor(tuple(domains), num_ids, arch, net, init_gen).to(self.device)
        self.critics = nn.ModuleDict(
            {
                d.name: TwinQ(
                    d.obs_dim + num_ids + d.action_dim, net.critic_hidden, d.n_tasks, init_gen
                )
                for d in domains
            }
        ).to(self.device)
        self.critic_targets = copy.deepcopy(self.critics).requires_grad_(False)

        self.task_keys: tuple[str, ...] = tuple(k for d in domains for k in d.task_keys)
        """All run tasks in global order."""
        self.offsets = dict(self.actor.offsets)
        n_total = len(self.task_keys)
        self.log_alpha = nn.ParameterList(
            [
                nn.Parameter(torch.tensor(math.log(sac.init_alpha), device=self.device))
                for _ in range(n_total)
            ]
        )
        self.target_entropy = torch.tensor(
            [-sac.target_entropy_scale * d.action_dim for d in domains for _ in d.task_keys],
            device=self.device,
        )

        self._actor_params = list(self.actor.parameters())
        self._critic_params = list(self.critics.parameters())
        self._alpha_params = list(self.log_alpha)
        # Fused Adam (CPU and CUDA): one kernel over all tensors, ~15% faster updates on CPU
        # than the per-tensor loop; parameters with a None gradient are still skipped.
        if sac.actor_update == "joint":
            groups = {"joint": self._actor_params}
        elif sac.actor_update == "per-domain":
            groups = {d.name: self.actor.domain_parameters(d.name) for d in domains}
        else:
            raise ValueError(
                f"unknown actor_update {sac.actor_update!r}; valid: {', '.join(ACTOR_UPDATES)}"
            )
        self.actor_opts = {
            k: torch.optim.Adam(ps, lr=sac.actor_lr, fused=True) for k, ps in groups.items()
        }
        """Actor optimizers: one per domain (``per-domain``), or ``joint``."""
        self._actor_groups = groups
        self.critic_opt = torch.optim.Adam(self._critic_params, lr=sac.critic_lr, fused=True)
        self.alpha_opt = torch.optim.Adam(self._alpha_params, lr=sac.alpha_lr, fused=True)

        self._act_gen = torch.Generator(device=self.device).manual_seed(int(act_seed))
        self._update_gen = torch.Generator(device=self.device).manual_seed(int(update_seed))

        mode = compile_mode(sac.compile, self.device)
        self.compiled = mode is not None
        """Whether the hot paths run compiled (``SACConfig.compile``; module docstring)."""
        wrap = functools.partial(torch.compile, mode=mode) if self.compiled else (lambda f: f)
        self._act_fn = wrap(self._act_pure)
        self._critic_fn = wrap(self._critic_loss)
        self._actor_fn = wrap(self._actor_loss)
        self._alpha_fn = wrap(self._alpha_loss)

        self.updates = 0
        """Gradient steps taken."""
        self.samples = np.zeros(n_total, np.int64)
        """Cumulative samples of each run task (global order) consumed by `update`."""

    # ------------------------------------------------------------------ inputs

    def _spec(self, domain: str) -> DomainSpec:
        try:
            return self.domains[domain]
        except KeyError:
            raise ValueError(
                f"unknown domain {domain!r}; this learner has {', '.join(self.domains)}"
            ) from None

    def _obs_task(
        self, domain: str, obs: np.ndarray, task_idx: np.ndarray
    ) -> tuple[torch.Tensor, torch.Tensor]:
        d = self._spec(domain)
        obs = np.asarray(obs, dtype=np.float32)
        task_idx = np.asarray(task_idx, dtype=np.int64).reshape(-1)
        if obs.ndim != 2 or obs.shape[1] != d.obs_dim or obs.shape[0] != task_idx.shape[0]:
            raise ValueError(
                f"domain {domain!r}: obs shape {obs.shape} and {task_idx.shape[0]} task indices "
                f"do not match [n, {d.obs_dim}]"
            )
        if task_idx.size and (task_idx.min() < 0 or task_idx.max() >= d.n_tasks):
            raise ValueError(
                f"domain {domain!r}: task indices must lie in [0, {d.n_tasks}), "
                f"got {task_idx.min()}..{task_idx.max()}"
            )
        return (
            torch.from_numpy(obs).to(self.device),
            torch.from_numpy(task_idx).to(self.device),
        )

    def _float(self, x: np.ndarray, shape: tuple[int, ...], domain: str, what: str) -> torch.Tensor:
        a = np.asarray(x, dtype=np.float32)
        if a.shape != shape:
            raise ValueError(f"domain {domain!r}: {what} has shape {a.shape}, expected {shape}")
        return torch.from_numpy(a).to(self.device)

    def alphas(self) -> np.ndarray:
        """Current temperature of each run task, global order."""
        with torch.no_grad():
            return torch.stack(list(self.log_alpha)).exp().cpu().numpy()

    # ------------------------------------------------------------------ acting

    def act(
        self, domain: str, obs: np.ndarray, task_idx: np.ndarray, deterministic: bool
    ) -> np.ndarray:
        """Actions ``[n, action_dim]`` float32 in [-1, 1] for ``obs`` ``[n, obs_dim]``.

        ``deterministic`` gives ``tanh(mean)`` (evaluation); otherwise a tanh-Gaussian sample
        drawn with the learner's own exploration generator.
        """
        obs_t, task_t = self._obs_task(domain, obs, task_idx)
        eps = None if deterministic else self._noise(domain, obs_t.shape[0], self._act_gen)
        with torch.no_grad():
            a = self._act_fn(domain, obs_t, task_t, eps)
        return a.cpu().numpy().astype(np.float32, copy=False)

    def _act_pure(
        self, domain: str, obs: torch.Tensor, task: torch.Tensor, eps: torch.Tensor | None
    ) -> torch.Tensor:
        """``tanh(mean)`` where ``eps`` is None, else the tanh-Gaussian action of noise ``eps``."""
        ((mean, log_std),) = self.actor([(domain, obs, task)])
        return action(mean, log_std, eps)

    def _noise(self, domain: str, n: int, gen: torch.Generator) -> torch.Tensor:
        """Standard-normal ``[n, action_dim]`` from ``gen``: `Actor.sample`'s draw."""
        shape = (n, self.domains[domain].action_dim)
        return torch.randn(shape, generator=gen, device=self.device, dtype=torch.float32)

    def latents(self, domain: str, obs: np.ndarray, task_idx: np.ndarray) -> dict[str, np.ndarray]:
        """Latent vectors for t-SNE (paper section 4.6), each ``[n, width]`` float32.

        ``translation``: the shared trunk's input (translation output, or the padded input of
        ``pad-*`` architectures); ``trunk``: the shared trunk's output.
        """
        obs_t, task_t = self._obs_task(domain, obs, task_idx)
        with torch.no_grad():
            _, xs, hs = self.actor.forward_with_latents([(domain, obs_t, task_t)])
        return {"translation": xs[0].cpu().numpy(), "trunk": hs[0].cpu().numpy()}

    # ------------------------------------------------------------------ learning

    def update(self, batches: Mapping[str, Batch]) -> dict[str, float]:
        """One gradient step of critics, actor and temperatures; see the module docstring.

        ``batches`` maps domain names to their samples; a missing domain or one with zero rows
        takes no part. Returns the step's losses and means (floats; in ``per-domain`` mode
        each is the mean over the domains weighted by their rows).
        """
        groups = self._groups(batches)
        if not groups:
            raise ValueError("update needs at least one sample")
        alpha_before = torch.stack(self._alpha_params).detach().exp()
        for p in (*self._actor_params, *self._critic_params):
            p.grad = None  # a domain left out of this step keeps no gradient of an earlier one
        if self.cfg.actor_update == "joint":
            parts = [self._learn(groups, "joint")]
        else:
            parts = [self._learn([g], g["name"]) for g in groups]

        with torch.no_grad():
            tau = self.cfg.tau
            for g in groups:
                online = self.critics[g["name"]].parameters()
                for tp, p in zip(self.critic_targets[g["name"]].parameters(), online, strict=True):
                    tp.mul_(1.0 - tau).add_(p, alpha=tau)

        counts = sum(g["counts"] for g in groups)
        self.updates += 1
        self.samples += counts
        n_total = float(sum(p["n"] for p in parts))
        present = torch.from_numpy(np.flatnonzero(counts)).to(self.device)
        stats = torch.stack(
            [
                sum(p["critic_loss"] * p["n"] for p in parts) / n_total,
                sum(p["actor_loss"] * p["n"] for p in parts) / n_total,
                sum(p["alpha_loss"] * p["n"] for p in parts) / n_total,
                alpha_before[present].mean(),
                -sum(p["logp_sum"] for p in parts) / n_total,
                sum(p["q_sum"] for p in parts) / (2.0 * n_total),
            ]
        ).tolist()
        keys = ("critic_loss", "actor_loss", "alpha_loss", "alpha", "entropy", "q")
        return dict(zip(keys, stats, strict=True))

    def _groups(self, batches: Mapping[str, Batch]) -> list[dict]:
        """The non-empty batches as tensors on the device, in the learner's domain order."""
        groups = []
        for name in self.domains:
            b = batches.get(name)
            if b is None or len(b) == 0:
                continue
            d = self.domains[name]
            obs, task = self._obs_task(name, b.obs, b.task_idx)
            n = obs.shape[0]
            nobs = self._float(b.next_obs, (n, d.obs_dim), name, "next_obs")
            act = self._float(b.action, (n, d.action_dim), name, "action")
            rew = self._float(b.reward, (n,), name, "reward")
            term = self._float(b.terminated, (n,), name, "terminated")
            onehot = self.actor.one_hot(name, task)  # the critics see the actor's one table
            counts = np.bincount(
                np.asarray(b.task_idx).reshape(-1) + self.offsets[name],
                minlength=len(self.task_keys),
            )
            groups.append(
                {
                    "name": name,
                    "task": task,
                    "gidx": task + self.offsets[name],
                    "counts": counts,
                    "obs": obs,
                    "nobs": nobs,
                    "x": torch.cat([obs, onehot], dim=1),
                    "nx": torch.cat([nobs, onehot], dim=1),
                    "act": act,
                    "rew": rew,
                    "term": term,
                }
            )
        unknown = [name for name in batches if name not in self.domains]
        if unknown:
            self._spec(unknown[0])  # raises the error naming the learner's domains
        return groups

    def _learn(self, groups: list[dict], actor_opt: str) -> dict[str, torch.Tensor | float]:
        """Critic, actor and temperature steps on ``groups`` (one domain, or the union), the
        actor stepped by ``self.actor_opts[actor_opt]``. Losses are means over the groups'
        rows; returns them (detached) with the row count and the sums behind the stats."""
        n_total = float(sum(g["obs"].shape[0] for g in groups))
        names = tuple(g["name"] for g in groups)
        gs = [{k: g[k] for k in _TENSORS} for g in groups]
        alpha = torch.stack(self._alpha_params).detach().exp()
        # The noise of the policy samples, in the order of the eager draws (every next-state
        # sample, then every current-state one), outside any compiled code.
        gen = self._update_gen
        next_eps = [self._noise(g["name"], g["obs"].shape[0], gen) for g in groups]
        eps = [self._noise(g["name"], g["obs"].shape[0], gen) for g in groups]

        critic_loss, q_sum = self._critic_fn(names, gs, next_eps, alpha)
        self._step(self.critic_opt, self._critic_params, critic_loss)
        # Through the just-updated critics, their weights frozen: the actor's gradients are the
        # only ones taken, and a compiled backward pass so computes no critic weight gradients.
        self.critics.requires_grad_(False)
        try:
            actor_loss, logp_all = self._actor_fn(names, gs, eps, alpha)
        finally:
            self.critics.requires_grad_(True)
        self._step(self.actor_opts[actor_opt], self._actor_groups[actor_opt], actor_loss)
        # Per task, unclipped; tasks without rows keep a None gradient.
        gidx = torch.cat([g["gidx"] for g in groups])
        alpha_loss = self._alpha_fn(gidx, logp_all)
        keep = sum(g["counts"] for g in groups) > 0
        self._step(self.alpha_opt, self._alpha_params, alpha_loss, keep=keep, clip=False)
        return {
            "n": n_total,
            "critic_loss": critic_loss.detach(),
            "actor_loss": actor_loss.detach(),
            "alpha_loss": alpha_loss.detach(),
            "logp_sum": logp_all.sum(),
            "q_sum": q_sum,
        }

    def _critic_loss(
        self,
        names: tuple[str, ...],
        gs: list[dict[str, torch.Tensor]],
        next_eps: list[torch.Tensor],
        alpha: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """The critic loss (mean over the groups' rows) and the sum of both Q values, for the
        groups of domains ``names``, next-state policy noise ``next_eps`` and the temperatures
        ``alpha`` (detached). Targets need no graph."""
        n = sum(g["obs"].shape[0] for g in gs)
        gamma = self.cfg.gamma
        with torch.no_grad():
            pairs = zip(names, gs, strict=True)
            next_out = self.actor([(nm, g["nobs"], g["task"]) for nm, g in pairs])
            ys = []
            for nm, g, (mean, log_std), e in zip(names, gs, next_out, next_eps, strict=True):
                a2, logp2 = squash(mean, log_std, e)
                q_targ = self.critic_targets[nm](torch.cat([g["nx"], a2], dim=1), g["task"])
                soft = q_targ.amin(0) - alpha[g["gidx"]] * logp2
                ys.append(g["rew"] + gamma * (1.0 - g["term"]) * soft)
        critic_sum = 0.0
        q_sum = 0.0
        for nm, g, y in zip(names, gs, ys, strict=True):
            q = self.critics[nm](torch.cat([g["x"], g["act"]], dim=1), g["task"])
            critic_sum = critic_sum + (q - y).pow(2).sum()
            q_sum = q_sum + q.detach().sum()
        return critic_sum / n, q_sum

    def _actor_loss(
        self,
        names: tuple[str, ...],
        gs: list[dict[str, torch.Tensor]],
        eps: list[torch.Tensor],
        alpha: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """The actor loss (mean over the rows) and the samples' log-probabilities (detached,
        the groups' rows in order)."""
        n = sum(g["obs"].shape[0] for g in gs)
        outs = self.actor([(nm, g["obs"], g["task"]) for nm, g in zip(names, gs, strict=True)])
        actor_sum = 0.0
        logps = []
        for nm, g, (mean, log_std), e in zip(names, gs, outs, eps, strict=True):
            a, logp = squash(mean, log_std, e)
            q_pi = self.critics[nm](torch.cat([g["x"], a], dim=1), g["task"]).amin(0)
            actor_sum = actor_sum + (alpha[g["gidx"]] * logp - q_pi).sum()
            logps.append(logp.detach())
        return actor_sum / n, torch.cat(logps)

    def _alpha_loss(self, gidx: torch.Tensor, logp: torch.Tensor) -> torch.Tensor:
        """The temperature loss (paper eq. 2, mean over the rows) of samples of global tasks
        ``gidx`` with log-probabilities ``logp``."""
        log_alpha = torch.stack(self._alpha_params)
        return -(log_alpha[gidx] * (logp + self.target_entropy[gidx])).sum() / gidx.shape[0]

    def _step(
        self,
        opt: torch.optim.Optimizer,
        params: list[torch.Tensor],
        loss: torch.Tensor,
        keep: np.ndarray | None = None,
        clip: bool = True,
    ) -> None:
        """Set ``params``' gradients of ``loss`` (None where unused or not kept), clip to
        ``grad_clip`` (when ``clip``), step."""
        grads = torch.autograd.grad(loss, params, allow_unused=True)
        live = []
        for i, (p, g) in enumerate(zip(params, grads, strict=True)):
            if keep is not None and not keep[i]:
                g = None
            p.grad = g
            if g is not None:
                live.append(p)
        if clip and self.cfg.grad_clip > 0 and live:
            torch.nn.utils.clip_grad_norm_(live, self.cfg.grad_clip)
        opt.step()

    # ------------------------------------------------------------------ state

    def _meta(self) -> dict:
        return {
            "arch": self.arch,
            "actor_update": self.cfg.actor_update,
            "num_ids": self.num_ids,
            "domains": [dataclasses.asdict(d) for d in self.domains.values()],
        }

    def state_dict(self) -> dict:
        """Everything for an exact resume. Tensors are references (as in torch's
        ``state_dict``): serialise or deep-copy before further updates."""
        return {
            "meta": self._meta(),
            "actor": self.actor.state_dict(),
            "critics": self.critics.state_dict(),
            "critic_targets": self.critic_targets.state_dict(),
            "log_alpha": self.log_alpha.state_dict(),
            "actor_opts": {k: o.state_dict() for k, o in self.actor_opts.items()},
            "critic_opt": self.critic_opt.state_dict(),
            "alpha_opt": self.alpha_opt.state_dict(),
            "act_rng": self._act_gen.get_state(),
            "update_rng": self._update_gen.get_state(),
            "updates": self.updates,
            "samples": self.samples.copy(),
        }

    def load_state_dict(self, d: dict) -> None:
        """Restore a `state_dict` of a learner with the same architecture and domains."""
        meta = self._meta()
        got = dict(d["meta"])
        got["domains"] = [
            {k: (tuple(v) if isinstance(v, list) else v) for k, v in dom.items()}
            for dom in got["domains"]
        ]
        if got != meta:
            raise ValueError(
                f"learner state is for arch {got.get('arch')!r} with domains "
                f"{[x['name'] for x in got['domains']]}, num_ids {got.get('num_ids')}; "
                f"this learner is arch {meta['arch']!r}, domains {list(self.domains)}, "
                f"num_ids {self.num_ids}"
            )
        self.actor.load_state_dict(d["actor"])
        self.critics.load_state_dict(d["critics"])
        self.critic_targets.load_state_dict(d["critic_targets"])
        self.log_alpha.load_state_dict(d["log_alpha"])
        for k, o in self.actor_opts.items():
            o.load_state_dict(d["actor_opts"][k])
        self.critic_opt.load_state_dict(d["critic_opt"])
        self.alpha_opt.load_state_dict(d["alpha_opt"])
        for gen, key in ((self._act_gen, "act_rng"), (self._update_gen, "update_rng")):
            # A generator state is a CPU byte tensor whatever the generator's device; loading a
            # checkpoint with map_location moves it, and set_state takes only the CPU one.
            state = torch.as_tensor(d[key]).cpu()
            if state.numel() != gen.get_state().numel():
                raise ValueError(
                    f"its {key} generator is of a learner on another kind of device ({state.numel()}-"
                    f"byte state; this {self.device.type} learner's is {gen.get_state().numel()}): "
                    "resume the run on the kind of device it started on (--device)")
            gen.set_state(state)
        self.updates = int(d["updates"])
        self.samples = np.asarray(d["samples"], np.int64).copy()
