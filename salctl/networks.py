"""Actor architectures and the twin multi-head critic of multi-domain, multi-task SAC.

Inputs. A task's network input is its raw observation with the one-hot of its alignment ID
appended (``num_ids`` wide, the same for every domain; tasks of different domains may share an
ID, paper section 4.3). Padded architectures instead lay every domain's observation out in one
``pad_dim = max obs_dim`` vector (paper section 4.1; docs/domains.md, "The padded baselines'
input layout"): the observation body (all but the goal) at the start, zeros, the goal in the
last ``goal_dim`` slots, then the one-hot. The layout is computed from `DomainSpec` alone, never
from a domain's name.

Actors (`ARCHS`; widths and depths from `salctl.config.NetConfig`):

- ``sal``: per-domain translation layer f_theta_i -> shared trunk pi_eta -> per-domain action head
  g_phi_i (paper section 3, Figure 1);
- ``pad-heads``: padded input -> shared trunk (its first layers, ``pad_hidden`` then one to
  ``latent_dim``, map ``pad_dim + num_ids`` to the latent) -> per-domain action heads (Figure 2,
  blue);
- ``pad-max``: padded input -> shared trunk -> one head with the largest action size and one
  output slice per run task, each domain using its first ``action_dim`` dimensions (Figure 2,
  orange);
- ``trans-max``: translation layers -> shared trunk -> the one largest-action head (Figure 2,
  green);
- ``single``: the single-domain MT-SAC baseline (Tables 4-5), input MLP -> trunk -> multi-head
  output with no padding, i.e. ``sal`` on exactly one domain; it refuses any other number.

Every layer is Linear + ReLU. A head ends in one wide Linear with a ``2 * action_dim`` slice per
task (mean, then log-std), and each sample takes its task's slice with a gather: the prototype's
multi-head layer, never a Python loop over tasks, so a forward pass costs the same few kernels
however many tasks a run has. The log-std is clipped to ``[log_std_min, log_std_max]``; the
policy is tanh-Gaussian and its deterministic action is ``tanh(mean)``.

Critic (the same for every architecture, as in the prototype; docs/protocol.md,
``net.critic_hidden``): one `TwinQ` per domain on ``[raw observation, one-hot, action]`` with
``critic_hidden`` layers and one output per task of that domain (sliced by task); no translation
or shared layers, so a domain's critic only ever sees its own data. The two Q networks are stored
stacked (weights ``[2, in, out]``) and evaluated with one batched matmul per layer. Target
copies are updated by Polyak averaging in `salctl.sac`.

All parameters are initialised from an explicit ``torch.Generator`` (PyTorch's default Linear
initialisation, U(-1/sqrt(fan_in), 1/sqrt(fan_in)) for weights and biases), never the global RNG.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import nn

from salctl.acting import squash, tanh_gaussian_log_prob
from salctl.archs import ARCHS, ArchSpec
from salctl.config import NetConfig
from salctl.specs import DomainSpec, task_offsets

__all__ = [
    "ARCHS",
    "Actor",
    "ArchSpec",
    "DomainSpec",
    "TwinQ",
    "squash",
    "tanh_gaussian_log_prob",
]

def _init_linear(layer: nn.Linear, gen: torch.Generator) -> nn.Linear:
    """PyTorch's default Linear initialisation, drawn from ``gen``."""
    bound = 1.0 / math.sqrt(layer.in_features) if layer.in_features > 0 else 0.0
    with torch.no_grad():
        layer.weight.uniform_(-bound, bound, generator=gen)
        layer.bias.uniform_(-bound, bound, generator=gen)
    return layer


def mlp(in_dim: int, widths: Sequence[int], gen: torch.Generator) -> nn.Sequential:
    """Linear + ReLU for each width (an empty ``widths`` is the identity)."""
    layers: list[nn.Module] = []
    for w in widths:
        layers += [_init_linear(nn.Linear(in_dim, w), gen), nn.ReLU(inplace=True)]
        in_dim = w
    return nn.Sequential(*layers)


def one_hot_table(task_ids: Sequence[int], num_ids: int) -> torch.Tensor:
    """``[n_tasks, num_ids]`` float one-hot of each task's alignment ID."""
    table = torch.zeros(len(task_ids), num_ids)
    table[torch.arange(len(task_ids)), torch.as_tensor(task_ids, dtype=torch.long)] = 1.0
    return table


def pad_columns(spec: DomainSpec, pad_dim: int) -> torch.Tensor:
    """Destination column in the padded layout of each of ``spec``'s observation entries."""
    body = spec.obs_dim - spec.goal_dim
    return torch.cat([torch.arange(body), torch.arange(pad_dim - spec.goal_dim, pad_dim)]).long()


