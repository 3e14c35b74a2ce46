"""Every random stream of a run is seeded from the run's seed through `seed_of`.

Each stream has a tag of its own as the second part: 1 learner, 2 loop (warm-up actions), 3
training resets, 4 evaluation resets, 5 evaluation noise, 6 and 7 decoupled noise and warm-up,
8 TAG's lookahead, 9 inference probes. No salctl imports.
"""

from __future__ import annotations

import numpy as np

__all__ = ["seed_of"]


def seed_of(*parts: int) -> int:
    """A 31-bit seed that depends only on ``parts``, their number included: a SeedSequence
    reads its entropy as one integer, so ``(s, 6, u)`` and ``(s, 6, u, 0)`` would otherwise
    be the same stream."""
    return int(np.random.SeedSequence([*parts, len(parts)]).generate_state(1)[0] & 0x7FFFFFFF)
