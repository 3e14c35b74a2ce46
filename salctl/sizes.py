"""The learner's sizes from its configuration alone, without torch: the parameter counts of the
actor and the critics, and the bytes of the learner's checkpointed state.

A dry run and a study plan print these before anything is built; building the learner to count
them imported torch and set up its optimizers, seconds of CPU for a few numbers. The layer
sizes are those `salctl.networks` builds (its module docstring has the layouts), from the same
`salctl.config.NetConfig` fields; tests/test_networks.py holds every architecture's counts
equal to the built networks' ``numel``, and tests/test_estimate.py the state's bytes equal to a
stepped learner's.

A parameter tensor's size here is its element count; every parameter is float32.
"""

from __future__ import annotations

from collections.abc import Sequence

from salctl.archs import ACTOR_UPDATES, ARCHS
from salctl.config import NetConfig, SACConfig
from salctl.specs import DomainSpec

__all__ = ["actor_parameters", "actor_tensors", "critic_parameters", "critic_tensors",
           "learner_state_bytes"]

FLOAT_BYTES = 4
"""Bytes of a float32 entry: the parameters, Adam's moments and its step counter."""


def _linear(in_dim: int, out_dim: int) -> list[int]:
    """The weight and bias of ``nn.Linear(in_dim, out_dim)``."""
    return [in_dim * out_dim, out_dim]


def _mlp(in_dim: int, widths: Sequence[int]) -> tuple[list[int], int]:
    """``salctl.networks.mlp``'s tensors, and its output width."""
    out: list[int] = []
    for w in widths:
        out += _linear(in_dim, w)
        in_dim = w
    return out, in_dim


def _multi_head(in_dim: int, hidden: Sequence[int], n_tasks: int, width: int) -> list[int]:
    """``salctl.networks.MultiHead``'s tensors: its body, then one ``2 * width`` slice a task."""
    body, last = _mlp(in_dim, hidden)
    return body + _linear(last, n_tasks * 2 * width)


def actor_tensors(domains: Sequence[DomainSpec], num_ids: int, arch: str,
                  net: NetConfig) -> dict[str, list[int]]:
    """The sizes of the actor's parameter tensors by part: ``translation/<domain>`` (translating
    architectures), ``trunk``, and ``head/<domain>`` or the one shared ``head``."""
    if arch not in ARCHS:
        raise ValueError(f"unknown architecture {arch!r}; valid: {', '.join(ARCHS)}")
    spec = ARCHS[arch]
    parts: dict[str, list[int]] = {}
    if spec.padded:
        first = [*net.pad_hidden, net.latent_dim]
        trunk_in = max(d.obs_dim for d in domains) + num_ids
    else:
        for d in domains:
            parts[f"translation/{d.name}"] = _mlp(
                d.obs_dim + num_ids, (*net.translation_hidden, net.latent_dim))[0]
        first = []
        trunk_in = net.latent_dim
    parts["trunk"], trunk_out = _mlp(trunk_in, (*first, *net.trunk_hidden))
    if spec.shared_head:
        parts["head"] = _multi_head(trunk_out, net.head_hidden, sum(d.n_tasks for d in domains),
                                    max(d.action_dim for d in domains))
    else:
        for d in domains:
            parts[f"head/{d.name}"] = _multi_head(trunk_out, net.head_hidden, d.n_tasks,
                                                  d.action_dim)
    return parts


def critic_tensors(domains: Sequence[DomainSpec], num_ids: int, net: NetConfig) -> list[int]:
    """The sizes of the critics' parameter tensors: each domain's `salctl.networks.TwinQ` on
    ``[obs, one-hot, action]``, two stacked networks per layer, one output per task (its
    weights, then its biases)."""
    out: list[int] = []
    for d in domains:
        widths = (*net.critic_hidden, d.n_tasks)
        ins = (d.obs_dim + num_ids + d.action_dim, *widths[:-1])
        out += [2 * i * w for i, w in zip(ins, widths, strict=True)] + [2 * w for w in widths]
    return out


def actor_parameters(domains: Sequence[DomainSpec], num_ids: int, arch: str,
                     net: NetConfig) -> int:
    """The actor's parameter count (``sum(p.numel() for p in actor.parameters())``)."""
    return sum(sum(t) for t in actor_tensors(domains, num_ids, arch, net).values())


def critic_parameters(domains: Sequence[DomainSpec], num_ids: int, net: NetConfig) -> int:
    """The critics' parameter count, targets not included."""
    return sum(critic_tensors(domains, num_ids, net))


def _actor_groups(domains: Sequence[DomainSpec], parts: dict[str, list[int]],
                  actor_update: str) -> list[list[int]]:
    """The tensors each actor optimizer of `salctl.sac.MultiTaskSAC` holds: one optimizer of
    all of them (``joint``), or one per domain over its translation layer, the shared trunk and
    its head or the shared one (``per-domain``: the trunk is in every domain's)."""
    if actor_update == "joint":
        return [[t for ts in parts.values() for t in ts]]
    if actor_update == "per-domain":
        return [[*parts.get(f"translation/{d.name}", []), *parts["trunk"],
                 *parts.get(f"head/{d.name}", parts.get("head", []))] for d in domains]
    raise ValueError(f"unknown actor_update {actor_update!r}; valid: {', '.join(ACTOR_UPDATES)}")


def learner_state_bytes(domains: Sequence[DomainSpec], num_ids: int, arch: str, net: NetConfig,
                        sac: SACConfig) -> int:
    """Bytes of the learner's checkpointed state once it has stepped (what
    `salctl.estimate.learner_state_bytes` reads off a built learner): the actor, the critics
    and their targets, and for every tensor each Adam optimizer holds (the actor's, the
    critics', the per-task temperatures') two moments of its size and a step counter."""
    parts = actor_tensors(domains, num_ids, arch, net)
    critics = critic_tensors(domains, num_ids, net)
    held = [t for ts in _actor_groups(domains, parts, sac.actor_update) for t in ts]
    held += critics + [1] * sum(d.n_tasks for d in domains)  # a log-temperature per task
    out = sum(sum(ts) for ts in parts.values()) + 2 * sum(critics)
    out += sum(2 * t + 1 for t in held)
    return FLOAT_BYTES * out