class MultiHead(nn.Module):
    """An MLP ending in one wide Linear with a ``2 * width`` slice per task.

    ``forward(h, task)`` returns each sample's own task slice as ``(mean, log_std)``, each
    ``[n, width]``, by a gather over the ``[n, n_tasks, 2 * width]`` output.
    """

    def __init__(
        self, in_dim: int, hidden: Sequence[int], n_tasks: int, width: int, gen: torch.Generator
    ):
        super().__init__()
        self.n_tasks = n_tasks
        self.width = width
        self.body = mlp(in_dim, hidden, gen)
        last = hidden[-1] if hidden else in_dim
        self.out = _init_linear(nn.Linear(last, n_tasks * 2 * width), gen)

    def forward(self, h: torch.Tensor, task: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        out = self.out(self.body(h)).view(-1, self.n_tasks, 2 * self.width)
        idx = task.view(-1, 1, 1).expand(-1, 1, 2 * self.width)
        sel = out.gather(1, idx).squeeze(1)
        return sel[:, : self.width], sel[:, self.width :]


class Actor(nn.Module):
    """A tanh-Gaussian actor over several domains; see the module docstring for the layouts.

    ``forward`` takes ``[(domain, obs, task)]`` groups, ``obs`` ``[n, obs_dim]`` float and
    ``task`` ``[n]`` long (local task index within the domain), runs each domain's input layer
    once, the shared trunk once on all groups together, and returns ``(mean, log_std)`` per
    group, each ``[n, action_dim]`` with ``log_std`` already clipped.
    """

    def __init__(
        self,
        domains: Sequence[DomainSpec],
        num_ids: int,
        arch: str,
        net: NetConfig,
        gen: torch.Generator,
    ):
        super().__init__()
        if arch not in ARCHS:
            raise ValueError(f"unknown architecture {arch!r}; valid: {', '.join(ARCHS)}")
        spec = ARCHS[arch]
        domains = tuple(domains)
        if not domains:
            raise ValueError("an actor needs at least one domain")
        if spec.single_domain and len(domains) != 1:
            raise ValueError(
                f"architecture {arch!r} trains exactly one domain, got {len(domains)}: "
                f"{', '.join(d.name for d in domains)}"
            )
        names = [d.name for d in domains]
        if len(set(names)) != len(names):
            raise ValueError(f"domain names repeat: {names}")
        for d in domains:
            bad = [i for i in d.task_ids if not 0 <= i < num_ids]
            if bad:
                raise ValueError(f"domain {d.name!r}: task IDs {bad} outside [0, {num_ids})")

        self.arch = arch
        self.spec = spec
        self.domains = {d.name: d for d in domains}
        self.num_ids = num_ids
        self.log_std_min = net.log_std_min
        self.log_std_max = net.log_std_max
        self.pad_dim = max(d.obs_dim for d in domains)
        # Global task index = offset of the domain + local index (the shared head's slices).
        self.offsets = dict(zip(self.domains, task_offsets(domains), strict=True))
        self.n_tasks_total = total = sum(d.n_tasks for d in domains)
        self.max_action_dim = max(d.action_dim for d in domains)

        for d in domains:
            self.register_buffer(f"onehot_{d.name}", one_hot_table(d.task_ids, num_ids), False)
            if spec.padded:
                self.register_buffer(f"cols_{d.name}", pad_columns(d, self.pad_dim), False)

        if spec.padded:
            self.translation = None
            first = [*net.pad_hidden, net.latent_dim]
            trunk_in = self.pad_dim + num_ids
        else:
            self.translation = nn.ModuleDict(
                {
                    d.name: mlp(d.obs_dim + num_ids, (*net.translation_hidden, net.latent_dim), gen)
                    for d in domains
                }
            )
            first = []
            trunk_in = net.latent_dim
        trunk_widths = (*first, *net.trunk_hidden)
        self.trunk = mlp(trunk_in, trunk_widths, gen)
        trunk_out = trunk_widths[-1] if trunk_widths else trunk_in

        if spec.shared_head:
            self.heads = None
            self.shared_head = MultiHead(
                trunk_out, net.head_hidden, total, self.max_action_dim, gen
            )
        else:
            self.shared_head = None
            self.heads = nn.ModuleDict(
                {
                    d.name: MultiHead(trunk_out, net.head_hidden, d.n_tasks, d.action_dim, gen)
                    for d in domains
                }
            )

    def one_hot(self, domain: str, task: torch.Tensor) -> torch.Tensor:
        """``[n, num_ids]`` one-hot of each sample's task (local index ``task`` ``[n]``)."""
        return getattr(self, f"onehot_{domain}")[task]

    def domain_parameters(self, name: str) -> list[nn.Parameter]:
        """The parameters a step on domain ``name``'s samples can move: its translation layer
        (if any), the shared trunk, and its action head (or the shared largest-action head)."""
        self._domain(name)
        mods: list[nn.Module] = []
        if self.translation is not None:
            mods.append(self.translation[name])
        mods.append(self.trunk)
        mods.append(self.heads[name] if self.heads is not None else self.shared_head)
        return [p for m in mods for p in m.parameters()]

    def _domain(self, name: str) -> DomainSpec:
        try:
            return self.domains[name]
        except KeyError:
            raise ValueError(
                f"unknown domain {name!r}; this actor has {', '.join(self.domains)}"
            ) from None

    def encode(self, domain: str, obs: torch.Tensor, task: torch.Tensor) -> torch.Tensor:
        """The trunk's input for ``obs`` ``[n, obs_dim]``: translation output or padded input."""
        d = self._domain(domain)
        if obs.shape[1] != d.obs_dim:
            raise ValueError(f"domain {domain!r}: obs has {obs.shape[1]} entries, not {d.obs_dim}")
        onehot = self.one_hot(domain, task)
        if self.translation is not None:
            return self.translation[domain](torch.cat([obs, onehot], dim=1))
        x = obs.new_zeros(obs.shape[0], self.pad_dim + self.num_ids)
        x[:, getattr(self, f"cols_{domain}")] = obs
        x[:, self.pad_dim :] = onehot
        return x

    def _heads(
        self, groups: Sequence[tuple[str, torch.Tensor]], hs: Sequence[torch.Tensor]
    ) -> list[tuple[torch.Tensor, torch.Tensor]]:
        if self.heads is not None:
            outs = [self.heads[name](h, task) for (name, task), h in zip(groups, hs, strict=True)]
        else:
            # One wide head over all run tasks, run once on the union; a domain keeps its first
            # action_dim dimensions of mean and log-std (paper section 4.1).
            gidx = torch.cat([task + self.offsets[name] for name, task in groups])
            mean, log_std = self.shared_head(torch.cat(list(hs)), gidx)
            sizes = [h.shape[0] for h in hs]
            outs = [
                (m[:, : self.domains[name].action_dim], s[:, : self.domains[name].action_dim])
                for (name, _), m, s in zip(
                    groups, mean.split(sizes), log_std.split(sizes), strict=True
                )
            ]
        return [(m, s.clamp(self.log_std_min, self.log_std_max)) for m, s in outs]

    def forward_with_latents(
        self, groups: Sequence[tuple[str, torch.Tensor, torch.Tensor]]
    ) -> tuple[list[tuple[torch.Tensor, torch.Tensor]], list[torch.Tensor], list[torch.Tensor]]:
        """``(outputs, trunk inputs, trunk outputs)``, one entry per group."""
        xs = [self.encode(name, obs, task) for name, obs, task in groups]
        sizes = [x.shape[0] for x in xs]
        hs = list(self.trunk(torch.cat(xs) if len(xs) > 1 else xs[0]).split(sizes))
        outs = self._heads([(name, task) for name, _, task in groups], hs)
        return outs, xs, hs

    def forward(
        self, groups: Sequence[tuple[str, torch.Tensor, torch.Tensor]]
    ) -> list[tuple[torch.Tensor, torch.Tensor]]:
        return self.forward_with_latents(groups)[0]

    @staticmethod
    def sample(
        mean: torch.Tensor, log_std: torch.Tensor, gen: torch.Generator
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Reparameterised ``(action [n, A], log_prob [n])`` drawn with ``gen``."""
        eps = torch.randn(mean.shape, generator=gen, device=mean.device, dtype=mean.dtype)
        return squash(mean, log_std, eps)


def actor_from_state(plan, state: dict, what: str = "checkpoint") -> Actor:
    """The actor of checkpoint state ``state`` (`salctl.checkpoints.read_checkpoint`) of a run
    planned as ``plan`` (`salctl.plan.RunPlan`), on the CPU, for acting only. A state that does
    not fit the plan is one `SalctlError` line naming ``what``."""
    from salctl.errors import SalctlError

    cfg = plan.config
    actor = Actor(plan.domains, plan.num_ids, cfg.arch, cfg.net, torch.Generator().manual_seed(0))
    try:
        actor.load_state_dict(state["learner"]["actor"])
    except Exception as e:
        raise SalctlError(f"{what} could not be loaded "
                          f"({type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''})") from None
    return actor.eval().requires_grad_(False)


class TwinQ(nn.Module):
    """Two multi-head Q networks of one domain, stored stacked and evaluated together.

    ``forward(x, task)`` with ``x = [obs, one-hot, action]`` ``[n, in_dim]`` and ``task`` ``[n]``
    returns ``[2, n]``: both networks' value of each sample's own task.
    """

    def __init__(self, in_dim: int, hidden: Sequence[int], n_tasks: int, gen: torch.Generator):
        super().__init__()
        self.n_tasks = n_tasks
        widths = [*hidden, n_tasks]
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for w in widths:
            bound = 1.0 / math.sqrt(in_dim)
            weight = torch.empty(2, in_dim, w).uniform_(-bound, bound, generator=gen)
            bias = torch.empty(2, 1, w).uniform_(-bound, bound, generator=gen)
            self.weights.append(nn.Parameter(weight))
            self.biases.append(nn.Parameter(bias))
            in_dim = w

    def forward(self, x: torch.Tensor, task: torch.Tensor) -> torch.Tensor:
        h = torch.baddbmm(self.biases[0], x.unsqueeze(0).expand(2, -1, -1), self.weights[0])
        for w, b in zip(self.weights[1:], self.biases[1:], strict=True):
            h = torch.baddbmm(b, h.relu_(), w)
        return h.gather(2, task.view(1, -1, 1).expand(2, -1, 1)).squeeze(2)
