"""The actor architectures by name: what each is made of, readable without importing torch.

`salctl.networks` builds them; planning, validation and the CLI read this table alone.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["ACTOR_UPDATES", "ARCHS", "COMPILE_SETTINGS", "ArchSpec", "default_alignment"]

ACTOR_UPDATES = ("per-domain", "joint")
"""How one gradient step updates the actor (``SACConfig.actor_update``, `salctl.sac`)."""
COMPILE_SETTINGS = ("auto", "on", "off")
"""Whether the learner's hot paths run through ``torch.compile`` (``SACConfig.compile``,
`salctl.sac`): ``auto`` on a CUDA device only, ``on``, ``off``."""


@dataclass(frozen=True)
class ArchSpec:
    """What an actor architecture is made of."""

    padded: bool
    """Shared padded input layout instead of per-domain translation layers."""
    shared_head: bool
    """One head of the largest action size over all run tasks instead of per-domain heads."""
    single_domain: bool
    """Refuse anything but exactly one domain. Such an architecture is the single-domain
    multi-task baseline, whose task identifier is "a one-hot encoding of the task" (paper
    appendix D): one one-hot slot per task, so its default alignment is ``unique`` and an
    alignment that gives two of its tasks one slot is refused."""
    description: str


ARCHS: dict[str, ArchSpec] = {
    "sal": ArchSpec(
        padded=False,
        shared_head=False,
        single_domain=False,
        description="translation layers -> shared trunk -> per-domain action heads (Figure 1)",
    ),
    "pad-heads": ArchSpec(
        padded=True,
        shared_head=False,
        single_domain=False,
        description="padded inputs -> shared trunk -> per-domain action heads (Figure 2, blue)",
    ),
    "pad-max": ArchSpec(
        padded=True,
        shared_head=True,
        single_domain=False,
        description="padded inputs -> shared trunk -> one largest-action head (Figure 2, orange)",
    ),
    "trans-max": ArchSpec(
        padded=False,
        shared_head=True,
        single_domain=False,
        description="translation layers -> shared trunk -> one largest-action head (Figure 2, green)",
    ),
    "single": ArchSpec(
        padded=False,
        shared_head=False,
        single_domain=True,
        description="single-domain MT-SAC: input MLP -> trunk -> multi-head output (Tables 4-5)",
    ),
}


def default_alignment(arch: str) -> str:
    """The alignment a run of ``arch`` uses when none is named: ``unique`` for a single-domain
    architecture (one-hot task IDs, paper appendix D), the paper's ``manual`` otherwise."""
    spec = ARCHS.get(arch)
    return "unique" if spec is not None and spec.single_domain else "manual"
