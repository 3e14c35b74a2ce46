"""The gradient steps of a run: what the loop takes after a vector step once warm-up is over.

`GradientSteps.take` takes ``train.updates_per_step`` of them: each draws one batch per domain
from the replay buffers, split between the domains and their tasks by the run's ratio at its
progress (`salctl.ratio`), and updates the learner (`salctl.sac.MultiTaskSAC.update`). The
learner's statistics and the domains' shares are summed over the epoch for its record; a
statistic that is NaN or infinite ends the run (`TrainingDiverged`). With
``train.affinity_every`` every so many gradient steps also measure the tasks' affinity (TAG,
`salctl.affinity`) on their batches first; the sums, the run's and the epoch's, are
checkpointed with the run and written by an epoch observer (`salctl.observers.AffinityWriter`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping

import numpy as np

from salctl.errors import SalctlError
from salctl.ratio import batch_counts, ramp_progress, shares
from salctl.seeds import seed_of

__all__ = ["GradientSteps", "TrainingDiverged"]


class TrainingDiverged(SalctlError):
    """A learner statistic became NaN or infinite."""


class GradientSteps:
    """The gradient steps of the run planned as ``plan``, on ``learner`` and ``buffers``."""

    def __init__(self, plan, learner, buffers: Mapping):
        self.cfg = plan.config
        self.learner, self.buffers = learner, buffers
        self.n_tasks = {s.name: s.n_tasks for s in plan.domains}
        n = len(plan.task_keys)
        self.affinity = {"sum": np.zeros((n, n)), "count": np.zeros((n, n), np.int64),
                         "epoch_sum": np.zeros((n, n)), "epoch_count": np.zeros((n, n), np.int64)}
        """Sum and count of the TAG measurements (``train.affinity_every``): the whole run's and
        the current epoch's."""

    def begin_epoch(self) -> dict:
        """A fresh epoch: its TAG sums zeroed; returns its accumulator (statistics, shares and
        the count of gradient steps, which `take` adds to)."""
        for kind in ("epoch_sum", "epoch_count"):
            self.affinity[kind][...] = 0
        return {"stats": {}, "shares": dict.fromkeys(self.n_tasks, 0.0), "updates": 0}

    def affinity_copy(self) -> dict | None:
        """A copy of the TAG sums for the epoch's record (None: the run does not measure)."""
        if not self.cfg.train.affinity_every:
            return None
        return {k: v.copy() for k, v in self.affinity.items()}

    def take(self, epoch: int, env_steps: int, acc: dict, tm: dict[str, float]) -> None:
        """The ``updates_per_step`` gradient steps due after a vector step, ``env_steps`` per
        task taken so far: batches drawn by the ratio's counts at the run's progress,
        statistics and shares summed into ``acc``, seconds into ``tm``."""
        cfg, t = self.cfg, self.cfg.train
        clock = time.perf_counter
        n_tasks = self.n_tasks
        progress = ramp_progress(t.ratio_ramp_steps, self.learner.updates,
                                 env_steps / (t.epochs * t.steps_per_epoch), t.ratio_ramp)
        share = shares(cfg.ratio, list(n_tasks), progress)
        for _ in range(t.updates_per_step):
            counts = batch_counts(
                cfg.sac.batch_size, cfg.ratio, n_tasks, progress, 1.0, self.learner.updates,
            )
            t0 = clock()
            batches = {d: self.buffers[d].sample(c) for d, c in counts.items() if c.sum() > 0}
            t1 = clock()
            if t.affinity_every and self.learner.updates % t.affinity_every == 0:
                self._measure_affinity(batches)
            stats = self.learner.update(batches)
            tm["replay_sample"] += t1 - t0
            tm["update"] += clock() - t1
            for k, v in stats.items():
                acc["stats"][k] = acc["stats"].get(k, 0.0) + v
            for d in n_tasks:
                acc["shares"][d] += share[d]
            acc["updates"] += 1
        bad = [k for k, v in stats.items() if not math.isfinite(v)]
        if bad:
            raise TrainingDiverged(
                f"training diverged at epoch {epoch}, gradient step "
                f"{self.learner.updates}: {bad[0]} is {stats[bad[0]]}"
            )

    def _measure_affinity(self, batches) -> None:
        """One TAG measurement on this update's batches, added to the run's and the epoch's
        sums."""
        from salctl.affinity import action_affinity, lookahead_affinity

        t = self.cfg.train
        if t.affinity_space == "action":
            z = action_affinity(self.learner, batches, t.affinity_lr)
        else:
            z = lookahead_affinity(self.learner, batches, t.affinity_lr,
                                   seed_of(self.cfg.seed, 8, self.learner.updates))
        seen = np.isfinite(z)
        for kind in ("", "epoch_"):
            self.affinity[kind + "sum"][seen] += z[seen]
            self.affinity[kind + "count"] += seen
