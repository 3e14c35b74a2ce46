"""Every random stream of a run is seeded from the run's seed through `seed_of`.

Each stream has a tag of its own as the second part: 1 learner, 2 loop (warm-up actions), 3
training resets, 4 evaluation resets, 5 evaluation noise, 6 and 7 decoupled noise and warm-up,
8 TAG's lookahead, 9 inference probes. No salctl imports.

Evaluation's streams are keyed on names (`domain_key`): resets (4) on the domain's, noise (5)
on the task's, never on their places among the run's domains or tasks, so a task is evaluated
from the same start states, with the same noise, whichever tasks share its run: a
single-domain run and a SAL run of the same seed are compared episode for episode. Runs recorded before this (their recorded versions lack ``eval_seeds``, see
`eval_by_place`) were keyed on the place, and are resumed and replayed so.
"""

from __future__ import annotations

import zlib
from collections.abc import Mapping
from typing import Any

import numpy as np

__all__ = ["EVAL_SEEDS", "domain_key", "eval_by_place", "seed_of"]

EVAL_SEEDS = "domain"
"""What a new run records as ``eval_seeds`` in its versions: evaluation keyed on the domain's
name."""


def seed_of(*parts: int) -> int:
    """A 31-bit seed that depends only on ``parts``, their number included: a SeedSequence
    reads its entropy as one integer, so ``(s, 6, u)`` and ``(s, 6, u, 0)`` would otherwise
    be the same stream."""
    return int(np.random.SeedSequence([*parts, len(parts)]).generate_state(1)[0] & 0x7FFFFFFF)


def domain_key(name: str) -> int:
    """A 31-bit integer that depends only on ``name``, a domain's or a task's key (CRC-32: the
    same in every process and on every machine, unlike `hash`)."""
    return zlib.crc32(name.encode()) & 0x7FFFFFFF


def eval_by_place(versions: Mapping[str, Any] | None) -> bool:
    """Whether the run of recorded ``versions`` keys its evaluation seeds on the domain's place
    among the run's domains: a run recorded before runs recorded ``eval_seeds``."""
    return (versions or {}).get("eval_seeds") != EVAL_SEEDS
